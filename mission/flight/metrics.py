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

MAX_BREAKS = 10  # limit breaks kept per vehicle
SPEED_TOLERANCE = 0.02  # relative, on the flown speed band and turn rate (telemetry noise)

Positions = list[tuple[int, float, float, float]]  # (UAV index, x, y, alt) at one time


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
        # positions not yet held to their references: (id, lane, t, x, y)
        self._pending: list[tuple[str, int, float, float, float]] = []
        self._radar_of = [mission.radar(u.radar) for u in mission.uavs]  # by UAV index

    def _judged(self, t: float) -> bool:
        """Whether a position at ``t`` is held to the plan: in the run, and in the span
        still held for interpolation."""
        plan = self.live.plan
        return plan is not None and max(0.0, plan.horizons[0].t) <= t <= self.live.t_end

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
        self._check_limits(s)
        if not self._judged(st.t):
            return
        self._pending.append((s.id, s.index, st.t, st.x, st.y))
        rep = self.reports[s.id]
        rep.max_gap = max(rep.max_gap, st.t - (rep.last_measured or 0.0))
        rep.last_measured = st.t

    def settle(self) -> None:
        """Every pending position's distance from its reference, into its maximum."""
        pending, self._pending = self._pending, []
        plan = self.live.plan
        if not pending or plan is None:
            return
        refs = plan.uavs(np.array([p[2] for p in pending]), np.array([p[1] for p in pending]))
        for (vid, _, _, x, y), ref in zip(pending, refs.tolist(), strict=True):
            rep = self.reports[vid]
            rep.max_tracking_error = max(rep.max_tracking_error,
                                         math.hypot(x - ref[0], y - ref[1]))

    def measure(self, t: float, sessions: list[VehicleSession]
                ) -> tuple[dict[str, float], float | None, dict | None]:
        """At mission time ``t``: each vehicle's tracking error, and with every vehicle
        heard (dead-reckoned to ``t``) the planar spread and the radars' view."""
        plan = self.live.plan
        assert plan is not None
        self.settle()
        tracking: dict[str, float] = {}
        positions: Positions = []
        heard = [s for s in sessions if s.state is not None and not s.lost and s.state.t >= 0.0]
        judged = [s for s in heard if self._judged(s.state.t)]
        if judged:  # every vehicle's reference in one call (a team of hundreds: one each)
            refs = plan.uavs(np.array([s.state.t for s in judged]),
                             np.array([s.index for s in judged]))
            for s, ref in zip(judged, refs.tolist(), strict=True):
                tracking[s.id] = math.hypot(s.state.x - ref[0], s.state.y - ref[1])
        for s in heard:
            st = s.state
            # dead-reckon every vehicle to the common time t for the coherence figure
            dt = t - st.t
            positions.append((s.index, st.x + st.vx * dt, st.y + st.vy * dt, st.alt))
        spread = view = None
        if len(positions) == len(sessions) and len(positions) > 1 and t <= self.live.t_end:
            ph = plan.at(t).phantom  # once for both figures
            spread = self._spread(ph, positions)
            self.max_spread = max(self.max_spread, spread)
            self.latest_spread = spread
            view = self._radar_view(ph, positions)
        return tracking, spread, view

    def _radar_view(self, ph: np.ndarray, positions: Positions) -> dict:
        """Coherence as the radars see it (:mod:`planner.echo`): each radar's echo against
        the planned phantom in azimuth and elevation (mrad) and cross-range (m), the
        echoes' 3-D spread, and for radars that state their resolution whether every echo
        stayed in one cell."""
        idx = [p[0] for p in positions]
        radars = np.array([[r.x, r.y, r.alt] for r in (self._radar_of[i] for i in idx)])
        e = echo.echoes(radars, np.array([ph[0], ph[1], ph[7]]),
                        np.array([p[1:] for p in positions]))
        rids = [self.m.uavs[i].radar for i in idx]
        view: dict = {"spread": e.spread, "radars": {
            rid: {"azimuth_error": 1e3 * float(e.azimuth_error[k]),
                  "elevation_error": 1e3 * float(e.elevation_error[k]),
                  "cross_range": float(e.cross_range[k])} for k, rid in enumerate(rids)}}
        self.latest_view = view
        rv = self.radar_view
        rv.spread = max(rv.spread, e.spread)
        for k, rid in enumerate(rids):
            rv.azimuth[rid] = max(rv.azimuth.get(rid, 0.0), abs(1e3 * e.azimuth_error[k]))
            rv.elevation[rid] = max(rv.elevation.get(rid, 0.0),
                                    abs(1e3 * e.elevation_error[k]))
        stated = [self._radar_of[i] for i in idx]
        if any(r.range_cell or r.beam_width for r in stated):
            cells = echo.in_cell(
                radars, np.array([ph[0], ph[1], ph[7]]), e.points,
                np.array([r.range_cell or np.nan for r in stated]),
                np.radians([r.beam_width or np.nan for r in stated]))
            in_cell = {rid: bool(c) for rid, c in zip(rids, cells, strict=True)}
            view["in_cell"] = in_cell
            for rid, c in in_cell.items():
                rv.samples[rid] = rv.samples.get(rid, 0) + 1
                rv.outside[rid] = rv.outside.get(rid, 0) + (not c)
        return view

    def _spread(self, ph: np.ndarray, positions: Positions) -> float:
        """Largest distance between the phantoms the radars see from the actual UAVs, in
        the plane (the paper's figure); ``ph`` the planned phantom's sample."""
        radars = self.live.problem.radars[[i for i, *_ in positions]]
        uavs = np.array([(x, y) for _, x, y, _ in positions])
        return float(echo.planar_spread(radars, np.asarray(ph[:2]), uavs))

    def _check_limits(self, s: VehicleSession) -> None:
        rep = self.reports[s.id]
        if len(rep.limit_breaks) >= MAX_BREAKS:
            return  # enough to report; a sustained break would grow the list for ever
        st = s.state
        assert st is not None
        lim = self.m.uavs[s.index].limits
        speed = s.airspeed if s.airspeed is not None else st.speed
        tol = SPEED_TOLERANCE
        if not lim.speed_min * (1 - tol) <= speed <= lim.speed_max * (1 + tol):
            rep.limit_breaks.append(f"speed {speed:.1f} m/s at t={st.t:.1f} s")
        if s.yaw_rate is not None:
            bound = float(lim.turn_bound(speed))
            if abs(s.yaw_rate) > bound * (1 + tol) + 1e-3:
                rep.limit_breaks.append(f"turn rate {s.yaw_rate:.4f} rad/s at "
                                        f"t={st.t:.1f} s")
