"""One vehicle as the bridge sees it: its link, its latest state, its acknowledgements."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import steering
from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.frames import heading_from_yaw
from mavlink_bridge.linkclock import LinkClock
from mavlink_bridge.setpoints import Encoder, Setpoint, Steer
from mavlink_bridge.wire import Frame, message, param_value
from planner import guidance
from planner.geodesy import Geodetic


class VehicleState(NamedTuple):
    """Decoded from GLOBAL_POSITION_INT: ``t`` mission s (from the vehicle's own
    ``time_boot_ms``), ENU m, ``alt`` m above the mission origin, heading CCW from east,
    ground speed m/s. A named tuple, as :class:`~mavlink_bridge.setpoints.Setpoint`."""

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
MessageTap = Callable[["VehicleSession", str, Message], None]  # direction, the message


_BEFORE_LOCK = frozenset(("HEARTBEAT", "COMMAND_ACK"))  # taken from every candidate
_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
_GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
_VFR_HUD = mavlink.MAVLINK_MSG_ID_VFR_HUD
# the high-rate streams a flight takes as frames (:meth:`VehicleSession.take`)
LANE = frozenset((_ATTITUDE, _GLOBAL_POSITION_INT, _VFR_HUD))
_MISSION_PROTOCOL = frozenset(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
TEXT_CHUNK = 50  # characters of a STATUSTEXT: a full chunk has more to come
TEXT_CHUNKS_MAX = 20  # chunks of one text at the most (a thousand characters) ...
TEXT_PENDING_MAX = 8  # ... and incomplete texts kept at once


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
        self.stream_taps = True  # on_message sees the high-rate streams too (else: not)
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
        self.clock = LinkClock()  # the vehicle's clock, the link's delay, their faults
        self.stats = SessionStats()
        self.rel_alt: float | None = None  # m above home (GLOBAL_POSITION_INT)
        self.amsl: float | None = None  # m above mean sea level (GLOBAL_POSITION_INT)
        self.prearm_ok: bool | None = None  # SYS_STATUS pre-arm bit; None: not reported
        self.last_text: str | None = None  # the latest STATUSTEXT of severity <= WARNING
        self._text_chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> its chunks so far
        self.params: dict[str, float] = {}  # PARAM_VALUE answers
        self.mission_inbox: list[Message] = []  # the mission protocol's requests and acks
        self.taken_over: str | None = None  # out of the setpoint mode, not by the bridge
        self.refusals: dict[tuple[int, int], int] = {}  # (command, result) -> count
        self.tolerated: set[int] = set()  # commands sent best effort: a refusal is no news
        self.wind: tuple[float, float] | None = None  # estimated wind (m/s east, north)
        # "autopilot" once it reports its own (WIND, WIND_COV), else "estimated" by us
        self.wind_source = "estimated"
        self.guidance = steering.GuidanceSettings()
        self.speed_trim = steering.SpeedTrim()  # the px4 profile's along-track trim
        self.heard_wall: float | None = None  # wall time of the last valid message
        self.signed_seen = False

    @property
    def one_way(self) -> float:
        """The link's one-way delay in mission seconds (:attr:`LinkClock.one_way`)."""
        return self.clock.one_way

    @property
    def fault(self) -> str | None:
        """A reboot, a jumped clock, another speed-up, or a take-over (out of the
        setpoint mode while streaming): the flight fails."""
        return self.clock.fault or self.taken_over

    @property
    def url(self) -> str:
        return self.ch.url

    def _statustext(self, msg: Message) -> str | None:
        """A STATUSTEXT's text, its chunks joined: a text longer than one message's 50
        characters comes in chunks under one nonzero ``id``, the last one shorter (MAVLink
        2; PX4 splits its longer ones). None while a text is incomplete. PX4's trailing tab
        (its mark of a text that is also an event) is dropped."""
        text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else str(msg.text)
        key = getattr(msg, "id", 0)
        if key:
            pending = self._text_chunks
            if key not in pending and len(pending) >= TEXT_PENDING_MAX:
                del pending[next(iter(pending))]  # the oldest: its last chunk was lost
            chunks = pending.setdefault(key, [])
            chunks.append(text)
            if len(text) >= TEXT_CHUNK and len(chunks) < TEXT_CHUNKS_MAX:
                return None
            del pending[key]
            text = "".join(chunks)
        return text.rstrip()

    def event(self, level: str, text: str) -> None:
        if self.on_event is not None:
            self.on_event(self, level, text)

    def _locked(self, addr: tuple[str, int]) -> None:
        """The handshake found the vehicle: what every candidate sent before it (a replay,
        a spoofer) may have set the clock estimates and the state; they start again from
        the vehicle's own messages."""
        self.clock.reset()
        self.state = None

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
            self.clock.command_sent(msg.command)
        data = self.ch.send(msg)
        if self.on_message is not None:
            self.on_message(self, "out", msg)
        return data

    def send_setpoint(self, sp: Setpoint, time_boot_ms: int, line: Setpoint | None = None
                      ) -> None:
        """The setpoint ``sp`` (the reference at its time), through the profile's encoder;
        a path-following profile is sent ``line`` (the path where the vehicle is), the
        outer loop closing on ``sp``."""
        steer = self.steer(sp) if self.encoder.profile.closes_loop else None
        for msg in self.encoder.frames(line or sp, time_boot_ms, steer):
            if isinstance(msg, tuple):
                self.send_frame(*msg)
            else:
                self.send(msg)
        self.stats.setpoints_sent += 1

    def send_frame(self, msg_id: int, values: tuple) -> None:
        """:meth:`send` of a stream's message given by its fields (no commands: none is)."""
        self.ch.send_bytes(self.ch.frame(msg_id, values))
        if self.on_message is not None and self.stream_taps:
            self.on_message(self, "out", message(msg_id, values))

    def steer(self, sp: Setpoint) -> Steer | None:
        """The outer loop's course, airspeed and altitude for ``sp``, from the latest
        telemetry (:mod:`mavlink_bridge.steering`); None before the first position."""
        st = self.state
        if st is None:
            return None
        measured = steering.Measured(st.t, st.x, st.y, st.vx, st.vy, st.heading, st.speed,
                                     self.yaw_rate, self.wind or (0.0, 0.0), self.amsl,
                                     self.params.get("GUIDED_P"))
        steer = steering.steer(sp, measured, self.guidance, self.geo)
        if self.encoder.profile.speed_param is not None:
            flown = None if self.airspeed is None or self.amsl is None else \
                self.airspeed / guidance.eas2tas(self.amsl)
            steer = dataclasses.replace(steer, airspeed=self.speed_trim.trim(
                steer.airspeed, flown, sp.t))
        return steer

    def handle(self, msg: Message, t: float, wall: float) -> None:
        """Take one message received at mission time ``t``."""
        if msg.get_srcSystem() != self.target:
            self.ch.counters.foreign += 1
            return
        name = msg.get_type()
        if self.on_message is not None:
            self.on_message(self, "in", msg)
        if name not in _BEFORE_LOCK and not self.ch.locked:
            return  # before the handshake, anyone's: only who is there, and the answers
        self.heard_wall = wall  # any valid message is a sign of life, not only HEARTBEAT
        if getattr(msg.get_header(), "incompat_flags", 0) & mavlink.MAVLINK_IFLAG_SIGNED:
            self.signed_seen = True  # the vehicle signs (verified or not, if we have no key)
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and msg.get_srcComponent() == 1 \
                and not self._believed(boot_ms, t):
            return  # from before a reboot's detection, or a jumped clock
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
            self._position(msg.time_boot_ms, msg.lat, msg.lon, msg.alt, msg.relative_alt,
                           msg.vx, msg.vy, msg.hdg, t, wall)
        elif name == "VFR_HUD":
            self._airspeed(msg.airspeed)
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
            text = self._statustext(msg)
            if text is None:  # a chunk of a longer text: the rest to come
                return
            if msg.severity <= mavlink.MAV_SEVERITY_WARNING:
                self.last_text = text
            self.event("warn" if msg.severity <= mavlink.MAV_SEVERITY_WARNING else "info",
                       f"autopilot says: {text}")
        elif name == "PARAM_VALUE":
            pid = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) \
                else str(msg.param_id)
            self.params[pid] = param_value(msg.param_value, msg.param_type,
                                           self.encoder.profile.bytewise_params)
        elif name == "ATTITUDE":
            self.yaw_rate = -msg.yawspeed  # NED yaw rate to ENU turn rate
        elif name in _MISSION_PROTOCOL:
            self.mission_inbox.append(msg)
        elif name == "TIMESYNC":
            self.clock.timesync_answered(msg.tc1, msg.ts1, t, wall)
        elif name == "COMMAND_ACK":
            self.clock.command_acked(msg.command, wall)
            self.stats.acks[msg.command] = msg.result
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self.stats.commands_acked += 1
                self.event("info", f"command {msg.command} accepted")
            elif msg.command in self.tolerated:
                self.event("info", f"command {msg.command} refused (result {msg.result}; "
                           "best effort)")
            elif msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                self.stats.commands_refused += 1
                kind = (msg.command, msg.result)
                self.refusals[kind] = self.refusals.get(kind, 0) + 1
                # once per kind on the console; every one in the log
                self.event("warn" if self.refusals[kind] == 1 else "info",
                           f"command {msg.command} refused (result {msg.result})")

    def _believed(self, boot_ms: int, t: float) -> bool:
        """Whether the autopilot's ``time_boot_ms`` (received at mission time ``t``) can be
        believed (:meth:`LinkClock.believe`); a fault just found is said."""
        believed, fault = self.clock.believe(boot_ms * 1e-3, t)
        if fault is not None:
            self.event("error", fault)
        return believed

    def _position(self, boot_ms: int, lat: int, lon: int, alt: int, relative_alt: int,
                  vn: int, ve: int, hdg: int, t: float, wall: float) -> None:
        """GLOBAL_POSITION_INT's fields (received at mission time ``t``, ``wall``): the
        state."""
        when = self.clock.dated(boot_ms * 1e-3, t, wall)
        x, y, up = self.geo.to_enu(lat * 1e-7, lon * 1e-7, alt * 1e-3)
        vx, vy = ve * 0.01, vn * 0.01  # NED cm/s to ENU m/s
        heading = (heading_from_yaw(math.radians(hdg * 0.01)) if hdg != 65535
                   else math.atan2(vy, vx))
        self.state = VehicleState(when, x, y, up, heading, math.hypot(vx, vy), vx, vy)
        self.rel_alt = relative_alt * 1e-3
        self.amsl = alt * 1e-3
        if self.on_state is not None:
            self.on_state(self, self.state)

    def _airspeed(self, airspeed: float) -> None:
        """VFR_HUD's airspeed. The autopilot's is equivalent airspeed: true airspeed here,
        as the planner's limits and the wind are (an ISA atmosphere at the vehicle's AMSL)."""
        self.airspeed = airspeed * guidance.eas2tas(self.amsl or 0.0)
        if self.wind_source != "autopilot":
            self._estimate_wind()

    def take(self, f: Frame, t: float, wall: float) -> None:
        """:meth:`handle` for a stream's :class:`~mavlink_bridge.wire.Frame` (one of
        ``LANE``: the channel hands only those, and only from the locked vehicle)."""
        if f.sysid != self.target:
            self.ch.counters.foreign += 1
            return
        if self.on_message is not None and self.stream_taps:
            self.on_message(self, "in", f.message())
        self.heard_wall = wall
        v = f.values
        msg_id = f.id
        if msg_id != _VFR_HUD and f.compid == 1 and not self._believed(v[0], t):
            return  # (the two with time_boot_ms, its first field)
        if msg_id == _GLOBAL_POSITION_INT:
            self._position(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[8], t, wall)
        elif msg_id == _ATTITUDE:
            self.yaw_rate = -v[6]  # yawspeed: NED yaw rate to ENU turn rate
        else:
            self._airspeed(v[0])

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

    def send_timesync(self, ts1: int) -> None:
        """A TIMESYNC request (tc1 = 0; ``ts1``: the bridge's clock in ns, on the same
        base as its setpoints' ``time_boot_ms``); the answer gives a round trip."""
        self.clock.timesync_sent(ts1)
        self.send(mavlink.MAVLink_timesync_message(0, ts1))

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
        self.clock.shift(jump)
        if self.heartbeat_t is not None:
            self.heartbeat_t += jump
        self.state = None  # positions from before the mission are not part of it
