"""The receding-horizon loop of the paper's Fig. 3, one horizon at a time.

Each subsystem (radar, UAV and the UAV's own copy of the phantom) integrates the candidate
controls over ``[t, t + dt]``, checks every limit of both vehicles at every step, and
votes; the team applies one common candidate, so the phantom copies stay in agreement.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from planner import vote
from planner.initial import initial_state
from planner.limits import LimitFailure, LimitTable, feasible, first_failure, margins
from planner.model import Problem


@dataclass(frozen=True)
class Stop:
    """Why planning ended: ``reached`` (last waypoint), ``max_time`` or ``infeasible``."""

    kind: str
    t: float
    message: str
    failure: LimitFailure | None = None


@dataclass(frozen=True)
class Horizon:
    """One planned horizon.

    ``alpha``: applied scale (1 team goal, 0 feasibility); ``votes``: per UAV id,
    ``"goal"``/``"feasible"`` (binary) or the reported alpha (graded, ``None`` if nothing
    was feasible); ``failures``: per UAV id, the first limit its subsystem broke under the
    best candidate (alpha = 1), or ``None``; ``margins``: (5, 2, N) least normalised margin
    per limit over the applied trajectory; ``times`` (K+1,); ``states``/``rates``
    (K+1, 5, 2, N) as in :mod:`planner.dynamics`; ``alts``/``climbs`` (K+1, 2, N): altitude
    (m above the origin) and climb rate of each phantom copy and UAV
    (:mod:`planner.vertical`); ``copy_spread``: largest distance (m)
    between two phantom copies; ``waypoint``: index flown to; ``stop``: set on the last
    horizon (an ``infeasible`` stop carries no applied trajectory: ``times`` is empty).
    """

    t: float
    dt: float
    alpha: float
    votes: dict[str, str | float | None]
    failures: dict[str, LimitFailure | None]
    margins: np.ndarray
    times: np.ndarray
    states: np.ndarray
    rates: np.ndarray
    alts: np.ndarray
    climbs: np.ndarray
    copy_spread: float
    waypoint: int
    stop: Stop | None = None

    @property
    def mode(self) -> str | float:
        """``"goal"``/``"feasible"`` for the ends of the ladder, else the applied alpha."""
        if self.alpha == 1.0:
            return "goal"
        if self.alpha == 0.0:
            return "feasible"
        return self.alpha


@dataclass(frozen=True)
class Candidate:
    """One candidate's trajectories over a horizon, the margins of every limit on them
    and which lanes' subsystems respect every limit."""

    ys: np.ndarray
    dys: np.ndarray
    alts: np.ndarray
    climbs: np.ndarray
    marg: np.ndarray
    ok: np.ndarray
    wind: tuple


def kernel_params(problem: Problem) -> np.ndarray:
    """The kernel's parameter row (:data:`planner.kernel.PARAMS`) of ``problem``."""
    g, lim = problem.settings.gains, problem.phantom_limits
    return np.array([g.k_w, g.k_beta, g.k_v, g.k_wi, lim.speed_min, lim.speed_max,
                     lim.force_max, lim.decel_max, lim.torque_max,
                     problem.settings.heading_threshold])


