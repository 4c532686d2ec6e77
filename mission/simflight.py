"""Plans flown in-process against the simulator's vehicle model: the pure, vectorised
:func:`mavlink_bridge.sim.vehicle.step`, with no sockets and no autopilot in between, for a
study of many missions (``phantom sweep --fly``).

Each UAV starts in the air at its start state (air-relative in the mission's wind) and is
given its plan as TRACK setpoints at the plan's sample rate (10 Hz at the defaults), each
extrapolated by the vehicle model until the next, as the simulator flies the bridge's;
the vehicles of many missions are stepped together. Measured at every setpoint: each UAV's
tracking error (its position, with the reported-position noise if asked, from its
reference at that time) and the coherence spread (the largest distance between the
phantoms the radars see from the UAVs, in the plane, as the flight report's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.sim import vehicle as V
from mission.model import Mission
from mission.vehicles import sim_config
from planner.echo import planar_spread
from planner.model import wind_at
from planner.plan import Plan

TICK = 0.02  # s per vehicle-model step: the simulator's


@dataclass(frozen=True)
class Flown:
    """One mission's in-process flight: per UAV id its largest tracking error (m), the
    largest coherence spread (m), and the time flown (s)."""

    tracking: dict[str, float]
    coherence: float
    t_end: float


class _LaneWind(V.Wind):
    """Each vehicle's own wind (the missions of a batch have their own): (N,) arrays, and
    per-mission layers by altitude."""

    def __init__(self, east: np.ndarray, north: np.ndarray,
                 layered: list[tuple[slice, np.ndarray, tuple[float, float]]]) -> None:
        super().__init__()
        self.east_lanes, self.north_lanes, self.layered = east, north, layered

    def at(self, alt: np.ndarray) -> tuple:
        if not self.layered:
            return self.east_lanes, self.north_lanes
        e, n = self.east_lanes.copy(), self.north_lanes.copy()
        for cols, layers, base in self.layered:
            e[cols], n[cols] = wind_at(base, layers, alt[cols])
        return e, n


def _teams(arrays: tuple[np.ndarray, ...], starts: np.ndarray, same: bool):
    """(mission index or indices, its UAVs' rows of each of ``arrays`` (V, 2)): all
    missions at once when their teams are of one size, else one by one."""
    if same:
        n = int(starts[1] - starts[0])
        yield slice(None), tuple(a.reshape(-1, n, 2) for a in arrays)
        return
    for j in range(len(starts) - 1):
        yield j, tuple(a[starts[j]:starts[j + 1]] for a in arrays)


def fly(missions: Sequence[Mission], plans: Sequence[Plan], noise: float = 0.0,
        seed: int = 0) -> list[Flown]:
    """Fly every plan (with at least one horizon) with its mission's vehicles and wind."""
    configs = [sim_config(m) for m in missions]
    vehicles = [v for c in configs for v in c.vehicles]
    arr = lambda name: np.array([getattr(v, name) for v in vehicles], float)  # noqa: E731
    state = V.FleetState(arr("x"), arr("y"), arr("heading"), arr("speed"),
                           arr("turn_rate"), arr("alt"))
    limits = V.VehicleLimits(arr("v_min"), arr("v_max"), arr("w_max"), arr("r_min"),
                             arr("f_max"), arr("decel"), arr("tau_max"), arr("g_tan_bank"))
    sizes = [len(c.vehicles) for c in configs]
    starts = np.cumsum([0, *sizes])
    layered = []
    for k, m in enumerate(missions):
        if m.wind_layers:
            layered.append((slice(starts[k], starts[k + 1]), np.array(m.wind_layers, float),
                            m.wind))
    wind = _LaneWind(np.repeat([m.wind[0] for m in missions], sizes).astype(float),
                     np.repeat([m.wind[1] for m in missions], sizes).astype(float), layered)
    # every plan's setpoints on one clock (its samples), held at the last after its end
    samples = [p.samples() for p in plans]
    step_t = float(samples[0][0][1] - samples[0][0][0])
    count = max(len(s[0]) for s in samples)
    refs = np.empty((count, len(vehicles), 9))
    phantom = np.empty((count, len(missions), 9))
    valid = np.zeros((count, len(vehicles)), bool)
    for k, (times, ph, uavs) in enumerate(samples):
        cols = slice(starts[k], starts[k + 1])
        refs[:len(times), cols], refs[len(times):, cols] = uavs, uavs[-1]
        phantom[:len(times), k], phantom[len(times):, k] = ph, ph[-1]
        valid[:len(times), cols] = True
    radars = np.concatenate([p.problem.radars for p in plans])  # (N, 2)
    owner = np.repeat(np.arange(len(missions)), sizes)
    same = len(set(sizes)) == 1
    cmd = V.FleetCommand.idle(len(vehicles), state.alt)
    cmd.mode[:] = V.TRACK
    rng = np.random.default_rng(seed)
    tracking = np.zeros(len(vehicles))
    spread = np.zeros(len(missions))
    per_setpoint = max(1, round(step_t / TICK))
    t = 0.0
    for k in range(count):
        t = k * step_t
        ref = refs[k]
        # measure where each vehicle is at the setpoint's time
        x, y = state.x, state.y
        if noise > 0:
            x = x + rng.normal(0.0, noise, x.shape)
            y = y + rng.normal(0.0, noise, y.shape)
        err = np.hypot(x - ref[:, 0], y - ref[:, 1])
        tracking = np.where(valid[k], np.maximum(tracking, err), tracking)
        ph = phantom[k][owner]  # each vehicle's mission's phantom
        flown = np.stack([x, y], 1)
        live = valid[k, starts[:-1]]  # the missions still flying their plan
        for j, (b, p, u) in _teams((radars, ph[:, :2], flown), starts, same):
            gap = planar_spread(b, p, u)
            spread[j] = np.where(live[j], np.maximum(spread[j], gap), spread[j])
        # the setpoint: the reference here, flown until the next
        cmd.px, cmd.py = ref[:, 0].copy(), ref[:, 1].copy()
        cmd.vx, cmd.vy = ref[:, 3] * np.cos(ref[:, 2]), ref[:, 3] * np.sin(ref[:, 2])
        cmd.w_ref, cmd.alt_ref = ref[:, 4].copy(), ref[:, 7].copy()
        cmd.t_ref = np.full(len(vehicles), t)
        for q in range(per_setpoint):
            state = V.step(state, cmd, limits, t + q * TICK, TICK, wind)
    out = []
    for k, (m, s) in enumerate(zip(missions, samples, strict=True)):
        lanes = range(starts[k], starts[k + 1])
        out.append(Flown({u.id: float(tracking[i]) for u, i in zip(m.uavs, lanes, strict=True)},
                         float(spread[k]), float(s[0][-1])))
    return out
