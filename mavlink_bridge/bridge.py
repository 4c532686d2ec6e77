"""The bridge: vehicle sessions on one selector loop, setpoint streaming on a schedule.

Every vehicle gets setpoints at ``rate_hz`` (mission time), phase-staggered across the
period so that a large team does not burst; the ground-station heartbeat goes out at 1 Hz;
incoming telemetry updates each session; a vehicle is lost after 3 s without heartbeat.
Every wait is on the clock's ``wall()``: the machine's, or in lockstep the simulator's steps
(:mod:`mavlink_bridge.lockstep`), so a lockstepped flight times nothing by the machine.
"""

from __future__ import annotations

import heapq
import selectors
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import lockstep, profiles, steering
from mavlink_bridge.acknowledged import MIN_LOST_WALL, AcknowledgedCommands
from mavlink_bridge.channel import Message
from mavlink_bridge.clock import Clock, SteppedClock
from mavlink_bridge.errors import BridgeError, NoHeartbeat
from mavlink_bridge.profiles import Profile
from mavlink_bridge.session import LANE, VehicleSession
from mavlink_bridge.setpoints import Setpoint
from mavlink_bridge.wire import Frame

GCS_SYSID, GCS_COMPID = 255, 190
LOST_AFTER = 3.0  # mission seconds without heartbeat (never under MIN_LOST_WALL wall s)
MIN_RATE_HZ = 2.0
SYNC_EVERY = 0.1  # wall s between TIMESYNC requests to each vehicle (MAVROS: 10 Hz) at
# the most, and ...
SYNC_MISSION_EVERY = 0.5  # ... mission s at the least: 2 Hz at 1x (a 256-vehicle team's 10 Hz
# was 2,560 requests a second each way), 10 Hz from 5x up. The least uplink delay is taken
# over as many samples as the vehicle's least over setpoints
MEASURE_TEAM_RATE = 2048.0  # TIMESYNC requests a wall second to the team while the link
# delays are measured before the flight, at the most (up to 51 vehicles: 40 Hz each)
SYNC_TEAM_RATE = 256.0  # requests a wall second to the whole team, at the most: past 128
# vehicles each is asked less often (1,024 vehicles: every 4 s), not the link ever more
SLICE = 8  # vehicles a heartbeat or TIMESYNC round reaches per loop pass while streaming
CHECK_EVERY = 0.05  # wall s between two looks for lost links while streaming
DUE_EPS = 1e-6  # mission s: what is due this close to now is due now (lockstep's clock
# is in whole milliseconds; a schedule's sums of periods miss it by rounding)
FIRST_COPIES = 3  # the stream's first setpoint to each vehicle, sent this many times
TELEMETRY_HZ = {  # requested from every vehicle (mission time)
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 2.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
}
TELEMETRY_TEAM_RATE = 5120.0  # messages of one stream a mission second from the whole
# team, at the most: up to 512 vehicles each streams as TELEMETRY_HZ says, 1,024 at 5 Hz
# (a vehicle's position is what the flight reads and logs most: at 10 Hz a 1,024-vehicle
# team's was half of what both the bridge and the simulator did)

STREAM_SLOTS = 16  # phases a period's setpoints are spread over, at most, ...
SLOT_VEHICLES = 8  # ... each of at least this many vehicles (a team of up to 15: one
# phase, with the tick: four vehicles in four phases woke the loop 60 times a second)
READ_AT_LEAST = 32  # links a poll reads before it stops for a setpoint due (1 ms of reading)
UNREAD_MAX = 0.25  # wall s a link is left unread at most: then every waiting one is read
IDLE_EVERY = 0.1  # wall s between two idle callbacks (the log's drain) outside streaming
SLACK_MARGIN = 0.001  # wall s kept free before a wake when the slack is given away,
SLACK_MIN = 0.0005  # the least worth giving, and the most at once (while streaming:
SLACK_MAX = 0.005  # on_slack; telemetry that comes meanwhile waits that long at most)
FOLLOW_EVERY = 1.0  # wall s between two corrections of the clock to the vehicles' rate
FOLLOW_GAIN = 0.3  # the share of the rate difference corrected each time
FOLLOW_BAND = (0.8, 1.2)  # the most the rate is moved off the asked speed-up

Reference = Callable[[int, float], Setpoint]
References = Callable[[list[int], list[float]], list[Setpoint]]


