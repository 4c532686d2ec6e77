"""Many missions planned together: the missions of one team size (and horizon, samples,
vote) are the lanes of one kernel call per candidate, so a sweep of thousands of missions is
not bound by the per-horizon Python work of planning each alone.

Each mission keeps its own radars, limits, gains, waypoints, wind and stop; the team's vote
is taken within each mission's lanes; a mission leaves the batch when it stops. The result
per mission is what a study needs of a plan (:class:`Outcome`: the stop, the tightest
margin per vehicle, every limit's least margin and the first limit failure), the same as
:func:`planner.plan` gives (the tests hold the two to each other), without the
trajectories.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner import kernel
from planner import safety as envelope
from planner.dynamics import X, Y
from planner.engine import Candidate, Stop, kernel_params
from planner.initial import initial_state
from planner.limits import (
    LIMITS,
    LimitFailure,
    LimitTable,
    feasible,
    first_failure,
    margins,
    tightest,
)
from planner.model import Problem
from planner.plan import ALT, Plan


@dataclass(frozen=True)
class Outcome:
    """One mission's plan, summarised: ``stop``; ``first_failure``: the earliest limit any
    vehicle broke under the team-goal controls (flown or not), or the stop's, or ``None``;
    ``horizons`` planned; ``margins`` every limit's least margin over the flown horizons,
    per vehicle and lane (5, 2, N; ``None`` if none was flown), of the UAVs ``uav_ids``."""

    stop: Stop
    first_failure: LimitFailure | None
    horizons: int
    margins: np.ndarray | None
    uav_ids: tuple[str, ...]
    # the least 3-D distance between two UAVs over the flown horizons (m; inf: fewer than
    # two), and the least margin to the mission's fence and band (m; inf: none given)
    separation: float = float("inf")
    fence_margin: float = float("inf")

    @property
    def tightest(self) -> dict[str, tuple[str, float]]:
        """As :meth:`planner.plan.Plan.tightest` (empty if no horizon was flown)."""
        return {} if self.margins is None else tightest(self.margins, self.uav_ids)

    def by_limit(self) -> dict[str, dict[str, float]]:
        """Per vehicle (``phantom``, each UAV id), its least margin of each limit."""
        if self.margins is None:
            return {}
        out = {"phantom": {lim: float(self.margins[k, 0].min()) for k, lim in enumerate(LIMITS)}}
        for i, uid in enumerate(self.uav_ids):
            out[uid] = {lim: float(self.margins[k, 1, i]) for k, lim in enumerate(LIMITS)}
        return out


# Lanes per kernel call (144 paper-size missions): the per-horizon work of a batch is shared
# by its missions; its arrays are allocated once per batch (see _buffers).
MAX_LANES = 576


def summarise(plan: Plan, env: envelope.Envelope | None = None) -> Outcome:
    """The :class:`Outcome` of a plan made alone (:func:`planner.plan`), its safety
    figures against ``env``."""
    fails = [f for h in plan.decisions for f in h.failures.values() if f is not None]
    assert plan.stop is not None
    if plan.stop.failure is not None:
        fails.insert(0, plan.stop.failure)  # a tie goes to the stop's, as in a batch
    first = min(fails, key=lambda f: f.t) if fails else None
    least = plan.least_margins() if plan.horizons else None
    sep = fence = float("inf")
    if plan.horizons:
        t, _, uavs = plan.samples()
        pos = np.stack([uavs[..., 0], uavs[..., 1], uavs[..., ALT]], axis=-1)
        closest = envelope.closest_pair(t, pos)
        sep = closest.distance if closest is not None else sep
        worst = envelope.least_margin(env, t, pos) if env is not None else None
        fence = worst.margin if worst is not None else fence
    return Outcome(plan.stop, first, len(plan.decisions), least, plan.problem.uav_ids,
                   sep, fence)


def shape(problem: Problem) -> tuple:
    """Missions with equal shapes can share kernel calls."""
    s = problem.settings
    return (problem.n, s.samples, s.dt, s.vote, s.ladder())


class _Lanes:
    """The per-lane arrays of a set of missions (each ``n`` consecutive lanes)."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        n = problems[0].n
        self.n = n
        self.radar = np.ascontiguousarray(np.concatenate([p.radars.T for p in problems], 1))
        self.par = np.repeat(np.stack([kernel_params(p) for p in problems]), n, axis=0)
        tables = [LimitTable.build(p.phantom_limits, p.uav_limits) for p in problems]
        self.table = LimitTable(*(np.concatenate([getattr(t, f) for t in tables], axis=1)
                                  for f in LimitTable.__dataclass_fields__))
        self.radar_alt = np.concatenate([p.radar_alts() for p in problems])
        self.fixed_alt = np.concatenate([p.fixed_alts() for p in problems])
        lim = [p.phantom_limits.climb_rate_max for p in problems]
        self.climb_max = np.repeat([np.inf if c is None else c for c in lim], n)
        self.goal_radius = np.repeat([p.settings.goal_radius for p in problems], n)
        self.wind = (np.repeat([float(p.wind[0]) for p in problems], n),
                     np.repeat([float(p.wind[1]) for p in problems], n))
        self.layered = [k for k, p in enumerate(problems) if p.wind_layers is not None]

    def take(self, keep: np.ndarray) -> _Lanes:
        """The lanes of the missions ``keep`` (indices into this set's missions)."""
        lanes = (keep[:, None] * self.n + np.arange(self.n)).ravel()
        out = object.__new__(_Lanes)
        out.n = self.n
        out.radar = np.ascontiguousarray(self.radar[:, lanes])
        out.par = np.ascontiguousarray(self.par[lanes])
        out.table = self.table.take(lanes)
        out.radar_alt, out.fixed_alt = self.radar_alt[lanes], self.fixed_alt[lanes]
        out.climb_max, out.goal_radius = self.climb_max[lanes], self.goal_radius[lanes]
        out.wind = (self.wind[0][lanes], self.wind[1][lanes])
        pos = {int(k): j for j, k in enumerate(keep)}
        out.layered = [pos[k] for k in self.layered if k in pos]
        return out


