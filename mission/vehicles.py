"""From a mission to the simulator's and the bridge's vehicle tables (the wiring layer)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.sim.server import SimConfig, SimVehicle
from mission.model import Mission
from planner.guidance import air_relative
from planner.initial import initial_state
from planner.model import GRAVITY, wind_at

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


@dataclass(frozen=True)
class Gate:
    """Where and how UAV ``index`` starts the run: ENU m, heading CCW from east (rad),
    speed m/s, turn rate rad/s, altitude m above the origin."""

    x: float
    y: float
    heading: float
    speed: float
    turn_rate: float
    alt: float


@dataclass(frozen=True)
class Home:
    """Where a UAV stands before a ground start, and its runway heading (rad, CCW from
    east): ENU m, altitude m above the origin."""

    x: float
    y: float
    alt: float
    heading: float


def gates(m: Mission) -> list[Gate]:
    """Every UAV's start state (the plan's state at t = 0)."""
    state = initial_state(m.problem())
    return [Gate(float(state[0, 1, i]), float(state[1, 1, i]), float(state[2, 1, i]),
                 float(state[3, 1, i]), float(state[4, 1, i]), m.start_alt(i))
            for i in range(len(m.uavs))]


def homes(m: Mission) -> list[Home]:
    """Every UAV's home: the mission's, facing its start point, or by default
    ``launch.home_distance`` behind the start point on the start heading."""
    out = []
    for u, g in zip(m.uavs, gates(m), strict=True):
        if u.home is not None:
            x, y, alt = u.home
            far = math.hypot(g.x - x, g.y - y) > 1.0
            heading = math.atan2(g.y - y, g.x - x) if far else g.heading
            out.append(Home(x, y, alt, heading))
        else:
            d = m.launch.home_distance
            out.append(Home(g.x - d * math.cos(g.heading), g.y - d * math.sin(g.heading), 0.0,
                            g.heading))
    return out


def sim_config(m: Mission, speedup: float = 1.0, only: tuple[str, ...] | None = None,
               base: int = BASE_PORT, **options) -> SimConfig:
    """One endpoint per UAV of ``m`` (``only``: a subset by id): in the air at its start
    state, or on the ground at its home for a ground start."""
    offset = listen_offset(len(m.uavs))
    vehicles = []
    ground = m.launch.start == "ground"
    wind: tuple[float, float] = options.setdefault("wind", m.wind)
    layers = np.array(options.setdefault("wind_layers", m.wind_layers), float).reshape(-1, 3)

    def air(g: Gate) -> tuple[float, float, float]:
        """An air start: the start state is ground-relative, the vehicle's air-relative
        (in the wind at its altitude)."""
        e, n = wind_at(wind, layers if len(layers) else None, g.alt)
        th, v, w = air_relative(g.heading, g.speed, g.turn_rate, (float(e), float(n)))
        return float(th), float(v), float(w)

    starts = [(h.x, h.y, h.heading, 0.0, 0.0, h.alt) for h in homes(m)] if ground else \
        [(g.x, g.y, *air(g), g.alt) for g in gates(m)]
    for i, (u, (x, y, heading, speed, turn_rate, alt)) in enumerate(
            zip(m.uavs, starts, strict=True)):
        if only is not None and u.id not in only:
            continue
        lim = u.limits
        vehicles.append(SimVehicle(
            id=u.id, sysid=sysid(i), url=f"udpout:127.0.0.1:{base + i}",
            local_port=base + offset + i, x=x, y=y, heading=heading, speed=speed,
            turn_rate=turn_rate, alt=alt, on_ground=ground,
            v_min=lim.speed_min, v_max=lim.speed_max,
            w_max=math.inf if lim.turn_rate_max is None else lim.turn_rate_max,
            r_min=math.inf if lim.min_turn_radius is None else lim.min_turn_radius,
            f_max=lim.force_max, decel=lim.decel_max, tau_max=lim.torque_max,
            g_tan_bank=math.inf if lim.bank_max is None else GRAVITY * math.tan(lim.bank_max)))
    o = m.origin
    options.setdefault("takeoff_alt", m.launch.takeoff_alt)
    return SimConfig(tuple(vehicles), (o.lat, o.lon, o.alt), speedup=speedup, **options)
