"""A flight: plan online one horizon ahead, drive the vehicles, measure, record.

The conductor owns the mission clock (so tests fly it faster than real time) and wires
the planner (:mod:`mission.flight.live`), the bridge, the metrics, the wind loop and the
log feed, which know nothing of one another; the phases from the ground are
:mod:`mission.phases`'.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from logs.errors import LogError
from logs.flight import FlightWriter
from logs.info import listed
from logs.recorder import Recorder
from logs.topics import PlanWriter
from mavlink_bridge.bridge import DUE_EPS, GCS_COMPID, Bridge
from mavlink_bridge.channel import Channel, signing_key
from mavlink_bridge.clock import Clock, SteppedClock
from mavlink_bridge.errors import BridgeError
from mavlink_bridge.link import open_transport
from mavlink_bridge.session import VehicleSession, VehicleState
from mavlink_bridge.setpoints import Encoder, Setpoint
from mission.flight import gonogo
from mission.flight.feed import (
    DECODE_ALL_UP_TO,
    DRAIN_BUDGET_S,
    IDLE_MAX_AGE,
    TRAFFIC_MAX_AGE,
    LogFeed,
)
from mission.flight.live import LivePlan
from mission.flight.metrics import Metrics
from mission.flight.report import MAX_UNMEASURED, MIN_UNMEASURED_WALL, FlightReport
from mission.flight.safety import SafetyWatch
from mission.flight.wind import WIND_EVERY, WindLoop
from mission.model import Mission
from mission.phases import GroundStart
from mission.safety import give_fence
from mission.vehicles import BASE_PORT, gates, sysid, vehicle_url
from planner.geodesy import Geodetic
from planner.plan import Plan

if TYPE_CHECKING:  # rerun's import is a second's work: only a flight with a viewer pays it
    from logs.rerun_view import LiveRerun
    from logs.viewer import Served

IDLE_DRAIN_S = 0.05  # wall s of log writing per idle callback (every 0.1 s) before the run
START_TOLERANCE_S = 5.0  # s of flight: how far from its start state an air start may be
MODE_LEFT_S = 3.0  # mission s out of the setpoint mode while streaming: taken over
FENCE_ACTION_WAIT = 3.0  # mission s for a vehicle out of the fence to take its own action
HOLD_RECHECK = 10.0  # mission s between two go/no-go checks while the team holds
SCAN_EVERY = 0.02  # wall s between two scans of the team for a fault or a loss, at the
SCAN_TEAM_RATE = 12_800.0  # least; and vehicles scanned a wall second at the most (a team
# of 1,024 every 80 ms: its scans were 2 % of the loop)
AIR_WIND_WAIT = 3.0  # mission s an air start waits for its vehicles' wind estimates
PRE_JOIN_T = -1e6  # the clock's reading before a join-up (handshake, launch, hold)
JOIN_CHECK_EVERY = 1.0  # mission s between two checks of the team against its join-up
REJOIN_WAIT = 10.0  # mission s a restarted agent waits for the team's levels
UP_WAIT = 300.0  # mission s past launch.ready_timeout a team waits for all to be up
GATE_WAIT = 60.0  # mission s a team's agent waits for every agent's departure
SILENT_AGENT = 3.0  # mission s of silence of an agent once heard: lost before the run
DEPART_MARGIN = 2.0  # mission s from the last departure to the common one (its delivery)
REJOIN_LIMIT = 120.0  # mission s its vehicle has to come within tracking of its reference
REJOIN_SETTLE = 5.0  # mission s within tracking before its tracking is judged again
METRICS_TEAM_RATE = 2048.0  # vehicles' figures (tracking, each radar's echo) in /metrics a
# mission second, at the most: up to 204 vehicles every tick (10 Hz), 1,024 at 2 Hz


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
    team: TeamOptions | None = None  # this flight is one agent of a distributed team


@dataclass(frozen=True)
class TeamOptions:
    """One agent of a distributed team (``phantom agent``): the whole ``mission``, the
    agent's ``lane`` in it (the flight's mission is that UAV alone), its team-network
    address ``listen`` and its ``peers`` (lane -> address), the team's signing ``key``,
    the impairment of what it sends (``delay``, ``jitter`` s, ``loss``), and the Unix
    time of mission t = 0, common to the team (``start_at``; or a function polled for it,
    None until it is known, after ``ready()`` said the vehicle waits at its start)."""

    mission: Mission
    lane: int
    listen: tuple[str, int]
    peers: dict[int, tuple[str, int]]
    start_at: float | Callable[[], float | None]
    key: bytes | None = None
    delay: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    seed: int = 0
    ready: Callable[[], None] | None = None


def _setpoint(t: float, x: float, y: float, th: float, v: float, w: float, alt: float
              ) -> Setpoint:
    """The setpoint of a plan's row (heading ``th``, speed ``v``, turn rate ``w``), in
    Python floats."""
    return Setpoint(t, float(x), float(y), float(alt), float(v * math.cos(th)),
                    float(v * math.sin(th)), float(th), float(w))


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
        self.team_link: Any = None  # an agent's mavlink_bridge.team.TeamLink
        if opts.team is not None:
            self.live = self._team_plan(opts.team)
        else:
            self.live = LivePlan(mission, self.plan_writer)
        self.metrics = Metrics(mission, self.live)
        self.wind = WindLoop(mission, self.live, self.flight_writer)
        self.safety = SafetyWatch(mission.safety)
        self.planned_safety: list[str] = []
        self.settle = gonogo.WindSettle()
        self._settle_next = -math.inf
        self.check: gonogo.Check | None = None  # a go/no-go check in progress
        self.go: gonogo.Decision | None = None  # the go the run flies on
        self.no_go: gonogo.Decision | None = None  # a no-go still to be acted on
        self.decisions: list[str] = []  # every decision's line, for the summary
        self._off_mode: dict[str, float] = {}  # vehicle -> since when out of the mode
        self._join_off: dict[str, float] = {}  # vehicle -> m off its join-up reference
        self._join_next = -math.inf  # mission t of the next join-up check
        self._join_missed = 0  # join-ups a vehicle could not make its gate from
        self._rejoin_from: float | None = None  # a restarted agent's first setpoint, t
        self._line: tuple[Any, float, float] | None = None  # a team's roll-out line:
        # (departure, speed, t at the join-up path's start)
        self.rejoined: list[str] = []  # its rejoin's lines, for the summary
        self._rejoin_within: float | None = None  # since when within the tolerance
        self.feed = LogFeed(recorder, self.flight_writer, self.clock, self.geo, opts.lockstep,
                            decode_streams=len(mission.uavs) <= DECODE_ALL_UP_TO)
        self.bridge_streaming = False  # positions count once the mission clock runs
        self._status_wall = 0.0
        self._run_start: tuple[float, int] | None = None  # (t, setpoints sent) at the run
        self.bridge: Bridge | None = None
        self.viewer: LiveRerun | None = None
        self._next_view = 0.0
        self._next_metrics = -math.inf
        self.phase = "connect"
        self.ground: GroundStart | None = None
        self._tty = bool(getattr(out, "isatty", lambda: False)())

    def _team_plan(self, team: TeamOptions) -> LivePlan:
        """An agent's live plan: its team link open, its horizons from the team's vote."""
        from mavlink_bridge.team import Impairment, TeamLink
        from mission.flight.team import TeamPlan

        impair = Impairment(team.delay, team.jitter, team.loss, team.seed) \
            if team.delay or team.jitter or team.loss else None
        self.team_link = TeamLink(team.lane, sysid(team.lane), team.listen, team.peers,
                                  team.key, impair)
        fw = self.flight_writer
        return TeamPlan(team.mission, team.lane, self.team_link, self.plan_writer,
                        fw.team if fw is not None else None)  # type: ignore[return-value]

    def _ids(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        return tuple(u.id for u in self.m.uavs), tuple(u.radar for u in self.m.uavs)

    # -- events from the bridge -----------------------------------------------------------
    def _event(self, s: VehicleSession, level: str, text: str) -> None:
        t = self.clock.now()
        if self.flight_writer is not None:
            self.flight_writer.log(max(t, 0.0), level, s.id, text)
        if level == "error" and s.lost:
            self.metrics.reports[s.id].lost_at = t
        if level != "info" and self.opts.status:
            self.out.write(f"\n{s.id}: {text}\n")

    def _on_state(self, s: VehicleSession, st: VehicleState) -> None:
        """Every decoded position: recorded, held to the limits and to the reference."""
        if not self.bridge_streaming or st.t < 0.0:
            return  # positions from before t = 0 (the handshake) are not part of the mission
        self.feed.state(s.id, st)
        if self.phase != "rejoin":  # (a restarted agent's vehicle, not yet back on track)
            self.metrics.position(s)

    def reference(self, i: int, t: float) -> Setpoint:
        if self._line is not None and t < self._line[2]:  # a team's: its line, to its path
            dep, v, t0 = self._line
            s = (t - t0) * v
            return _setpoint(t, dep.x + s * math.cos(dep.course),
                             dep.y + s * math.sin(dep.course), dep.course, v, 0.0, dep.alt)
        if t < 0.0 and self.ground is not None and self.ground.paths:
            x, y, th, v, w = self.ground.reference(i, t)
            return Setpoint(t, x, y, self.ground.altitude(i, t), v * math.cos(th),
                            v * math.sin(th), th, w)
        plan = self.live.plan
        assert plan is not None
        x, y, th, v, w, _, _, alt, _ = plan.uav(min(max(t, 0.0), self.live.t_end), i)
        if t < 0.0:  # an air start's lead: the start state, flown straight back
            x, y = x + v * math.cos(th) * t, y + v * math.sin(th) * t
        return _setpoint(t, x, y, th, v, w, alt)

    def references(self, indices: list[int], times: list[float]) -> list[Setpoint]:
        """:meth:`reference` for many vehicles at once (bit for bit): the run's references
        from one interpolation of the plan, the rest (join-up, lead) one by one."""
        plan = self.live.plan
        run = [j for j, t in enumerate(times) if t >= 0.0]
        out: list[Setpoint | None] = [None] * len(times)
        if plan is not None and len(run) > 1:
            t_end = self.live.t_end
            rows = plan.uavs(np.minimum([times[j] for j in run], t_end),
                             np.array([indices[j] for j in run])).tolist()
            for j, (x, y, th, v, w, _, _, alt, _) in zip(run, rows, strict=True):
                out[j] = _setpoint(times[j], x, y, th, v, w, alt)
        return [sp if sp is not None else self.reference(i, t)
                for sp, i, t in zip(out, indices, times, strict=True)]

    # -- metrics --------------------------------------------------------------------------
    def _measure(self, t: float) -> None:
        if self.bridge is None or self.live.plan is None or not self.bridge_streaming \
                or t < 0.0:
            return  # the figures of merit are the run's
        # every vehicle's and radar's figures (and a /metrics record) at most
        # METRICS_TEAM_RATE figures a mission second: a team of 1,024 twice a second, the
        # coherence spread (its maximum) still every tick
        full = t >= self._next_metrics
        if full:
            self._next_metrics = t + len(self.bridge.sessions) / METRICS_TEAM_RATE - DUE_EPS
        tracking, spread, view = self.metrics.measure(t, self.bridge.sessions, full)
        if self.flight_writer is not None and tracking:
            self.flight_writer.metrics(t, tracking, spread, view)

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
                    if (e := self.metrics.tracking_error(s)) is not None}
        self.viewer.positions(t, (float(ph[0]), float(ph[1])), uavs, tracking,
                              self.metrics.latest_spread, self.metrics.latest_view)

    def _watch(self, t: float) -> None:
        """The safety envelope, from the latest telemetry (a breach stops the flight:
        ``self.safety.breach``)."""
        if not self.safety.active or self.bridge is None:
            return
        had = self.safety.breach
        live = [s for s in self.bridge.sessions if s.state is not None and not s.lost]
        if not live:
            return
        pos = np.array([(s.state.x, s.state.y, s.state.alt) for s in live])
        air = self.m.launch.start == "air"
        agl = np.array([np.inf if air or s.rel_alt is None else s.rel_alt for s in live])
        breach = self.safety.watch(t, self.phase, [s.id for s in live], pos, agl)
        if self.flight_writer is not None:
            if breach is not None and had is None:
                self.flight_writer.safety(t, "breach", self.safety.latest or {}, breach)
                self.say(f"safety: {breach}")
            elif (sample := self.safety.sample_due(t)) is not None:
                self.flight_writer.safety(t, "sample", sample)

    def _watch_modes(self, t: float) -> None:
        """A vehicle out of the setpoint mode for ``MODE_LEFT_S`` while the bridge streams
        to it was taken over (its autopilot's own failsafe or fence, another pilot): a
        fault, which ends the flight (``VehicleSession.fault``)."""
        bridge = self.bridge
        if bridge is None:
            return
        want = bridge.mode_numbers("GUIDED")[2]
        for s in bridge.sessions:
            if s.lost or s.custom_mode is None or s.taken_over is not None:
                continue
            if s.custom_mode == want:
                self._off_mode.pop(s.id, None)
                continue
            since = self._off_mode.setdefault(s.id, t)
            if t - since >= MODE_LEFT_S:
                s.taken_over = (f"left {bridge.profile.mode_name('GUIDED')} for {s.mode} "
                                "(its autopilot or another pilot took over)")
                s.event("error", s.taken_over)

    def _watch_join(self, t: float) -> None:
        """Every ``JOIN_CHECK_EVERY`` s of the join-up, each vehicle's distance from its
        join-up reference (the status line's figure until the run). A vehicle that cannot
        come within the tracking tolerance of its reference by the gates, whatever it
        flies, is a no-go, named before a run starts that it could not be tracked on:
        behind by more than the top of its speed band makes up in the time left, ahead by
        more than its bottom loses, or off to the side by more than it covers at its top
        speed. ``launch.no_go = "hold"`` holds and joins up again from where the vehicles
        are (once: a second miss aborts); otherwise the flight aborts to recovery."""
        bridge, ground = self.bridge, self.ground
        if self.phase != "join-up" or bridge is None or ground is None or not ground.paths \
                or self.no_go is not None or t >= 0.0 or t < self._join_next:
            return
        self._join_next = t + JOIN_CHECK_EVERY
        tol, left = self.opts.track_tolerance, -t
        miss: tuple[str, str] | None = None
        for s in bridge.sessions:
            st = s.state
            if s.lost or st is None:
                continue
            sp = self.reference(s.index, t)
            dt = min(max(t - st.t, 0.0), 1.0)  # the state dead-reckoned to t
            ex, ey = sp.x - st.x - st.vx * dt, sp.y - st.y - st.vy * dt
            self._join_off[s.id] = math.hypot(ex, ey)
            v = max(sp.speed, 1e-6)
            behind = (ex * sp.vx + ey * sp.vy) / v  # negative: ahead
            aside = abs(ex * sp.vy - ey * sp.vx) / v
            lim = self.m.uavs[s.index].limits
            if miss is None:
                if behind > tol + max(lim.speed_max - v, 0.0) * left:
                    miss = (s.id, f"{behind:.0f} m behind its join-up reference {left:.0f} s "
                            f"before the gates: more than its top speed, {lim.speed_max:g} "
                            "m/s, makes up")
                elif -behind > tol + max(v - lim.speed_min, 0.0) * left:
                    miss = (s.id, f"{-behind:.0f} m ahead of its join-up reference "
                            f"{left:.0f} s before the gates: more than its least speed, "
                            f"{lim.speed_min:g} m/s, loses")
                elif aside > tol + lim.speed_max * left:
                    miss = (s.id, f"{aside:.0f} m off its join-up path {left:.0f} s before "
                            "the gates: more than it flies by then")
        if miss is None:
            return
        again = self._join_missed > 0
        self._join_missed += 1
        action = "hold" if self.m.launch.no_go == "hold" and not again else "abort"
        line = (f"no-go: {miss[0]} cannot make its gate, {miss[1]} (to the {tol:g} m "
                "tracking tolerance)" + ("; again after a hold" if again else ""))
        d = gonogo.Decision(False, self.wind.planned(), self.live.problem.settings.vote, t,
                            None, None, line, bool(self.wind.estimates), joinup=True)
        self.say(line)
        self.decisions.append(line)
        if self.flight_writer is not None:
            self.flight_writer.go(t, {**d.record(), "action": action})
        self.go = None  # a hold checks again before it goes
        self.no_go = d

    # -- go/no-go ------------------------------------------------------------------------
    def _go_tick(self, t: float) -> None:
        """The go/no-go before the gates (:mod:`mission.flight.gonogo`): started once the
        wind estimates have settled (or by its deadline), planned a few horizons a tick,
        acted on once decided."""
        if self.go is not None or self.no_go is not None or self.bridge is None \
                or self.ground is None:
            return  # (an air start decides before its first setpoint: _air_go)
        sessions = self.bridge.sessions
        if t >= self._settle_next and self.wind.estimates:
            self._settle_next = t + WIND_EVERY
            self.settle.add(t, self.wind.estimates)
        if self.check is None:
            ids = [s.id for s in sessions if not s.lost]
            deadline = -self.m.launch.run_in - gonogo.CHECK_LEAD
            if not (self.settle.settled(ids, t) or t >= deadline):
                return
            self.check = gonogo.Check(self.live.planner, t, bool(self.wind.estimates),
                                      mission=self.m)
        late = t >= -self.m.launch.run_in  # the run-in: decide now
        d = self.check.finish() if late else self.check.advance()
        if d is not None:
            self.check = None
            self._decided(t, d)

    def _air_go(self, bridge: Bridge) -> None:
        """An air start's go/no-go, before its first setpoint (the vehicles wait at their
        start states): each vehicle's wind estimate (``AIR_WIND_WAIT`` mission s for the
        first), the whole run planned in it, decided at once. A no-go ends the flight
        before it flies (the graded vote is checked first when the mission says so)."""
        with contextlib.suppress(BridgeError):  # no estimate: the mission's wind
            bridge.wait_for(lambda s: s.wind is not None, AIR_WIND_WAIT, "reporting wind")
        t = self.clock.now()
        self.wind.tick(t, bridge.sessions)
        self.wind.reset()  # (the run's own estimates follow from its first tick)
        self._decided(t, gonogo.Check(self.live.planner, t, bool(self.wind.estimates),
                                      mission=self.m).finish())
        if self.check is not None:  # the graded vote, checked before it flies
            check, self.check = self.check, None
            self._decided(t, check.finish())
        if self.no_go is not None:
            raise BridgeError(self._no_go_reason(self.no_go))
        if self.opts.team is None:  # (an agent's first horizon is the team's vote)
            self.live.ahead(0.0)

    def _team_start(self, bridge: Bridge, lead: float) -> None:
        """An agent's clock set to the team's (mission t = 0 at ``start_at``), then the
        team's first horizon voted on while the vehicle waits at its start state, until
        mission ``lead`` (an air start's first setpoint)."""
        start_at = self._team_told(bridge)
        t = (self.clock.unix() - start_at) * self.opts.speedup
        if t > lead:
            raise BridgeError(f"the team's start (--start-at {start_at:.1f}) was "
                              f"{t - lead:.1f} mission s ago: this agent was not ready")
        bridge.restart_clock(t)
        while True:
            now = self.clock.now()
            self.live.ahead(now)
            if now >= lead:
                break
            self._idle(bridge, min(0.02, max(self.clock.wall_until(lead), 0.0)))
        if self.live.plan is None:
            raise BridgeError("the team did not decide its first horizon before the start")

    def _idle(self, bridge: Bridge, wait: float) -> None:
        """One step of a wait before the run: a heartbeat, the link read for up to
        ``wait`` wall s, the log's traffic written."""
        bridge.heartbeat()
        bridge.poll(wait)
        self.feed.drain()
        self.feed.flush()

    def _team_told(self, bridge: Bridge) -> float:
        """The team's start (Unix s): ``--start-at``, or (stdin) read once this agent
        has said it is ready."""
        team = self.opts.team
        assert team is not None
        start_at = team.start_at
        if callable(start_at):  # told once every agent is ready
            if team.ready is not None:
                team.ready()
            while (at := start_at()) is None:
                self._idle(bridge, 0.05)
            start_at = at
        return start_at

    def _team_wait(self, bridge: Bridge, kind: int, what: str, timeout: float,
                   stream: Callable[[int, float], Setpoint] | None = None
                   ) -> dict[int, Any]:
        """A ground start's agreement: until every agent's word of ``kind`` is in (this
        agent's announced), ``timeout`` mission s at the most; the vehicle circles on
        its own meanwhile, or flies the reference ``stream``. Each agent's value, by
        lane."""
        voter = self.live.voter  # type: ignore[attr-defined]
        n = self.live.agent.team.n  # type: ignore[attr-defined]
        until = self.clock.now() + timeout

        def silent(t: float) -> list[int]:
            """The agents heard from, and silent for ``SILENT_AGENT`` s since (dead: an
            agent sends its word every 0.1 s until its run)."""
            return [k for k, at in voter.heard_at.items()
                    if k not in voter.phases.get(kind, {}) and t - at > SILENT_AGENT]

        def all_in(t: float) -> bool:
            return len(voter.phases.get(kind, {})) >= n or t >= until or any(
                s.lost or s.fault is not None for s in bridge.sessions) or bool(silent(t))

        def tick(t: float) -> None:
            self.live.ahead(t)  # (held: it listens, and sends its word again)
            self._status(t)
            self.feed.drain(DRAIN_BUDGET_S)
            self.feed.flush()

        if stream is not None:
            bridge.stream(stream, all_in, tick)
        else:
            while not all_in(self.clock.now()):
                tick(self.clock.now())
                bridge.heartbeat()
                bridge.poll(0.05)
        got = voter.phases.get(kind, {})
        if len(got) < n:
            lost = next((s for s in bridge.sessions if s.lost or s.fault is not None), None)
            if lost is not None:
                raise BridgeError(f"{lost.fault or 'lost'} while its team {what}", lost.id,
                                  lost.url)
            ids = self.live.agent.team.uav_ids  # type: ignore[attr-defined]
            dead = silent(self.clock.now())
            if dead:
                raise BridgeError(f"team: {listed([ids[k] for k in dead])}'s agent fell "
                                  f"silent while the team {what} (lost before its run)")
            missing = [ids[k] for k in range(n) if k not in got]
            raise BridgeError(f"team: no word from {listed(missing)}'s agent in "
                              f"{timeout:g} s while the team {what}")
        return dict(got)

    def _team_join(self, bridge: Bridge, ground: GroundStart) -> float:
        """A ground start's join-up, the team's: this agent's departure (its roll-out
        line now: position, course, speed, and its wind) to the team, every agent's
        taken (the vehicle flies on its line meanwhile), each projected along its line to
        a common instant ``DEPART_MARGIN`` after the last, and from those the join-up
        planned as ``fly`` plans it: every agent plans the same. Its duration from now
        (the mission clock starts there: its line, then its path)."""
        from mavlink_bridge.team import PHASE_DEPART
        from mission import joinplan
        from planner import joinup

        team = self.opts.team
        assert team is not None and ground.line_reference is not None
        voter = self.live.voter  # type: ignore[attr-defined]
        speed = self.opts.speedup
        s = bridge.sessions[0]
        sp = ground.line_reference(0, self.clock.now())
        wind = s.wind if s.wind is not None else self.m.wind
        mine = (round(self.clock.unix() * 1e6), sp.x, sp.y, sp.heading, sp.alt, sp.speed,
                float(wind[0]), float(wind[1]))
        voter.announce(PHASE_DEPART, mine, self.clock.now())
        got = self._team_wait(bridge, PHASE_DEPART, "plans its join-up", GATE_WAIT,
                              stream=ground.line_reference)
        at = max(d[0] for d in got.values()) / 1e6 + DEPART_MARGIN / speed
        deps, winds = [], []
        for k in range(len(got)):
            at_k, x, y, course, alt, v, we, wn = got[k]
            ahead = (at - at_k / 1e6) * speed * v
            deps.append(joinplan.Departure(x + ahead * math.cos(course),
                                           y + ahead * math.sin(course), course, alt))
            winds.append((we, wn))
        try:
            join = joinplan.plan(team.mission, deps, winds)
        except joinup.JoinUpError as exc:
            raise BridgeError(f"join-up: {exc}") from None
        ground.fly(join, team.lane, [u.id for u in team.mission.uavs])
        own = deps[team.lane]
        self._line = (own, float(got[team.lane][5]), -join.t)  # its line, to the path
        t = join.t + (at - self.clock.unix()) * speed
        self.say(f"join-up: the team crosses its start gates in {t:.0f} s (planned from "
                 f"every agent's departure)")
        return t

    def _team_late(self) -> float | None:
        """An agent started after its team's first decision: the team's start (Unix s),
        which it rejoins; None for an agent at the start (or not an agent)."""
        team = self.opts.team
        if team is None or callable(team.start_at):
            return None
        from mission.flight.team import deadline

        t = (self.clock.unix() - team.start_at) * self.opts.speedup
        if t < deadline(0, self.m.settings.dt):
            return None
        if team.mission.team.on_agent_lost == "abort":
            raise BridgeError(f"the team started {t:.1f} mission s ago (--start-at "
                              f"{team.start_at:.1f}) and aborts when an agent is lost "
                              '(team.on_agent_lost = "abort"): no agent rejoins it')
        return team.start_at

    def _rejoin(self, bridge: Bridge, start_at: float) -> None:
        """A restarted agent: its clock set to the team's, its planner caught up on the
        levels the team flew (from any agent), then its vehicle (wherever it is: it flew
        on without setpoints) put back in the setpoint mode on its moving reference. Its
        tracking is judged from when it is within the tracking tolerance of it
        (:meth:`_watch_rejoin`)."""
        t = (self.clock.unix() - start_at) * self.opts.speedup
        ground = self.m.launch.start == "ground"  # (its mission t = 0: the gates, agreed)
        bridge.restart_clock(t)
        voter = self.live.voter  # type: ignore[attr-defined]
        voter.rejoin(wait_epoch=ground)
        self.live.held = False  # (the team's go was decided at its start)
        bridge.wait_for(lambda s: s.state is not None, 5.0, "reporting its position")
        self._rejoin_say("rejoin: catching up on the team's levels" + (
            "" if ground else f"; the team has flown for {t:.1f} s"))
        give_fence(bridge, self.m, self.say)
        until = t + REJOIN_WAIT
        answers = 0
        while (span := self.live.span) is None or not span[0] <= self.clock.now() <= span[1]:
            now = self.clock.now()
            if voter.answers > answers and not voter.team_epoch_us and ground:
                if not answers:  # the team answers, but is not yet in its run
                    self._rejoin_say("rejoin: the team is not yet past its gates; its "
                                     "vehicle circles on its own until then")
                answers, until = voter.answers, now + REJOIN_WAIT
            if self.live.stop is not None and self.live.plan is not None \
                    and now > self.live.t_end:
                raise BridgeError("the team's flight was over when this agent caught up")
            if now > until:
                raise BridgeError(f"no agent of the team gave its levels in {REJOIN_WAIT:g} "
                                  "s: is the team still flying, on these team ports?")
            self.live.ahead(now)
            if voter.wait_epoch and voter.team_epoch_us:  # the team's clock, from it
                t = (self.clock.unix() - voter.team_epoch_us / 1e6) * self.opts.speedup
                bridge.restart_clock(t)
                until = t + REJOIN_WAIT
                voter.wait_epoch = False
            self._idle(bridge, 0.02)
        caught = self.clock.now()
        self._rejoin_say(f"rejoin: caught up at t={caught:.1f} s, horizon "
                 f"{self.live.agent.horizon}, {caught - t:.2f} s after its clock was set")  # type: ignore[attr-defined]
        bridge.engage(self.reference)
        bridge.measure_delay()
        self._rejoin_from = self.clock.now()

    def _rejoin_say(self, line: str) -> None:
        self.rejoined.append(line)
        self.say(line)

    def _watch_rejoin(self, t: float) -> None:
        """A rejoined vehicle's tracking counts once it has been within the tracking
        tolerance of its reference for ``REJOIN_SETTLE`` s; not within ``REJOIN_LIMIT`` s
        of its first setpoint, the flight stops."""
        if self.phase != "rejoin" or self.bridge is None:
            return
        s = self.bridge.sessions[0]
        e = self.metrics.tracking_error(s)
        if e is None or e > self.opts.track_tolerance:
            self._rejoin_within = None
        elif self._rejoin_within is None:
            self._rejoin_within = t
        if self._rejoin_within is not None and t - self._rejoin_within >= REJOIN_SETTLE:
            self.phase = "run"
            self.metrics.judged_from(s.index, t)
            self._rejoin_say(
                f"rejoin: {s.id} tracked again from t={t:.1f} s ({e:.1f} m off; within "
                f"{self.opts.track_tolerance:g} m since t={self._rejoin_within:.1f} s, "
                f"{self._rejoin_within - (self._rejoin_from or 0.0):.1f} s after its first "
                "setpoint)")
        elif self._rejoin_from is not None and t - self._rejoin_from > REJOIN_LIMIT:
            raise BridgeError(f"not within the {self.opts.track_tolerance:g} m tracking "
                              f"tolerance of its reference {REJOIN_LIMIT:g} s after its "
                              f"rejoin ({'?' if e is None else f'{e:.0f}'} m off)", s.id)

    def _decided(self, t: float, d: gonogo.Decision) -> None:
        """A decision said and recorded; a go lets the run be planned; a no-go does what
        ``launch.no_go`` says (the graded vote is checked again before it flies)."""
        how = self.m.launch.no_go
        action = "fly" if d.go else (
            "graded" if how == "graded" and d.vote == "binary" else
            "hold" if how == "hold" and self.ground is not None else "abort")
        self.say(d.line)
        self.decisions.append(d.line)
        if self.flight_writer is not None:
            self.flight_writer.go(t, {**d.record(), "action": action})
        if d.go:
            self.go = d
            self.live.held = False
            return
        if action == "graded":
            self.say('no-go: the graded vote, which never stalls, flies instead '
                     '(launch.no_go = "graded"): checked first')
            self.live.planner.set_vote("graded")
            self.check = gonogo.Check(self.live.planner, t, d.estimated, mission=self.m)
            return
        self.no_go = d

    def _no_go_reason(self, d: gonogo.Decision) -> str:
        how = self.m.launch.no_go
        return d.line + (f' (launch.no_go = "{how}")' if how != "graded" or d.joinup
                         else " (the graded vote too)")

    def _hold(self, bridge: Bridge) -> None:
        """A no-go with ``launch.no_go = "hold"``: every vehicle loiters where it is (its
        autopilot's own LOITER), the check runs again every ``HOLD_RECHECK`` s in the wind
        then measured, until a go (the caller joins up again from where the vehicles are)
        or ``launch.hold_timeout`` (raised: recovery, exit 2)."""
        assert self.no_go is not None
        timeout = self.m.launch.hold_timeout
        last = self.no_go
        self.phase = "hold"
        self.say(f"hold: every vehicle loiters where it is; checked again every "
                 f"{HOLD_RECHECK:g} s for up to {timeout:g} s")
        bridge.set_mode("LOITER")
        # the join-up's clock is void: until the next join-up, the clock reads as before
        # the first (t = -1e6 on), so nothing of the hold is dated as the run
        bridge.restart_clock(PRE_JOIN_T)
        self._clock_went_back()
        t0 = self.clock.now()
        next_check = t0 + HOLD_RECHECK
        self.no_go = None

        def on_tick() -> None:
            nonlocal next_check, last
            t = self.clock.now()
            self.wind.tick(t, bridge.sessions)
            if self.check is None and t >= next_check:
                self.check = gonogo.Check(self.live.planner, t, bool(self.wind.estimates),
                                      mission=self.m)
            if self.check is not None and (d := self.check.advance()) is not None:
                self.check = None
                next_check = t + HOLD_RECHECK
                if d.go:
                    self._decided(t, d)
                else:
                    last = d
                    self.say(f"hold: {d.line}")
            assert self.ground is not None and self.ground.on_tick is not None
            self.ground.on_tick()  # the log, the envelope, the status line

        try:
            bridge.wait_for(lambda s: self.go is not None, timeout, "cleared to go",
                            on_tick)
        except BridgeError as exc:
            if self.go is not None or not exc.reason.startswith("not cleared to go"):
                raise
            raise BridgeError(f"{last.line} (held {timeout:g} s: launch.hold_timeout)"
                              ) from None

    def _clock_went_back(self) -> None:
        """What is due by the mission clock is due now (after the clock was set back)."""
        self.wind.reset()
        self._join_next = -math.inf
        self._join_off.clear()
        self.safety.reset_schedule()
        self._settle_next = -math.inf
        self.settle = gonogo.WindSettle()
        self._next_view = 0.0

    def _plan_safety(self) -> None:
        """The envelope over the whole plan, before anything flies: a plan that breaks it
        is refused (as `phantom check` refuses it)."""
        if not self.m.safety.active:
            return
        import planner
        from mission.safety import planned

        safe = planned(self.m, planner.plan(self.live.problem), before=False)
        breach = safe.breach()
        if breach is not None:
            raise BridgeError(f"the plan breaks the safety envelope: {breach}")
        self.planned_safety = safe.lines(note=False)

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
            err = self.metrics.tracking_error(s)
            if err is None and self.phase == "join-up":
                err = self._join_off.get(s.id)  # off its join-up path
            shown = "-" if err is None else f"{err:.1f}m"
            alt = "" if s.rel_alt is None else f" {s.rel_alt:.0f}m agl"
            parts.append(f"{s.id} {s.mode} {'armed' if s.armed else 'disarmed'}{alt} {link} "
                         f"{shown}")
        clock = f" t={t:6.1f}s" if t > -1e5 else ""  # the clock runs from the join-up on
        rate = self._rate_kept(t)
        behind = f" SETPOINT RATE {100 * rate:.0f}%" if rate is not None and rate < 0.95 \
            else ""
        if self.wind.departs(self.bridge.sessions):
            w = self.wind.planned()
            behind += f" WIND EST ({w[0]:.0f},{w[1]:.0f})"
        view = self.metrics.latest_view
        if view is not None and self.phase == "run":
            behind += f" echoes {view['spread']:.0f}m"
        behind += self.safety.status()
        line = f"{self.phase}{clock}{behind}  " + " | ".join(parts)
        width = shutil.get_terminal_size((100, 24)).columns if self._tty else 200
        if len(line) >= width:  # a large team: the summary of it, worst first
            errs = {s.id: e for s in self.bridge.sessions
                    if (e := self.metrics.tracking_error(s)) is not None}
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
        starts = gates(self.m)
        for s in bridge.sessions:
            st = s.state
            assert st is not None
            g = starts[s.index]
            off = math.hypot(st.x - g.x, st.y - g.y)
            if off > max(200.0, START_TOLERANCE_S * g.speed):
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
        out = self.safety.out_of_fence  # left to its autopilot's own fence action
        skip = frozenset({out} if out is not None else ())
        missing = bridge.release(mode, skip)
        live = [s.id for s in bridge.sessions if not s.lost and s.id not in skip]
        done = [vid for vid in live if vid not in missing]
        if done:
            self.say(f"recovery: {listed(done)} in {mode}")
        for vid in missing:
            self.say(f"recovery: {vid} did not confirm {mode}")
        if out is not None:
            self._fence_action(bridge, out)

    def _fence_action(self, bridge: Bridge, vid: str) -> None:
        """The vehicle out of the fence: its autopilot's own fence action (RTL) is waited
        for, ``FENCE_ACTION_WAIT`` mission s; without it, RTL is asked. Never raises."""
        s = next(x for x in bridge.sessions if x.id == vid)
        if s.lost:
            return
        rtl = bridge.mode_numbers("RTL")[2]
        with contextlib.suppress(BridgeError):
            bridge.wait_for(lambda x: x is not s or x.custom_mode == rtl, FENCE_ACTION_WAIT,
                            "in its fence action")
        if s.custom_mode == rtl:
            self.say(f"recovery: {vid} in RTL, its autopilot's own fence action")
            return
        missing = bridge.release("RTL", frozenset(x.id for x in bridge.sessions if x is not s))
        self.say(f"recovery: {vid} " + ("did not confirm RTL" if missing else
                                        "in RTL (its autopilot took no fence action)"))

    def _sessions(self) -> list[VehicleSession]:
        key = signing_key(self.opts.signing) if self.opts.signing else None
        unknown = set(self.opts.urls) - {u.id for u in self.m.uavs}
        if unknown:
            raise BridgeError(f"--connect names no UAV of the mission: {sorted(unknown)[0]}")
        sessions = []
        try:
            team = self.opts.team
            for i, u in enumerate(self.m.uavs):
                j = i if team is None else team.lane  # its port and id: the team's
                url = self.opts.urls.get(u.id, vehicle_url(j, self.opts.base_port))
                ch = Channel(open_transport(url), self.m.link.gcs_sysid, GCS_COMPID, key,
                             tap=self.feed.raw_tap(u.id), peer_sysid=sysid(j))
                session = VehicleSession(u.id, i, ch, sysid(j), self.geo,
                                         Encoder(self.opts.profile, self.geo, sysid(j)),
                                         self._event)
                if self.flight_writer is not None:
                    session.on_message = self.feed.on_message
                    session.stream_taps = self.feed.decode_streams
                    session.on_link = self.feed.on_link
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
        self._plan_safety()
        # the run is planned once the go/no-go has passed, in the wind then measured; its
        # first horizon, in the mission's wind, is tried now
        probe = copy.deepcopy(self.live.planner)
        if not probe.step().times.size:
            stop = probe.stop
            raise BridgeError("the planner produced no trajectory: " + (
                stop.message if stop else "no horizon"))
        self.live.held = True
        self.bridge = bridge = Bridge(self._sessions(), self.clock, self.opts.rate_hz,
                                      self.opts.profile, stall=self.opts.heartbeat_timeout)
        bridge.on_setpoint = self.feed.setpoint
        if self.team_link is not None:  # ballots taken as they come
            bridge.watch(self.team_link.fileno(), lambda: self.live.ahead(self.clock.now()))
        # the log's link traffic in the loop's free time too, not only a tick's budget
        bridge.on_slack = self.feed.drain
        reason = ""
        gate_errors = []
        started = False  # whether any vehicle may be flying: then it is sent to recover

        def tick(t: float) -> None:
            self._check_log()
            self.wind.tick(t, bridge.sessions)
            self._go_tick(t)
            self.live.ahead(t if self.opts.team is not None else max(t, 0.0))
            for line in getattr(self.live, "news", ()):  # an agent's: its team's changes
                self.say(line)
            self._measure(t)
            self._watch(t)
            self._watch_modes(t)
            self._watch_join(t)
            self._watch_rejoin(t)
            self._status(t)
            self.feed.scene(t, self.m, self.live, bridge.sessions)
            self._view(t)
            self.feed.drain(DRAIN_BUDGET_S)
            self.feed.flush()

        def pre_tick(budget: float = DRAIN_BUDGET_S, max_age: float = TRAFFIC_MAX_AGE
                     ) -> None:
            self._check_log()
            if self.team_link is not None:  # an agent's word to its team, every 0.1 s
                self.live.ahead(self.clock.now())
            if self.phase in ("launch", "join-up", "hold"):  # airborne, or getting there
                self._watch(self.clock.now())
                if self.safety.breach is not None:
                    raise BridgeError(f"safety: {self.safety.breach}")
            self._status(self.clock.now())
            self.feed.drain(budget, max_age)
            self.feed.flush()

        # between the handshake's and the commands' messages nothing is due: the log may
        # take half of the wall time (an autopilot's unasked streams come first)
        bridge.on_idle = lambda: pre_tick(IDLE_DRAIN_S, IDLE_MAX_AGE)
        g = self.m.link.guidance
        for s, u in zip(bridge.sessions, self.m.uavs, strict=True):
            # the ardupilot profile's outer loop: the mission's gains, within the UAV's
            # limits
            s.guidance = dataclasses.replace(s.guidance, gains=g.gains, limits=u.limits,
                                             bank_max=math.radians(g.bank_max))
        try:
            self.clock.start(PRE_JOIN_T)  # before the join-up it only paces the handshake
            bridge.wait_heartbeats(self.opts.heartbeat_timeout)
            if (team_start := self._team_late()) is not None:
                bridge.request_telemetry()
                self._rejoin(bridge, team_start)
                started = True
            elif self.m.launch.start == "ground":
                self.ground = ground = GroundStart(self.m, bridge, self.say, pre_tick)
                if self.opts.team is not None:  # the team starts together
                    from mavlink_bridge.team import PHASE_HERE

                    self._team_told(bridge)
                    self.live.voter.announce(PHASE_HERE, 1, self.clock.now())  # type: ignore[attr-defined]
                self.phase = "preflight"
                ground.preflight()
                self.phase = "launch"
                started = True
                ground.launch()
                if self.opts.team is not None:
                    from mavlink_bridge.team import PHASE_UP

                    self.live.voter.announce(PHASE_UP, 1, self.clock.now())  # type: ignore[attr-defined]
                    self.say("launch: up; waiting for the team")
                    self._team_wait(bridge, PHASE_UP, "takes off",
                                    self.m.launch.ready_timeout + UP_WAIT)
                self.phase = "join-up"
                while True:
                    self.phase = "join-up"
                    ground.engage()
                    t_join = ground.join_up() if self.opts.team is None else \
                        self._team_join(bridge, ground)
                    if ground.planned is not None and self.safety.active:
                        self.planned_safety.append(ground.planned)
                        self.say(f"join-up: {ground.planned}")
                    self.feed.drain()
                    bridge.restart_clock(-t_join)
                    bridge.stream(self.reference, lambda t: t >= 0.0 or any(
                        s.lost or s.fault is not None for s in bridge.sessions)
                        or self.safety.breach is not None or self.no_go is not None, tick)
                    if self.no_go is None:
                        break
                    if self.m.launch.no_go != "hold" or self._join_missed > 1:
                        raise BridgeError(self._no_go_reason(self.no_go))
                    self._hold(bridge)  # then joined up again, from where they are
                if self.safety.breach is not None:
                    raise BridgeError(f"safety: {self.safety.breach}")
                faulty = next((s for s in bridge.sessions if s.fault is not None), None)
                if faulty is not None:
                    raise BridgeError(f"{faulty.fault} during the join-up", faulty.id,
                                      faulty.url)
                if any(s.lost for s in bridge.sessions):
                    lost = next(s for s in bridge.sessions if s.lost)
                    raise BridgeError("lost during the join-up", lost.id, lost.url)
                gate_errors = ground.gate_errors(0.0)
                for ge in gate_errors:
                    self.say(ge.line())
            else:
                bridge.request_telemetry()
                self._check_start_states(bridge)
                give_fence(bridge, self.m, self.say)
                self._air_go(bridge)
                bridge.engage(self.reference)
                bridge.measure_delay()
                started = True
                self.feed.drain()  # the handshake's traffic, before the clock starts
                # the vehicles wait at their start states for their first setpoint: start
                # the clock a link delay and a margin for its jitter early, so that it is
                # there before t = 0 (the references before 0 are the start states, back;
                # a setpoint's position lets the simulator's gate place the vehicle on it).
                # ArduPlane's course commands carry no position: one delay early only.
                lead = -max(s.one_way for s in bridge.sessions) - bridge.profile.start_lead
                if self.opts.team is None:
                    bridge.restart_clock(lead)
                else:
                    self._team_start(bridge, lead)
            self.phase = "run" if self._rejoin_from is None else "rejoin"
            self.bridge_streaming = True
            # the unix time of mission t = 0 (an air start's clock starts a little before)
            epoch = self.clock.unix() - self.clock.now() / self.opts.speedup
            if self.team_link is not None:  # the team's epoch, for a rejoining agent
                self.live.voter.epoch_us = round(epoch * 1e6)  # type: ignore[attr-defined]
            self._run_start = (max(self.clock.now(), 0.0), bridge.stream_stats.sent)
            if self.flight_writer is not None:
                self.flight_writer.start(epoch, self.opts.speedup, self.opts.profile,
                                         self.opts.track_tolerance, self.opts.lockstep)

            scan_wall = -math.inf
            scan_every = max(SCAN_EVERY, len(bridge.sessions) / SCAN_TEAM_RATE)

            def done(t: float) -> bool:
                nonlocal reason, scan_wall
                wall = self.clock.wall()
                if wall >= scan_wall:  # the team's faults and losses: every SCAN_EVERY
                    scan_wall = wall + scan_every  # (a loss is itself judged every 50 ms)
                    faulty = [s for s in bridge.sessions if s.fault is not None]
                    if faulty:
                        reason = f"vehicle fault: {faulty[0].id} {faulty[0].fault}"
                        return True
                    if any(s.lost for s in bridge.sessions):
                        lost = [s.id for s in bridge.sessions if s.lost]
                        reason = "vehicle lost: " + listed(lost)
                        return True
                if self.safety.breach is not None:
                    reason = f"safety: {self.safety.breach}"
                    return True
                abort = getattr(self.live, "abort", None)  # an agent's team
                if abort is not None:
                    reason = abort
                    return True
                if t >= self.live.t_end and (self.live.stop is not None):
                    reason = self.live.stop.message
                    return True
                return False

            bridge.stream(self.reference, done, tick, references=self.references)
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
            self.feed.drain()
            if self.plan_writer is not None:
                self.plan_writer.finish(self.live.stop)
            if self.viewer is not None:
                self.viewer.close()
            bridge.close()
            if self.team_link is not None:
                self.team_link.close()
        self.metrics.settle()
        if self.bridge_streaming:
            self.metrics.finish(bridge.sessions, self.live.t_end)
        for sess in bridge.sessions:
            self.metrics.reports[sess.id].fault = sess.fault
        stop = self.live.stop
        completed = stop is not None and stop.kind == "reached" and not reason.startswith(
            ("vehicle lost", "vehicle fault", "interrupted", "log write failed", "safety:",
             "team:"))
        stats = [s.stats for s in bridge.sessions]
        counters = [s.ch.counters for s in bridge.sessions]
        report = FlightReport(
            completed=completed, track_tolerance=self.opts.track_tolerance, reason=reason,
            t_end=self.clock.now(), vehicles=self.metrics.reports,
            max_coherence_spread=self.metrics.max_spread,
            setpoints_sent=sum(x.setpoints_sent for x in stats),
            commands_sent=sum(x.commands_sent for x in stats),
            commands_acked=sum(x.commands_acked for x in stats),
            malformed=sum(c.malformed for c in counters),
            bad_signature=sum(c.bad_signature for c in counters),
            unknown=sum(c.unknown for c in counters),
            unknown_ids=tuple(sorted({i for c in counters for i in c.unknown_ids})),
            gates=gate_errors,
            refusals=[f"{s.id}: {r}" for s in bridge.sessions for r in s.refusal_summary()],
            impostors=[f"{s.id}: {r}" for s in bridge.sessions
                       for r in s.impostor_summary()],
            rate_kept=self._rate_kept(self.clock.now()), rate_hz=bridge.rate_hz,
            log_dropped=self.feed.dropped,
            max_gap=max(MAX_UNMEASURED, MIN_UNMEASURED_WALL * self.opts.speedup),
            wind=self.wind.line(bridge.sessions), radar_view=self.metrics.radar_view,
            safety=self.safety.lines(self.planned_safety) if self.safety.active else [],
            decisions=self.decisions)
        if self.flight_writer is not None:
            for line in report.lines():
                self.flight_writer.log(report.t_end, "info" if report.ok else "error",
                                       "flight", line.strip())
        return report
