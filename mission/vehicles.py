"""From a mission to the simulator's and the bridge's vehicle tables (the wiring layer)."""

from __future__ import annotations

import math

from mavlink_bridge.sim.server import SimConfig, SimVehicle
from mission.model import Mission
from planner.initial import initial_state

BASE_PORT = 14540  # PX4 SITL: instance i sends to 14540 + i ...
LISTEN_OFFSET = 40  # ... and listens on 14580 + i (up to 40 vehicles)


def listen_offset(n: int) -> int:
    """Port offset of the simulator's listening ports: PX4's 40 while that leaves no
    overlap with the bridge's ports, else clear of all of them."""
    return LISTEN_OFFSET if n <= LISTEN_OFFSET else 100 * (n // 100 + 1)


def sysid(index: int) -> int:
    """MAVLink system id of vehicle ``index``: 1, 2, ... 250, then again from 1 (every
    vehicle has a link of its own, so ids only need to be unique per link)."""
    return index % 250 + 1


def vehicle_url(index: int, base: int = BASE_PORT) -> str:
    """Where the bridge listens for vehicle ``index`` (and the simulator sends)."""
    return f"udpin:127.0.0.1:{base + index}"


def sim_config(m: Mission, speedup: float = 1.0, only: tuple[str, ...] | None = None,
               base: int = BASE_PORT, **options) -> SimConfig:
    """One endpoint per UAV of ``m`` at its initial state (``only``: a subset by id)."""
    state = initial_state(m.problem())
    offset = listen_offset(len(m.uavs))
    vehicles = []
    for i, u in enumerate(m.uavs):
        if only is not None and u.id not in only:
            continue
        lim = u.limits
        vehicles.append(SimVehicle(
            id=u.id, sysid=sysid(i), url=f"udpout:127.0.0.1:{base + i}",
            local_port=base + offset + i,
            x=float(state[0, 1, i]), y=float(state[1, 1, i]), heading=float(state[2, 1, i]),
            speed=float(state[3, 1, i]), turn_rate=float(state[4, 1, i]), alt=u.alt,
            v_min=lim.speed_min, v_max=lim.speed_max,
            w_max=math.inf if lim.turn_rate_max is None else lim.turn_rate_max,
            r_min=math.inf if lim.min_turn_radius is None else lim.min_turn_radius,
            f_max=lim.force_max, decel=lim.decel_max, tau_max=lim.torque_max))
    o = m.origin
    return SimConfig(tuple(vehicles), (o.lat, o.lon, o.alt), speedup=speedup, **options)