@dataclass
class StreamStats:
    """Send-time lateness against the ideal schedule (wall seconds) and counts."""

    lateness: list[float]
    sent: int = 0


def silence_hint(s: VehicleSession) -> str:
    """What the link did hear, as a hint for a vehicle that sent no heartbeat."""
    c = s.ch.counters
    if c.bad_signature:
        return (f"{c.bad_signature} unsigned or wrongly signed messages arrived (is the "
                "vehicle signing with the same key, or signing at all?)")
    if c.foreign:
        return (f"{c.foreign} messages from another system id than {s.target} arrived "
                "(is it the vehicle for this UAV? see sysid / SYSID_THISMAV)")
    if c.malformed:
        return f"{c.malformed} datagrams arrived but none was valid MAVLink 2"
    return ("nothing arrived; is a vehicle sending to it? (phantom sim MISSION "
            "--port-base P, phantom sitl MISSION, or SITL with --out to this port)")


def telemetry_hz(vehicles: int) -> dict[int, float]:
    """The rate (Hz, mission time) each vehicle of a team of ``vehicles`` is asked for
    each stream: ``TELEMETRY_HZ``, capped at ``TELEMETRY_TEAM_RATE`` for the team."""
    cap = TELEMETRY_TEAM_RATE / max(vehicles, 1)
    return {m: min(hz, cap) for m, hz in TELEMETRY_HZ.items()}