@dataclass(frozen=True)
class _Candidate(Candidate):
    """A candidate for some of the active missions (``ok`` is (B, n) here)."""

    table: LimitTable
    rows: np.ndarray  # the active positions of its missions, ascending

    def at(self, j: int) -> int:
        """The candidate's own position of active mission ``j``."""
        return int(np.searchsorted(self.rows, j))

    def failure(self, pos: int, lane: int, times: np.ndarray, uav_id: str,
                h: float) -> LimitFailure | None:
        """The first failure of UAV ``lane`` of the candidate's mission ``pos``."""
        col = pos * self.ok.shape[1] + lane
        one = slice(col, col + 1)
        wind = tuple(np.asarray(w)[..., one] for w in self.wind)
        return first_failure(self.marg[..., one], self.ys[..., one], self.dys[..., one],
                             times, 0, uav_id, self.table.take(np.array([col])), wind, h,
                             self.climbs[..., one])


def _buffers(buffers: dict[float, np.ndarray], alpha: float, k: int, m: int, most: int
             ) -> tuple[np.ndarray, ...]:
    """C-contiguous arrays for a candidate of ``m`` lanes: states and rates (k, 5, 2, m),
    altitudes and climb rates (k, 2, m), margins (k, 5, 2, m); carved from one flat buffer
    per ladder level, kept for the group's every horizon (a horizon's candidates are done
    with when it ends), so a large batch does not allocate (and, in a Dask worker, mmap)
    them anew each horizon."""
    big, small = k * 5 * 2 * m, k * 2 * m
    flat = buffers.get(alpha)
    if flat is None:
        flat = buffers[alpha] = np.empty(3 * k * 5 * 2 * most + 2 * k * 2 * most)
    sizes = (big, big, small, small, big)
    shapes = ((k, 5, 2, m), (k, 5, 2, m), (k, 2, m), (k, 2, m), (k, 5, 2, m))
    out, at = [], 0
    for size, shp in zip(sizes, shapes, strict=True):
        out.append(flat[at:at + size].reshape(shp))
        at += size
    return tuple(out)


