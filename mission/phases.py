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

import numpy as np

from mavlink_bridge.bridge import Bridge
from mavlink_bridge.errors import BridgeError
from mavlink_bridge.session import VehicleState
from mavlink_bridge.setpoints import Setpoint
from mission.model import Mission
from mission.safety import give_fence
from mission.vehicles import Gate, gates
from planner import joinup
from planner.safety import closest_pair

TURN_MARGIN = 1.3  # join-up turns at this multiple of the UAV's minimum turn radius
CLIMB_RATE = 3.0  # m/s assumed for the climb from take-off altitude to mission altitude
SPEED_BAND = 0.1  # the transit flies within this fraction of the gate speed ...
ALONG_ROOM = 0.1  # ... and this fraction below the top of the UAV's band: room to catch up
ROLL_OUT = 8.0  # s straight on before the join-up is planned
JOIN_CHECK_EVERY = 0.5  # s between two samples of the join-up's separation check
LAYER = 1.5  # a join-up's separation layer, in separation_min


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
        self.paths: list[joinup.JoinPath] = []
        self.planned: str | None = None  # the join-up's least separation, in words
        self.layers: list[float] = []  # m above its gate each UAV transits (separation)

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
        """Each UAV's path to its gate; returns ``T``, the join-up's duration (the caller
        starts the mission clock at ``-T``, calls :meth:`engage` and streams
        :meth:`reference`)."""
        b, launch = self.bridge, self.m.launch
        vehicles = []
        climb = 0.0
        for s, u, g in zip(b.sessions, self.m.uavs, self.gates, strict=True):
            st = s.state
            if st is None:
                raise BridgeError("no position for the join-up", s.id, s.url)
            course = math.atan2(st.vy, st.vx) if st.speed > 3.0 else st.heading
            lim = u.limits
            radius = TURN_MARGIN * g.speed / float(lim.turn_bound(g.speed))
            lo = max(lim.speed_min, (1 - SPEED_BAND) * g.speed)
            hi = max(g.speed, min((1 - ALONG_ROOM) * lim.speed_max,
                                  (1 + SPEED_BAND) * g.speed))
            vehicles.append(joinup.Vehicle(joinup.Pose(st.x, st.y, course),
                                           joinup.Pose(g.x, g.y, g.heading), radius,
                                           lo, hi, g.speed, g.speed))
            climb = max(climb, abs(g.alt - st.alt) / CLIMB_RATE)
        t, self.paths = joinup.schedule(vehicles, launch.run_in, t_min=climb + launch.run_in)
        self._check_separation(t)
        for s, p in zip(b.sessions, self.paths, strict=True):
            orbit = f", {p.orbits} holding orbit{'s' if p.orbits > 1 else ''}" \
                if p.orbits else ""
            self.say(f"join-up: {s.id} {joinup.path_length(p.segments):.0f} m at "
                     f"{p.speed:.1f} m/s{orbit}, then {launch.run_in:g} s run-in")
        self.say(f"join-up: the team crosses its start gates in {t:.0f} s")
        return t

    def altitude(self, i: int, t: float) -> float:
        """UAV ``i``'s join-up reference altitude at mission time ``t`` (< 0): its gate's,
        or, when the separation needs it, a layer ``layers[i]`` m above it over the
        transit, down to the gate's at ``CLIMB_RATE`` before the run-in."""
        gate = self.m.start_alt(i)
        up = self.layers[i] if self.layers else 0.0
        if up <= 0.0:
            return gate
        end = -self.m.launch.run_in  # at the gate's altitude from the run-in on
        down = end - up / CLIMB_RATE
        if t <= down:
            return gate + up
        return gate + up * max(0.0, (end - t) / (end - down))

    def _closest(self, ts: np.ndarray):
        pos = np.array([[(*p.at(float(tk))[:2], self.altitude(i, float(tk)))
                         for i, p in enumerate(self.paths)] for tk in ts])
        return closest_pair(ts, pos)

    def _check_separation(self, t_join: float) -> None:
        """The join-up's paths against ``safety.separation_min`` before they are flown: the
        least 3-D distance between two references, every 0.5 s over ``[-t_join, 0]``. Too
        close: the later UAV of the pair transits a layer higher (``LAYER`` times
        ``separation_min``, within ``alt_max``), and again, once per UAV at most; still too
        close: refused in one line (the caller's recovery follows). The figure is kept
        for the summary (``planned``)."""
        env = self.m.safety
        n = len(self.paths)
        self.layers = [0.0] * n
        ts = np.arange(-t_join, 0.0 + 1e-9, JOIN_CHECK_EVERY)
        closest = self._closest(ts)
        if closest is None:
            return
        for _ in range(n):
            if closest.distance >= env.separation_min:
                break
            b = closest.pair[1]
            up = self.layers[b] + LAYER * env.separation_min
            if env.alt_max is not None and self.m.start_alt(b) + up > env.alt_max:
                break  # no room above: refused below
            self.layers[b] = up
            closest = self._closest(ts)
            assert closest is not None
        ids = [s.id for s in self.bridge.sessions]
        a, b = ids[closest.pair[0]], ids[closest.pair[1]]
        self.planned = (f"separation: least {closest.distance:.1f} m, {a} and {b} at "
                        f"t={closest.t:.1f} s (join-up)")
        if closest.distance < env.separation_min:
            raise BridgeError(f"safety: {a} and {b} {closest.distance:.1f} m apart "
                              f"(separation_min {env.separation_min:g} m) at "
                              f"t={closest.t:.1f} s (join-up)")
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
        b.stream(lambda i, t: on_course(i, t, lines[i]), lambda t: t >= t_engage + ROLL_OUT
                 or any(s.lost for s in b.sessions),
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


def gate_error(vid: str, st, g: Gate, t: float) -> GateError:
    dt = t - st.t
    x, y = st.x + st.vx * dt, st.y + st.vy * dt
    ux, uy = math.cos(g.heading), math.sin(g.heading)
    along = (x - g.x) * ux + (y - g.y) * uy  # positive: ahead of the gate, early
    course = math.atan2(st.vy, st.vx)
    return GateError(vid, math.hypot(x - g.x, y - g.y),
                     math.atan2(math.sin(course - g.heading), math.cos(course - g.heading)),
                     st.speed - g.speed, -along / max(g.speed, 1.0))
