"""The join-up of a ground start, planned: each UAV from where it departs to its start
gate, layered apart in altitude where two paths would come closer than
``safety.separation_min``; and, before any vehicle has flown, predicted from its home.

In flight the join-up is planned from where the vehicles are once out of the take-off
(:class:`mission.phases.GroundStart`). Before take-off (`phantom check` and `plan`) the
same planner runs from a predicted departure: a straight climb on the runway heading at
``TAKEOFF_CLIMB`` to the take-off altitude, then ``ROLL_OUT`` seconds straight on at the
gate speed, as the flight does. The prediction's figures are the plan's; the flight's
own come from where its vehicles really are (an autopilot circles at the take-off
altitude until the whole team is up).

Pure: no link, no clock.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from mission.model import Mission
from mission.vehicles import Gate, Home, gates, homes
from planner import joinup
from planner.safety import Closest, Margin, closest_pair, least_margin

TURN_MARGIN = 1.3  # join-up turns at this multiple of the UAV's minimum turn radius
CLIMB_RATE = 3.0  # m/s assumed for the climb from take-off altitude to mission altitude
SPEED_BAND = 0.1  # the transit flies within this fraction of the gate speed ...
ALONG_ROOM = 0.1  # ... and this fraction below the top of the UAV's band: room to catch up
ROLL_OUT = 8.0  # s straight on before the join-up is planned
CHECK_EVERY = 0.5  # s between two samples of the separation check
LAYER = 1.5  # a join-up's separation layer, in separation_min
TAKEOFF_CLIMB = 5.0  # m/s, the predicted take-off's climb (on the runway heading)


@dataclass(frozen=True)
class Departure:
    """Where a UAV's join-up starts: ENU m, course (rad, CCW from east), m above the
    origin."""

    x: float
    y: float
    course: float
    alt: float


@dataclass(frozen=True)
class JoinUp:
    """The join-up planned: ``t`` its duration (the gates at ``t = 0``), every UAV's
    path, the layer (m above its gate) each transits, and the least separation of the
    references (None: fewer than two UAVs)."""

    m: Mission
    t: float
    paths: tuple[joinup.JoinPath, ...]
    layers: tuple[float, ...]
    closest: Closest | None

    def altitude(self, i: int, t: float) -> float:
        """UAV ``i``'s reference altitude at mission time ``t`` (< 0): its gate's, or a
        layer ``layers[i]`` m above it over the transit, down to the gate's at
        ``CLIMB_RATE`` before the run-in."""
        return layered_altitude(self.m, self.layers[i] if self.layers else 0.0, t,
                                self.m.start_alt(i))

    def times(self) -> np.ndarray:
        return np.arange(-self.t, 0.0 + 1e-9, CHECK_EVERY)

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """Every UAV's reference position (S, N, 3) at ``ts``."""
        return reference_positions(self.m, self.paths, self.layers, ts)

    def line(self, ids: tuple[str, ...] | list[str], phase: str = "join-up") -> str | None:
        c = self.closest
        if c is None:
            return None
        return (f"separation: least {c.distance:.1f} m, {ids[c.pair[0]]} and "
                f"{ids[c.pair[1]]} at t={c.t:.1f} s ({phase})")

    def breach(self, ids: tuple[str, ...] | list[str], phase: str = "join-up") -> str | None:
        """The one line that refuses the join-up, or None."""
        c, sep = self.closest, self.m.safety.separation_min
        if c is None or c.distance >= sep:
            return None
        return (f"safety: {ids[c.pair[0]]} and {ids[c.pair[1]]} {c.distance:.1f} m apart "
                f"(separation_min {sep:g} m) at t={c.t:.1f} s ({phase})")


def layered_altitude(m: Mission, up: float, t: float, gate: float) -> float:
    if up <= 0.0:
        return gate
    end = -m.launch.run_in  # at the gate's altitude from the run-in on
    down = end - up / CLIMB_RATE
    if t <= down:
        return gate + up
    return gate + up * max(0.0, (end - t) / (end - down))


def reference_positions(m: Mission, paths, layers, ts: np.ndarray) -> np.ndarray:
    n = len(paths)
    ups = list(layers) if layers else [0.0] * n
    return np.array([[(*p.at(float(tk))[:2],
                       layered_altitude(m, ups[i], float(tk), m.start_alt(i)))
                      for i, p in enumerate(paths)] for tk in ts]).reshape(len(ts), n, 3)


def vehicle(m: Mission, i: int, dep: Departure, g: Gate,
            wind: tuple[float, float] = (0.0, 0.0)) -> joinup.Vehicle:
    """What the join-up schedule needs of UAV ``i`` departing at ``dep``, in ``wind``
    (m/s east, north). The paths are over the ground, flown at one ground speed: with the
    wind along the way from the departure to the gate (``w``, positive a tailwind) a
    vehicle at its minimum airspeed is still ``speed_min + w`` fast over the ground, and
    at ``speed_max - w`` as fast as it goes into a headwind, so the transit's band is the
    UAV's shifted by the wind (in a tailwind the schedule gives a vehicle holding orbits
    rather than an early gate); its turns are planned at the fastest airspeed they take."""
    lim = m.uavs[i].limits
    dx, dy = g.x - dep.x, g.y - dep.y
    far = math.hypot(dx, dy)
    along = (wind[0] * dx + wind[1] * dy) / far if far > 1.0 else 0.0
    fastest = g.speed + math.hypot(*wind)
    radius = TURN_MARGIN * fastest / float(lim.turn_bound(fastest))
    lo = max(lim.speed_min + max(along, 0.0), (1 - SPEED_BAND) * g.speed)
    hi = max(g.speed, min((1 - ALONG_ROOM) * lim.speed_max + min(along, 0.0),
                          (1 + SPEED_BAND) * g.speed))
    hi = max(hi, lo)  # a wind wider than the band: one ground speed, the lowest it allows
    cruise = min(max(g.speed, lo), hi)
    return joinup.Vehicle(joinup.Pose(dep.x, dep.y, dep.course),
                          joinup.Pose(g.x, g.y, g.heading), radius, lo, hi, cruise, g.speed)