def plan_many(problems: Sequence[Problem],
              envelopes: Sequence[envelope.Envelope] | None = None) -> list[Outcome]:
    """Plan every problem to its stop, those of one :func:`shape` together (up to
    :data:`MAX_LANES` lanes a call); outcomes in the order given, each one's safety
    figures against its envelope (``envelopes``, in the same order)."""
    envs = list(envelopes) if envelopes is not None else [envelope.Envelope()] * len(problems)
    groups: dict[tuple, list[int]] = {}
    for k, p in enumerate(problems):
        groups.setdefault(shape(p), []).append(k)
    out: list[Outcome | None] = [None] * len(problems)
    for members in groups.values():
        size = max(1, MAX_LANES // problems[members[0]].n)
        for c in range(0, len(members), size):
            chunk = members[c:c + size]
            for k, o in zip(chunk, _plan_group([problems[k] for k in chunk],
                                               [envs[k] for k in chunk]), strict=True):
                out[k] = o
    return [o for o in out if o is not None]


def _least_separation(pos: np.ndarray) -> np.ndarray:
    """Per mission, the least distance between two of its UAVs: ``pos`` (S, M, n, 3)."""
    n = pos.shape[2]
    if n < 2:
        return np.full(pos.shape[1], np.inf)
    i, j = np.triu_indices(n, 1)
    return np.linalg.norm(pos[:, :, i] - pos[:, :, j], axis=-1).min(axis=(0, 2))


def _plan_group(problems: list[Problem], envs: list[envelope.Envelope]) -> list[Outcome]:
    first = problems[0]
    s, n = first.settings, first.n
    ladder = s.ladder()
    last = len(ladder) - 1
    steps, h = s.samples, s.dt / s.samples
    count = len(problems)
    # every mission's waypoints, padded to the longest list: (count, W, 2), (count, W)
    most = max(len(p.waypoints) for p in problems)
    wps = np.zeros((count, most, 2))
    wp_alt = np.zeros((count, most))
    for k, p in enumerate(problems):
        wps[k, :len(p.waypoints)] = p.waypoints
        wp_alt[k, :len(p.waypoints)] = p.waypoint_alts()
    final = np.array([len(p.waypoints) - 1 for p in problems])
    radius = np.array([p.settings.goal_radius for p in problems])
    max_time = np.array([p.settings.max_time for p in problems])
    # the active missions (indices into ``problems``), their lanes and state, lane-major
    active = np.arange(count)
    lanes = _Lanes(problems)
    state = np.ascontiguousarray(np.concatenate([initial_state(p) for p in problems], 2))
    zp = np.repeat([float(p.phantom_alt) for p in problems], n)
    waypoint = np.zeros(count, int)
    tight = np.full((count, len(LIMITS), 2, n), np.inf)
    separation = np.full(count, np.inf)
    fence = np.full(count, np.inf)
    flown = np.zeros(count, int)
    planned = np.zeros(count, int)
    failure: list[LimitFailure | None] = [None] * count
    stops: list[Stop | None] = [None] * count
    t0 = 0.0
    buffers: dict[float, np.ndarray] = {}

    def evaluate(alpha: float, rows: np.ndarray) -> _Candidate:
        """Candidate ``alpha`` for the active missions at positions ``rows``."""
        whole = len(rows) == len(active)
        ln = lanes if whole else lanes.take(rows)
        st = state if whole else np.ascontiguousarray(
            state.reshape(5, 2, -1, n)[:, :, rows].reshape(5, 2, -1))
        z0 = zp if whole else zp.reshape(-1, n)[rows].ravel()
        which = active[rows]
        m = len(which) * n
        wp = np.ascontiguousarray(np.repeat(wps[which, waypoint[which]].T, n, axis=1))
        z_wp = np.repeat(wp_alt[which, waypoint[which]], n)
        ys, dys, alts, climbs, out = _buffers(buffers, alpha, steps + 1, m, count * n)
        kernel.integrate(st, ln.radar, np.full(m, alpha), wp, ln.par, h, steps, ys, dys)
        kernel.altitudes(ys, ln.radar, ln.radar_alt, ln.fixed_alt, z0, wp, z_wp, h,
                         ln.climb_max, ln.goal_radius, alts, climbs)
        wind: tuple = ln.wind
        if ln.layered:  # the missions with layers: their wind at each sample's altitude
            we = np.broadcast_to(wind[0], (steps + 1, m)).copy()
            wn = np.broadcast_to(wind[1], (steps + 1, m)).copy()
            for j in ln.layered:
                cols = slice(j * n, (j + 1) * n)
                we[:, cols], wn[:, cols] = problems[which[j]].wind_at(alts[:, 1, cols])
            wind = (we, wn)
        marg = margins(ys, dys, ln.table, wind, h, climbs, out)
        return _Candidate(ys, dys, alts, climbs, marg, feasible(marg).reshape(-1, n), wind,
                          ln.table, rows)

    while active.size:
        b = len(active)
        everyone = np.arange(b)
        times = t0 + h * np.arange(steps + 1)
        t_end = float(times[-1])
        planned[active] += 1
        best = evaluate(ladder[0], everyone)
        cands = {0: best}
        level = np.zeros(b, int)
        if s.vote == "binary":  # the paper's rule: the goal iff every UAV voted for it
            need = np.flatnonzero(~best.ok.all(axis=1))
            if need.size:
                cands[last] = evaluate(0.0, need)
                level[need] = np.where(cands[last].ok.all(axis=1), last, -1)
        else:  # planner.vote.graded, per mission
            for lv in range(1, last + 1):
                cands[lv] = evaluate(ladder[lv], everyone)
            ok = np.stack([cands[lv].ok for lv in range(last + 1)])  # (L, B, n)
            rep = np.where(ok.any(axis=0), np.argmax(ok, axis=0), -1)  # (B, n)
            level[:] = -1
            for j in np.flatnonzero((rep >= 0).all(axis=1)):
                for lv in range(int(rep[j].max()), last + 1):
                    if ok[lv, j].all():
                        level[j] = lv
                        break
        # the team-goal controls' failures (the lanes that broke a limit); the earliest kept
        for j, lane in zip(*np.nonzero(~best.ok), strict=True):
            k = active[j]
            f = best.failure(int(j), int(lane), times, problems[k].uav_ids[lane], h)
            if f is not None and (failure[k] is None or f.t < failure[k].t):
                failure[k] = f
        done = level < 0
        # no candidate for the whole team: the stop names the first UAV that broke one
        for j in np.flatnonzero(done):
            k, worst = active[j], cands[last]
            pos = worst.at(int(j))
            i = int(np.flatnonzero(~worst.ok[pos])[0])
            fail = worst.failure(pos, i, times, problems[k].uav_ids[i], h)
            assert fail is not None
            stops[k] = Stop("infeasible", t0, "no feasible choice: even the feasibility "
                            "controls break a limit: " + fail.describe(), fail)
            if failure[k] is None or fail.t <= failure[k].t:
                failure[k] = fail
        # the rest fly their mission's applied candidate
        new_state = state.reshape(5, 2, b, n).copy()
        new_zp = zp.reshape(b, n).copy()
        copy = np.empty((steps + 1, 2, b))  # each mission's first phantom copy, as Planner
        for lv in np.unique(level[~done]):
            rows = np.flatnonzero(level == lv)
            cand = cands[int(lv)]
            own = np.searchsorted(cand.rows, rows)
            ks = active[rows]
            least = cand.marg.min(axis=0).reshape(len(LIMITS), 2, -1, n)[:, :, own]
            tight[ks] = np.minimum(tight[ks], least.transpose(2, 0, 1, 3))
            new_state[:, :, rows] = cand.ys[-1].reshape(5, 2, -1, n)[:, :, own]
            new_zp[rows] = cand.alts[-1, 0].reshape(-1, n)[own]
            copy[:, :, rows] = cand.ys[:, :2, 0].reshape(steps + 1, 2, -1, n)[:, :, own, 0]
            # the UAVs' positions (S, rows, n, 3), for the safety envelope's figures
            uav_pos = np.stack([cand.ys[:, X, 1].reshape(steps + 1, -1, n)[:, own],
                                cand.ys[:, Y, 1].reshape(steps + 1, -1, n)[:, own],
                                cand.alts[:, 1].reshape(steps + 1, -1, n)[:, own]], axis=-1)
            separation[ks] = np.minimum(separation[ks], _least_separation(uav_pos))
            for r, k in enumerate(ks):
                env = envs[k]
                if env.fenced or env.banded:
                    edge = envelope.margins(env, uav_pos[:, r].reshape(-1, 3))[0]
                    fence[k] = min(fence[k], float(edge.min()))
        live = ~done
        flown[active[live]] += 1
        goal = wps[active, waypoint[active]]  # (b, 2)
        dist = np.hypot(copy[:, 0] - goal[:, 0], copy[:, 1] - goal[:, 1])  # (K, b)
        inside = (dist <= radius[active]) & live
        hit = inside.any(axis=0)
        arrived = hit & (waypoint[active] == final[active])
        for j in np.flatnonzero(arrived):
            t_hit = float(times[int(np.argmax(inside[:, j]))])
            stops[active[j]] = Stop("reached", t_hit,
                                    f"reached the last waypoint at t={t_hit:.1f} s")
        waypoint[active[hit & ~arrived]] += 1
        late = live & ~arrived & (t_end >= max_time[active] - 1e-9)
        for j in np.flatnonzero(late):
            stops[active[j]] = Stop("max_time", t_end, f"max time {max_time[active[j]]:g} s "
                                    "reached before the last waypoint")
        done |= arrived | late
        t0 = t_end
        keep = np.flatnonzero(~done)
        state = np.ascontiguousarray(new_state[:, :, keep].reshape(5, 2, -1))
        zp = new_zp[keep].ravel()
        if keep.size < b:
            active = active[keep]
            lanes = lanes.take(keep)
    out = []
    for k, p in enumerate(problems):
        stop = stops[k]
        assert stop is not None
        out.append(Outcome(stop, failure[k], int(planned[k]), tight[k] if flown[k] else None,
                           p.uav_ids, float(separation[k]), float(fence[k])))
    return out
