"""What one simulated autopilot says and does on its MAVLink link, as a ground station
sees it: heartbeat and telemetry at their intervals, commands acknowledged, setpoints
honoured in GUIDED (ArduPlane) or OFFBOARD (PX4) mode.

Flight behaviour, for an air start: the vehicle waits at the mission's initial state,
frozen, until it is armed and receives its first setpoint or reposition (a start gate, so
every vehicle starts on the mission clock). After that it never stops: with no setpoint
for ``timeout`` it circles where it is, as ArduPlane does.

For a ground start it stands at its home as ArduPlane SITL does: arming is refused (with
the reason in a STATUSTEXT) until its checks pass ``ready_after`` seconds after boot; armed
in GUIDED on the ground it holds the throttle at zero; TAKEOFF (mode 13) rolls, lifts off
and climbs on the runway heading to ``TKOFF_ALT`` above home, then circles there; GUIDED in
the air circles the current position until told otherwise, and takes
GUIDED_CHANGE_HEADING / _SPEED (airspeed only) / _ALTITUDE; LOITER circles where it is; RTL
flies home and circles over it.

The px4 flavour has PX4's lifecycle instead: it boots in AUTO.LOITER (Hold); arming is
allowed in any mode, and an armed vehicle still on the ground disarms itself after
``PX4_AUTO_DISARM`` seconds (COM_DISARM_PRFLT); MAV_CMD_NAV_TAKEOFF (param7 AMSL, or
MIS_TAKEOFF_ALT above home when NaN) switches to AUTO.TAKEOFF, climbs on the current heading
and then holds in AUTO.LOITER; OFFBOARD takes setpoints; AUTO.RTL flies home.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.frames import heading_from_yaw, yaw_from_heading
from mavlink_bridge.setpoints import (
    ARDUPLANE_GUIDED,
    IGNORE_POS,
    IGNORE_VEL,
    IGNORE_YAW_RATE,
    PX4_AUTO_MAIN,
    PX4_LOITER_SUB,
    PX4_OFFBOARD_MAIN,
    PX4_RTL_SUB,
    PX4_TAKEOFF_SUB,
    px4_custom,
)
from mavlink_bridge.sim import vehicle as V
from planner.geodesy import Geodetic
from planner.guidance import eas2tas

# ArduPlane mode numbers this simulator flies; PX4 main modes are in bits 16-23.
ARDUPLANE_MANUAL, ARDUPLANE_CIRCLE, ARDUPLANE_RTL, ARDUPLANE_LOITER = 0, 1, 11, 12
ARDUPLANE_TAKEOFF = 13
ARDUPLANE_MODES = (ARDUPLANE_MANUAL, ARDUPLANE_CIRCLE, ARDUPLANE_RTL, ARDUPLANE_LOITER,
                   ARDUPLANE_TAKEOFF, ARDUPLANE_GUIDED)
HEADING_TYPE_COG, HEADING_TYPE_HEADING = 0, 1
SPEED_TYPE_AIRSPEED = 0
PX4_HOLD = px4_custom(PX4_AUTO_MAIN, PX4_LOITER_SUB)
PX4_TAKEOFF = px4_custom(PX4_AUTO_MAIN, PX4_TAKEOFF_SUB)
PX4_RTL = px4_custom(PX4_AUTO_MAIN, PX4_RTL_SUB)
PX4_AUTO_DISARM = 10.0  # s armed on the ground without a take-off (PX4's COM_DISARM_PRFLT)
GRAVITY = 9.80665
# MAVLink FTP opcodes and error codes (the file-transfer microservice)
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS, FTP_LIST_DIRECTORY, FTP_OPEN_FILE_RO = 1, 2, 3, 4
FTP_ACK, FTP_NAK = 128, 129
FTP_UNKNOWN_COMMAND, FTP_FILE_NOT_FOUND = 7, 10
FORCE = 21196  # ARM_DISARM param2: force (disarm in flight)
MIN_INTERVAL, MAX_INTERVAL = 0.01, 3600.0  # s of simulated time: telemetry 100 Hz at most
GCS_RESTART = 2.0  # s: a sender's clock offset this far above its least is a new clock
MAX_CATCH_UP = 3.0  # s of flight: the most an air start's gate moves a vehicle on
WP_RADIUS = 90.0  # m: a go-to point is reached inside this (ArduPlane's WP_RADIUS default)

DEFAULT_INTERVALS = {  # seconds of simulated time
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.25,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.25,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.5,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 5.0,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 5.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 5.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
# the wind estimate, as each autopilot publishes it: ArduPilot's WIND, PX4's WIND_COV
WIND_MESSAGE = {"ardupilot": mavlink.MAVLINK_MSG_ID_WIND, "px4": mavlink.MAVLINK_MSG_ID_WIND_COV}
WIND_INTERVAL = 1.0
STREAMABLE = set(DEFAULT_INTERVALS) | set(WIND_MESSAGE.values())


def default_intervals(flavour: str) -> dict[int, float]:
    return DEFAULT_INTERVALS | {WIND_MESSAGE[flavour]: WIND_INTERVAL}
ON_REQUEST = {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION}  # sent when asked, not streamed
# what this simulator does, as AUTOPILOT_VERSION's capability bits say it
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
_ADDRESSED = frozenset(("COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_GLOBAL_INT",
                        "SET_POSITION_TARGET_LOCAL_NED", "SET_MODE", "PARAM_SET",
                        "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "MISSION_REQUEST_LIST",
                        "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT",
                        "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL",
                        "MISSION_SET_CURRENT"))
ARM_WAITING = "Arm: AHRS: waiting for home"  # what ArduPlane SITL says while it settles


def _least(offset: float | None, sample: float) -> float:
    """The least clock offset seen (the least delay), started afresh when a sample is
    ``GCS_RESTART`` seconds above it: the sender's clock began again (a new ground station
    process), and the old least belongs to a clock that is gone."""
    if offset is None or sample < offset or sample > offset + GCS_RESTART:
        return sample
    return offset


@dataclass
class Stats:
    ignored_commands: int = 0  # from a system other than the ground station, or not for us
    unsupported_commands: int = 0
    setpoints: int = 0


class Autopilot:
    """One vehicle's link behaviour. ``index`` is its slot in the vectorised state."""

    def __init__(self, index: int, ident: str, sysid: int, channel: Channel, geo: Geodetic,
                 gcs_sysid: int | None, flavour: str, home: tuple[float, float, float],
                 timeout: float, loiter_radius: float, takeoff_alt: float = 60.0,
                 ready_after: float = 0.0, refuse_arm: str | None = None,
                 airspeeds: tuple[float, float, float] = (0.0, 0.0, math.inf)) -> None:
        self.index, self.id, self.sysid, self.ch, self.geo = index, ident, sysid, channel, geo
        self.gcs_sysid, self.flavour, self.timeout = gcs_sysid, flavour, timeout
        self.home = home  # ENU (x, y, alt above origin) of the local NED origin
        self.ready_after, self.refuse_arm = ready_after, refuse_arm
        # the parameters this simulator flies by, under ArduPlane's names
        self.params: dict[str, float] = {
            "TKOFF_ALT": takeoff_alt, "WP_LOITER_RAD": loiter_radius,
            "AIRSPEED_MIN": airspeeds[0], "AIRSPEED_CRUISE": airspeeds[1],
            "AIRSPEED_MAX": airspeeds[2], "SYSID_THISMAV": float(sysid),
            "GUIDED_P": 100.0 * V.GUIDED_P}
        if flavour == "px4":
            self.params["MIS_TAKEOFF_ALT"] = takeoff_alt
        self.armed_at: float | None = None
        self.wind = (0.0, 0.0)  # m/s east, north: the air the vehicle flies in (the server's)
        self.outbox: list[Message] = []  # sent by the server after the current message
        self.armed = False
        self.custom_mode = 0 if flavour == "ardupilot" else PX4_HOLD
        self.intervals = default_intervals(self.flavour)
        self.started = False
        self.last_setpoint: float | None = None
        self._prev_position: tuple[float, float, float] | None = None
        self._prev_velocity: tuple[float, float, float] | None = None
        self.goto_speed = 0.0
        self.gcs_offset: float | None = None
        # each ground station's clock, from its TIMESYNC requests (sysid -> least offset)
        self.sync_offsets: dict[int, float] = {}
        # stored missions, fences and rally points (MAV_MISSION_TYPE -> items), and an
        # upload in progress (type -> (count, items so far))
        self.missions: dict[int, list[Message]] = {0: [], 1: [], 2: []}
        self._upload: dict[int, tuple[int, list[Message]]] = {}
        self.mission_current = 0
        self._last_alt: tuple[float, float] | None = None  # (t, alt) for vertical speed
        self._climb_rate = 0.0
        self.pending_requests: list[int] = []
        self.changed_intervals: list[int] = []
        self.stats = Stats()
        self.boot_t = 0.0  # simulated time of the last (re)boot
        self.silent_until = 0.0  # a rebooting vehicle sends and hears nothing until then

    def _up_here(self, s: V.VehicleState, amsl: float) -> float:
        """The simulator's altitude (ENU up) of ``amsl`` where the vehicle is."""
        i = self.index
        lat, lon, _ = self.geo.to_geodetic(s.x[i], s.y[i], s.alt[i])
        return self.geo.to_enu(lat, lon, amsl)[2]

    @property
    def home_amsl(self) -> float:
        """Home's altitude above mean sea level, by the one geodetic conversion every
        reported position uses (ENU up drifts from it away from the origin: the earth's
        curvature, 20 m at 16 km)."""
        return self.geo.to_geodetic(*self.home)[2]

    def boot_ms(self, t: float) -> int:
        """``time_boot_ms`` at simulated time ``t``: from the last (re)boot."""
        return int((t - self.boot_t) * 1000)

    def reboot(self, t: float, silent: float, s: V.VehicleState, cmd: V.Command) -> None:
        """Fault injection: restart at ``t``, silent for ``silent`` seconds, then up
        again disarmed in its boot mode with default rates and no setpoints (disarmed,
        it holds where it is, as every disarmed vehicle of this simulator does)."""
        self.boot_t, self.silent_until = t, t + silent
        self.armed = self.started = False
        self.custom_mode = 0 if self.flavour == "ardupilot" else PX4_HOLD
        self.intervals = default_intervals(self.flavour)
        self.changed_intervals.extend(self.intervals)
        self.gcs_offset = None
        self.sync_offsets.clear()
        self._prev_position = self._prev_velocity = None
        self.last_setpoint = None

    @property
    def loiter_radius(self) -> float:
        return self.params["WP_LOITER_RAD"]

    def text(self, severity: int, text: str) -> None:
        self.outbox.append(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    # -- modes -----------------------------------------------------------------------
    @property
    def guided(self) -> bool:
        if self.flavour == "ardupilot":
            return self.custom_mode == ARDUPLANE_GUIDED
        return (self.custom_mode >> 16) & 0xFF == PX4_OFFBOARD_MAIN

    def _mode_ok(self, custom: int) -> bool:
        if self.flavour == "ardupilot":
            return custom in ARDUPLANE_MODES
        main = (custom >> 16) & 0xFF
        return main == PX4_OFFBOARD_MAIN or (main == PX4_AUTO_MAIN and (custom >> 24) & 0xFF
                                             in (0, PX4_LOITER_SUB, PX4_RTL_SUB,
                                                 PX4_TAKEOFF_SUB))

    # -- incoming ----------------------------------------------------------------------
    def handle(self, msg: Message, t: float, s: V.VehicleState, cmd: V.Command) -> None:
        """React to one message at simulated time ``t``; may change ``cmd`` in place."""
        name = msg.get_type()
        src = msg.get_srcSystem()
        if name in _ADDRESSED and ((self.gcs_sysid is not None and src != self.gcs_sysid)
                                   or msg.target_system not in (0, self.sysid)):
            self.stats.ignored_commands += 1  # not the ground station, or not for us
            return
        if name == "COMMAND_LONG" or name == "COMMAND_INT":
            result = self._command(msg, name == "COMMAND_INT", t, s, cmd)
            self.ch.send(mavlink.MAVLink_command_ack_message(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif name == "SET_MODE":
            if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._set_mode(msg.custom_mode, s, cmd)
        elif name.startswith("SET_POSITION_TARGET"):
            self._setpoint(msg, name.endswith("LOCAL_NED"), t, s, cmd)
        elif name.startswith("PARAM_"):
            self._param(msg, name)
        elif name == "TIMESYNC" and msg.tc1 == 0:  # a request: answer with our time
            self.outbox.append(mavlink.MAVLink_timesync_message(
                max(1, int((t - self.boot_t) * 1e9)), msg.ts1))  # time_boot_ms's base
            # the least per sender: that ground station's clock (a new one: it restarted)
            self.sync_offsets[src] = _least(self.sync_offsets.get(src), t - msg.ts1 * 1e-9)
        elif name.startswith("MISSION_"):
            self._mission(msg, name, src)
        elif name == "FILE_TRANSFER_PROTOCOL" and msg.target_system in (0, self.sysid):
            self._ftp(msg, src)

    def _ftp(self, m: Message, src: int) -> None:
        """MAVLink FTP, answered but not served: no file system here. Session resets are
        acknowledged, a file or folder asked for is not found, anything else unknown; so a
        ground station (MAVProxy's parameter download by FTP) falls back at once instead
        of timing out."""
        req = bytes(m.payload)
        seq, session, opcode = struct.unpack_from("<HBB", req)
        if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
            reply, data = FTP_ACK, b""
        else:
            reply = FTP_NAK
            data = bytes([FTP_FILE_NOT_FOUND if opcode in (FTP_LIST_DIRECTORY, FTP_OPEN_FILE_RO)
                          else FTP_UNKNOWN_COMMAND])
        payload = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply, len(data),
                              opcode, 0, 0, 0) + data
        self.outbox.append(mavlink.MAVLink_file_transfer_protocol_message(
            0, src, m.get_srcComponent(), list(payload.ljust(251, b"\0"))))

    def _mission(self, m: Message, name: str, src: int) -> None:
        """The mission protocol (missions, fences, rally points: MAV_MISSION_TYPE 0-2):
        list, download, upload, clear, set current. Items are stored for the run; this
        simulator has no AUTO mode, so a mission is kept, not flown."""
        kind = getattr(m, "mission_type", 0)
        if kind not in self.missions:
            self.outbox.append(mavlink.MAVLink_mission_ack_message(
                src, m.get_srcComponent(), mavlink.MAV_MISSION_UNSUPPORTED, kind))
            return
        comp = m.get_srcComponent()
        if name == "MISSION_REQUEST_LIST":
            self.outbox.append(mavlink.MAVLink_mission_count_message(
                src, comp, len(self.missions[kind]), kind))
        elif name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.missions[kind]
            if not 0 <= m.seq < len(items):
                self.outbox.append(mavlink.MAVLink_mission_ack_message(
                    src, comp, mavlink.MAV_MISSION_INVALID_SEQUENCE, kind))
                return
            it = items[m.seq]
            self.outbox.append(mavlink.MAVLink_mission_item_int_message(
                src, comp, m.seq, it.frame, it.command, int(m.seq == self.mission_current),
                it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                kind))
        elif name == "MISSION_COUNT":
            if m.count == 0:
                self.missions[kind] = []
                self.outbox.append(mavlink.MAVLink_mission_ack_message(
                    src, comp, mavlink.MAV_MISSION_ACCEPTED, kind))
                return
            self._upload[kind] = (m.count, [])
            self.outbox.append(mavlink.MAVLink_mission_request_int_message(src, comp, 0, kind))
        elif name in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if kind not in self._upload:
                return  # not uploading: a stray item
            count, got = self._upload[kind]
            if m.seq != len(got):  # out of order: ask again for the one wanted
                self.outbox.append(mavlink.MAVLink_mission_request_int_message(
                    src, comp, len(got), kind))
                return
            if name == "MISSION_ITEM":  # float degrees: keep it as MISSION_ITEM_INT does
                m = mavlink.MAVLink_mission_item_int_message(
                    m.target_system, m.target_component, m.seq, m.frame, m.command, m.current,
                    m.autocontinue, m.param1, m.param2, m.param3, m.param4,
                    round(m.x * 1e7), round(m.y * 1e7), m.z, kind)
            got.append(m)
            if len(got) < count:
                self.outbox.append(mavlink.MAVLink_mission_request_int_message(
                    src, comp, len(got), kind))
            else:
                self.missions[kind] = got
                del self._upload[kind]
                self.outbox.append(mavlink.MAVLink_mission_ack_message(
                    src, comp, mavlink.MAV_MISSION_ACCEPTED, kind))
        elif name == "MISSION_CLEAR_ALL":
            self.missions[kind] = []
            self.outbox.append(mavlink.MAVLink_mission_ack_message(
                src, comp, mavlink.MAV_MISSION_ACCEPTED, kind))
        elif name == "MISSION_SET_CURRENT":
            if 0 <= m.seq < max(len(self.missions[0]), 1):
                self.mission_current = m.seq
            self.outbox.append(mavlink.MAVLink_mission_current_message(self.mission_current))

    def _param(self, m: Message, name: str) -> None:
        names = list(self.params)
        if name == "PARAM_REQUEST_LIST":
            wanted = names
        else:
            pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            pid = pid.rstrip("\x00")
            if name == "PARAM_REQUEST_READ" and m.param_index >= 0:
                wanted = names[m.param_index:m.param_index + 1]
            elif pid in self.params:
                wanted = [pid]
                if name == "PARAM_SET":
                    self.params[pid] = float(m.param_value)
            else:
                return  # unknown parameter: ArduPilot stays silent
        for pid in wanted:
            self.outbox.append(mavlink.MAVLink_param_value_message(
                pid.encode(), self.params[pid], mavlink.MAV_PARAM_TYPE_REAL32, len(names),
                names.index(pid)))

    def _command(self, m: Message, is_int: bool, t: float, s: V.VehicleState,
                 cmd: V.Command) -> int:
        c = m.command
        i = self.index
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = m.param1 >= 0.5
            if not arm and self.armed and s.airborne[i] and round(m.param2) != FORCE:
                self.text(mavlink.MAV_SEVERITY_CRITICAL, "Disarm: refused, flying")
                return mavlink.MAV_RESULT_FAILED  # ArduPlane: only forced (21196) in flight
            if arm and not self.armed and (t < self.ready_after or self.refuse_arm):
                self.text(mavlink.MAV_SEVERITY_CRITICAL, f"Arm: {self.refuse_arm}"
                          if self.refuse_arm else ARM_WAITING)
                return mavlink.MAV_RESULT_FAILED
            if arm and not self.armed:
                self.armed_at = t
            self.armed = arm
            if not self.armed:
                cmd.mode[i] = V.HOLD
                self.started = False
            elif self.custom_mode == self._modes[0]:
                self._takeoff(s, cmd)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_NAV_TAKEOFF and self.flavour == "px4":
            if not self.armed:
                self.text(mavlink.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            alt = m.z if is_int else m.param7
            if math.isfinite(alt):
                self.params["MIS_TAKEOFF_ALT"] = alt - self.geo.alt0 - self.home[2]
            self.custom_mode = PX4_TAKEOFF
            self._takeoff(s, cmd)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(m.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_DENIED
            custom = int(m.param2) if self.flavour == "ardupilot" else (
                (int(m.param2) << 16) | (int(m.param3) << 24))
            return mavlink.MAV_RESULT_ACCEPTED if self._set_mode(custom, s, cmd) \
                else mavlink.MAV_RESULT_DENIED
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = int(m.param1), m.param2
            if msg_id not in STREAMABLE:
                return mavlink.MAV_RESULT_DENIED
            if interval == 0:
                self.intervals[msg_id] = default_intervals(self.flavour).get(msg_id, math.inf)
            elif interval < 0:
                self.intervals[msg_id] = math.inf
            elif not math.isfinite(interval):
                return mavlink.MAV_RESULT_DENIED
            else:  # within a sane range: a 1e-45 us interval is not an endless loop
                self.intervals[msg_id] = min(max(interval * 1e-6, MIN_INTERVAL),
                                             MAX_INTERVAL)
            self.changed_intervals.append(msg_id)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(m.param1)
            if msg_id not in STREAMABLE and msg_id not in ON_REQUEST:
                return mavlink.MAV_RESULT_DENIED
            self.pending_requests.append(msg_id)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.pending_requests.append(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_GET_HOME_POSITION:
            self.pending_requests.append(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            # speed -1 or 0: unchanged
            return self._set_airspeed(m.param2, cmd) if m.param2 > 0 \
                else mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return mavlink.MAV_RESULT_ACCEPTED if self._set_mode(self._modes[1], s, cmd) \
                else mavlink.MAV_RESULT_DENIED
        if c == mavlink.MAV_CMD_DO_REPOSITION:
            if is_int:
                lat, lon = m.x * 1e-7, m.y * 1e-7
            else:
                lat, lon = m.param5, m.param6
            z = m.z if is_int else m.param7
            if is_int and m.frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                      mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                z += self.home_amsl  # above home (MAVProxy's guided)
            elif is_int and m.frame not in (mavlink.MAV_FRAME_GLOBAL,
                                            mavlink.MAV_FRAME_GLOBAL_INT):
                return mavlink.MAV_RESULT_DENIED  # terrain frames: no terrain here
            x, y, alt = self.geo.to_enu(lat, lon, z)
            if int(m.param2) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                self._set_mode(ARDUPLANE_GUIDED if self.flavour == "ardupilot"
                               else PX4_OFFBOARD_MAIN << 16, s, cmd)
            if m.param1 > 0:
                self.goto_speed = float(m.param1)
            self._go(V.GOTO, t, cmd, px=x, py=y, alt=alt)
            return mavlink.MAV_RESULT_ACCEPTED
        if c in (mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_GUIDED_CHANGE_HEADING,
                 mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE):
            return self._slew(m, is_int, s, cmd)
        self.stats.unsupported_commands += 1
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _slew(self, m: Message, is_int: bool, s: V.VehicleState, cmd: V.Command) -> int:
        """ArduPlane's GUIDED slew commands: airspeed, altitude, course."""
        if not self.guided:
            return mavlink.MAV_RESULT_FAILED
        i, c = self.index, m.command
        if c == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
            if int(m.param1) != SPEED_TYPE_AIRSPEED:
                return mavlink.MAV_RESULT_DENIED
            return self._set_airspeed(m.param2, cmd)
        if c == mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            z = m.z if is_int else m.param7
            frame = m.frame if is_int else mavlink.MAV_FRAME_GLOBAL
            if z in (0.0, -1.0):
                return mavlink.MAV_RESULT_DENIED
            if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
                cmd.alt_ref[i] = self._up_here(s, z)
            elif frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                cmd.alt_ref[i] = self._up_here(s, self.home_amsl + z)
            else:
                return mavlink.MAV_RESULT_DENIED
            return mavlink.MAV_RESULT_ACCEPTED
        if not 0.0 <= m.param2 < 360.0 or int(m.param1) not in (HEADING_TYPE_COG,
                                                                  HEADING_TYPE_HEADING):
            return mavlink.MAV_RESULT_DENIED
        cmd.mode[i], cmd.course[i] = V.COURSE, heading_from_yaw(math.radians(m.param2))
        cmd.accel[i] = max(m.param3, 0.05)  # ArduPlane's floor
        if self.armed:
            self.started = True  # an air start's gate opens on the first steering command
        if cmd.speed[i] <= 0:
            cmd.speed[i] = s.v[i]
        return mavlink.MAV_RESULT_ACCEPTED

    @property
    def takeoff_alt(self) -> float:
        return self.params["TKOFF_ALT" if self.flavour == "ardupilot" else "MIS_TAKEOFF_ALT"]

    def _takeoff(self, s: V.VehicleState, cmd: V.Command) -> None:
        """Roll and climb on the runway heading to the take-off altitude above home."""
        i = self.index
        if s.airborne[i]:
            self._hold(s, cmd)
            return
        cmd.mode[i] = V.TAKEOFF
        cmd.alt_ref[i] = self.home[2] + self.takeoff_alt
        cmd.speed[i] = self.params["AIRSPEED_CRUISE"]
        self.started = True
        self.text(mavlink.MAV_SEVERITY_INFO, f"Takeoff to {self.takeoff_alt:.0f}m")

    def _hold(self, s: V.VehicleState, cmd: V.Command) -> None:
        """Circle where it is (PX4: in AUTO.LOITER, as after a take-off)."""
        if self.flavour == "px4":
            self.custom_mode = PX4_HOLD
        self.loiter_here(s, cmd)

    def _set_mode(self, custom: int, s: V.VehicleState, cmd: V.Command) -> bool:
        if not self._mode_ok(custom):
            return False
        self.custom_mode = custom
        takeoff, rtl = self._modes
        if not self.armed:
            return True
        if custom == takeoff:
            self._takeoff(s, cmd)
        elif custom == rtl:
            self._rtl(s, cmd)
        elif (self.flavour == "ardupilot" or not self.guided) and self.started \
                and s.airborne[self.index]:
            # ArduPlane's GUIDED, LOITER, CIRCLE circle where it is; PX4's OFFBOARD waits
            # for its setpoints
            self.loiter_here(s, cmd)
        return True

    @property
    def _modes(self) -> tuple[int, int]:
        """This flavour's custom modes of take-off and return to launch."""
        if self.flavour == "ardupilot":
            return ARDUPLANE_TAKEOFF, ARDUPLANE_RTL
        return PX4_TAKEOFF, PX4_RTL

    def _set_airspeed(self, speed: float, cmd: V.Command) -> int:
        """Fly at ``speed`` (m/s of equivalent airspeed, as ArduPlane's DO_CHANGE_SPEED) from
        now on, if inside the airspeed band."""
        if not self.params["AIRSPEED_MIN"] <= speed <= self.params["AIRSPEED_MAX"]:
            return mavlink.MAV_RESULT_FAILED
        self.goto_speed = float(speed)
        cmd.speed[self.index] = self.goto_speed
        return mavlink.MAV_RESULT_ACCEPTED

    def _rtl(self, s: V.VehicleState, cmd: V.Command) -> None:
        i = self.index
        self._go(V.GOTO, 0.0, cmd, px=self.home[0], py=self.home[1], alt=s.alt[i])
        cmd.speed[i] = self.params["AIRSPEED_CRUISE"]

    def _setpoint(self, m: Message, local: bool, t: float, s: V.VehicleState,
                  cmd: V.Command) -> None:
        if not (self.guided and self.armed):
            return
        i = self.index
        if local:
            if m.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED,
                                          mavlink.MAV_FRAME_LOCAL_OFFSET_NED):
                self.stats.unsupported_commands += 1  # body frames: not flown
                return
            x, y, alt = self.home[0] + m.y, self.home[1] + m.x, self.home[2] - m.z
        else:
            frame = m.coordinate_frame
            if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
                amsl = m.alt
            elif frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                amsl = self.home_amsl + m.alt  # above home
            else:  # terrain frames: this simulator has no terrain
                self.stats.unsupported_commands += 1
                return
            x, y, alt = self.geo.to_enu(m.lat_int * 1e-7, m.lon_int * 1e-7, amsl)
        self.stats.setpoints += 1
        if m.type_mask & IGNORE_POS == IGNORE_POS:
            # velocity only: fly that velocity (its course, at its speed), where it is
            if m.type_mask & IGNORE_VEL == IGNORE_VEL:
                return  # nothing to fly
            ve, vn = m.vy, m.vx
            if math.hypot(ve, vn) > 0.1:
                cmd.mode[i], cmd.course[i] = V.COURSE, math.atan2(vn, ve)
                # a speed over the ground, not an airspeed: as the equivalent airspeed
                # that flies it here (cmd.speed is EAS)
                cmd.speed[i] = math.hypot(ve, vn) / float(eas2tas(self.geo.alt0 + s.alt[i]))
                cmd.accel[i] = GRAVITY
                cmd.alt_ref[i] = s.alt[i]
                self.last_setpoint = t
                if self.armed:
                    self.started = True
            return
        # The setpoint holds at the sender's time_boot_ms; map that onto this clock by the
        # least offset seen (the least latency), so transport delay does not lag the
        # reference (it matters at high speed-ups).
        self.gcs_offset = _least(self.gcs_offset, t - m.time_boot_ms * 1e-3)
        sync = self.sync_offsets.get(m.get_srcSystem())
        if sync is not None and 0.0 < self.gcs_offset - sync < GCS_RESTART:
            # TIMESYNC requests date the same clock, and many came first: their least
            # delay dates the first setpoints too (the start gate's included)
            self.gcs_offset = sync
        if not self.started and s.airborne[self.index]:
            self._catch_up(t, m.time_boot_ms * 1e-3, x, y, sync, s)
        t = min(t, m.time_boot_ms * 1e-3 + self.gcs_offset)
        w_ref = 0.0 if m.type_mask & IGNORE_YAW_RATE else -m.yaw_rate
        vx: float | None
        vy: float | None
        if not m.type_mask & IGNORE_VEL:
            vx, vy = m.vy, m.vx  # NED to ENU
        elif self._prev_position is not None and 0 < t - self._prev_position[2] <= 2.0:
            # position only (PX4 fixed-wing OFFBOARD): the reference's velocity and turn
            # rate from successive setpoints
            px, py, pt = self._prev_position
            vx, vy = (x - px) / (t - pt), (y - py) / (t - pt)
            if self._prev_velocity is not None and m.type_mask & IGNORE_YAW_RATE:
                pvx, pvy, pvt = self._prev_velocity
                turn = math.atan2(pvx * vy - pvy * vx, pvx * vx + pvy * vy)
                w_ref = turn / (t - pvt) if t > pvt else 0.0
            self._prev_velocity = (vx, vy, t)
        else:
            vx = vy = None
        self._prev_position = (x, y, t)
        self.last_setpoint = t
        if vx is None or (m.type_mask & IGNORE_VEL and math.hypot(vx, vy) < 1.0):
            # a position alone, or one that stands still: flown to and circled (ArduPlane)
            self._go(V.GOTO, t, cmd, px=x, py=y, alt=alt)
            return
        self._go(V.TRACK, t, cmd, px=x, py=y, alt=alt, vx=vx, vy=vy, w_ref=w_ref)

    def _catch_up(self, now: float, stamp: float, x: float, y: float, sync: float | None,
                  s: V.VehicleState) -> None:
        """An air start's gate. The vehicle waits at its start state (flying it, as far as
        the mission is concerned) for its first setpoint, whose position ``(x, y)`` holds
        from ``stamp`` (the sender's clock; dated by the ground station's clock as its
        TIMESYNC requests show it, when known). It goes on from there: moved along its
        start heading abreast of that position, plus what it flew while the setpoint was
        on its way. So neither the link's delay nor the ground station's start lead makes
        it start late or early; across track it is not moved. A setpoint more than
        ``MAX_CATCH_UP`` seconds of flight away along track opens the gate where the
        vehicle is."""
        i = self.index
        late = 0.0
        if sync is not None:
            late = min(max(now - (stamp + sync), 0.0), MAX_CATCH_UP)
        # along its ground track: the air velocity plus the wind
        gx = s.v[i] * math.cos(s.th[i]) + self.wind[0]
        gy = s.v[i] * math.sin(s.th[i]) + self.wind[1]
        speed = math.hypot(gx, gy)
        if speed < 1.0:
            return
        c, sn = gx / speed, gy / speed
        along = (x - s.x[i]) * c + (y - s.y[i]) * sn
        if abs(along) > MAX_CATCH_UP * speed:
            return
        along += speed * late
        s.x[i] += along * c
        s.y[i] += along * sn

    def _go(self, mode: int, t: float, cmd: V.Command, px: float, py: float, alt: float,
            vx: float = 0.0, vy: float = 0.0, w_ref: float = 0.0) -> None:
        i = self.index
        cmd.mode[i], cmd.px[i], cmd.py[i], cmd.alt_ref[i] = mode, px, py, alt
        cmd.vx[i], cmd.vy[i], cmd.w_ref[i], cmd.t_ref[i] = vx, vy, w_ref, t
        cmd.speed[i] = self.goto_speed
        self.last_setpoint = t
        if self.armed:
            self.started = True

    def loiter_here(self, s: V.VehicleState, cmd: V.Command) -> None:
        """Circle counter-clockwise, entering tangentially from the current position."""
        i, r = self.index, self.loiter_radius
        th = s.th[i]
        cmd.mode[i] = V.LOITER
        cmd.cx[i], cmd.cy[i] = s.x[i] - r * math.sin(th), s.y[i] + r * math.cos(th)
        cmd.radius[i], cmd.turn[i] = r, 1.0
        cmd.alt_ref[i] = s.alt[i]

    def supervise(self, t: float, s: V.VehicleState, cmd: V.Command) -> None:
        """Timeouts and arrival: called once per simulation tick."""
        i = self.index
        if self.flavour == "px4" and self.armed and not s.airborne[i] \
                and cmd.mode[i] != V.TAKEOFF and self.armed_at is not None \
                and t - self.armed_at > PX4_AUTO_DISARM:
            self.armed = self.started = False
            self.text(mavlink.MAV_SEVERITY_INFO, "Disarmed by auto preflight disarming")
        if not self.armed or not self.started:
            cmd.mode[i] = V.HOLD
            return
        mode = cmd.mode[i]
        if mode == V.TAKEOFF and s.airborne[i] and s.alt[i] >= cmd.alt_ref[i] - 1.0:
            self.text(mavlink.MAV_SEVERITY_INFO, "Takeoff complete")
            self._hold(s, cmd)
        elif mode == V.TRACK and self.last_setpoint is not None \
                and t - self.last_setpoint > self.timeout:
            self.loiter_here(s, cmd)
        elif mode == V.GOTO and math.hypot(cmd.px[i] - s.x[i], cmd.py[i] - s.y[i]) \
                < WP_RADIUS:
            # arrived: circle the target point, as ArduPlane does
            cmd.mode[i], cmd.cx[i], cmd.cy[i] = V.LOITER, cmd.px[i], cmd.py[i]
            cmd.radius[i], cmd.turn[i] = self.loiter_radius, 1.0

    # -- outgoing ----------------------------------------------------------------------
    def _climb(self, t: float, alt: float) -> float:
        """Vertical speed (m/s, up) from the altitude's change since the last sample."""
        last = self._last_alt
        if last is None or t - last[0] >= 0.05:
            rate = 0.0 if last is None or t <= last[0] else (alt - last[1]) / (t - last[0])
            self._last_alt = (t, alt)
            self._climb_rate = rate
        return self._climb_rate


    def telemetry(self, msg_id: int, t: float, boot_ms: int, s: V.VehicleState,
                  errors: int, rng_noise: tuple[float, float],
                  wind: tuple[float, float] = (0.0, 0.0)) -> Message:
        i = self.index
        x, y = s.x[i] + rng_noise[0], s.y[i] + rng_noise[1]
        alt, th, v, w = s.alt[i], s.th[i], s.v[i], s.w[i]
        yaw = yaw_from_heading(th)
        # ground velocity: the air velocity plus the wind, once in the air
        we, wn = wind if s.airborne[i] else (0.0, 0.0)
        ve, vn = v * math.cos(th) + we, v * math.sin(th) + wn
        climb = self._climb(t, alt)
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt_amsl = self.geo.to_int(x, y, alt)
            cog = round(math.degrees(math.atan2(ve, vn)) % 360 * 100) % 36000
            return mavlink.MAVLink_gps_raw_int_message(
                boot_ms * 1000, mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, round(alt_amsl * 1000),
                80, 120, round(math.hypot(ve, vn) * 100), cog, 12)
        if msg_id == mavlink.MAVLINK_MSG_ID_WIND:  # ArduPilot: where it blows from, deg
            speed = math.hypot(*wind)
            return mavlink.MAVLink_wind_message(
                math.degrees(math.atan2(-wind[0], -wind[1])) % 360.0 if speed else 0.0,
                speed, 0.0)
        if msg_id == mavlink.MAVLINK_MSG_ID_WIND_COV:  # PX4: the air's velocity, NED
            return mavlink.MAVLink_wind_cov_message(
                int(boot_ms * 1000), wind[1], wind[0], 0.0, 0.1, 0.1,
                self.geo.to_geodetic(x, y, alt)[2], 0.3, 0.3)
        if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return mavlink.MAVLink_extended_sys_state_message(
                mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_IN_AIR
                if s.airborne[i] else mavlink.MAV_LANDED_STATE_ON_GROUND)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            return mavlink.MAVLink_system_time_message(int(time.time() * 1e6), boot_ms)
        if msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            return mavlink.MAVLink_mission_current_message(self.mission_current)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            ap = self.flavour == "ardupilot"
            return mavlink.MAVLink_autopilot_version_message(
                CAPABILITIES, (4 << 24) | (5 << 16) if ap else (1 << 24) | (14 << 16), 0, 0, 0,
                list(b"phantom\0"), [0] * 8, [0] * 8, 0, 0, self.sysid)
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            if self.guided:
                base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            return mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_FIXED_WING,
                mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if self.flavour == "ardupilot"
                else mavlink.MAV_AUTOPILOT_PX4, base, self.custom_mode,
                mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY, 3)
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt_amsl = self.geo.to_int(x, y, alt)
            return mavlink.MAVLink_global_position_int_message(
                boot_ms, lat, lon, round(alt_amsl * 1000),
                round((alt_amsl - self.home_amsl) * 1000),
                round(vn * 100), round(ve * 100), round(-climb * 100),
                round(math.degrees(yaw) % 360 * 100) % 36000)
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mavlink.MAVLink_local_position_ned_message(
                boot_ms, y - self.home[1], x - self.home[0], self.home[2] - alt, vn, ve, -climb)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            roll = math.atan(v * w / GRAVITY)  # coordinated turn, banked left for w > 0
            return mavlink.MAVLink_attitude_message(boot_ms, -roll, 0.0, yaw, 0.0, 0.0, -w)
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            amsl = self.geo.to_geodetic(x, y, alt)[2]  # the same AMSL as the GPS
            return mavlink.MAVLink_vfr_hud_message(
                v / float(eas2tas(amsl)),  # equivalent airspeed, as ArduPlane's
                math.hypot(ve, vn), round(math.degrees(yaw)) % 360,
                60 if self.armed and (s.airborne[i] or v > 0) else 0, amsl, climb)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            fence = mavlink.MAV_SYS_STATUS_GEOFENCE  # present, not enabled, not breached
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
                       | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
                       | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS
                       | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            health = sensors | (prearm if t >= self.ready_after else 0)
            return mavlink.MAVLink_sys_status_message(
                sensors | prearm | fence, sensors | prearm, health | fence, 150, 12600, 1000,
                95, 0,
                min(errors, 65535), 0, 0, 0, 0, 0, 0, 0)
        lat, lon, home_amsl = self.geo.to_int(*self.home)
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return mavlink.MAVLink_home_position_message(
                lat, lon, round(home_amsl * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0, boot_ms * 1000)
        return mavlink.MAVLink_gps_global_origin_message(lat, lon, round(home_amsl * 1000),
                                                         boot_ms * 1000)

