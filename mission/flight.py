"""A flight: plan online one horizon ahead, drive the vehicles, measure, record.

The run owns the mission clock (so tests fly it faster than real time) and wires the
planner, the bridge and the recorder, which know nothing of one another.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TextIO

import numpy as np

from logs import foxglove
from logs.errors import LogError
from logs.flight import FlightWriter
from logs.recorder import Recorder
from logs.topics import PlanWriter
from mavlink_bridge.bridge import GCS_COMPID, Bridge
from mavlink_bridge.channel import Channel, signing_key
from mavlink_bridge.clock import Clock, SteppedClock
from mavlink_bridge.errors import BridgeError
from mavlink_bridge.link import open_transport
from mavlink_bridge.session import VehicleSession, VehicleState
from mavlink_bridge.setpoints import Encoder, Setpoint
from mission.model import Mission
from mission.phases import GroundStart
from mission.vehicles import BASE_PORT, sysid, vehicle_url
from planner import Planner, echo
from planner.engine import Horizon, Stop
from planner.geodesy import Geodetic
from planner.plan import Plan

if TYPE_CHECKING:  # rerun's import is a second's work: only a flight with a viewer pays it
    from logs.rerun_view import LiveRerun, Served

FLUSH_S = 0.5  # wall seconds between chunk flushes of the flight log
DRAIN_BUDGET_S = 0.01  # wall seconds of link-traffic writing per tick (10 Hz) at most
TRAFFIC_MAX = 50_000  # link-traffic records queued for the log at most ...
TRAFFIC_MAX_AGE = 0.5  # ... and none older than this (wall s): dropped, counted
WINDOW = 4  # horizons kept for interpolation: the live reference never looks further back
MAX_BREAKS = 10  # limit breaks kept per vehicle
MAX_UNMEASURED = 1.0  # mission s: a vehicle unmeasured for longer fails the run ...
MIN_UNMEASURED_WALL = 0.25  # ... and never under this many wall seconds (a process's
# scheduling hiccup at a high speed-up, the simulator's or ours, is not a silent vehicle)
MIN_RATE_KEPT = 0.9  # a run that kept less of the setpoint rate is not a success
START_TOLERANCE_S = 5.0  # s of flight: how far from its start state an air start may be
SPEED_TOLERANCE = 0.02  # relative, on the flown speed band and turn rate (telemetry noise)
WIND_EVERY = 1.0  # mission s between wind estimates taken into the plan (and /wind)
WIND_DEPARTS = 2.0  # m/s: an estimate this far from the mission's wind is on the status line
WIND_MIN_AGL = 5.0  # m: a ground start's wind estimates count once it flies this high


@dataclass(frozen=True)
class FlightOptions:
    profile: str = "generic"
    speedup: float = 1.0
    rate_hz: float = 10.0
    urls: dict[str, str] = field(default_factory=dict)
    signing: str | None = None
    heartbeat_timeout: float = 10.0
    status: bool = True
    rerun: str | None = None  # spawn, serve or FILE.rrd
    track_tolerance: float = 25.0  # m: a vehicle further from its reference is not tracked
    base_port: int = BASE_PORT
    end: str | None = None  # loiter or rtl; None: the mission's launch.end
    served: Served | None = None  # the web viewer for rerun = "serve"
    lockstep: bool = False  # the built-in simulator steps only when the bridge has answered


@dataclass
class VehicleReport:
    max_tracking_error: float = 0.0
    lost_at: float | None = None
    limit_breaks: list[str] = field(default_factory=list)
    fault: str | None = None  # a reboot or a jumped clock
    last_measured: float | None = None  # mission time of the last tracking measurement
    max_gap: float = 0.0  # the longest stretch of the run without one (s)


@dataclass
class RadarView:
    """The run's worst figures as the radars see it (mrad, m) and, for radars that state
    their resolution, how many measurements had an echo outside the cell."""

    spread: float = 0.0
    azimuth: dict[str, float] = field(default_factory=dict)
    elevation: dict[str, float] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)
    outside: dict[str, int] = field(default_factory=dict)

    def lines(self) -> list[str]:
        if not self.azimuth:
            return []
        out = [f"max 3-D coherence spread {self.spread:.2f} m (the radars' echoes)",
               "worst echo angle errors, azimuth/elevation mrad: " + ", ".join(
                   f"{r} {self.azimuth[r]:.2f}/{self.elevation[r]:.2f}" for r in self.azimuth)]
        if self.samples:
            bad = {r: n for r, n in self.outside.items() if n}
            out.append("one resolution cell for every radar: " + (
                "yes, throughout" if not bad else "NO: " + ", ".join(
                    f"{r} {n} of {self.samples[r]} measurements outside" for r, n in
                    bad.items())))
        return out


@dataclass
class FlightReport:
    completed: bool
    track_tolerance: float
    reason: str
    t_end: float
    vehicles: dict[str, VehicleReport]
    max_coherence_spread: float
    setpoints_sent: int
    commands_sent: int
    commands_acked: int
    malformed: int
    bad_signature: int
    gates: list = field(default_factory=list)  # GateError per UAV, for a ground start
    refusals: list[str] = field(default_factory=list)
    impostors: list[str] = field(default_factory=list)  # per vehicle and source address
    rate_kept: float | None = None  # fraction of the setpoint rate kept over the run
    rate_hz: float = 10.0
    log_dropped: int = 0  # link-traffic records the log writer dropped (it fell behind)
    max_gap: float = MAX_UNMEASURED  # mission s a vehicle may go without a measurement
    wind: str | None = None  # the wind the run was planned in, when estimated
    radar_view: RadarView = field(default_factory=RadarView)

    @property
    def ok(self) -> bool:
        if self.rate_kept is not None and self.rate_kept < MIN_RATE_KEPT:
            return False
        return self.completed and all(
            not v.limit_breaks and v.lost_at is None and v.fault is None
            and v.max_gap <= self.max_gap
            and v.max_tracking_error <= self.track_tolerance for v in self.vehicles.values())

    def lines(self) -> list[str]:
        out = [f"flight: {self.reason} (t = {self.t_end:.1f} s)"]
        out += ["  " + g.line() for g in self.gates]
        if self.gates:
            timing = [g.timing for g in self.gates]
            out.append(f"  gate timing spread {max(timing) - min(timing):.2f} s")
        for vid, v in self.vehicles.items():
            tail = f", lost at t={v.lost_at:.1f} s" if v.lost_at is not None else ""
            limits = "limits respected" if not v.limit_breaks else \
                "limits broken: " + "; ".join(v.limit_breaks[:3])
            tracked = "" if v.max_tracking_error <= self.track_tolerance else \
                f" (NOT TRACKED: over {self.track_tolerance:g} m)"
            if v.max_gap > self.max_gap:
                tracked += (f" (NOT MEASURED for {v.max_gap:.1f} s: no position over "
                            f"{self.max_gap:g} s)")
            if v.fault is not None:
                tail += f", {v.fault}"
            out.append(f"  {vid}: max tracking error {v.max_tracking_error:.2f} m{tracked}, "
                       f"{limits}{tail}")
        out.append(f"  max coherence spread {self.max_coherence_spread:.2f} m")
        out += ["  " + line for line in self.radar_view.lines()]
        if self.wind:
            out.append("  " + self.wind)
        out.append(f"  setpoints sent {self.setpoints_sent}; commands sent "
                   f"{self.commands_sent}, acknowledged {self.commands_acked}; "
                   f"malformed {self.malformed}, bad signature {self.bad_signature}")
        out += ["  " + r for r in self.refusals]
        out += ["  " + r for r in self.impostors]
        if self.rate_kept is not None:
            slow = (f" (NOT KEPT: under {100 * MIN_RATE_KEPT:.0f} %)"
                    if self.rate_kept < MIN_RATE_KEPT else "")
            out.append(f"  setpoint rate kept {100 * min(self.rate_kept, 1.0):.0f} % of "
                       f"{self.rate_hz:g} Hz{slow}")
        if self.log_dropped:
            out.append(f"  log: {self.log_dropped} link-traffic records dropped (the writer "
                       "fell behind; states and setpoints are all there)")
        return out


class LivePlan:
    """The planner, run ahead of the clock, and the recent horizons for interpolation."""

    def __init__(self, mission: Mission, writer: PlanWriter | None) -> None:
        self.problem = mission.problem()
        self.planner = Planner(self.problem)
        self.writer = writer
        self.recent: list[Horizon] = []
        self.fresh: list[Horizon] = []  # planned since the last look (for live views)
        self.plan: Plan | None = None
        self.stop: Stop | None = None

    def ahead(self, t: float) -> None:
        """Plan until the plan covers ``t`` plus one horizon (or planning stops)."""
        dt = self.problem.settings.dt
        while self.planner.stop is None and self.planner.t < t + dt + 1e-9:
            h = self.planner.step()
            if self.writer is not None:
                self.writer.horizon(h)
            if h.times.size:
                self.fresh.append(h)
                self.recent = [*self.recent[-(WINDOW - 1):], h]
                self.plan = Plan(self.problem, tuple(self.recent))
        self.stop = self.planner.stop

    @property
    def t_end(self) -> float:
        """End of the flight: where the plan reached its goal, or ends."""
        if self.stop is not None and self.stop.kind == "reached":
            return self.stop.t
        return self.plan.t_end if self.plan is not None else 0.0


class Flight:
    """One flight of ``mission`` against live vehicles."""

    def __init__(self, mission: Mission, opts: FlightOptions, recorder: Recorder | None,
                 out: TextIO = sys.stdout) -> None:
        self.m, self.opts, self.out = mission, opts, out
        self.clock = SteppedClock(opts.speedup) if opts.lockstep else Clock(opts.speedup)
        self.geo = Geodetic(mission.origin.lat, mission.origin.lon, mission.origin.alt)
        self.rec = recorder
        self.plan_writer = PlanWriter(recorder, *self._ids(), geo=self.geo) \
            if recorder else None
        self.flight_writer = FlightWriter(recorder) if recorder else None
        self.live = LivePlan(mission, self.plan_writer)
        self.reports = {u.id: VehicleReport() for u in mission.uavs}
        self.max_spread = 0.0
        self.radar_view = RadarView()
        self.latest_view: dict | None = None  # the radars' view at the last measurement
        self.bridge_streaming = False  # positions count once the mission clock runs
        self._status_wall = 0.0
        self._flush_wall = time.monotonic()
        self._queue: list[tuple] = []  # states and setpoints: never dropped
        self._traffic: deque[tuple[float, tuple]] = deque(maxlen=TRAFFIC_MAX)
        self.traffic_dropped = 0
        self._run_start: tuple[float, int] | None = None  # (t, setpoints sent) at the run
        self._next_scene = self._next_tf = 0.0
        self._next_wind = -math.inf
        self.wind_estimates: dict[str, tuple[float, float]] = {}
        self.bridge: Bridge | None = None
        self.viewer: LiveRerun | None = None
        self._next_view = 0.0
        self.phase = "connect"
        self.ground: GroundStart | None = None
        self._tty = bool(getattr(out, "isatty", lambda: False)())

    def _ids(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        return tuple(u.id for u in self.m.uavs), tuple(u.radar for u in self.m.uavs)

    # -- events from the bridge -----------------------------------------------------------
    def _event(self, s: VehicleSession, level: str, text: str) -> None:
        t = self.clock.now()
        if self.flight_writer is not None:
            self.flight_writer.log(max(t, 0.0), level, s.id, text)
        if level == "error" and s.lost:
            self.reports[s.id].lost_at = t
        if level != "info" and self.opts.status:
            self.out.write(f"\n{s.id}: {text}\n")

    # Link traffic is queued where it happens (a list append) and written on the next tick,
    # so recording never delays a setpoint on its way out.
    def _raw_tap(self, vid: str):
        if self.flight_writer is None:
            return None
        clock = self.clock
        return lambda direction, data: self._traffic_in(
            ("raw", vid, max(clock.now(), 0.0), direction, data))

    def _on_link(self, s: VehicleSession, event: str, source: str, text: str) -> None:
        assert self.flight_writer is not None
        self.flight_writer.link(max(self.clock.now(), 0.0), s.id, event, source, text)

    def _on_message(self, s: VehicleSession, direction: str, name: str, fields: dict) -> None:
        self._traffic_in(("msg", s.id, max(self.clock.now(), 0.0), direction, name, fields))

    def _traffic_in(self, item: tuple) -> None:
        """Link traffic (raw datagrams, decoded messages) for the log: a bounded queue
        that drops its oldest when full, counted; states and setpoints queue apart and
        are never dropped."""
        q = self._traffic
        if len(q) == q.maxlen and not self.opts.lockstep:
            self.traffic_dropped += 1
        elif len(q) == q.maxlen:  # lockstep waits for the log rather than drop from it
            self._drain()
        q.append((time.monotonic(), item))

    def _on_state(self, s: VehicleSession, st: VehicleState) -> None:
        """Every decoded position: recorded, held to the limits and to the reference."""
        if not self.bridge_streaming or st.t < 0.0:
            return  # positions from before t = 0 (the handshake) are not part of the mission
        if self.flight_writer is not None:
            self._queue.append(("state", s.id, st))
        self._check_limits(s)
        err = self._tracking_error(s)
        if err is not None:
            rep = self.reports[s.id]
            rep.max_tracking_error = max(rep.max_tracking_error, err)
            rep.max_gap = max(rep.max_gap, st.t - (rep.last_measured or 0.0))
            rep.last_measured = st.t

    def _tracking_error(self, s: VehicleSession) -> float | None:
        """Distance (m) of the vehicle's latest position from its reference at the same
        time; ``None`` outside the planned span still held for interpolation."""
        st, plan = s.state, self.live.plan
        if st is None or plan is None or not (
                max(0.0, plan.horizons[0].t) <= st.t <= self.live.t_end):
            return None
        ref = plan.uav(st.t, s.index)
        return math.hypot(st.x - ref[0], st.y - ref[1])

    def _drain(self, budget: float = math.inf) -> None:
        """Write the queued log: every state and setpoint, then link traffic for what is
        left of ``budget`` wall seconds. Traffic older than ``TRAFFIC_MAX_AGE`` is dropped
        (counted) rather than written late: the file keeps up with the flight at any
        team size, so a crash loses about a flush interval of it."""
        w = self.flight_writer
        if w is None:
            return
        start = time.monotonic()
        if self.opts.lockstep:
            budget = math.inf  # the simulator waits: every record is written, none late
        queue, self._queue = self._queue, []
        for kind, vid, *rest in queue:
            if kind == "setpoint":
                sp = rest[0]
                w.setpoint(vid, sp.t, sp.x, sp.y, sp.alt, sp.vx, sp.vy, sp.heading)
            else:
                st = rest[0]
                w.state(vid, st.t, st.x, st.y, st.alt, st.heading, st.speed)
                w.fix(vid, st.t, *self.geo.to_geodetic(st.x, st.y, st.alt))
        traffic, end = self._traffic, start + budget
        stale = time.monotonic() - TRAFFIC_MAX_AGE if budget != math.inf else -math.inf
        k = 0
        while traffic:
            queued, (kind, vid, *rest) = traffic.popleft()
            if queued < stale:
                self.traffic_dropped += 1
                continue
            if kind == "raw":
                w.raw(vid, *rest)
            else:
                w.mavlink(vid, *rest)
            k += 1
            if k % 64 == 0 and time.monotonic() > end:
                break

    def _on_setpoint(self, s: VehicleSession, sp: Setpoint) -> None:
        # the log's clock starts at the gates: join-up references (t < 0) are not recorded
        if self.flight_writer is not None and sp.t >= 0.0:
            self._queue.append(("setpoint", s.id, sp))

    def reference(self, i: int, t: float) -> Setpoint:
        if t < 0.0 and self.ground is not None and self.ground.paths:
            x, y, th, v, w = self.ground.reference(i, t)
            return Setpoint(t, x, y, self.m.start_alt(i), v * math.cos(th), v * math.sin(th),
                            th, w)
        plan = self.live.plan
        assert plan is not None
        x, y, th, v, w, _, _, alt, _ = plan.uav(min(max(t, 0.0), self.live.t_end), i)
        if t < 0.0:  # an air start's lead: the start state, flown straight back
            x, y = x + v * math.cos(th) * t, y + v * math.sin(th) * t
        return Setpoint(t, float(x), float(y), float(alt), float(v * math.cos(th)),
                        float(v * math.sin(th)), float(th), float(w))

    # -- metrics --------------------------------------------------------------------------
    def _measure(self, t: float) -> None:
        sessions = self.bridge.sessions if self.bridge else []
        plan = self.live.plan
        if plan is None or not self.bridge_streaming or t < 0.0:
            return  # the figures of merit are the run's
        tracking: dict[str, float] = {}
        positions = []
        for s in sessions:
            st = s.state
            if st is None or s.lost or st.t < 0.0:
                continue  # a position from before the run is not dead-reckoned into it
            err = self._tracking_error(s)
            if err is not None:
                tracking[s.id] = err
            # dead-reckon every vehicle to the common time t for the coherence figure
            dt = t - st.t
            positions.append((s.index, st.x + st.vx * dt, st.y + st.vy * dt, st.alt))
        spread = view = None
        if len(positions) == len(sessions) and len(positions) > 1 and t <= self.live.t_end:
            spread = self._spread(plan, t, positions)
            self.max_spread = max(self.max_spread, spread)
            view = self._radar_view(plan, t, positions)
        if self.flight_writer is not None and tracking:
            self.flight_writer.metrics(t, tracking, spread, view)

    def _radar_view(self, plan: Plan, t: float,
                    positions: list[tuple[int, float, float, float]]) -> dict:
        """Coherence as the radars see it (:mod:`planner.echo`): each radar's echo against
        the planned phantom in azimuth and elevation (mrad) and cross-range (m), the
        echoes' 3-D spread, and for radars that state their resolution whether every echo
        stayed in one cell."""
        ph = plan.at(t).phantom
        idx = [p[0] for p in positions]
        radars = np.array([[r.x, r.y, r.alt] for r in
                           (self.m.radar(self.m.uavs[i].radar) for i in idx)])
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
        stated = [self.m.radar(r) for r in rids]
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

    def _spread(self, plan: Plan, t: float,
                positions: list[tuple[int, float, float, float]]) -> float:
        """Largest distance between the phantoms the radars see from the actual UAVs, in
        the plane (the paper's figure)."""
        ph = np.asarray(plan.at(t).phantom[:2])
        radars = self.live.problem.radars[[i for i, *_ in positions]]
        uavs = np.array([(x, y) for _, x, y, _ in positions])
        return float(echo.planar_spread(radars, ph, uavs))

    def _mission_wind(self, s: VehicleSession) -> tuple[float, float]:
        """The mission's wind where ``s`` flies (its layer, with layers)."""
        alt = s.state.alt if s.state is not None else self.m.start_alt(s.index)
        e, n = self.live.problem.wind_at(alt)
        return float(e), float(n)

    def _wind(self, t: float) -> None:
        """Once a mission second: each airborne vehicle's wind estimate (the autopilot's
        own, or ours) becomes the wind its lane's next horizons are planned in (a vehicle
        without one keeps the mission's where it flies), and ``/wind`` records them."""
        if t < self._next_wind or self.bridge is None:
            return
        self._next_wind = t + WIND_EVERY
        air_start = self.m.launch.start == "air"  # in the air from the start
        est = {s.id: s.wind for s in self.bridge.sessions if s.wind is not None
               and not s.lost and (air_start or (s.rel_alt or 0.0) >= WIND_MIN_AGL)}
        if est:
            self.wind_estimates = est
            lanes = [est.get(s.id) or self._mission_wind(s) for s in self.bridge.sessions]
            self.live.planner.set_wind(np.array([w[0] for w in lanes]),
                                       np.array([w[1] for w in lanes]))
        if self.flight_writer is not None and t >= 0.0:
            self.flight_writer.wind(t, self.m.wind, self.planned_wind(), est,
                                    {s.id: s.wind_source for s in self.bridge.sessions
                                     if s.id in est})

    def planned_wind(self) -> tuple[float, float]:
        """The team's mean of the winds its lanes are planned in."""
        w = self.live.planner.wind
        return float(np.mean(w[0])), float(np.mean(w[1]))

    def wind_departs(self) -> bool:
        """Whether some vehicle's estimate is off the mission's wind where it flies."""
        if not self.wind_estimates or self.bridge is None:
            return False
        return any(math.hypot(w[0] - m[0], w[1] - m[1]) > WIND_DEPARTS
                   for s in self.bridge.sessions if (w := self.wind_estimates.get(s.id))
                   for m in (self._mission_wind(s),))

    def _wind_line(self) -> str | None:
        calm = self.m.wind == (0.0, 0.0) and not self.m.wind_layers
        if not self.wind_estimates or (calm and not self.wind_departs()):
            return None
        w, m = self.planned_wind(), self.m.wind
        sources = {s.wind_source for s in self.bridge.sessions if s.id in self.wind_estimates}
        return (f"wind: planned in ({w[0]:.1f}, {w[1]:.1f}) m/s estimated by "
                + " and ".join(sorted("the autopilots" if x == "autopilot" else "the bridge"
                                      for x in sources))
                + f"; the mission's ({m[0]:g}, {m[1]:g})")

    def _check_limits(self, s: VehicleSession) -> None:
        rep = self.reports[s.id]
        if len(rep.limit_breaks) >= MAX_BREAKS:
            return  # enough to report; a sustained break would grow the list for ever
        lim = self.m.uavs[s.index].limits
        speed = s.airspeed if s.airspeed is not None else s.state.speed
        tol = SPEED_TOLERANCE
        if not lim.speed_min * (1 - tol) <= speed <= lim.speed_max * (1 + tol):
            rep.limit_breaks.append(f"speed {speed:.1f} m/s at t={s.state.t:.1f} s")
        if s.yaw_rate is not None:
            bound = float(lim.turn_bound(speed))
            if abs(s.yaw_rate) > bound * (1 + tol) + 1e-3:
                rep.limit_breaks.append(f"turn rate {s.yaw_rate:.4f} rad/s at "
                                        f"t={s.state.t:.1f} s")

    def _scene(self, t: float) -> None:
        """The 3-D scene for Foxglove, twice a mission second."""
        if self.rec is None or t < self._next_scene or self.live.plan is None:
            return
        self._next_scene = t + 0.5
        tn = round(t * 1e9)
        if t >= self._next_tf:
            foxglove.frame_transform(self.rec, tn)
            self._next_tf = t + 5.0
        ph = self.live.plan.at(min(t, self.live.t_end)).phantom
        radars = [(r.id, r.x, r.y) for r in self.m.radars]
        uavs = [(s.id, self.m.uavs[s.index].radar, s.state.x, s.state.y, s.state.alt)
                for s in self.bridge.sessions if s.state is not None]
        foxglove.scene(self.rec, tn, radars, (float(ph[0]), float(ph[1]), float(ph[7])), uavs)

    def _view(self, t: float) -> None:
        """The live Rerun view: each new horizon, and positions twice a mission second."""
        if self.viewer is None:
            return
        ids = self._ids()[0]
        for h in self.live.fresh:
            self.viewer.horizon(*Plan(self.live.problem, (h,)).samples(), ids)
        self.live.fresh.clear()
        if t < self._next_view or self.live.plan is None:
            return
        self._next_view = t + 0.5
        ph = self.live.plan.at(min(t, self.live.t_end)).phantom
        uavs = [(s.id, self.m.uavs[s.index].radar, s.state.x, s.state.y)
                for s in self.bridge.sessions if s.state is not None]
        tracking = {s.id: e for s in self.bridge.sessions
                    if (e := self._tracking_error(s)) is not None}
        self.viewer.positions(t, (float(ph[0]), float(ph[1])), uavs, tracking, None,
                              self.latest_view)

    def _flush(self) -> None:
        """Close the open chunk once a wall second: a crash loses at most that."""
        wall = time.monotonic()
        if self.rec is not None and wall - self._flush_wall >= FLUSH_S:
            self._flush_wall = wall
            self.rec.flush()

    def say(self, text: str) -> None:
        """A phase's news: on the console (its own line) and in the log."""
        if self.flight_writer is not None:
            self.flight_writer.log(max(self.clock.now(), 0.0), "info", "flight", text)
        if self.opts.status:
            self.out.write(("\n" if self._tty else "") + text + "\n")
            self.out.flush()

    def _status(self, t: float) -> None:
        """The live status line: redrawn on a terminal, a line every 5 s otherwise."""
        wall = time.monotonic()
        every = 0.25 if self._tty else 5.0
        if not self.opts.status or wall - self._status_wall < every:
            return
        self._status_wall = wall
        parts = []
        for s in self.bridge.sessions:
            link = "LOST" if s.lost else "ok"
            err = self._tracking_error(s)
            shown = "-" if err is None else f"{err:.1f}m"
            alt = "" if s.rel_alt is None else f" {s.rel_alt:.0f}m agl"
            parts.append(f"{s.id} {s.mode} {'armed' if s.armed else 'disarmed'}{alt} {link} "
                         f"{shown}")
        clock = f" t={t:6.1f}s" if t > -1e5 else ""  # the clock runs from the join-up on
        rate = self._rate_kept(t)
        behind = f" SETPOINT RATE {100 * rate:.0f}%" if rate is not None and rate < 0.95 \
            else ""
        if self.wind_departs():
            w = self.planned_wind()
            behind += f" WIND EST ({w[0]:.0f},{w[1]:.0f})"
        if self.latest_view is not None and self.phase == "run":
            behind += f" echoes {self.latest_view['spread']:.0f}m"
        line = f"{self.phase}{clock}{behind}  " + " | ".join(parts)
        width = shutil.get_terminal_size((100, 24)).columns if self._tty else 200
        if len(line) >= width:  # a large team: the summary of it, worst first
            errs = {s.id: e for s in self.bridge.sessions
                    if (e := self._tracking_error(s)) is not None}
            lost = [s.id for s in self.bridge.sessions if s.lost]
            worst = max(errs, key=lambda v: errs[v]) if errs else None
            line = (f"{self.phase}{clock}{behind}  {len(self.bridge.sessions)} vehicles, "
                    f"{sum(s.armed for s in self.bridge.sessions)} armed, "
                    f"{len(lost)} lost{' (' + ', '.join(lost[:3]) + ')' if lost else ''}"
                    + (f", worst {worst} {errs[worst]:.1f}m" if worst else ""))
        if self._tty:
            self.out.write("\r" + line[:width - 1].ljust(width - 1))
        else:
            self.out.write(line + "\n")
        self.out.flush()

    def _check_start_states(self, bridge: Bridge) -> None:
        """An air start flies from where the vehicles are: each must be at its start state
        (within ``START_TOLERANCE_S`` of flight, or 200 m), or the run would open with a
        jump (a simulator that already flew, a vehicle elsewhere). Refused in one line."""
        bridge.wait_for(lambda s: s.state is not None, 5.0, "reporting its position")
        plan = self.live.plan
        assert plan is not None
        for s in bridge.sessions:
            st = s.state
            assert st is not None
            x, y, _, v = plan.uav(0.0, s.index)[:4]
            off = math.hypot(st.x - float(x), st.y - float(y))
            if off > max(200.0, START_TOLERANCE_S * float(v)):
                raise BridgeError(
                    f"{off / 1000:.1f} km from its start state: an air start needs every "
                    "vehicle at its start state (restart the simulator, or fly from the "
                    "ground: launch.start = \"ground\")", s.id, s.url)

    def _check_log(self) -> None:
        """Raise the recorder's held write error: the flight stops, its vehicles loiter."""
        if self.rec is not None and self.rec.failed is not None:
            raise self.rec.failed

    def _rate_kept(self, t: float) -> float | None:
        """The fraction of the setpoint rate kept since the run began (to vehicles not
        lost); None before a second of the run."""
        if self._run_start is None or self.bridge is None:
            return None
        t0, sent0 = self._run_start
        live = sum(not s.lost for s in self.bridge.sessions)
        span = min(t, self.live.t_end) - t0
        if span < 1.0 or live == 0:
            return None
        return (self.bridge.stream_stats.sent - sent0) / (live * self.bridge.rate_hz * span)

    # -- the flight -----------------------------------------------------------------------
    def _recover(self, bridge: Bridge) -> None:
        """Every vehicle still heard to loiter where it is (or RTL), at the end or on
        abort; never raises, so the log closes whatever happened."""
        end = self.opts.end or self.m.launch.end
        self.phase = "recovery"
        mode = "RTL" if end == "rtl" else "LOITER"
        missing = bridge.release(mode)
        live = [s.id for s in bridge.sessions if not s.lost]
        done = [vid for vid in live if vid not in missing]
        if done:
            self.say(f"recovery: {', '.join(done)} in {mode}")
        for vid in missing:
            self.say(f"recovery: {vid} did not confirm {mode}")

    def _sessions(self) -> list[VehicleSession]:
        key = signing_key(self.opts.signing) if self.opts.signing else None
        unknown = set(self.opts.urls) - {u.id for u in self.m.uavs}
        if unknown:
            raise BridgeError(f"--connect names no UAV of the mission: {sorted(unknown)[0]}")
        sessions = []
        try:
            for i, u in enumerate(self.m.uavs):
                url = self.opts.urls.get(u.id, vehicle_url(i, self.opts.base_port))
                ch = Channel(open_transport(url), self.m.link.gcs_sysid, GCS_COMPID, key,
                             tap=self._raw_tap(u.id), peer_sysid=sysid(i))
                session = VehicleSession(u.id, i, ch, sysid(i), self.geo,
                                         Encoder(self.opts.profile, self.geo, sysid(i)),
                                         self._event)
                if self.flight_writer is not None:
                    session.on_message = self._on_message
                    session.on_link = self._on_link
                session.on_state = self._on_state
                sessions.append(session)
        except BridgeError as exc:
            for s in sessions:
                s.ch.close()
            if exc.vehicle is None:
                exc = BridgeError(exc.reason, u.id, exc.url)
            raise exc from None
        return sessions

    def run(self) -> FlightReport:
        if self.plan_writer is not None:
            self.plan_writer.mission(self.m.to_dict())
        if self.opts.rerun:
            from logs.rerun_view import LiveRerun

            self.viewer = LiveRerun(self.opts.rerun, self.m.to_dict(),
                                    served=self.opts.served)
        self.live.ahead(0.0)
        if self.live.plan is None:
            raise BridgeError("the planner produced no trajectory: " + (
                self.live.stop.message if self.live.stop else "no horizon"))
        self.bridge = bridge = Bridge(self._sessions(), self.clock, self.opts.rate_hz,
                                      self.opts.profile, stall=self.opts.heartbeat_timeout)
        bridge.on_setpoint = self._on_setpoint
        reason = ""
        gate_errors = []
        started = False  # whether any vehicle may be flying: then it is sent to recover

        def tick(t: float) -> None:
            self._check_log()
            self._wind(t)
            self.live.ahead(max(t, 0.0))
            self._measure(t)
            self._status(t)
            self._scene(t)
            self._view(t)
            self._drain(DRAIN_BUDGET_S)
            self._flush()

        def pre_tick() -> None:
            self._check_log()
            self._status(self.clock.now())
            self._drain(DRAIN_BUDGET_S)
            self._flush()

        g = self.m.link.guidance
        for s, u in zip(bridge.sessions, self.m.uavs, strict=True):
            # the ardupilot profile's outer loop: the mission's gains, within the UAV's
            # limits
            s.guidance = dataclasses.replace(s.guidance, gains=g.gains, limits=u.limits,
                                             bank_max=math.radians(g.bank_max))
        try:
            self.clock.start(-1e6)  # before t = 0 the clock only paces the handshake
            bridge.wait_heartbeats(self.opts.heartbeat_timeout)
            if self.m.launch.start == "ground":
                self.ground = ground = GroundStart(self.m, bridge, self.say, pre_tick)
                self.phase = "preflight"
                ground.preflight()
                self.phase = "launch"
                started = True
                ground.launch()
                self.phase = "join-up"
                ground.engage()
                t_join = ground.join_up()
                self._drain()
                bridge.restart_clock(-t_join)
                bridge.stream(self.reference, lambda t: t >= 0.0 or any(
                    s.lost for s in bridge.sessions), tick)
                if any(s.lost for s in bridge.sessions):
                    lost = next(s for s in bridge.sessions if s.lost)
                    raise BridgeError("lost during the join-up", lost.id, lost.url)
                gate_errors = ground.gate_errors(0.0)
                for ge in gate_errors:
                    self.say(ge.line())
            else:
                bridge.request_telemetry()
                self._check_start_states(bridge)
                bridge.engage(self.reference)
                bridge.measure_delay()
                started = True
                self._drain()  # the handshake's traffic, before the clock starts
                # the vehicles wait at their start states for their first setpoint: start
                # the clock a link delay and a margin for its jitter early, so that it is
                # there before t = 0 (the references before 0 are the start states, back;
                # a setpoint's position lets the simulator's gate place the vehicle on it).
                # ArduPlane's course commands carry no position: one delay early only.
                lead = bridge.profile.start_lead
                bridge.restart_clock(-max(s.one_way for s in bridge.sessions) - lead)
            self.phase = "run"
            self.bridge_streaming = True
            self._run_start = (max(self.clock.now(), 0.0), bridge.stream_stats.sent)
            if self.flight_writer is not None:
                # the unix time of mission t = 0 (an air start's clock starts a little before)
                self.flight_writer.start(self.clock.unix() - self.clock.now() / self.opts.speedup,
                                         self.opts.speedup, self.opts.profile,
                                         self.opts.track_tolerance, self.opts.lockstep)

            def done(t: float) -> bool:
                nonlocal reason
                faulty = [s for s in bridge.sessions if s.fault is not None]
                if faulty:
                    reason = f"vehicle fault: {faulty[0].id} {faulty[0].fault}"
                    return True
                if any(s.lost for s in bridge.sessions):
                    lost = [s.id for s in bridge.sessions if s.lost]
                    reason = "vehicle lost: " + ", ".join(lost)
                    return True
                if t >= self.live.t_end and (self.live.stop is not None):
                    reason = self.live.stop.message
                    return True
                return False

            bridge.stream(self.reference, done, tick)
            self._measure(self.clock.now())
        except KeyboardInterrupt:
            reason = "interrupted"
        except LogError as exc:  # the disk is full, or the like: land, then report it
            reason = f"log write failed ({exc.reason})"
        finally:
            if self.opts.status:
                self.out.write("\n")
            if started:
                self._recover(bridge)
            self._drain()
            if self.plan_writer is not None:
                self.plan_writer.finish(self.live.stop)
            if self.viewer is not None:
                self.viewer.close()
            bridge.close()
        if self.bridge_streaming:
            # the run's last stretch counts too: to the end of the plan, or to the latest
            # position (a link's delay holds the last ones back; silence is "lost")
            for sess in bridge.sessions:
                rep = self.reports[sess.id]
                latest = sess.state.t if sess.state is not None else 0.0
                t_run = min(latest, self.live.t_end)
                rep.max_gap = max(rep.max_gap, t_run - (rep.last_measured or 0.0))
        for sess in bridge.sessions:
            self.reports[sess.id].fault = sess.fault
        stop = self.live.stop
        completed = stop is not None and stop.kind == "reached" and not reason.startswith(
            ("vehicle lost", "vehicle fault", "interrupted", "log write failed"))
        stats = [s.stats for s in bridge.sessions]
        counters = [s.ch.counters for s in bridge.sessions]
        report = FlightReport(
            completed=completed, track_tolerance=self.opts.track_tolerance, reason=reason,
            t_end=self.clock.now(), vehicles=self.reports,
            max_coherence_spread=self.max_spread,
            setpoints_sent=sum(x.setpoints_sent for x in stats),
            commands_sent=sum(x.commands_sent for x in stats),
            commands_acked=sum(x.commands_acked for x in stats),
            malformed=sum(c.malformed for c in counters),
            bad_signature=sum(c.bad_signature for c in counters), gates=gate_errors,
            refusals=[f"{s.id}: {r}" for s in bridge.sessions for r in s.refusal_summary()],
            impostors=[f"{s.id}: {r}" for s in bridge.sessions
                       for r in s.impostor_summary()],
            rate_kept=self._rate_kept(self.clock.now()), rate_hz=bridge.rate_hz,
            log_dropped=self.traffic_dropped,
            max_gap=max(MAX_UNMEASURED, MIN_UNMEASURED_WALL * self.opts.speedup),
            wind=self._wind_line(), radar_view=self.radar_view)
        if self.flight_writer is not None:
            for line in report.lines():
                self.flight_writer.log(report.t_end, "info" if report.ok else "error",
                                       "flight", line.strip())
        return report