class Planner:
    """Plans ``problem`` horizon by horizon: call :meth:`step` until :attr:`stop` is set."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        s = problem.settings
        self.ladder = s.ladder()
        self.state = initial_state(problem)
        self.t = 0.0
        self.waypoint = 0
        self.stop: Stop | None = None
        self._radar = np.ascontiguousarray(problem.radars.T)
        self._limits = LimitTable.build(problem.phantom_limits, problem.uav_limits)
        lim, n = problem.phantom_limits, problem.n
        self._par = np.tile(kernel_params(problem), (n, 1))  # (n, P): the kernel's, per lane
        self._h = s.dt / s.samples
        # the wind the horizons are planned in: the mission's (by altitude, with layers),
        # or an estimate a live planner sets (:meth:`set_wind`)
        self.wind: tuple = problem.wind
        self.estimated = False
        self._radar_alt = problem.radar_alts()
        self._waypoint_alt = problem.waypoint_alts()
        self._fixed_alt = problem.fixed_alts()
        self._climb_max = np.full(n, np.inf if lim.climb_rate_max is None
                                  else lim.climb_rate_max)
        self._goal_radius = np.full(n, s.goal_radius)
        # each waypoint, and its altitude, for every lane: (2, n), (n,)
        self._wp_lanes = [np.repeat(wp[:, None], n, axis=1) for wp in problem.waypoints]
        self._wp_alt_lanes = [np.full(n, z) for z in self._waypoint_alt]
        self.zp = np.full(n, float(problem.phantom_alt))  # the copies' altitude
        self._cands: dict[int, Candidate] = {}  # the last ballot's, by ladder level

    def _evaluate(self, alpha: float) -> Candidate:
        from planner import kernel  # numba: loaded by the first plan, not by an import

        n, steps = self.problem.n, self.problem.settings.samples
        ys = np.empty((steps + 1, 5, 2, n))
        dys = np.empty_like(ys)
        wp = self._wp_lanes[self.waypoint]
        kernel.integrate(self.state, self._radar, np.full(n, alpha), wp, self._par, self._h,
                         steps, ys, dys)
        alts = np.empty((steps + 1, 2, n))
        climbs = np.empty_like(alts)
        kernel.altitudes(ys, self._radar, self._radar_alt, self._fixed_alt, self.zp, wp,
                         self._wp_alt_lanes[self.waypoint], self._h, self._climb_max,
                         self._goal_radius, alts, climbs)
        wind = self._wind(alts)
        marg = margins(ys, dys, self._limits, wind, self._h, climbs)
        return Candidate(ys, dys, alts, climbs, marg, feasible(marg), wind)

    def _failure(self, cand: Candidate, times: np.ndarray, lane: int) -> LimitFailure | None:
        return first_failure(cand.marg, cand.ys, cand.dys, times, lane,
                             self.problem.uav_ids[lane], self._limits, cand.wind, self._h,
                             cand.climbs)

    def _wind(self, alts: np.ndarray) -> tuple:
        """Each UAV's wind over a horizon: an estimate as given, else the mission's at the
        UAV's altitude at each sample (K, M), or its constant wind."""
        if self.estimated or self.problem.wind_layers is None:
            return self.wind
        return self.problem.wind_at(alts[:, 1])

    def set_wind(self, east, north) -> None:
        """Plan the next horizons in an estimated wind: floats, or (M,) per UAV."""
        self.wind, self.estimated = (east, north), True

    def set_vote(self, vote: str) -> None:
        """Vote ``"binary"`` or ``"graded"`` from the next horizon on."""
        settings = dataclasses.replace(self.problem.settings, vote=vote)
        self.problem = dataclasses.replace(self.problem, settings=settings)
        self.ladder = settings.ladder()

    def step(self) -> Horizon:
        """Plan the next horizon ``[t, t + dt]`` and advance to its end: the team's vote
        over this planner's lanes (:meth:`ballot` and :meth:`apply`, with the binary
        rule's feasibility controls integrated only when the goal is refused)."""
        return self.apply(vote.decide(self.problem.settings.vote, self.ballot(lazy=True)))

    def ballot(self, lazy: bool = False) -> np.ndarray:
        """This planner's lanes' votes for the next horizon: (L, n) whether each level of
        the ladder keeps every limit of each lane's subsystem (the candidates are kept for
        :meth:`apply`). With ``lazy``, the binary rule's last row is integrated only when
        some lane refuses the goal (else it reads False: :func:`planner.vote.decide` does
        not look at it); an agent of a distributed team votes on every row."""
        if self.stop is not None:
            raise RuntimeError("planning has stopped: " + self.stop.message)
        s = self.problem.settings
        last = len(self.ladder) - 1
        self._cands = {0: self._evaluate(self.ladder[0])}
        if s.vote != "binary" or not lazy or not vote.binary(self._cands[0].ok):
            for lv in range(1, last + 1):
                self._cands[lv] = self._evaluate(self.ladder[lv])
        return np.stack([self._cands[lv].ok if lv in self._cands
                         else np.zeros(self.problem.n, bool) for lv in range(last + 1)])

    def apply(self, level: int | None, feasible: np.ndarray | None = None,
              blame: str = "") -> Horizon:
        """Fly ladder ``level`` (the team's choice; None: none is feasible for all, and
        planning stops) over the horizon the last :meth:`ballot` evaluated, and advance to
        its end. ``feasible`` (L, n): this planner's lanes' rows that the votes it records
        are read from (the last ballot's, unless given); ``blame``: whose subsystem broke
        a limit under every choice, when none of this planner's lanes did (an agent's)."""
        s, ids = self.problem.settings, self.problem.uav_ids
        cands = self._cands
        t0 = self.t
        times = t0 + self._h * np.arange(s.samples + 1)
        last = len(self.ladder) - 1
        ok = feasible if feasible is not None else np.stack(
            [cands[lv].ok if lv in cands else np.zeros(self.problem.n, bool)
             for lv in range(last + 1)])
        if s.vote == "binary":
            votes: dict[str, str | float | None] = {
                u: ("goal" if g else "feasible") for u, g in zip(ids, ok[0], strict=True)}
        else:
            rep = vote.reports(ok)
            votes = {u: (self.ladder[r] if r >= 0 else None) for u, r in zip(ids, rep, strict=True)}
        best = cands[0]
        failures = {u: self._failure(best, times, i) for i, u in enumerate(ids)}
        if level is None:
            if last not in cands:
                cands[last] = self._evaluate(0.0)
            worst = cands[last]
            bad = np.flatnonzero(~worst.ok)
            fail = self._failure(worst, times, int(bad[0])) if bad.size else None
            self.stop = Stop("infeasible", t0, "no feasible choice: even the feasibility "
                             "controls break a limit: " + (
                                 fail.describe() if fail is not None else blame), fail)
            empty = np.empty((0, 5, 2, self.problem.n))
            flat = np.empty((0, 2, self.problem.n))
            return Horizon(t0, s.dt, 0.0, votes, failures, worst.marg.min(axis=0),
                           times[:0], empty, empty, flat, flat, 0.0, self.waypoint, self.stop)
        if level not in cands:  # (a level this planner's lanes did not vote on)
            cands[level] = self._evaluate(self.ladder[level])
        cand = cands[level]
        phantom_xy = cand.ys[:, :2, 0, :]
        spread = float(np.ptp(phantom_xy, axis=-1).max()) if self.problem.n > 1 else 0.0
        horizon_wp = self.waypoint
        self._advance(cand, times)
        return Horizon(t0, s.dt, self.ladder[level], votes, failures, cand.marg.min(axis=0),
                       times, cand.ys, cand.dys, cand.alts, cand.climbs, spread, horizon_wp,
                       self.stop)

    def _advance(self, cand: Candidate, times: np.ndarray) -> None:
        s = self.problem.settings
        self.state = cand.ys[-1].copy()
        self.zp = cand.alts[-1, 0].copy()
        self.t = float(times[-1])
        wp = self.problem.waypoints[self.waypoint]
        dist = np.hypot(cand.ys[:, 0, 0, 0] - wp[0], cand.ys[:, 1, 0, 0] - wp[1])
        inside = np.flatnonzero(dist <= s.goal_radius)
        if inside.size:
            if self.waypoint == len(self.problem.waypoints) - 1:
                t_hit = float(times[inside[0]])
                self.stop = Stop("reached", t_hit,
                                 f"reached the last waypoint at t={t_hit:.1f} s")
                return
            self.waypoint += 1
        if self.t >= s.max_time - 1e-9:
            self.stop = Stop("max_time", self.t,
                             f"max time {s.max_time:g} s reached before the last waypoint")

    def run(self) -> list[Horizon]:
        """Plan until a stop condition; returns every horizon."""
        out = []
        while self.stop is None:
            out.append(self.step())
        return out
