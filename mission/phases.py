"""The phases of a flight from the ground, before and after the run: preflight, launch,
join-up, and recovery.

Each phase drives the bridge until every vehicle is through it and says so in events (the
status line and the flight log); a vehicle that cannot get through fails the flight with
its own reason. The run itself is :class:`mission.flight.Flight`'s.

ArduPlane (and the generic profile) takes off in TAKEOFF mode and is steered in GUIDED;
PX4 is armed, takes off on MAV_CMD_NAV_TAKEOFF (AUTO.TAKEOFF, then AUTO.LOITER) and is
steered in OFFBOARD. The built-in simulator flies both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from mavlink_bridge.bridge import Bridge
from mavlink_bridge.errors import BridgeError
from mavlink_bridge.session import VehicleState
from mavlink_bridge.setpoints import Setpoint
from mission import joinplan
from mission.model import Mission
from mission.safety import give_fence
from mission.vehicles import Gate, gates
from planner import joinup

ROLL_OUT = joinplan.ROLL_OUT  # s straight on before the join-up is planned, at least ...
ROLL_OUT_MAX = 3 * ROLL_OUT  # ... and until no vehicle turns, at most this long
STRAIGHT_RATE = 0.03  # rad/s: a vehicle turning slower than this flies straight


@dataclass(frozen=True)
class GateError:
    """How far UAV ``vid`` was from its start state when the mission clock started:
    position (m), heading (rad), speed (m/s), timing (s, positive when late)."""

    vid: str
    position: float
    heading: float
    speed: float
    timing: float

    def line(self) -> str:
        return (f"gate: {self.vid} off by {self.position:.1f} m, heading "
                f"{math.degrees(self.heading):+.1f} deg, speed {self.speed:+.1f} m/s, "
                f"timing {self.timing:+.2f} s")


Say = Callable[[str], None]


class GroundStart:
    """Preflight, take-off and join-up of every vehicle of ``m`` on ``bridge``."""

    def __init__(self, m: Mission, bridge: Bridge, say: Say,
                 on_tick: Callable[[], None] | None = None) -> None:
        self.m, self.bridge, self.say, self.on_tick = m, bridge, say, on_tick
        self.gates = gates(m)
        self.join: joinplan.JoinUp | None = None  # planned from where the vehicles are
        self.planned: str | None = None  # the join-up's least separation, in words
        # the roll-out line, once engaged: (i, t) -> Setpoint
        self.line_reference: Callable[[int, float], Setpoint] | None = None

    def preflight(self) -> None:
        """Telemetry, then every vehicle ready to arm (its own pre-arm checks), then the
        parameters the bridge flies by."""
        b, launch = self.bridge, self.m.launch
        b.request_telemetry()
        self.say("preflight: waiting for every vehicle's pre-arm checks")
        b.wait_for(lambda s: s.prearm_ok is not False, launch.ready_timeout,
                   "ready to arm (pre-arm checks)", self.on_tick)
        if b.profile.takeoff_param is not None:  # (PX4's take-off command carries it)
            b.set_param(b.profile.takeoff_param, launch.takeoff_alt)
        if b.profile.heading_gain_param is not None:  # for the outer loop (GUIDED_P)
            b.request_param(b.profile.heading_gain_param)
        give_fence(b, self.m, self.say)  # before arming: the autopilots' own fences

    def launch(self) -> None:
        """TAKEOFF mode and arm (ArduPlane), or arm and NAV_TAKEOFF (PX4); the arm is
        retried while the autopilot refuses; then the climb to take-off altitude."""
        b, launch = self.bridge, self.m.launch
        if not b.profile.takeoff_command:
            b.set_mode("TAKEOFF")
        self.say("launch: arming")
        b.arm(launch.ready_timeout)
        if b.profile.takeoff_command:
            b.takeoff(launch.takeoff_alt)  # straight after arming: PX4 disarms if idle
        self.say(f"launch: taking off to {launch.takeoff_alt:g} m")
        climb = launch.takeoff_alt / 1.0 + 120.0  # mission seconds: a slow climb and more
        b.wait_for(lambda s: (s.rel_alt or 0.0) >= 0.9 * launch.takeoff_alt, climb,
                   f"at take-off altitude ({launch.takeoff_alt:g} m)", self.on_tick)

    def join_up(self) -> float:
        """Each UAV's path to its gate, from where it is, layered apart where two would
        come closer than ``separation_min`` (:func:`mission.joinplan.plan`); a join-up a
        layer cannot part is refused in one line (the caller's recovery follows).
        Returns ``T``, the join-up's duration (the caller starts the mission clock at
        ``-T``, calls :meth:`engage` and streams :meth:`reference`)."""
        b, launch = self.bridge, self.m.launch
        deps, winds = [], []
        for s in b.sessions:
            st = s.state
            if st is None:
                raise BridgeError("no position for the join-up", s.id, s.url)
            course = math.atan2(st.vy, st.vx) if st.speed > 3.0 else st.heading
            deps.append(joinplan.Departure(st.x, st.y, course, st.alt))
            winds.append(s.wind if s.wind is not None else self.m.wind)  # its estimate
        try:
            self.join = joinplan.plan(self.m, deps, winds)
        except joinup.JoinUpError as exc:
            raise BridgeError(f"join-up: {exc}") from None
        self._checked()
        t = self.join.t
        for s, p in zip(b.sessions, self.paths, strict=True):
            self.say(_path_line(s.id, p, launch.run_in))
        self.say(f"join-up: the team crosses its start gates in {t:.0f} s")
        return t

    def fly(self, join: joinplan.JoinUp, lane: int, ids: list[str]) -> None:
        """A distributed team's join-up (every agent plans the same, from every
        vehicle's departure): lane ``lane``'s path is this one vehicle's; the team's
        separation (UAVs ``ids``) said, or its breach raised."""
        self.planned = join.line(ids)
        breach = join.breach(ids)
        if breach is not None:
            raise BridgeError(breach)
        self.join = joinplan.JoinUp(self.m, join.t, (join.paths[lane],),
                                    (join.layers[lane],), join.closest)
        up = join.layers[lane]
        self.say(_path_line(ids[lane], join.paths[lane], self.m.launch.run_in)
                 + (f", {up:.0f} m above its gate's altitude (separation)" if up else ""))

    @property
    def paths(self) -> tuple[joinup.JoinPath, ...]:
        return self.join.paths if self.join is not None else ()

    @property
    def layers(self) -> tuple[float, ...]:
        return self.join.layers if self.join is not None else ()

    def altitude(self, i: int, t: float) -> float:
        """UAV ``i``'s join-up reference altitude at mission time ``t`` (< 0)
        (:meth:`mission.joinplan.JoinUp.altitude`)."""
        if self.join is None:
            return self.m.start_alt(i)
        return self.join.altitude(i, t)

    def _checked(self) -> None:
        """The planned join-up's separation kept for the summary (``planned``), its
        layers said, or its breach raised."""
        ids = [s.id for s in self.bridge.sessions]
        assert self.join is not None
        self.planned = self.join.line(ids)
        breach = self.join.breach(ids)
        if breach is not None:
            raise BridgeError(breach)
        for vid, up in zip(ids, self.layers, strict=True):
            if up > 0.0:
                self.say(f"join-up: {vid} transits {up:.0f} m above its gate's altitude "
                         "(separation)")

    def engage(self) -> None:
        """The setpoint mode, then ``ROLL_OUT`` seconds straight on at the gate speed,
        before the join-up is planned from where each vehicle then is: out of the
        take-off's orbit, on a course, not turning (so that the join-up's first turn can
        go either way) and at the speed of its gate (the take-off's climb ends fast, and
        a vehicle ahead of its join-up cannot lose much time). GUIDED, or OFFBOARD (PX4),
        entered on the stream of that straight line."""
        b = self.bridge

        def state(i: int) -> VehicleState:
            st = b.sessions[i].state
            if st is None:
                raise BridgeError("no position for the join-up", b.sessions[i].id,
                                  b.sessions[i].url)
            return st

        def on_course(i: int, t: float, line: VehicleState) -> Setpoint:
            """On ``line`` (through a state, on its course) at the gate speed, abreast of
            the vehicle's latest position: cross-track and speed are
            corrected, the along-track position is the vehicle's own."""
            st, v = state(i), self.gates[i].speed
            course = math.atan2(line.vy, line.vx)
            ux, uy = math.cos(course), math.sin(course)
            along = (st.x - line.x) * ux + (st.y - line.y) * uy + (t - st.t) * v
            return Setpoint(t, line.x + along * ux, line.y + along * uy, line.alt, v * ux,
                            v * uy, course, 0.0)
        # entering the mode: on each vehicle's latest course; then straight on along the
        # course it had when the mode was in
        b.enter_setpoint_mode(lambda i, t: on_course(i, t, state(i)))
        lines = [state(i) for i in range(len(b.sessions))]
        t_engage = b.clock.now()
        self.line_reference = lambda i, t: on_course(i, t, lines[i])  # (a team's wait)

        def straight() -> bool:
            """Every vehicle on its line and no longer turning: a join-up planned from a
            vehicle still in a turn would open with a reversal it cannot fly (its torque
            limit takes seconds to turn a bank the other way)."""
            return all(s.yaw_rate is None or abs(s.yaw_rate) <= STRAIGHT_RATE
                       for s in b.sessions)

        b.stream(lambda i, t: on_course(i, t, lines[i]),
                 lambda t: (t >= t_engage + ROLL_OUT and straight())
                 or t >= t_engage + ROLL_OUT_MAX or any(s.lost for s in b.sessions),
                 lambda t: self.on_tick() if self.on_tick else None)
        lost = next((s for s in b.sessions if s.lost), None)
        if lost is not None:
            raise BridgeError("lost while rolling out of the take-off orbit", lost.id,
                              lost.url)

    def reference(self, i: int, t: float) -> tuple[float, float, float, float, float]:
        """UAV ``i``'s join-up reference at mission time ``t`` (< 0)."""
        return self.paths[i].at(t)

    def gate_errors(self, t: float) -> list[GateError]:
        """Every vehicle's error against its gate, its latest state dead-reckoned to
        ``t``: the mission clock's start."""
        out = []
        for s, g in zip(self.bridge.sessions, self.gates, strict=True):
            st = s.state
            if st is None:
                continue
            out.append(gate_error(s.id, st, g, t))
        return out


def _path_line(vid: str, p: joinup.JoinPath, run_in: float) -> str:
    """A join-up path, said: its length, speed, holding orbits and run-in."""
    orbit = f", {p.orbits} holding orbit{'s' if p.orbits > 1 else ''}" if p.orbits else ""
    return (f"join-up: {vid} {joinup.path_length(p.segments):.0f} m at {p.speed:.1f} m/s"
            f"{orbit}, then {run_in:g} s run-in")


def gate_error(vid: str, st, g: Gate, t: float) -> GateError:
    dt = t - st.t
    x, y = st.x + st.vx * dt, st.y + st.vy * dt
    ux, uy = math.cos(g.heading), math.sin(g.heading)
    along = (x - g.x) * ux + (y - g.y) * uy  # positive: ahead of the gate, early
    course = math.atan2(st.vy, st.vx)
    return GateError(vid, math.hypot(x - g.x, y - g.y),
                     math.atan2(math.sin(course - g.heading), math.cos(course - g.heading)),
                     st.speed - g.speed, -along / max(g.speed, 1.0))
