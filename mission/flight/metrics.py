"""The run's figures of merit, live from telemetry: each vehicle's tracking error and its
limits, the planar coherence spread, and coherence as the radars see it."""

from __future__ import annotations

import math

import numpy as np

from mavlink_bridge.session import VehicleSession
from mission.flight.live import LivePlan
from mission.flight.report import RadarView, VehicleReport
from mission.model import Mission
from planner import echo
from planner.limits import LimitTable

MAX_BREAKS = 10  # limit breaks kept per vehicle
SPEED_TOLERANCE = 0.02  # relative, on the flown speed band and turn rate (telemetry noise)



class Metrics:
    """Per vehicle (``reports``) and per team (``max_spread``, ``radar_view``), with the
    latest of each for live views."""

    def __init__(self, mission: Mission, live: LivePlan) -> None:
        self.m, self.live = mission, live
        self.reports = {u.id: VehicleReport() for u in mission.uavs}
        self.max_spread = 0.0
        self.radar_view = RadarView()
        self.latest_spread: float | None = None
        self.latest_view: dict | None = None  # the radars' view at the last measurement
        # positions not yet held to their limits and references: (lane, t, x, y, speed,
        # turn rate or NaN, judged 1/0)
        self._pending: list[tuple[int, float, float, float, float, float, int]] = []
        # every vehicle's limits, as the planner holds them (row 1: the UAVs)
        self._limits = LimitTable.build(mission.phantom.limits,
                                        [u.limits for u in mission.uavs])
        self._ids = [u.id for u in mission.uavs]  # by UAV index
        self._worst = np.zeros(len(mission.uavs))  # each UAV's largest tracking error
        # each UAV's last measured position's time, and its longest stretch without one
        self._last = np.zeros(len(mission.uavs))
        self._gap = np.zeros(len(mission.uavs))
        self._radar_of = [mission.radar(u.radar) for u in mission.uavs]  # by UAV index
        self._radar_xyz = np.array([[r.x, r.y, r.alt] for r in self._radar_of]).reshape(-1, 3)
        self._rid = [u.radar for u in mission.uavs]
        self._any_stated = any(r.range_cell or r.beam_width for r in self._radar_of)

    def _judged(self, t: float) -> bool:
        """Whether a position at ``t`` is held to the plan (:attr:`LivePlan.span`)."""
        span = self.live.span
        return span is not None and span[0] <= t <= span[1]

    def tracking_error(self, s: VehicleSession) -> float | None:
        """Distance (m) of the vehicle's latest position from its reference at the same
        time; ``None`` outside the planned span still held for interpolation."""
        st, plan = s.state, self.live.plan
        if st is None or plan is None or not self._judged(st.t):
            return None
        ref = plan.uav(st.t, s.index)
        return math.hypot(st.x - ref[0], st.y - ref[1])

    def position(self, s: VehicleSession) -> None:
        """A position of the run: held to the vehicle's limits and to its reference (the
        distance is taken at the next :meth:`settle`, for every position since in one
        vectorised call)."""
        st = s.state
        assert st is not None
        t, span = st.t, self.live.span
        self._pending.append((s.index, t, st.x, st.y,
                              st.speed if s.airspeed is None else s.airspeed,
                              math.nan if s.yaw_rate is None else s.yaw_rate,
                              span is not None and span[0] <= t <= span[1]))

    def settle(self) -> None:
        """Every pending position held to its vehicle's limits (a break said in its
        report), and its distance from its reference into its maximum. In arrays: a team
        of hundreds is thousands of positions a second."""
        pending, self._pending = self._pending, []
        if not pending:
            return
        rows = np.array(pending)
        lanes = rows[:, 0].astype(np.intp)
        self._check_limits(lanes, rows)
        plan = self.live.plan
        judged = rows[:, 6] > 0
        if plan is None or not judged.any():
            return
        rows, lanes = rows[judged], lanes[judged]
        self._gaps(lanes, rows[:, 1])
        refs = plan.uavs(rows[:, 1], lanes)
        before, worst = self._worst.copy(), self._worst
        np.maximum.at(worst, lanes, np.hypot(rows[:, 2] - refs[:, 0], rows[:, 3] - refs[:, 1]))
        for j in np.nonzero(worst > before)[0].tolist():  # only the reports that grew
            self.reports[self._ids[j]].max_tracking_error = float(worst[j])

    def _gaps(self, lanes: np.ndarray, ts: np.ndarray) -> None:
        """The longest stretch without a measured position, per UAV, with measured
        positions at ``ts`` (in the order heard) of UAVs ``lanes``."""
        order = np.argsort(lanes, kind="stable")  # each UAV's together, in the order heard
        lanes, ts = lanes[order], ts[order]
        first = np.ones(len(lanes), bool)
        first[1:] = lanes[1:] != lanes[:-1]
        before = np.empty(len(ts))
        before[1:] = ts[:-1]
        before[first] = self._last[lanes[first]]
        gaps = np.zeros(len(self._gap))
        np.maximum.at(gaps, lanes, ts - before)
        last = np.ones(len(lanes), bool)
        last[:-1] = first[1:]
        self._last[lanes[last]] = ts[last]
        for j in np.nonzero(gaps > self._gap)[0].tolist():  # only the reports that grew
            self._gap[j] = gaps[j]
            self.reports[self._ids[j]].max_gap = float(gaps[j])

    def judged_from(self, index: int, t: float) -> None:
        """Vehicle ``index`` is held to its reference from mission ``t`` (a restarted
        agent's, back on track): nothing before is a gap in its measurement."""
        self._last[index] = max(self._last[index], t)

    def finish(self, sessions: list[VehicleSession], t_end: float) -> None:
        """The run's last stretch counts too: to ``t_end``, or to each vehicle's latest
        position (a link's delay holds the last ones back; silence is "lost")."""
        self.settle()
        for s in sessions:
            rep = self.reports[s.id]
            latest = s.state.t if s.state is not None else 0.0
            rep.last_measured = float(self._last[s.index]) if self._last[s.index] > 0 \
                else None
            rep.max_gap = max(rep.max_gap, min(latest, t_end) - self._last[s.index])

    def measure(self, t: float, sessions: list[VehicleSession], full: bool = True
                ) -> tuple[dict[str, float], float | None, dict | None]:
        """At mission time ``t``: each vehicle's tracking error, and with every vehicle
        heard (dead-reckoned to ``t``) the planar spread and the radars' view; with
        ``full`` False the spread alone (into its maximum: a large team's per-vehicle
        figures are taken less often than its spread). In arrays over the team: a team
        of hundreds is measured ten times a second."""
        plan = self.live.plan
        assert plan is not None
        self.settle()
        tracking: dict[str, float] = {}
        heard = [s for s in sessions if s.state is not None and not s.lost and s.state.t >= 0.0]
        if not heard:
            return tracking, None, None
        states = [s.state for s in heard]
        cols = np.array([(st.t, st.x, st.y, st.alt, st.vx, st.vy) for st in states])
        ts, xs, ys = cols[:, 0], cols[:, 1], cols[:, 2]
        span = self.live.span
        assert span is not None
        lo, hi = span
        judged = np.nonzero((ts >= lo) & (ts <= hi))[0]
        if len(judged) and full:  # every vehicle's reference in one call (not one each)
            lanes = np.array([heard[j].index for j in judged.tolist()])
            refs = plan.uavs(ts[judged], lanes)
            errs = np.hypot(xs[judged] - refs[:, 0], ys[judged] - refs[:, 1])
            tracking = dict(zip([heard[j].id for j in judged.tolist()], errs.tolist(),
                                strict=True))
        spread = view = None
        if len(heard) == len(sessions) and len(heard) > 1 and t <= self.live.t_end:
            # dead-reckon every vehicle to the common time t for the coherence figures
            dt = t - ts
            uavs = np.stack([xs + cols[:, 4] * dt, ys + cols[:, 5] * dt, cols[:, 3]], axis=1)
            idx = [s.index for s in heard]
            ph = plan.at(t).phantom  # once for both figures
            spread = self._spread(ph, idx, uavs)
            self.max_spread = max(self.max_spread, spread)
            self.latest_spread = spread
            if full:
                view = self._radar_view(ph, idx, uavs)
        return tracking, spread, view

    def _radar_view(self, ph: np.ndarray, idx: list[int], uavs: np.ndarray) -> dict:
        """Coherence as the radars see it (:mod:`planner.echo`): each radar's echo against
        the planned phantom in azimuth and elevation (mrad) and cross-range (m), the
        echoes' 3-D spread, and for radars that state their resolution whether every echo
        stayed in one cell (UAVs ``idx`` at ``uavs``, (N, 3))."""
        radars = self._radar_xyz[idx]
        phantom = np.array([ph[0], ph[1], ph[7]])
        e = echo.echoes(radars, phantom, uavs)
        rids = [self._rid[i] for i in idx]
        az, el = 1e3 * e.azimuth_error, 1e3 * e.elevation_error
        rows = np.stack([az, el, e.cross_range], axis=1)
        view: dict = {"spread": e.spread, "radars": {
            rid: {"azimuth_error": a, "elevation_error": b, "cross_range": c}
            for rid, (a, b, c) in zip(rids, rows.tolist(), strict=True)},
            "finite": bool(np.isfinite(rows).all())}
        self.latest_view = view
        rv = self.radar_view
        rv.spread = max(rv.spread, e.spread)
        worst_az, worst_el = rv.azimuth, rv.elevation
        for rid, a, b in zip(rids, np.abs(az).tolist(), np.abs(el).tolist(), strict=True):
            worst_az[rid] = max(worst_az.get(rid, 0.0), a)
            worst_el[rid] = max(worst_el.get(rid, 0.0), b)
        stated = [self._radar_of[i] for i in idx]
        if self._any_stated and any(r.range_cell or r.beam_width for r in stated):
            cells = echo.in_cell(
                radars, phantom, e.points,
                np.array([r.range_cell or np.nan for r in stated]),
                np.radians([r.beam_width or np.nan for r in stated]))
            in_cell = {rid: bool(c) for rid, c in zip(rids, cells, strict=True)}
            view["in_cell"] = in_cell
            for rid, c in in_cell.items():
                rv.samples[rid] = rv.samples.get(rid, 0) + 1
                rv.outside[rid] = rv.outside.get(rid, 0) + (not c)
        return view

    def _spread(self, ph: np.ndarray, idx: list[int], uavs: np.ndarray) -> float:
        """Largest distance between the phantoms the radars see from the actual UAVs, in
        the plane (the paper's figure); ``ph`` the planned phantom's sample."""
        radars = self.live.problem.radars[idx]
        return float(echo.planar_spread(radars, np.asarray(ph[:2]), uavs[:, :2]))

    def _check_limits(self, lanes: np.ndarray, rows: np.ndarray) -> None:
        """Positions ``rows`` (of :attr:`_pending`) of UAVs ``lanes`` against each UAV's
        speed band and its turn-rate bound at the speed flown (the planner's
        :class:`~planner.limits.LimitTable`), to ``SPEED_TOLERANCE``: each break in its
        vehicle's report, in the order heard, ``MAX_BREAKS`` at most."""
        t, speed, rate = rows[:, 1], rows[:, 4], rows[:, 5]
        lim, tol = self._limits.take(lanes), SPEED_TOLERANCE
        slow_or_fast = ~((lim.v_min[1] * (1 - tol) <= speed)
                         & (speed <= lim.v_max[1] * (1 + tol)))
        bound = lim.turn_bound(np.broadcast_to(speed, lim.v_min.shape))[1]
        turning = ~np.isnan(rate) & (np.abs(rate) > bound * (1 + tol) + 1e-3)
        for j in np.nonzero(slow_or_fast | turning)[0].tolist():  # seldom any
            rep = self.reports[self._ids[lanes[j]]]
            for broken, text in ((slow_or_fast[j], f"speed {speed[j]:.1f} m/s"),
                                 (turning[j], f"turn rate {rate[j]:.4f} rad/s")):
                if broken and len(rep.limit_breaks) < MAX_BREAKS:
                    rep.limit_breaks.append(f"{text} at t={t[j]:.1f} s")
