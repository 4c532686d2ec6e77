"""One vehicle as the bridge sees it: its link, its latest state, its acknowledgements."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import steering
from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.frames import heading_from_yaw
from mavlink_bridge.setpoints import Encoder, Setpoint, Steer
from planner import guidance
from planner.geodesy import Geodetic


@dataclass(frozen=True)
class VehicleState:
    """Decoded from GLOBAL_POSITION_INT: ``t`` mission s (from the vehicle's own
    ``time_boot_ms``), ENU m, ``alt`` m above the mission origin, heading CCW from east,
    ground speed m/s."""

    t: float
    x: float
    y: float
    alt: float
    heading: float
    speed: float
    vx: float
    vy: float


@dataclass
class SessionStats:
    setpoints_sent: int = 0
    commands_sent: int = 0
    commands_acked: int = 0
    commands_refused: int = 0
    acks: dict[int, int] = field(default_factory=dict)  # command -> last MAV_RESULT


Event = Callable[["VehicleSession", str, str], None]  # (session, level, text)
# (session, event, source address "host:port", text): a link event (an impostor)
LinkEvent = Callable[["VehicleSession", str, str, str], None]
# (session, "in" | "out", message name, fields as plain data)
MessageTap = Callable[["VehicleSession", str, str, dict], None]


_BEFORE_LOCK = frozenset(("HEARTBEAT", "COMMAND_ACK"))  # taken from every candidate
REBOOT_BACK = 1.0  # s: time_boot_ms going back this far is a reboot (not reordering)
CLOCK_JUMP = 1.0  # s: a clock offset this far below the one believed is a jump
RATE_WINDOW = 1.5  # mission s of dated messages before the clocks' rates are compared
RATE_BAND = (0.5, 2.0)  # the vehicle's clock rate / the mission's, outside: a fault
MAX_RTT = 10.0  # wall s: a longer "round trip" is not one
SYNC_PENDING = 32  # TIMESYNC requests remembered while unanswered


class VehicleSession:
    """Link state and telemetry of one vehicle (``target`` is its sysid)."""

    def __init__(self, vid: str, index: int, channel: Channel, target: int, geo: Geodetic,
                 encoder: Encoder, on_event: Event | None = None) -> None:
        self.id, self.index, self.ch, self.target = vid, index, channel, target
        self.geo, self.encoder = geo, encoder
        self.on_event = on_event
        self.on_link: LinkEvent | None = None
        channel.on_impostor = self._impostor
        channel.on_lock = self._locked
        self.on_message: MessageTap | None = None
        self.on_state: Callable[[VehicleSession, VehicleState], None] | None = None
        self.heartbeat_t: float | None = None  # mission time of the last heartbeat
        self.heartbeat_wall: float | None = None
        self.custom_mode: int | None = None
        self.mode = "-"  # the mode's name, as a ground station shows it
        self.armed = False
        self.autopilot: int | None = None
        self.lost = False
        self.state: VehicleState | None = None
        self.airspeed: float | None = None
        self.yaw_rate: float | None = None
        self.offset: float | None = None  # mission time - vehicle boot time (s)
        self.stats = SessionStats()
        self.rel_alt: float | None = None  # m above home (GLOBAL_POSITION_INT)
        self.amsl: float | None = None  # m above mean sea level (GLOBAL_POSITION_INT)
        self.prearm_ok: bool | None = None  # SYS_STATUS pre-arm bit; None: not reported
        self.last_text: str | None = None  # the latest STATUSTEXT of severity <= WARNING
        self.params: dict[str, float] = {}  # PARAM_VALUE answers
        self.refusals: dict[tuple[int, int], int] = {}  # (command, result) -> count
        self.wind: tuple[float, float] | None = None  # estimated wind (m/s east, north)
        # "autopilot" once it reports its own (WIND, WIND_COV), else "estimated" by us
        self.wind_source = "estimated"
        self.guidance = steering.GuidanceSettings()
        self.heard_wall: float | None = None  # wall time of the last valid message
        self.last_boot: float | None = None  # the latest time_boot_ms seen (s)
        self.fault: str | None = None  # a reboot or a jumped clock: the flight fails
        self.signed_seen = False
        self._rate_ref: tuple[float, float] | None = None  # (mission t, boot) first seen
        self._rate_checked = False
        self.speedup = 1.0  # mission seconds per wall second (the bridge sets it)
        self.rtt: float | None = None  # the least command round trip (wall s)
        self._cmd_sent: dict[int, float | None] = {}  # command -> wall time it went out
        self._sync_sent: dict[int, float] = {}  # unanswered TIMESYNC: ts1 -> wall sent
        self.uplink: float | None = None  # least (vehicle clock - mission time), TIMESYNC
        self.wall: Callable[[], float] = time.monotonic  # the bridge's clock's wall time

    @property
    def one_way(self) -> float:
        """The link's one-way delay in mission seconds. With TIMESYNC answers: half the
        sum of the least uplink offset (vehicle clock - mission time, from TIMESYNC) and
        the least downlink offset (mission time - vehicle clock, from every dated
        message): the least delay each way, each taken over its own samples, the clock
        difference cancelling. Else half the least round trip of a command and its
        acknowledgement; 0 until either is measured."""
        if self.uplink is not None and self.offset is not None:
            return max(0.0, 0.5 * (self.uplink + self.offset))
        return 0.0 if self.rtt is None else 0.5 * self.rtt * self.speedup

    @property
    def url(self) -> str:
        return self.ch.url

    def event(self, level: str, text: str) -> None:
        if self.on_event is not None:
            self.on_event(self, level, text)

    def _locked(self, addr: tuple[str, int]) -> None:
        """The handshake found the vehicle: what every candidate sent before it (a replay,
        a spoofer) may have set the clock estimates and the state; they start again from
        the vehicle's own messages."""
        self.offset = self.uplink = self.rtt = self.last_boot = None
        self.state = None
        self._rate_ref, self._rate_checked = None, False
        self._sync_sent.clear()

    def _impostor(self, addr: tuple[str, int]) -> None:
        source = f"{addr[0]}:{addr[1]}"
        text = (f"impostor: {source} sends as system {self.target} (its frames are "
                "ignored; the vehicle is the sender that answered the handshake)")
        self.event("warn", text)
        if self.on_link is not None:
            self.on_link(self, "impostor", source, text)

    def impostor_summary(self) -> list[str]:
        """One line per impostor address: how many frames it sent, all ignored."""
        return [f"impostor {h}:{p} sent {n} frame{'s' if n > 1 else ''} as system "
                f"{self.target}, ignored" for (h, p), n in self.ch.impostors.items()]

    def send(self, msg: Message) -> bytes:
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            self.stats.commands_sent += 1
            # a command sent again makes its acknowledgement's round trip ambiguous
            c = msg.command
            self._cmd_sent[c] = None if c in self._cmd_sent else self.wall()
        data = self.ch.send(msg)
        if self.on_message is not None:
            self.on_message(self, "out", msg.get_type(), msg.to_dict())
        return data

    def send_setpoint(self, sp: Setpoint, time_boot_ms: int) -> None:
        steer = self.steer(sp) if self.encoder.profile.steers else None
        for msg in self.encoder.encode(sp, time_boot_ms, steer):
            self.send(msg)
        self.stats.setpoints_sent += 1

    def steer(self, sp: Setpoint) -> Steer | None:
        """The outer loop's course, airspeed and altitude for ``sp``, from the latest
        telemetry (:mod:`mavlink_bridge.steering`); None before the first position."""
        st = self.state
        if st is None:
            return None
        measured = steering.Measured(st.t, st.x, st.y, st.vx, st.vy, st.heading, st.speed,
                                     self.yaw_rate, self.wind or (0.0, 0.0), self.amsl,
                                     self.params.get("GUIDED_P"))
        return steering.steer(sp, measured, self.guidance, self.geo)

    def handle(self, msg: Message, t: float, wall: float) -> None:
        """Take one message received at mission time ``t``."""
        if msg.get_srcSystem() != self.target:
            self.ch.counters.foreign += 1
            return
        name = msg.get_type()
        if self.on_message is not None:
            self.on_message(self, "in", name, msg.to_dict())
        if name not in _BEFORE_LOCK and not self.ch.locked:
            return  # before the handshake, anyone's: only who is there, and the answers
        self.heard_wall = wall  # any valid message is a sign of life, not only HEARTBEAT
        if getattr(msg.get_header(), "incompat_flags", 0) & mavlink.MAVLINK_IFLAG_SIGNED:
            self.signed_seen = True  # the vehicle signs (verified or not, if we have no key)
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and msg.get_srcComponent() == 1 \
                and not self._check_boot(boot_ms * 1e-3, t):
            return  # from before a reboot's detection, or a jumped clock: not believed
        if name == "HEARTBEAT":
            if msg.get_srcComponent() != 1 and self.heartbeat_t is not None:
                return
            first = self.heartbeat_t is None
            was_lost = self.lost
            self.heartbeat_t, self.heartbeat_wall = t, wall
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if first:
                self.event("info", f"connected (autopilot {msg.autopilot}, type {msg.type})")
                hint = self.encoder.profile.hint(msg.autopilot)
                if hint:
                    self.event("warn", hint)
            if was_lost:
                self.lost = False
                self.event("warn", "heartbeat regained")
            mode = mavutil.mode_string_v10(msg)
            if self.custom_mode is not None and mode != self.mode:
                self.event("info", f"mode {self.mode} -> {mode}")
            if armed != self.armed and not first:
                self.event("info", "armed" if armed else "disarmed")
            self.custom_mode, self.armed, self.autopilot = msg.custom_mode, armed, msg.autopilot
            self.mode = mode
        elif name == "GLOBAL_POSITION_INT":
            boot = msg.time_boot_ms * 1e-3
            sample = t - boot
            if self.offset is None or sample < self.offset:
                self.offset = sample  # least latency seen: the best clock estimate
            assert self.offset is not None
            x, y, up = self.geo.to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
            vx, vy = msg.vy * 0.01, msg.vx * 0.01  # NED cm/s to ENU m/s
            heading = (heading_from_yaw(math.radians(msg.hdg * 0.01)) if msg.hdg != 65535
                       else math.atan2(vy, vx))
            # the least offset still holds the least downlink delay: take off the link's
            # one-way delay (:attr:`one_way`) to date the position when it was
            self.state = VehicleState(boot + self.offset - self.one_way, x, y, up, heading,
                                      math.hypot(vx, vy), vx, vy)
            self.rel_alt = msg.relative_alt * 1e-3
            self.amsl = msg.alt * 1e-3
            if self.on_state is not None:
                self.on_state(self, self.state)
        elif name == "VFR_HUD":
            # the autopilot's airspeed is equivalent airspeed: true airspeed here, as the
            # planner's limits and the wind are (an ISA atmosphere at the vehicle's AMSL)
            self.airspeed = msg.airspeed * float(guidance.eas2tas(self.amsl or 0.0))
            if self.wind_source != "autopilot":
                self._estimate_wind()
        elif name == "WIND":  # ArduPilot's estimate: speed, and where it blows from (deg)
            away = math.radians(msg.direction) + math.pi
            self.wind = (msg.speed * math.sin(away), msg.speed * math.cos(away))
            self.wind_source = "autopilot"
        elif name == "WIND_COV":  # PX4's: the air's velocity, NED m/s
            if math.isfinite(msg.wind_x) and math.isfinite(msg.wind_y):
                self.wind = (float(msg.wind_y), float(msg.wind_x))
                self.wind_source = "autopilot"
        elif name == "SYS_STATUS":
            bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            if msg.onboard_control_sensors_present & bit:
                self.prearm_ok = bool(msg.onboard_control_sensors_health & bit)
        elif name == "STATUSTEXT":
            text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else str(msg.text)
            if msg.severity <= mavlink.MAV_SEVERITY_WARNING:
                self.last_text = text
            self.event("warn" if msg.severity <= mavlink.MAV_SEVERITY_WARNING else "info",
                       f"autopilot says: {text}")
        elif name == "PARAM_VALUE":
            pid = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) \
                else str(msg.param_id)
            self.params[pid] = float(msg.param_value)
        elif name == "ATTITUDE":
            self.yaw_rate = -msg.yawspeed  # NED yaw rate to ENU turn rate
        elif name == "TIMESYNC":
            # an answer to ours: tc1 is the vehicle's time, ts1 our send time echoed
            sent = self._sync_sent.pop(msg.ts1, None) if msg.tc1 != 0 else None
            if sent is not None:
                self._round_trip(wall - sent)
                # the uplink's offset: the vehicle's clock when our request arrived, less
                # the mission time when it left (its least: plus the least uplink delay)
                up = msg.tc1 * 1e-9 - (t - (wall - sent) * self.speedup)
                if self.uplink is None or up < self.uplink:
                    self.uplink = up
        elif name == "COMMAND_ACK":
            sent = self._cmd_sent.pop(msg.command, None)
            if sent is not None:
                self._round_trip(wall - sent)
            self.stats.acks[msg.command] = msg.result
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self.stats.commands_acked += 1
                self.event("info", f"command {msg.command} accepted")
            elif msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                self.stats.commands_refused += 1
                kind = (msg.command, msg.result)
                self.refusals[kind] = self.refusals.get(kind, 0) + 1
                # once per kind on the console; every one in the log
                self.event("warn" if self.refusals[kind] == 1 else "info",
                           f"command {msg.command} refused (result {msg.result})")

    def _estimate_wind(self) -> None:
        """Wind from the ground velocity and the air velocity (airspeed along the heading),
        low-pass filtered; only at a flying airspeed, where the pitot means something."""
        st, v_air = self.state, self.airspeed
        if st is None or v_air is None or v_air < 5.0:
            return
        we = st.vx - v_air * math.cos(st.heading)
        wn = st.vy - v_air * math.sin(st.heading)
        if self.wind is None:
            self.wind = (we, wn)
        else:
            a = 0.1
            self.wind = (self.wind[0] + a * (we - self.wind[0]),
                         self.wind[1] + a * (wn - self.wind[1]))

    def _round_trip(self, rtt: float) -> None:
        if 0.0 <= rtt < MAX_RTT:
            self.rtt = rtt if self.rtt is None else min(self.rtt, rtt)

    def send_timesync(self, ts1: int) -> None:
        """A TIMESYNC request (tc1 = 0; ``ts1``: the bridge's clock in ns, on the same
        base as its setpoints' ``time_boot_ms``); the answer gives a round trip. At most
        ``SYNC_PENDING`` are outstanding (the oldest unanswered is forgotten)."""
        if len(self._sync_sent) >= SYNC_PENDING:
            del self._sync_sent[next(iter(self._sync_sent))]
        self._sync_sent[ts1] = self.wall()
        self.send(mavlink.MAVLink_timesync_message(0, ts1))

    def _check_boot(self, boot: float, t: float) -> bool:
        """Watch the vehicle's ``time_boot_ms`` (``boot`` s, received at mission time
        ``t``): going back by more than ``REBOOT_BACK`` is a reboot; an offset from the
        mission clock ``CLOCK_JUMP`` below the one believed so far (the vehicle's clock
        ran ahead of the link) is a jumped clock. Either is a fault (an event and
        ``fault`` set; the flight fails): the vehicle's state and clock are no longer
        those of the mission. Returns whether the message can be believed."""
        if self.fault is not None:
            return False
        last = self.last_boot
        if last is not None and boot < last - REBOOT_BACK:
            self.fault = (f"rebooted (time_boot_ms went back from {last:.1f} s to "
                          f"{boot:.1f} s)")
        elif self.offset is not None and t - boot < self.offset - CLOCK_JUMP:
            self.fault = (f"clock jumped {self.offset - (t - boot):.1f} s ahead "
                          "(time_boot_ms no longer matches the link)")
        if self.fault is None:
            self._check_rate(boot, t)
        if self.fault is not None:
            self.event("error", self.fault)
            return False
        self.last_boot = boot if last is None else max(last, boot)
        return True

    def _check_rate(self, boot: float, t: float) -> None:
        """Once, ``RATE_WINDOW`` mission seconds after the first dated message: the
        vehicle's clock against the mission's. Outside ``RATE_BAND`` they run at different
        speed-ups (a simulator started at another --speedup): a fault."""
        if self._rate_ref is None:
            self._rate_ref = (t, boot)
            return
        t0, b0 = self._rate_ref
        if self._rate_checked or t - t0 < RATE_WINDOW:
            return
        self._rate_checked = True
        ratio = (boot - b0) / (t - t0)
        if not RATE_BAND[0] <= ratio <= RATE_BAND[1]:
            self.fault = (f"clock runs at {ratio:.2f}x the mission's: is it at another "
                          f"--speedup than this flight ({self.speedup:g})?")

    def refusal_summary(self) -> list[str]:
        """One line per kind of refused command: command, result, how often."""
        return [f"command {c} refused {n} time{'s' if n > 1 else ''} (result {r})"
                for (c, r), n in sorted(self.refusals.items())]

    def check_lost(self, wall: float, after_wall: float, speedup: float) -> bool:
        """Declare the vehicle lost after ``after_wall`` wall seconds without any valid
        message from it; returns True when it has just become lost."""
        if self.lost or self.heartbeat_wall is None or self.heard_wall is None:
            return False
        silent = wall - self.heard_wall
        if silent > after_wall:
            self.lost = True
            self.event("error", f"lost: nothing heard for {silent * speedup:.1f} s")
            return True
        return False

    def shift_clock(self, jump: float) -> None:
        """The mission clock jumped by ``jump`` seconds: move every time estimate along."""
        if self.offset is not None:
            self.offset += jump
        if self.uplink is not None:
            self.uplink -= jump
        if self._rate_ref is not None:
            self._rate_ref = (self._rate_ref[0] + jump, self._rate_ref[1])
        if self.heartbeat_t is not None:
            self.heartbeat_t += jump
        self.state = None  # positions from before the mission are not part of it
