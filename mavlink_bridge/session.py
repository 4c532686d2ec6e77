"""One vehicle as the bridge sees it: its link, its latest state, its acknowledgements."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.frames import heading_from_yaw
from mavlink_bridge.setpoints import Encoder, Setpoint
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
# (session, "in" | "out", message name, fields as plain data)
MessageTap = Callable[["VehicleSession", str, str, dict], None]


class VehicleSession:
    """Link state and telemetry of one vehicle (``target`` is its sysid)."""

    def __init__(self, vid: str, index: int, channel: Channel, target: int, geo: Geodetic,
                 encoder: Encoder, on_event: Event | None = None) -> None:
        self.id, self.index, self.ch, self.target = vid, index, channel, target
        self.geo, self.encoder = geo, encoder
        self.on_event = on_event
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

    @property
    def url(self) -> str:
        return self.ch.url

    def event(self, level: str, text: str) -> None:
        if self.on_event is not None:
            self.on_event(self, level, text)

    def send(self, msg: Message) -> bytes:
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            self.stats.commands_sent += 1
        data = self.ch.send(msg)
        if self.on_message is not None:
            self.on_message(self, "out", msg.get_type(), msg.to_dict())
        return data

    def send_setpoint(self, sp: Setpoint, time_boot_ms: int, ahead: Setpoint | None = None
                      ) -> None:
        speed = None
        if self.encoder.profile == "ardupilot" and self.state is not None:
            # ArduPlane flies to the reposition point at the speed it is given: close the
            # along-track gap by adjusting that speed (within 15 %).
            ref_speed = sp.speed
            if ref_speed > 0:
                along = ((sp.x - self.state.x) * sp.vx + (sp.y - self.state.y) * sp.vy) \
                    / ref_speed
                speed = ref_speed * min(1.15, max(0.85, 1.0 + 0.02 * along / ref_speed))
        for msg in self.encoder.encode(sp, time_boot_ms, ahead, speed):
            self.send(msg)
        self.stats.setpoints_sent += 1

    def handle(self, msg: Message, t: float, wall: float) -> None:
        """Take one message received at mission time ``t``."""
        if msg.get_srcSystem() != self.target:
            self.ch.counters.foreign += 1
            return
        name = msg.get_type()
        if self.on_message is not None:
            self.on_message(self, "in", name, msg.to_dict())
        if name == "HEARTBEAT":
            if msg.get_srcComponent() != 1 and self.heartbeat_t is not None:
                return
            first = self.heartbeat_t is None
            was_lost = self.lost
            self.heartbeat_t, self.heartbeat_wall = t, wall
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if first:
                self.event("info", f"connected (autopilot {msg.autopilot}, type {msg.type})")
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
            x, y, up = self.geo.to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
            vx, vy = msg.vy * 0.01, msg.vx * 0.01  # NED cm/s to ENU m/s
            heading = (heading_from_yaw(math.radians(msg.hdg * 0.01)) if msg.hdg != 65535
                       else math.atan2(vy, vx))
            self.state = VehicleState(boot + self.offset, x, y, up, heading,
                                      math.hypot(vx, vy), vx, vy)
            if self.on_state is not None:
                self.on_state(self, self.state)
        elif name == "VFR_HUD":
            self.airspeed = msg.airspeed
        elif name == "ATTITUDE":
            self.yaw_rate = -msg.yawspeed  # NED yaw rate to ENU turn rate
        elif name == "COMMAND_ACK":
            self.stats.acks[msg.command] = msg.result
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                self.stats.commands_acked += 1
                self.event("info", f"command {msg.command} accepted")
            elif msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                self.stats.commands_refused += 1
                self.event("warn", f"command {msg.command} refused (result {msg.result})")

    def check_lost(self, wall: float, after_wall: float, speedup: float) -> bool:
        """Declare the vehicle lost after ``after_wall`` wall seconds without a heartbeat;
        returns True when it has just become lost."""
        if self.lost or self.heartbeat_wall is None:
            return False
        silent = wall - self.heartbeat_wall
        if silent > after_wall:
            self.lost = True
            self.event("error", f"lost: no heartbeat for {silent * speedup:.1f} s")
            return True
        return False

    def shift_clock(self, jump: float) -> None:
        """The mission clock jumped by ``jump`` seconds: move every time estimate along."""
        if self.offset is not None:
            self.offset += jump
        if self.heartbeat_t is not None:
            self.heartbeat_t += jump
        self.state = None  # positions from before the mission are not part of it
