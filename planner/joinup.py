"""Join-up: every UAV from wherever it is to its start gate, the whole team at one instant.

Pure geometry. Each UAV's transit is a Dubins path (the shortest path of bounded curvature
between two poses) flown at one constant speed within its band, preceded, when the team's
arrival time leaves it slack, by whole holding orbits at its departure pose, and followed
by a straight run-in of ``run_in`` seconds at the gate's own speed along the gate heading,
so that every vehicle is lined up and at speed when the mission clock starts. The team's
arrival time is set by the slowest transit; every other UAV absorbs its slack by its speed
and its holding orbits.

Conventions as in the planner: ENU metres, heading counter-clockwise from east (rad), m/s,
rad/s. Time is mission time: the gates are crossed at ``t = 0``, the join-up runs over
``[-T, 0]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TWO_PI = 2.0 * math.pi
REVERSAL_ARC = 0.3  # rad: a turn shorter than this is no turn to orbit against


def _mod2pi(a: float) -> float:
    return a % TWO_PI


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    heading: float


@dataclass(frozen=True)
class Segment:
    """``turn`` +1 left (counter-clockwise), -1 right, 0 straight; ``length`` m;
    ``radius`` m of the turn (ignored when straight)."""

    turn: int
    length: float
    radius: float = math.inf


def dubins(start: Pose, goal: Pose, radius: float) -> tuple[Segment, ...]:
    """The shortest of the six Dubins words from ``start`` to ``goal`` with turns of
    ``radius`` (Shkel & Lumelsky's closed forms)."""
    dx, dy = goal.x - start.x, goal.y - start.y
    d = math.hypot(dx, dy) / radius
    theta = _mod2pi(math.atan2(dy, dx))
    a, b = _mod2pi(start.heading - theta), _mod2pi(goal.heading - theta)
    sa, ca, sb, cb = math.sin(a), math.cos(a), math.sin(b), math.cos(b)
    cab = math.cos(a - b)
    # 2 - 2 cos(a - b), without the cancellation (a goal a few um ahead on the same heading
    # had its straight leg lengthened by 2e-16 / d: 7 um in 10)
    gap = 4.0 * math.sin(0.5 * (a - b)) ** 2
    best: tuple[float, tuple[tuple[int, float], ...]] | None = None

    def consider(word: str, t: float, p: float, q: float) -> None:
        nonlocal best
        total = t + p + q
        if best is None or total < best[0] - 1e-12:
            turns = {"L": 1, "S": 0, "R": -1}
            best = (total, tuple((turns[c], v) for c, v in zip(word, (t, p, q), strict=True)))

    p2 = d * d + gap + 2 * d * (sa - sb)  # LSL
    if p2 >= 0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        consider("LSL", _mod2pi(tmp - a), math.sqrt(p2), _mod2pi(b - tmp))
    p2 = d * d + gap + 2 * d * (sb - sa)  # RSR
    if p2 >= 0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        consider("RSR", _mod2pi(a - tmp), math.sqrt(p2), _mod2pi(tmp - b))
    p2 = d * d - gap + 2 * d * (sa + sb)  # LSR
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        consider("LSR", _mod2pi(tmp - a), p, _mod2pi(tmp - b))
    p2 = d * d - gap - 2 * d * (sa + sb)  # RSL
    if p2 >= 0:
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        consider("RSL", _mod2pi(a - tmp), p, _mod2pi(b - tmp))
    # the CCC words at their existence boundary (|tmp| = 1: a middle arc of 0 or 2 pi) are
    # round-off: a goal 10 um to the side would be "reached" by a plain loop
    tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8  # RLR
    if abs(tmp) < 1 - 1e-9:
        p = _mod2pi(TWO_PI - math.acos(tmp))
        t = _mod2pi(a - math.atan2(ca - cb, d - sa + sb) + p / 2)
        consider("RLR", t, p, _mod2pi(a - b - t + p))
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8  # LRL
    if abs(tmp) < 1 - 1e-9:
        p = _mod2pi(TWO_PI - math.acos(tmp))
        t = _mod2pi(-a - math.atan2(ca - cb, d + sa - sb) + p / 2)
        consider("LRL", t, p, _mod2pi(b - a - t + p))
    assert best is not None  # LSL and RSR always exist for distinct or equal poses
    return tuple(Segment(turn, v * radius, radius) for turn, v in best[1] if v * radius > 1e-9)


def advance(pose: Pose, seg: Segment, s: float) -> Pose:
    """The pose ``s`` metres along ``seg`` from ``pose``."""
    if seg.turn == 0:
        return Pose(pose.x + s * math.cos(pose.heading), pose.y + s * math.sin(pose.heading),
                    pose.heading)
    r, k = seg.radius, seg.turn
    th = pose.heading + k * s / r
    return Pose(pose.x + k * r * (math.sin(th) - math.sin(pose.heading)),
                pose.y - k * r * (math.cos(th) - math.cos(pose.heading)), th)


def path_length(segments: tuple[Segment, ...]) -> float:
    return sum(s.length for s in segments)


@dataclass(frozen=True)
class JoinPath:
    """One UAV's join-up: ``segments`` from ``start`` at ``speed``, starting at mission
    time ``t0`` (< 0), then the run-in at ``gate_speed`` to the gate at ``t = 0``.

    ``orbits``: how many holding orbits open the path (their radius is the first
    segment's)."""

    start: Pose
    segments: tuple[Segment, ...]
    speed: float
    t0: float
    gate: Pose
    gate_speed: float
    run_in: float
    orbits: int = 0

    @property
    def transit_end(self) -> float:
        return -self.run_in

    def at(self, t: float) -> tuple[float, float, float, float, float]:
        """Reference ``(x, y, heading, speed, turn rate)`` at mission time ``t``: the start
        pose before ``t0``, the gate line after ``t = 0`` (straight on)."""
        if t >= self.transit_end:
            s, g = t * self.gate_speed, self.gate
            return (g.x + s * math.cos(g.heading), g.y + s * math.sin(g.heading), g.heading,
                    self.gate_speed, 0.0)
        s = max(0.0, t - self.t0) * self.speed
        pose = self.start
        for seg in self.segments:
            if s <= seg.length:
                p = advance(pose, seg, s)
                w = 0.0 if seg.turn == 0 else seg.turn * self.speed / seg.radius
                return (p.x, p.y, p.heading, self.speed, w)
            pose = advance(pose, seg, seg.length)
            s -= seg.length
        return (pose.x, pose.y, pose.heading, self.speed, 0.0)


@dataclass(frozen=True)
class Vehicle:
    """What the schedule needs of one UAV: where it is, where its gate is, how it flies.

    ``radius``: the turn radius to plan with (m, at or above the UAV's minimum at the
    transit speed); ``speed_min``/``speed_max``: the band the transit may use; ``cruise``:
    the preferred transit speed; ``gate_speed``: the speed at the gate (the plan's)."""

    start: Pose
    gate: Pose
    radius: float
    speed_min: float
    speed_max: float
    cruise: float
    gate_speed: float


class JoinUpError(ValueError):
    """No schedule exists (for instance a speed band too narrow to absorb any slack)."""


def schedule(vehicles: list[Vehicle], run_in: float = 15.0, t_min: float = 0.0,
             step: float = 1.0, max_time: float = 3600.0) -> tuple[float, list[JoinPath]]:
    """The earliest common join-up duration ``T`` (s) and each UAV's path.

    ``T`` starts at the slowest UAV's transit at its cruise speed (plus the run-in, and no
    less than ``t_min``) and grows by ``step`` until every UAV can fill it exactly: a
    constant speed in its band over its Dubins path, with ``k`` whole orbits of radius in
    ``[radius, 2 radius)`` ahead of it when the path alone is too short.
    """
    runs = []
    for v in vehicles:
        # the run-in ends at the gate: the transit aims at the run-in's start
        g = v.gate
        back = v.gate_speed * run_in
        entry = Pose(g.x - back * math.cos(g.heading), g.y - back * math.sin(g.heading),
                     g.heading)
        runs.append((v, entry, dubins(v.start, entry, v.radius)))
    t = max(max(path_length(p) / v.cruise for v, _, p in runs) + run_in, t_min)
    t = math.ceil(t / step) * step
    while t <= max_time:
        paths = [_fill(v, entry, p, t - run_in, run_in, -t) for v, entry, p in runs]
        if all(p is not None for p in paths):
            return t, paths  # type: ignore[return-value]
        t += step
    raise JoinUpError(f"no common arrival time within {max_time:g} s")


def _fill(v: Vehicle, entry: Pose, path: tuple[Segment, ...], span: float, run_in: float,
          t0: float) -> JoinPath | None:
    """The path of ``v`` that takes exactly ``span`` s, or None if none does."""
    length = path_length(path)
    lo, hi = v.speed_min * span, v.speed_max * span
    if hi < length:
        return None
    if lo <= length:  # the Dubins path alone, at a speed in the band
        return JoinPath(v.start, path, length / span, t0, v.gate, v.gate_speed, run_in)
    # too much time: orbit at the start, at the cruise speed where that fits
    orbit = 2 * math.pi * v.radius
    want = min(max(v.cruise * span, lo), hi)
    k = math.floor((want - length) / orbit)
    if k < 1:
        if length + orbit > hi:
            return None
        k, want = 1, length + orbit
    radius = (want - length) / (k * TWO_PI)
    # the orbits turn the way the path's first real turn does (a Dubins word may open
    # with a sliver of the other way): no reversal from the orbit into the path
    turn = next((seg.turn for seg in path if seg.turn and seg.length > REVERSAL_ARC *
                 seg.radius), path[0].turn if path and path[0].turn else 1)
    orbits = (Segment(turn, k * TWO_PI * radius, radius),)
    return JoinPath(v.start, orbits + path, want / span, t0, v.gate, v.gate_speed, run_in, k)