def plan(m: Mission, departures: list[Departure],
         winds: list[tuple[float, float]] | None = None) -> JoinUp:
    """Every UAV's path from ``departures`` to its gate, each in its wind (``winds``, m/s;
    default the mission's), the team at its gates at one instant, then layered apart
    (:func:`layered`). Raises ``joinup.JoinUpError`` when no common arrival time exists."""
    gs = gates(m)
    ws = winds if winds is not None else [m.wind] * len(gs)
    vehicles = [vehicle(m, i, d, g, w)
                for i, (d, g, w) in enumerate(zip(departures, gs, ws, strict=True))]
    climb = max((abs(g.alt - d.alt) / CLIMB_RATE for d, g in zip(departures, gs, strict=True)),
                default=0.0)
    t, paths = joinup.schedule(vehicles, m.launch.run_in, t_min=climb + m.launch.run_in)
    return layered(m, t, tuple(paths))


def layered(m: Mission, t: float, paths: tuple[joinup.JoinPath, ...]) -> JoinUp:
    """The join-up ``paths`` against ``safety.separation_min``: the least 3-D distance
    between two references, every ``CHECK_EVERY`` s over ``[-t, 0]``. Too close: the later
    UAV of the pair transits a layer higher (``LAYER`` times ``separation_min``, within
    ``alt_max``), and again, once per UAV at most. What a layer cannot part is left to
    :meth:`JoinUp.breach`."""
    env = m.safety
    n = len(paths)
    layers = [0.0] * n
    ts = np.arange(-t, 0.0 + 1e-9, CHECK_EVERY)
    closest = closest_pair(ts, reference_positions(m, paths, layers, ts))
    for _ in range(n):
        if closest is None or closest.distance >= env.separation_min:
            break
        b = closest.pair[1]
        up = layers[b] + LAYER * env.separation_min
        if env.alt_max is not None and m.start_alt(b) + up > env.alt_max:
            break  # no room above
        layers[b] = up
        closest = closest_pair(ts, reference_positions(m, paths, layers, ts))
    return JoinUp(m, t, paths, tuple(layers), closest)


@dataclass(frozen=True)
class Predicted:
    """A ground start's phases before the gates, predicted before take-off: the join-up
    planned from the predicted departures, and the whole span sampled: take-off (from
    ``t_takeoff``), roll-out (from ``t_rollout``), join-up (from ``-join.t``) to the gates.
    ``closest`` and ``margin`` over the span (the altitude floor from the join-up on: a
    take-off starts below it)."""

    join: JoinUp
    t_takeoff: float
    t_rollout: float
    closest: Closest | None
    margin: Margin | None

    def phase(self, t: float) -> str:
        if t < self.t_rollout:
            return "take-off"
        if t < -self.join.t:
            return "roll-out"
        return "join-up"


def departures(m: Mission) -> tuple[list[Departure], float]:
    """Each UAV's predicted departure, and the take-off's duration (s): the climb on the
    runway heading to ``launch.takeoff_alt`` above home at ``TAKEOFF_CLIMB``, at the gate
    speed, then ``ROLL_OUT`` s straight on."""
    climb = m.launch.takeoff_alt / TAKEOFF_CLIMB
    out = []
    for h, g in zip(homes(m), gates(m), strict=True):
        d = g.speed * (climb + ROLL_OUT)
        out.append(Departure(h.x + d * math.cos(h.heading), h.y + d * math.sin(h.heading),
                             h.heading, h.alt + m.launch.takeoff_alt))
    return out, climb


def _before(m: Mission, hs: list[Home], gs: list[Gate], climb: float, t_takeoff: float,
            ts: np.ndarray) -> np.ndarray:
    """The take-off and roll-out's positions (S, N, 3) at ``ts``."""
    out = np.empty((len(ts), len(hs), 3))
    for i, (h, g) in enumerate(zip(hs, gs, strict=True)):
        dt = ts - t_takeoff
        s = g.speed * dt
        out[:, i, 0] = h.x + s * math.cos(h.heading)
        out[:, i, 1] = h.y + s * math.sin(h.heading)
        out[:, i, 2] = h.alt + np.minimum(TAKEOFF_CLIMB * dt, m.launch.takeoff_alt)
    return out


def predicted(m: Mission) -> Predicted:
    """A ground start's take-off, roll-out and join-up, predicted and checked against the
    envelope (raises ``joinup.JoinUpError`` when no join-up schedule exists)."""
    deps, climb = departures(m)
    join = plan(m, deps)
    t_rollout = -join.t - ROLL_OUT
    t_takeoff = t_rollout - climb
    early = np.arange(t_takeoff, -join.t, CHECK_EVERY)
    late = join.times()
    pos_early = _before(m, homes(m), gates(m), climb, t_takeoff, early)
    pos_late = join.positions(late)
    t_all = np.concatenate([early, late])
    closest = closest_pair(t_all, np.concatenate([pos_early, pos_late]))
    env = m.safety
    margins = [least_margin(env, late, pos_late),
               least_margin(dataclasses.replace(env, alt_min=None), early, pos_early)]
    margin = min((x for x in margins if x is not None), key=lambda x: x.margin, default=None)
    return Predicted(join, t_takeoff, t_rollout, closest, margin)