class Bridge(AcknowledgedCommands):
    """The vehicles' sessions on one selector loop (commands: :mod:`.acknowledged`)."""

    def __init__(self, sessions: list[VehicleSession], clock: Clock, rate_hz: float = 10.0,
                 profile: str | Profile = "generic", stall: float = 10.0) -> None:
        """``clock`` a :class:`SteppedClock` flies in lockstep, and a simulator silent for
        ``stall`` wall seconds then ends the flight. For a profile of autopilots that keep
        their own clock (SITL), the mission clock follows theirs: a SITL that cannot keep
        its speed-up under load runs slower, and the flight with it
        (:meth:`follow_vehicles`)."""
        if rate_hz < MIN_RATE_HZ:
            raise BridgeError(f"setpoint rate {rate_hz:g} Hz is below {MIN_RATE_HZ:g} Hz")
        self.sessions, self.clock, self.rate_hz = sessions, clock, rate_hz
        self.profile = profiles.get(profile)
        self.sel = selectors.DefaultSelector()
        for s in sessions:
            self.sel.register(s.ch.transport.fileno(), selectors.EVENT_READ, s)
            s.ch.lane = LANE  # the high-rate streams unpacked, not made objects
            s.clock.speedup = clock.speedup
            s.clock.wall = clock.wall
        self.lockstep = lockstep.GroundLockstep(sessions, clock, self.sel, stall,
                                                silence_hint) \
            if isinstance(clock, SteppedClock) else None
        self._watched = False  # another reader than the vehicles' (:meth:`watch`)
        self._next_heartbeat = -float("inf")
        self._next_sync = -float("inf")
        self._sync_round: list[VehicleSession] = []  # still to send this round
        self._beat_round: list[VehicleSession] = []
        self._boot_wall, self._boot_s = clock.wall(), 0.0
        self.follow = self.profile.own_clock and not isinstance(clock, SteppedClock)
        if self.follow:
            for s in sessions:
                s.clock.drifting()
        self._asked_speedup = clock.speedup
        self._next_follow = -float("inf")
        self.stream_stats = StreamStats([])
        self.streaming = False  # setpoints have gone out: the flight is under way
        # called with every setpoint sent (a recorder hooks in there)
        self.on_setpoint: Callable[[VehicleSession, Setpoint], None] | None = None
        # called after every poll outside streaming, at most every IDLE_EVERY wall s: the
        # handshake's and the commands' waits let a recorder keep up with the traffic
        self.on_idle: Callable[[], None] | None = None
        # while streaming, called with wall seconds free (nothing to read, SLACK_MARGIN
        # before the next wake, SLACK_MAX at most), to spend at most that on work that can
        # wait (the log's link traffic: a large team's was written a tick's budget at a
        # time, and dropped); it says whether work is left (then it is called again,
        # after a look at the links, while the time lasts)
        self.on_slack: Callable[[float], bool] | None = None
        self._next_idle = -float("inf")
        # links left unread when a poll stopped for a setpoint due: read first next time
        # (epoll gives the ready links in the same order every time, so without this an
        # overloaded bridge would read the first ones only, and lose the others)
        self._unread: list[VehicleSession] = []
        self._unread_since = 0.0  # wall s: when the oldest of them was first left

    # -- receiving ---------------------------------------------------------------------
    def poll(self, timeout: float, until: float | None = None) -> None:
        """Wait up to ``timeout`` wall seconds for input; handle everything waiting (or,
        with ``until``, what can be handled before that mission time: the rest waits for
        the next poll, behind the setpoints due). In lockstep: let the simulator step
        ``timeout`` ahead, and take what it sent."""
        if self.lockstep is not None:
            self.lockstep.poll(timeout, self._take)  # type: ignore[arg-type]
        else:
            unread = self._unread
            ready = [key.data for key, _ in
                     self.sel.select(0.0 if unread else max(0.0, timeout))]
            if self._watched:
                for on_ready in [d for d in ready if not isinstance(d, VehicleSession)]:
                    on_ready()
                ready = [d for d in ready if isinstance(d, VehicleSession)]
            # links left unread UNREAD_MAX ago are all read now, whatever is due: at
            # READ_AT_LEAST a pass, an overloaded bridge's passes came too seldom to go
            # round 1,024 links, and one link waited 3 s (lost, with its telemetry there)
            wall = self.clock.wall()
            overdue = bool(unread) and wall - self._unread_since > UNREAD_MAX
            if unread:
                first = set(unread)
                ready = unread + [s for s in ready if s not in first]
            self._unread = []
            for i, s in enumerate(ready):
                self._take(s, s.ch.poll())
                # at least READ_AT_LEAST links a poll, late or not: a bridge behind its
                # setpoints read one link a loop pass, and a large team's telemetry waited
                # seconds in its sockets (a clock read as 0.5x, vehicles lost)
                if until is not None and not overdue and i + 1 >= READ_AT_LEAST \
                        and self.clock.now() >= until:
                    if i + 1 >= len(unread):  # the ones left before are all read
                        self._unread_since = wall
                    self._unread = ready[i + 1:]
                    break
        if self.on_idle is not None and not self.streaming:
            wall = self.clock.wall()
            if wall >= self._next_idle:
                self._next_idle = wall + IDLE_EVERY
                self.on_idle()

    def watch(self, fileno: int, on_ready: Callable[[], None]) -> None:
        """Call ``on_ready()`` whenever ``fileno`` is readable, in the bridge's own waits
        (an agent's team network: a ballot is taken when it comes, not at the next
        tick)."""
        self.sel.register(fileno, selectors.EVENT_READ, on_ready)
        self._watched = True

    def lead(self, timeout: float) -> None:
        """Lockstep: everything due until ``timeout`` wall seconds from now is sent, so the
        simulator may step that far while the bridge does its own work."""
        if self.lockstep is not None:
            self.lockstep.grant(timeout)

    def _take(self, s: VehicleSession, msgs: list[Message]) -> None:
        t, wall = self.clock.now(), self.clock.wall()
        for msg in msgs:
            if type(msg) is Frame:  # a high-rate stream's, from the locked vehicle
                s.take(msg, t, wall)
                continue
            if lockstep.is_step(msg) and msg.get_srcSystem() == s.target:
                raise BridgeError("the simulator steps in lockstep (phantom sim --lockstep): "
                                  "fly with --lockstep too", s.id, s.url)
            s.handle(msg, t, wall)
        if s.ch.conflict is not None:
            (h1, p1), (h2, p2) = s.ch.conflict
            raise BridgeError(f"two vehicles answer as system {s.target} (from {h1}:{p1} "
                              f"and {h2}:{p2}): {'stopped' if self.streaming else 'not flown'};"
                              " stop the other one", s.id, s.url)

    def check_lost(self) -> list[VehicleSession]:
        wall = self.clock.wall()
        # 3 s of mission time, but never under 0.3 s of wall time (a scheduling hiccup at a
        # high speed-up is not a lost link)
        after_wall = max(LOST_AFTER / self.clock.speedup, MIN_LOST_WALL)
        if self.lockstep is None:
            # before a vehicle is judged silent, what waits in its socket is read: a
            # bridge that was itself held up (a loaded machine) has not heard it yet
            for s in self.sessions:
                if not s.lost and s.heard_wall is not None \
                        and wall - s.heard_wall > after_wall:
                    self._take(s, s.ch.poll())
        # judged at the same wall time as the reads were chosen: a link read now is heard
        # after it, and one not read was not silent for long enough then (judged at a
        # later reading, a link whose time came during the reads was lost unread)
        return [s for s in self.sessions if s.check_lost(wall, after_wall, self.clock.speedup)]

    def restart_clock(self, t0: float = 0.0) -> None:
        """Start mission time at ``t0`` now. The clock estimates made so far (from the
        handshake's telemetry) carry over, shifted by the jump."""
        jump = t0 - self.clock.now()
        self.clock.start(t0)
        self._next_heartbeat = -float("inf")
        for s in self.sessions:
            s.shift_clock(jump)

    def heartbeat(self) -> None:
        """The ground station's heartbeat, 1 Hz of mission time, to every vehicle; and a
        TIMESYNC request every ``SYNC_EVERY`` wall seconds (the link's delay)."""
        wall = self.clock.wall()
        if wall >= self._next_sync:
            self._next_sync = wall + max(SYNC_EVERY, SYNC_MISSION_EVERY / self.clock.speedup,
                                         len(self.sessions) / SYNC_TEAM_RATE)
            self._sync_round = list(self.sessions)
        if self._sync_round:
            # a round to a large team goes out SLICE vehicles a call while streaming, so
            # no setpoint waits behind hundreds of sends (each request carries its own
            # send time: the round trip is measured from it)
            batch = self._slice(self._sync_round)
            ts1 = self._boot_ms() * 1_000_000
            for s in batch:
                if not s.lost:
                    s.send_timesync(ts1)
        if self.follow and wall >= self._next_follow:
            self._next_follow = wall + FOLLOW_EVERY
            self.follow_vehicles()
        t = self.clock.now()
        if t + DUE_EPS >= self._next_heartbeat:
            self._next_heartbeat = t + 1.0
            self._beat_round = list(self.sessions)
        if self._beat_round:
            for s in self._slice(self._beat_round):
                if not s.lost:
                    s.send(mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                        mavlink.MAV_STATE_ACTIVE, 3))

    def _slice(self, round_: list[VehicleSession]) -> list[VehicleSession]:
        """The next part of a round of sends to take now: all of it outside streaming and
        in lockstep, else ``SLICE`` vehicles (the rest on the next calls)."""
        k = SLICE if self.streaming and self.lockstep is None else len(round_)
        batch = round_[:k]
        del round_[:k]
        return batch

    def follow_vehicles(self) -> None:
        """Move the mission clock's rate towards the median of the vehicles' clock rates
        (each over its last positions), within ``FOLLOW_BAND`` of the speed-up asked for,
        once every vehicle's clock has passed the rate check (a simulator at another
        speed-up is a fault, not something to follow)."""
        live = [s for s in self.sessions if not s.lost]
        rates = [s.clock.rate() for s in live]
        if not live or any(r is None for r in rates) \
                or not all(s.clock.rate_checked for s in live):
            return
        target = sorted(rates)[len(rates) // 2]  # type: ignore[type-var]
        assert target is not None
        lo, hi = (b * self._asked_speedup for b in FOLLOW_BAND)
        rate = self.clock.speedup + FOLLOW_GAIN * (min(max(target, lo), hi)
                                                   - self.clock.speedup)
        wall = self.clock.wall()  # the boot clock goes on from where it is, at the new rate
        self._boot_s += (wall - self._boot_wall) * self.clock.speedup
        self._boot_wall = wall
        self.clock.set_rate(rate)
        for s in self.sessions:
            s.clock.speedup = rate

    # -- connecting and configuring ---------------------------------------------------
    def wait_heartbeats(self, timeout: float) -> None:
        """Every vehicle's first heartbeat within ``timeout`` wall seconds, or
        :class:`NoHeartbeat` naming the first that stayed silent."""
        deadline = self.clock.wall() + timeout
        while True:
            self.heartbeat()
            missing = [s for s in self.sessions if s.heartbeat_t is None]
            if not missing:
                # a profile speaks its autopilot's mode numbers: PX4's OFFBOARD (6) is
                # ArduPlane's FBWB, so another autopilot is refused before it is commanded
                for s in self.sessions:
                    mismatch = s.encoder.profile.hint(s.autopilot or 0)
                    if mismatch:
                        raise BridgeError(mismatch, s.id, s.url)
                return
            left = deadline - self.clock.wall()
            if left <= 0:
                s = missing[0]
                raise NoHeartbeat(f"no heartbeat within {timeout:g} s: {silence_hint(s)}",
                                  s.id, s.url)
            self.poll(min(left, 0.05))

    def configure(self, reference: Reference) -> None:
        """Message intervals, then mode and arming as the profile requires (an air start:
        the vehicles are flying, or waiting in the air, at their start states); then the
        link delays measured."""
        self.request_telemetry()
        self.engage(reference)
        self.measure_delay()

    def measure_delay(self, n: int = 20, every: float = 0.025) -> None:
        """``n`` TIMESYNC round trips to every vehicle, ``every`` wall seconds apart (the
        least of them, and of every command's, dates telemetry and setpoints); a large
        team's rounds further apart, at most ``MEASURE_TEAM_RATE`` requests a wall second
        (512 vehicles: 5 s, where 20,000 a second overran the simulator)."""
        every = max(every, len(self.sessions) / MEASURE_TEAM_RATE)
        for _ in range(n):
            ts1 = self._boot_ms() * 1_000_000
            for s in self.sessions:
                s.send_timesync(ts1)
            until = self.clock.wall() + every
            while self.clock.wall() < until:
                self.poll(until - self.clock.wall())

    def request_telemetry(self) -> None:
        """The message intervals the bridge needs, from every vehicle; then every other
        stream heard is turned off (PX4's onboard link streams 30 kinds unasked, 130 a
        second; ArduPilot a dozen)."""
        wanted = telemetry_hz(len(self.sessions))
        if self.profile.wind is not None:
            msg_id, hz = self.profile.wind
            wanted[msg_id] = hz
        for msg_id, hz in wanted.items():
            def interval(s: VehicleSession, m: int = msg_id, h: float = hz
                         ) -> mavlink.MAVLink_message:
                return mavlink.MAVLink_command_long_message(
                    s.target, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, m, 1e6 / h,
                    0, 0, 0, 0, 0)
            self.command_all(interval, f"SET_MESSAGE_INTERVAL {msg_id}")
        if self.profile.quiet_streams or self.lockstep is None:
            # what is not read is not sent: fewer datagrams to parse and log, both ends (in
            # lockstep the streams stay: what is heard by a wall-clock deadline would vary)
            self.quiet_streams(set(wanted))

    def engage(self, reference: Reference) -> None:
        """The profile's setpoint mode, then arming."""
        self.enter_setpoint_mode(reference)
        self.command_all(lambda s: mavlink.MAVLink_command_long_message(
            s.target, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), "arm")

    def enter_setpoint_mode(self, reference: Reference) -> None:
        """The profile's setpoint mode (GUIDED, OFFBOARD). PX4 leaves OFFBOARD unless
        setpoints already stream (> 2 Hz) when it enters: for a profile that primes, one
        second of wall time at 10 Hz of ``reference`` at the clock's time goes first, and
        goes on while the mode is asked for and confirmed."""
        if not self.profile.prime_setpoints:
            self.set_mode("GUIDED")
            return

        def send() -> None:
            for s in self.sessions:
                sp = reference(s.index, self.clock.now())
                line = steering.abreast(self.profile, reference, s.index, s.state, sp)
                s.send_setpoint(sp, self._boot_ms(), line)

        start = self.clock.wall()
        for k in range(10):
            send()
            while (left := start + 0.1 * (k + 1) - self.clock.wall()) > 0:
                self.poll(left)
            self.heartbeat()
        next_send = self.clock.wall() + 0.1

        def keep() -> None:  # on at 10 Hz while the mode is asked for and confirmed
            nonlocal next_send
            if self.clock.wall() >= next_send:
                next_send = self.clock.wall() + 0.1
                send()
        self.set_mode("GUIDED", keep=keep)

    def _boot_ms(self) -> int:
        """The bridge's own ``time_boot_ms``: monotonic, on the (scaled) mission clock's
        rate, never restarted, so a vehicle can map it onto its own clock."""
        return int((self._boot_s + (self.clock.wall() - self._boot_wall)
                    * self.clock.speedup) * 1000)

    # -- streaming ---------------------------------------------------------------------
    def stream(self, reference: Reference, until: Callable[[float], bool],
               on_tick: Callable[[float], None] | None = None, tick_hz: float = 10.0,
               references: References | None = None) -> None:
        """Send setpoints from ``reference(index, t)`` until ``until(t)`` is true.

        ``on_tick(t)`` runs at ``tick_hz`` of mission time (planning, metrics, status).
        ``references(indices, times)``, when given, is ``reference`` for the setpoints due
        together, in one call (a large team's slot: one interpolation, not one a vehicle).
        """
        period = 1.0 / self.rate_hz
        n = len(self.sessions)
        t0 = self.clock.now()
        self.streaming = True
        for s in self.sessions:
            s.ch.probing = False  # the flight is under way: another sender is an impostor
        # the first round goes to everyone at once (the vehicles start on it, together);
        # after it, phases are staggered across the period (a real link's load spread; in
        # lockstep the simulator waits for the round, so one round a period is the least)
        # in at most STREAM_SLOTS phases: a large team's setpoints go out a slot's worth at
        # a time, so the loop wakes (polls, checks) a bounded number of times a period
        slots = max(1, min(n // SLOT_VEHICLES, STREAM_SLOTS))
        stagger = 0.0 if self.lockstep is not None else period / slots
        heap = [(t0, i) for i in range(n)]
        first = [True] * n
        next_tick = t0
        next_check = -float("inf")
        lateness = self.stream_stats.lateness
        while True:
            now = self.clock.now()
            if until(now):
                return
            due = []
            while heap and heap[0][0] <= now + DUE_EPS:
                due.append(heapq.heappop(heap))
            sending = [(t_due, i) for t_due, i in due if not self.sessions[i].lost]
            if sending:
                t = self.clock.now()
                boot_ms = self._boot_ms()
                # the reference for when it arrives: one link delay ahead
                at = [t + self.sessions[i].one_way for _, i in sending]
                sps = references([i for _, i in sending], at) if references is not None \
                    else [reference(i, ta) for (_, i), ta in zip(sending, at, strict=True)]
                for (t_due, i), sp in zip(sending, sps, strict=True):
                    s = self.sessions[i]
                    lateness.append((t - t_due) / self.clock.speedup)
                    line = steering.abreast(self.profile, reference, s.index, s.state, sp)
                    # the first, which may open a start gate, goes out thrice against loss
                    for _ in range(FIRST_COPIES if first[i] else 1):
                        s.send_setpoint(sp, boot_ms, line)
                    self.stream_stats.sent += 1
                    if self.on_setpoint is not None:
                        self.on_setpoint(s, sp)
            for t_due, i in due:
                nxt = t_due + period
                if first[i]:
                    first[i] = False
                    nxt += stagger * (i % slots)
                if nxt <= now:  # fell a whole period behind: skip, keep the phase
                    nxt += period * (1 + int((now - nxt) / period))
                heapq.heappush(heap, (nxt, i))
            self.heartbeat()
            ticking = on_tick is not None and now + DUE_EPS >= next_tick
            if ticking:
                next_tick += 1.0 / tick_hz
                if next_tick <= now:
                    next_tick = now + 1.0 / tick_hz
            wake = min(heap[0][0] if heap else now + period, self._next_heartbeat,
                       next_tick if on_tick is not None else float("inf"))
            # nothing more goes out before the wake: in lockstep the simulator steps on
            # while the tick plans, measures and logs
            self.lead(self.clock.wall_until(wake))
            if ticking:
                assert on_tick is not None
                on_tick(now)
            wall = self.clock.wall()
            if wall >= next_check:  # a link is lost after 0.3 s at the least: 50 ms will do
                next_check = wall + CHECK_EVERY
                self.check_lost()
            while self.on_slack is not None and self.lockstep is None:
                # only free time: with a link waiting to be read the poll comes first (a
                # loaded bridge that wrote its log instead fell behind its telemetry)
                spare = self.clock.wall_until(wake) - SLACK_MARGIN
                if spare < SLACK_MIN or self._unread or self.sel.select(0.0) \
                        or not self.on_slack(min(spare, SLACK_MAX)):
                    break
            self.poll(self.clock.wall_until(wake), until=wake)

    def close(self) -> None:
        self.sel.close()
        for s in self.sessions:
            s.ch.close()
