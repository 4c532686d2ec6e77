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
flies home and circles over it; MANUAL, STABILIZE, FBWA, FBWB and CRUISE (no pilot on the
sticks) fly straight and level; AUTO flies the uploaded mission (NAV_WAYPOINT, LOITER_UNLIM
/ _TURNS / _TIME, NAV_TAKEOFF, RTL, LAND, DO_CHANGE_SPEED; MISSION_ITEM_REACHED and
MISSION_CURRENT as it goes). Home is where it stands, or for an air start the ground below
where it booted.

The px4 flavour has PX4's lifecycle instead: it boots in AUTO.LOITER (Hold); arming is
allowed in any mode, and an armed vehicle still on the ground disarms itself after
``PX4_AUTO_DISARM`` seconds (COM_DISARM_PRFLT); MAV_CMD_NAV_TAKEOFF (param7 AMSL, or
MIS_TAKEOFF_ALT above home when NaN) switches to AUTO.TAKEOFF, climbs on the current heading
and then holds in AUTO.LOITER; OFFBOARD takes setpoints; AUTO.RTL flies home; AUTO.MISSION
flies the mission; NAV_LAND (AUTO.LAND) glides straight ahead to the ground, touches down
and disarms 2 s later; DO_ORBIT circles a point in Hold; DO_REPOSITION flies to a point in
Hold; the manual modes fly straight and level.

Parameters under the flavour's own names (:data:`PARAM_NAMES`), each one the simulator
flies by: take-off altitude, loiter radius, airspeed band and cruise, bank limit (it bounds
the turn rate), system id.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.frames import heading_from_yaw, yaw_from_heading
from mavlink_bridge.profiles import (
    ARDUPLANE_GUIDED,
    IGNORE_POS,
    IGNORE_VEL,
    IGNORE_YAW_RATE,
    PX4_AUTO_MAIN,
    PX4_LAND_SUB,
    PX4_LOITER_SUB,
    PX4_MANUAL_MAINS,
    PX4_MISSION_SUB,
    PX4_OFFBOARD_MAIN,
    PX4_RTL_SUB,
    PX4_TAKEOFF_SUB,
    px4_custom,
)
from mavlink_bridge.sim import vehicle as V
from planner.geodesy import Geodetic
from planner.guidance import eas2tas
from planner.model import GRAVITY

# ArduPlane mode numbers this simulator flies; PX4 main modes are in bits 16-23.
ARDUPLANE_MANUAL, ARDUPLANE_CIRCLE, ARDUPLANE_RTL, ARDUPLANE_LOITER = 0, 1, 11, 12
ARDUPLANE_TAKEOFF, ARDUPLANE_AUTO = 13, 10
# with no pilot on the sticks, these fly straight and level on the current heading
ARDUPLANE_STRAIGHT = (ARDUPLANE_MANUAL, 2, 5, 6, 7)  # MANUAL, STABILIZE, FBWA, FBWB, CRUISE
ARDUPLANE_MODES = (*ARDUPLANE_STRAIGHT, ARDUPLANE_CIRCLE, ARDUPLANE_AUTO, ARDUPLANE_RTL,
                   ARDUPLANE_LOITER, ARDUPLANE_TAKEOFF, ARDUPLANE_GUIDED)
HEADING_TYPE_COG, HEADING_TYPE_HEADING = 0, 1
SPEED_TYPE_AIRSPEED = 0
PX4_HOLD = px4_custom(PX4_AUTO_MAIN, PX4_LOITER_SUB)
PX4_TAKEOFF = px4_custom(PX4_AUTO_MAIN, PX4_TAKEOFF_SUB)
PX4_RTL = px4_custom(PX4_AUTO_MAIN, PX4_RTL_SUB)
PX4_MISSION = px4_custom(PX4_AUTO_MAIN, PX4_MISSION_SUB)
PX4_LAND = px4_custom(PX4_AUTO_MAIN, PX4_LAND_SUB)
LANDED_DISARM = 2.0  # s on the ground after a landing before disarming (COM_DISARM_LAND)
# The battery: a 3S LiPo of 5 Ah, 12.6 V full to 10.5 V empty; amperes drawn flying, armed on
# the ground, and disarmed; the level below which it warns (as BATT_LOW_MAH / BATT_LOW_VOLT)
BATTERY_MAH, CELLS, CELL_FULL, CELL_EMPTY = 5000.0, 3, 4.2, 3.5
BATTERY_AMPS = (10.0, 3.0, 0.5)
BATTERY_LOW = 0.2
PX4_AUTO_DISARM = 10.0  # s armed on the ground without a take-off (PX4's COM_DISARM_PRFLT)
ISA_T0, ISA_P0, ISA_LAPSE, GAS_R = 288.15, 101325.0, 0.0065, 287.053  # K, Pa, K/m, J/(kg K)
# HIGHRES_IMU's fields_updated: accelerations and rates (bits 0-5), absolute and
# differential pressure, pressure altitude and temperature (bits 9-12); no magnetometer
HIGHRES_FIELDS = 0b1_1110_0011_1111
RANGE_CM = (0, 10000)  # the rangefinder's span (SIH's: 0-100 m); beyond it, max + 1 cm


def isa(amsl: float) -> tuple[float, float, float]:
    """Pressure (Pa), density (kg/m^3) and temperature (K) of the ISA troposphere."""
    temp = ISA_T0 - ISA_LAPSE * min(amsl, 11000.0)
    pressure = ISA_P0 * (temp / ISA_T0) ** (GRAVITY / (GAS_R * ISA_LAPSE))
    return pressure, pressure / (GAS_R * temp), temp


def quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """The NED attitude (w, x, y, z) of Euler angles (rad, ZYX)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
# The parameters the simulator flies by, by what they do: (ArduPlane name, PX4 name)
PARAM_NAMES: dict[str, tuple[str | None, str | None]] = {
    "takeoff_alt": ("TKOFF_ALT", "MIS_TAKEOFF_ALT"),  # m above home
    "loiter_radius": ("WP_LOITER_RAD", "NAV_LOITER_RAD"),  # m
    "airspeed_min": ("AIRSPEED_MIN", "FW_AIRSPD_MIN"),  # m/s, equivalent airspeed
    "airspeed_cruise": ("AIRSPEED_CRUISE", "FW_AIRSPD_TRIM"),
    "airspeed_max": ("AIRSPEED_MAX", "FW_AIRSPD_MAX"),
    "bank_max": ("ROLL_LIMIT_DEG", "FW_R_LIM"),  # degrees: bounds the turn rate
    "sysid": ("SYSID_THISMAV", "MAV_SYS_ID"),
    "heading_p": ("GUIDED_P", None),  # ArduPlane GUIDED heading hold, centideg per rad
    "disarm_preflight": (None, "COM_DISARM_PRFLT"),  # s armed on the ground, then disarm
}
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
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
# the wind estimate, as each autopilot publishes it: ArduPilot's WIND, PX4's WIND_COV
WIND_MESSAGE = {"ardupilot": mavlink.MAVLINK_MSG_ID_WIND, "px4": mavlink.MAVLINK_MSG_ID_WIND_COV}
WIND_INTERVAL = 1.0
# sent when a ground station asks (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, a data stream):
# the attitude as a quaternion, the altitudes, and the IMU, from the model's state and rates
ON_ASKING = {mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_ALTITUDE,
             mavlink.MAVLINK_MSG_ID_SCALED_IMU, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
             mavlink.MAVLINK_MSG_ID_RAW_IMU, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE,
             mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR}
# streamed unasked besides the common ones, as ArduPlane 4.7 SITL and PX4 1.16 SIH stream
# them (here at a second or a quarter of one: theirs are 1 Hz and 10-50 Hz)
FLAVOUR_INTERVALS = {
    "ardupilot": {mavlink.MAVLINK_MSG_ID_WIND: 1.0, mavlink.MAVLINK_MSG_ID_RAW_IMU: 1.0,
                  mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0},
    "px4": {mavlink.MAVLINK_MSG_ID_WIND_COV: 1.0,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.25,
            mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 0.25, mavlink.MAVLINK_MSG_ID_ODOMETRY: 0.25,
            mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
            mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 1.0},
}
# what each streams when asked (measured there): ArduPlane has no ALTITUDE, WIND_COV,
# ODOMETRY or rangefinder (DISTANCE_SENSOR: SIH has one); PX4 no WIND and no RAW_IMU
STREAMABLE = {
    "ardupilot": set(DEFAULT_INTERVALS) | {mavlink.MAVLINK_MSG_ID_WIND} | ON_ASKING - {
        mavlink.MAVLINK_MSG_ID_ALTITUDE, mavlink.MAVLINK_MSG_ID_ODOMETRY,
        mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR},
    "px4": set(DEFAULT_INTERVALS) | {mavlink.MAVLINK_MSG_ID_WIND_COV} | ON_ASKING - {
        mavlink.MAVLINK_MSG_ID_RAW_IMU},
}
# how each refuses a message it has not got: (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE)
NO_SUCH_MESSAGE = {"ardupilot": (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_FAILED),
                   "px4": (mavlink.MAV_RESULT_FAILED, mavlink.MAV_RESULT_DENIED)}
PX4_MAIN_MODES = range(1, 9)  # MANUAL .. RATTITUDE: another main mode is ignored (ACCEPTED)


def default_intervals(flavour: str) -> dict[int, float]:
    return DEFAULT_INTERVALS | FLAVOUR_INTERVALS[flavour]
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
# ArduPilot's streams (REQUEST_DATA_STREAM ids), with the messages of each this simulator
# sends; MAV_DATA_STREAM_ALL (0) is all of them
DATA_STREAMS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (mavlink.MAVLINK_MSG_ID_RAW_IMU,
                                          mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT),
    mavlink.MAV_DATA_STREAM_POSITION: (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, mavlink.MAVLINK_MSG_ID_WIND,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
}
_ADDRESSED = frozenset(("REQUEST_DATA_STREAM", "COMMAND_LONG", "COMMAND_INT",
                        "SET_POSITION_TARGET_GLOBAL_INT",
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
                 airspeeds: tuple[float, float, float] = (0.0, 0.0, math.inf),
                 bank_max: float = 45.0) -> None:
        self.index, self.id, self.sysid, self.ch, self.geo = index, ident, sysid, channel, geo
        self.gcs_sysid, self.flavour, self.timeout = gcs_sysid, flavour, timeout
        self.home = home  # ENU (x, y, alt above origin) of the local NED origin
        self.ready_after, self.refuse_arm = ready_after, refuse_arm
        # the parameters this simulator flies by, under the flavour's own names
        values = {"takeoff_alt": takeoff_alt, "loiter_radius": loiter_radius,
                  "airspeed_min": airspeeds[0], "airspeed_cruise": airspeeds[1],
                  "airspeed_max": airspeeds[2], "bank_max": bank_max,
                  "sysid": float(sysid), "heading_p": 100.0 * V.GUIDED_P,
                  "disarm_preflight": PX4_AUTO_DISARM}
        column = 0 if flavour == "ardupilot" else 1
        self.params: dict[str, float] = {
            names[column]: values[role] for role, names in PARAM_NAMES.items()
            if names[column] is not None}
        self.params_changed = True  # the server applies what changes how it flies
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
        # AUTO: what the current mission item waits for: ("goto"|"takeoff"|"hold", until)
        self.auto: tuple[str, float] | None = None
        self.landed_at: float | None = None  # touchdown time of a landing
        self.landing = False
        self.consumed_mah = 0.0  # drawn from the battery so far
        self._battery_t: float | None = None
        self._battery_warned = False
        self._last_alt: tuple[float, float] | None = None  # (t, alt) for vertical speed
        self._climb_rate = 0.0
        self.pending_requests: list[int] = []
        self.changed_intervals: list[int] = []
        self.unix = time.time  # the Unix clock its SYSTEM_TIME reports (lockstep: the steps')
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

    def _param_name(self, role: str) -> str:
        name = PARAM_NAMES[role][0 if self.flavour == "ardupilot" else 1]
        assert name is not None
        return name

    def param(self, role: str) -> float:
        """A parameter by what it does (:data:`PARAM_NAMES`), under this flavour's name."""
        return self.params[self._param_name(role)]

    @property
    def loiter_radius(self) -> float:
        return self.param("loiter_radius")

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
        return main == PX4_OFFBOARD_MAIN or main in PX4_MANUAL_MAINS or (
            main == PX4_AUTO_MAIN and (custom >> 24) & 0xFF in (
                0, PX4_LOITER_SUB, PX4_RTL_SUB, PX4_TAKEOFF_SUB, PX4_MISSION_SUB, PX4_LAND_SUB))

    def _kind(self, custom: int) -> str:
        """What a custom mode flies: straight, auto (the mission), land, or other."""
        if self.flavour == "ardupilot":
            return ("straight" if custom in ARDUPLANE_STRAIGHT else
                    "auto" if custom == ARDUPLANE_AUTO else "other")
        if (custom >> 16) & 0xFF in PX4_MANUAL_MAINS:
            return "straight"
        return {PX4_MISSION: "auto", PX4_LAND: "land"}.get(custom, "other")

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
            try:
                result = self._command(msg, name == "COMMAND_INT", t, s, cmd)
            except (ValueError, OverflowError):  # NaN or infinite where a number is due
                result = mavlink.MAV_RESULT_DENIED  # "supported, invalid parameters"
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
        elif name == "REQUEST_DATA_STREAM" and self.flavour == "ardupilot":
            self._data_stream(msg)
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
        list, download, upload, clear, set current. Items are kept for the run; AUTO flies
        the mission, fences and rally points are kept, not enforced."""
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

    def _data_stream(self, m: Message) -> None:
        """ArduPilot's REQUEST_DATA_STREAM (MAVProxy and Mission Planner set their rates
        with it): a stream's messages at ``req_message_rate`` Hz, or stopped."""
        ids = [i for k, v in DATA_STREAMS.items() if m.req_stream_id in (0, k) for i in v]
        for msg_id in ids:
            if m.start_stop and m.req_message_rate > 0:
                self.intervals[msg_id] = min(max(1.0 / m.req_message_rate, MIN_INTERVAL),
                                             MAX_INTERVAL)
            else:
                self.intervals[msg_id] = math.inf
            self.changed_intervals.append(msg_id)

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
                    self.params_changed = True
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
            if not arm and self.armed and s.airborne[i] and m.param2 != FORCE:
                if self.flavour == "px4":
                    self.text(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                    return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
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
            # AUTO.TAKEOFF, armed or not (PX4: it takes off once armed)
            alt = m.z if is_int else m.param7
            if math.isfinite(alt):
                self.params["MIS_TAKEOFF_ALT"] = alt - self.home_amsl
            else:
                self.text(mavlink.MAV_SEVERITY_INFO, "Using default takeoff altitude: "
                          f"{self.takeoff_alt:.1f} m")
            self.custom_mode = PX4_TAKEOFF
            if self.armed:
                self._takeoff(s, cmd)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(m.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_DENIED
            return self._do_set_mode(m, s, cmd)
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = int(m.param1), m.param2
            if msg_id not in STREAMABLE[self.flavour]:
                if self.flavour == "ardupilot":
                    self.text(mavlink.MAV_SEVERITY_INFO,
                              f"No ap_message for mavlink id ({msg_id})")
                return NO_SUCH_MESSAGE[self.flavour][0]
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
            if msg_id not in STREAMABLE[self.flavour] and msg_id not in ON_REQUEST:
                return NO_SUCH_MESSAGE[self.flavour][1]
            if msg_id == mavlink.MAVLINK_MSG_ID_WIND_COV and not s.airborne[i]:
                return mavlink.MAV_RESULT_DENIED  # PX4: no wind estimate on the ground
            self.pending_requests.append(msg_id)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.pending_requests.append(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_GET_HOME_POSITION:
            self.pending_requests.append(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_NAV_TAKEOFF:
            # ArduPlane takes off only as a QuadPlane (FAILED here); a COMMAND_INT's frame
            # must be LOCAL_OFFSET_NED, where it converts a COMMAND_LONG's (else DENIED)
            return mavlink.MAV_RESULT_DENIED if is_int and m.frame \
                != mavlink.MAV_FRAME_LOCAL_OFFSET_NED else mavlink.MAV_RESULT_FAILED
        if c == mavlink.MAV_CMD_NAV_LOITER_UNLIM and self.flavour == "ardupilot":
            return mavlink.MAV_RESULT_ACCEPTED if self._set_mode(ARDUPLANE_LOITER, s, cmd) \
                else mavlink.MAV_RESULT_FAILED
        if c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if self.flavour == "ardupilot" and self.custom_mode not in (ARDUPLANE_GUIDED,
                                                                        ARDUPLANE_AUTO):
                return mavlink.MAV_RESULT_FAILED  # ArduPlane: only in GUIDED or AUTO
            # speed -1 or 0: unchanged
            return self._set_airspeed(m.param2, cmd) if m.param2 > 0 \
                else mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_NAV_LAND and self.flavour == "px4":
            # PX4's AUTO.LAND (ArduPlane lands only from a mission: UNSUPPORTED, below)
            if not self._set_mode(PX4_LAND, s, cmd):
                return mavlink.MAV_RESULT_DENIED
            self.text(mavlink.MAV_SEVERITY_INFO, "Landing at current position")
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_ORBIT and self.flavour == "px4":
            return self._orbit(m, is_int, s, cmd)
        if c == mavlink.MAV_CMD_MISSION_START:
            if self.flavour == "ardupilot" and (m.param1 != 0 or m.param2 != 0):
                return mavlink.MAV_RESULT_DENIED  # ArduPlane: first/last item unsupported
            if not self.missions[0]:
                if self.flavour == "px4":
                    self.text(mavlink.MAV_SEVERITY_CRITICAL,
                              "Mission start denied! No valid mission")
                    return mavlink.MAV_RESULT_DENIED
                # ArduPlane: AUTO, at once done, and RTL
                self.text(mavlink.MAV_SEVERITY_INFO, "Mission complete, changing mode to RTL")
                return mavlink.MAV_RESULT_ACCEPTED if self._set_mode(ARDUPLANE_RTL, s, cmd) \
                    else mavlink.MAV_RESULT_FAILED
            self.mission_current = int(m.param1) if m.param1 > 0 else self.mission_current
            auto = ARDUPLANE_AUTO if self.flavour == "ardupilot" else PX4_MISSION
            return mavlink.MAV_RESULT_ACCEPTED if self._set_mode(auto, s, cmd) \
                else mavlink.MAV_RESULT_DENIED
        if c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not self._set_mode(self._modes[1], s, cmd):
                return mavlink.MAV_RESULT_DENIED
            if self.flavour == "px4":
                self.text(mavlink.MAV_SEVERITY_INFO, "Returning to launch")
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_REPOSITION:
            if not is_int and self.flavour == "ardupilot":
                self.stats.unsupported_commands += 1
                return mavlink.MAV_RESULT_UNSUPPORTED  # ArduPlane: COMMAND_INT only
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
            change = int(m.param2) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
            if self.flavour == "ardupilot" and not change and not self.guided:
                return mavlink.MAV_RESULT_FAILED  # ArduPlane: in GUIDED, or told to enter it
            if change:
                # ArduPlane: GUIDED to the point; PX4: Hold (AUTO.LOITER) at the point
                self._set_mode(ARDUPLANE_GUIDED if self.flavour == "ardupilot"
                               else PX4_HOLD, s, cmd)
            if m.param1 > 0:
                self.goto_speed = float(m.param1)
            self._go(V.GOTO, t, cmd, px=x, py=y, alt=alt)
            return mavlink.MAV_RESULT_ACCEPTED
        if c in (mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_GUIDED_CHANGE_HEADING,
                 mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE) and self.flavour == "ardupilot":
            return self._slew(m, is_int, s, cmd)
        if c == mavlink.MAV_CMD_DO_SET_HOME:
            return self._set_home(m, is_int, s)
        answer = self._refusal(c, s)
        if answer is None:
            self.stats.unsupported_commands += 1
            return mavlink.MAV_RESULT_UNSUPPORTED
        return answer

    def _do_set_mode(self, m: Message, s: V.VehicleState, cmd: V.Command) -> int:
        """DO_SET_MODE as each autopilot answers it: ArduPlane refuses a mode it has not
        got (FAILED, "No such mode N"); PX4 ignores an unknown main mode (ACCEPTED, no
        change) and refuses an unknown AUTO sub-mode (TEMPORARILY_REJECTED)."""
        if self.flavour == "ardupilot":
            custom = int(m.param2)
            if not self._mode_ok(custom):
                self.text(mavlink.MAV_SEVERITY_WARNING, f"No such mode {custom}")
                return mavlink.MAV_RESULT_FAILED
        else:
            main, sub = int(m.param2), int(m.param3)
            custom = (main << 16) | (sub << 24)
            if main not in PX4_MAIN_MODES:
                return mavlink.MAV_RESULT_ACCEPTED
            if main == PX4_AUTO_MAIN and not self._mode_ok(custom):
                self.text(mavlink.MAV_SEVERITY_CRITICAL, "Unsupported auto mode")
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        return mavlink.MAV_RESULT_ACCEPTED if self._set_mode(custom, s, cmd) \
            else mavlink.MAV_RESULT_DENIED

    def _set_home(self, m: Message, is_int: bool, s: V.VehicleState) -> int:
        """DO_SET_HOME: here (param1 1), or the given point (AMSL); ACCEPTED, as both
        autopilots answer. RTL, HOME_POSITION and the altitude above home follow it."""
        i = self.index
        if m.param1 >= 0.5:
            self.home = (float(s.x[i]), float(s.y[i]), float(s.alt[i]))
        else:
            lat, lon = (m.x * 1e-7, m.y * 1e-7) if is_int else (m.param5, m.param6)
            z = m.z if is_int else m.param7
            if not all(math.isfinite(v) for v in (lat, lon, z)) or not (
                    -90 <= lat <= 90 and -180 <= lon <= 180):
                return mavlink.MAV_RESULT_DENIED
            self.home = self.geo.to_enu(lat, lon, z)
        return mavlink.MAV_RESULT_ACCEPTED

    def _refusal(self, c: int, s: V.VehicleState) -> int | None:
        """How each autopilot turns down what it parses but this simulator does not fly
        (as measured on ArduPlane 4.7 SITL and PX4 1.16 SIH); None: unsupported."""
        ardupilot = self.flavour == "ardupilot"
        if c == mavlink.MAV_CMD_PREFLIGHT_CALIBRATION:
            if self.armed:
                if ardupilot:
                    self.text(mavlink.MAV_SEVERITY_CRITICAL, "Disarm to allow calibration")
                    return mavlink.MAV_RESULT_FAILED
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            return None if ardupilot else mavlink.MAV_RESULT_ACCEPTED  # nothing to do
        if c == mavlink.MAV_CMD_DO_FLIGHTTERMINATION:
            if ardupilot:
                self.text(mavlink.MAV_SEVERITY_CRITICAL,
                          "AFS not enabled, can't terminate the vehicle")
                return mavlink.MAV_RESULT_FAILED
            return mavlink.MAV_RESULT_DENIED
        if ardupilot and c == mavlink.MAV_CMD_DO_MOTOR_TEST:
            return mavlink.MAV_RESULT_FAILED  # no motors to test on a plane without Q
        if ardupilot and c == mavlink.MAV_CMD_DO_SET_SERVO:
            return mavlink.MAV_RESULT_ACCEPTED  # a servo output no one reads here
        return None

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
        return self.param("takeoff_alt")

    def _takeoff(self, s: V.VehicleState, cmd: V.Command) -> None:
        """Roll and climb on the runway heading to the take-off altitude above home."""
        i = self.index
        if s.airborne[i]:
            self._hold(s, cmd)
            return
        cmd.mode[i] = V.TAKEOFF
        cmd.alt_ref[i] = self.home[2] + self.takeoff_alt
        cmd.speed[i] = self.param("airspeed_cruise")
        self.started = True
        self.text(mavlink.MAV_SEVERITY_INFO, f"Takeoff to {self.takeoff_alt:.0f}m")

    def _hold(self, s: V.VehicleState, cmd: V.Command) -> None:
        """Circle where it is (PX4: in AUTO.LOITER, as after a take-off)."""
        if self.flavour == "px4":
            self.custom_mode = PX4_HOLD
        self.loiter_here(s, cmd)

    def _set_mode(self, custom: int, s: V.VehicleState, cmd: V.Command) -> bool:
        if not self._mode_ok(custom):
            self.text(mavlink.MAV_SEVERITY_WARNING, "Flight mode change failed")
            return False
        self.custom_mode = custom
        self.auto = None
        takeoff, rtl = self._modes
        if not self.armed:
            return True
        kind = self._kind(custom)
        if kind == "straight" and self.started and s.airborne[self.index]:
            i = self.index
            cmd.mode[i], cmd.alt_ref[i] = V.STRAIGHT, s.alt[i]
        elif kind == "auto":
            self._auto_start(s, cmd)
        elif kind == "land":
            self._land(s, cmd)
        elif custom == takeoff:
            self._takeoff(s, cmd)
        elif custom == rtl:
            self._rtl(s, cmd)
        elif (self.flavour == "ardupilot" or not self.guided) and self.started \
                and s.airborne[self.index]:
            # ArduPlane's GUIDED, LOITER, CIRCLE circle where it is; PX4's OFFBOARD waits
            # for its setpoints
            self.loiter_here(s, cmd)
        return True

    # -- AUTO: flying the uploaded mission --------------------------------------------
    def _item_target(self, it: Message, s: V.VehicleState) -> tuple[float, float, float]:
        """A mission item's position (ENU x, y, alt above the origin): lat/lon 0/0 is where
        the vehicle is; altitude by the item's frame (AMSL, or above home; terrain frames
        as above home: there is no terrain here); 0 keeps the current altitude."""
        i = self.index
        if it.x == 0 and it.y == 0:
            x, y = float(s.x[i]), float(s.y[i])
        else:
            x, y, _ = self.geo.to_enu(it.x * 1e-7, it.y * 1e-7, self.home_amsl)
        if it.z == 0 and it.command != mavlink.MAV_CMD_NAV_LAND:
            return x, y, float(s.alt[i])
        amsl = it.z if it.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT) \
            else self.home_amsl + it.z
        return x, y, self._up_here(s, amsl)

    def _auto_start(self, s: V.VehicleState, cmd: V.Command) -> None:
        """Enter AUTO: fly the mission from its current item (ArduPilot's item 0 is home)."""
        if self.flavour == "ardupilot" and self.mission_current == 0:
            self.mission_current = 1
        self._auto_item(s, cmd, 0.0)

    def _auto_item(self, s: V.VehicleState, cmd: V.Command, t: float) -> None:
        """Start the current item; DO_ items act and move on at once."""
        items, i = self.missions[0], self.index
        while self.mission_current < len(items):
            it = items[self.mission_current]
            c = it.command
            if c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                if it.param2 > 0:
                    self._set_airspeed(it.param2, cmd)
                self._auto_next(s, cmd, t, reached=False)
                return
            x, y, alt = self._item_target(it, s)
            if c == mavlink.MAV_CMD_NAV_WAYPOINT:
                self._go(V.GOTO, t, cmd, px=x, py=y, alt=alt)
                self.auto = ("goto", math.inf)
            elif c in (mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TURNS,
                       mavlink.MAV_CMD_NAV_LOITER_TIME):
                radius = abs(it.param3) or self.loiter_radius
                cmd.mode[i], cmd.cx[i], cmd.cy[i], cmd.alt_ref[i] = V.LOITER, x, y, alt
                cmd.radius[i], cmd.turn[i] = radius, -1.0 if it.param3 < 0 else 1.0
                speed = max(float(s.v[i]), 1.0)
                lap = 2.0 * math.pi * radius / speed
                until = (math.inf if c == mavlink.MAV_CMD_NAV_LOITER_UNLIM else
                         t + it.param1 * lap if c == mavlink.MAV_CMD_NAV_LOITER_TURNS
                         else t + it.param1)
                self.auto = ("hold", until)
            elif c == mavlink.MAV_CMD_NAV_TAKEOFF:
                if s.airborne[i] and s.alt[i] >= alt - 1.0:
                    self._auto_next(s, cmd, t)
                    return
                self.params[self._param_name("takeoff_alt")] = max(alt - self.home[2], 5.0)
                self._takeoff(s, cmd)
                self.auto = ("takeoff", math.inf)
            elif c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._rtl(s, cmd)
                self.auto = None
            elif c == mavlink.MAV_CMD_NAV_LAND:
                self._land(s, cmd)
                self.auto = None
            else:  # not flown by this simulator: skipped
                self.mission_current += 1
                continue
            return
        self.auto = None
        self.text(mavlink.MAV_SEVERITY_INFO, "Mission complete")
        self.loiter_here(s, cmd)

    def _auto_next(self, s: V.VehicleState, cmd: V.Command, t: float,
                   reached: bool = True) -> None:
        if reached:
            self.outbox.append(mavlink.MAVLink_mission_item_reached_message(
                self.mission_current))
            self.text(mavlink.MAV_SEVERITY_INFO, f"Reached waypoint #{self.mission_current}")
        self.mission_current += 1
        self.outbox.append(mavlink.MAVLink_mission_current_message(self.mission_current))
        self._auto_item(s, cmd, t)

    def _land(self, s: V.VehicleState, cmd: V.Command) -> None:
        """Land straight ahead: the course held, the approach airspeed (the band's low end
        plus a tenth), down to home's altitude at the vehicle's climb rate."""
        i = self.index
        if not s.airborne[i]:
            return
        cmd.mode[i], cmd.course[i] = V.COURSE, math.atan2(
            s.v[i] * math.sin(s.th[i]) + self.wind[1], s.v[i] * math.cos(s.th[i]) + self.wind[0])
        cmd.speed[i] = 1.1 * self.param("airspeed_min")
        cmd.accel[i], cmd.alt_ref[i] = GRAVITY, self.home[2]
        self.landing, self.started = True, True
        self.text(mavlink.MAV_SEVERITY_INFO, "Landing")

    def _orbit(self, m: Message, is_int: bool, s: V.VehicleState, cmd: V.Command) -> int:
        """PX4's DO_ORBIT: circle a point (param1 radius, positive clockwise; the centre
        where the vehicle is when not given), in Hold."""
        i = self.index
        lat, lon = (m.x * 1e-7, m.y * 1e-7) if is_int else (m.param5, m.param6)
        if (is_int and m.x == 0 and m.y == 0) or not (math.isfinite(lat) and math.isfinite(lon)):
            x, y = float(s.x[i]), float(s.y[i])
        else:
            x, y, _ = self.geo.to_enu(lat, lon, self.home_amsl)
        z = m.z if is_int else m.param7
        alt = self._up_here(s, z) if math.isfinite(z) and z != 0 else float(s.alt[i])
        radius = m.param1 if math.isfinite(m.param1) and m.param1 != 0 else self.loiter_radius
        if not self.armed or not s.airborne[i]:
            return mavlink.MAV_RESULT_ACCEPTED  # PX4 on the ground: accepted, nothing done
        self.custom_mode, self.auto = PX4_HOLD, None
        cmd.mode[i], cmd.cx[i], cmd.cy[i], cmd.alt_ref[i] = V.LOITER, x, y, alt
        cmd.radius[i], cmd.turn[i] = abs(radius), -1.0 if radius > 0 else 1.0
        self.started = True
        return mavlink.MAV_RESULT_ACCEPTED

    @property
    def _modes(self) -> tuple[int, int]:
        """This flavour's custom modes of take-off and return to launch."""
        if self.flavour == "ardupilot":
            return ARDUPLANE_TAKEOFF, ARDUPLANE_RTL
        return PX4_TAKEOFF, PX4_RTL

    def _set_airspeed(self, speed: float, cmd: V.Command) -> int:
        """Fly at ``speed`` (m/s of equivalent airspeed, as ArduPlane's DO_CHANGE_SPEED) from
        now on, if inside the airspeed band."""
        if not self.param("airspeed_min") <= speed <= self.param("airspeed_max"):
            return mavlink.MAV_RESULT_FAILED
        self.goto_speed = float(speed)
        cmd.speed[self.index] = self.goto_speed
        return mavlink.MAV_RESULT_ACCEPTED

    def _rtl(self, s: V.VehicleState, cmd: V.Command) -> None:
        i = self.index
        self._go(V.GOTO, 0.0, cmd, px=self.home[0], py=self.home[1], alt=s.alt[i])
        cmd.speed[i] = self.param("airspeed_cruise")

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

    def _battery(self, t: float, s: V.VehicleState) -> None:
        """Drain the battery by what the vehicle draws (flying, armed, idle)."""
        last, self._battery_t = self._battery_t, t
        if last is None or t <= last:
            return
        self.consumed_mah = min(self.consumed_mah + self._amps(s) * (t - last) / 3.6,
                                BATTERY_MAH)
        if not self._battery_warned and self.remaining < BATTERY_LOW:
            self._battery_warned = True
            self.text(mavlink.MAV_SEVERITY_WARNING, f"Battery 1 is low {self.volts:.2f}V used "
                      f"{self.consumed_mah:.0f} mAh")

    @property
    def remaining(self) -> float:
        return 1.0 - self.consumed_mah / BATTERY_MAH

    @property
    def volts(self) -> float:
        return CELLS * (CELL_EMPTY + (CELL_FULL - CELL_EMPTY) * self.remaining)

    def _amps(self, s: V.VehicleState) -> float:
        return BATTERY_AMPS[0 if self.armed and s.airborne[self.index] else
                            1 if self.armed else 2]

    def supervise(self, t: float, s: V.VehicleState, cmd: V.Command) -> None:
        """Timeouts, arrival and the battery: called once per simulation tick."""
        i = self.index
        self._battery(t, s)
        if self.flavour == "px4" and self.armed and not s.airborne[i] \
                and cmd.mode[i] != V.TAKEOFF and self.armed_at is not None \
                and t - self.armed_at > self.param("disarm_preflight"):
            self.armed = self.started = False
            self.text(mavlink.MAV_SEVERITY_INFO, "Disarmed by auto preflight disarming")
        if not self.armed or not self.started:
            cmd.mode[i] = V.HOLD
            return
        mode = cmd.mode[i]
        if self.landing and s.airborne[i] and s.alt[i] <= self.home[2] + 0.5:
            # touchdown: on the wheels, rolled out, disarmed a moment later
            s.airborne[i], s.alt[i], s.v[i], s.w[i] = False, self.home[2], 0.0, 0.0
            cmd.mode[i], self.landing, self.landed_at = V.HOLD, False, t
            self.text(mavlink.MAV_SEVERITY_INFO, "Landing detected")
        elif self.landed_at is not None and t - self.landed_at >= LANDED_DISARM:
            self.armed = self.started = False
            self.landed_at = None
            self.text(mavlink.MAV_SEVERITY_INFO, "Disarmed by landing")
        elif mode == V.TAKEOFF and s.airborne[i] and s.alt[i] >= cmd.alt_ref[i] - 1.0:
            self.text(mavlink.MAV_SEVERITY_INFO, "Takeoff complete")
            if self.auto is not None and self.auto[0] == "takeoff":
                self._auto_next(s, cmd, t)
            else:
                self._hold(s, cmd)
        elif self._item_done(t, s, cmd):
            self._auto_next(s, cmd, t)
        elif mode == V.TRACK and self.last_setpoint is not None \
                and t - self.last_setpoint > self.timeout:
            self.text(mavlink.MAV_SEVERITY_WARNING, "Setpoints stopped: loitering")
            self.loiter_here(s, cmd)
        elif mode == V.GOTO and math.hypot(cmd.px[i] - s.x[i], cmd.py[i] - s.y[i]) \
                < WP_RADIUS:
            # arrived: circle the target point, as ArduPlane does
            cmd.mode[i], cmd.cx[i], cmd.cy[i] = V.LOITER, cmd.px[i], cmd.py[i]
            cmd.radius[i], cmd.turn[i] = self.loiter_radius, 1.0

    def _item_done(self, t: float, s: V.VehicleState, cmd: V.Command) -> bool:
        """Whether the current AUTO item is done: its waypoint reached, its loiter over."""
        if self.auto is None:
            return False
        i = self.index
        if self.auto[0] == "goto":
            return cmd.mode[i] == V.GOTO and math.hypot(cmd.px[i] - s.x[i],
                                                        cmd.py[i] - s.y[i]) < WP_RADIUS
        return self.auto[0] == "hold" and t >= self.auto[1]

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
                  wind: tuple[float, float] = (0.0, 0.0), dv: float = 0.0) -> Message:
        """Message ``msg_id`` of the state ``s`` at ``t`` (``dv``: the vehicle's airspeed
        rate, m/s^2, for the IMU)."""
        if msg_id in ON_ASKING:
            return self._asked_for(msg_id, boot_ms, s, dv, wind)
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
            return mavlink.MAVLink_system_time_message(int(self.unix() * 1e6), boot_ms)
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
                sensors | prearm | fence, sensors | prearm, health | fence, 150,
                round(self.volts * 1000), round(self._amps(s) * 100),
                round(100 * self.remaining), 0, min(errors, 65535), 0, 0, 0, 0, 0, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            cell = round(self.volts / CELLS * 1000)
            amps = self._amps(s)
            left = self.remaining
            return mavlink.MAVLink_battery_status_message(
                0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
                [cell] * CELLS + [65535] * (10 - CELLS), round(amps * 100),
                round(self.consumed_mah), -1, round(100 * left),
                round(left * BATTERY_MAH * 3.6 / amps),
                mavlink.MAV_BATTERY_CHARGE_STATE_OK if left >= BATTERY_LOW
                else mavlink.MAV_BATTERY_CHARGE_STATE_LOW, [0] * 4, 0, 0)
        lat, lon, home_amsl = self.geo.to_int(*self.home)
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return mavlink.MAVLink_home_position_message(
                lat, lon, round(home_amsl * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0, boot_ms * 1000)
        return mavlink.MAVLink_gps_global_origin_message(lat, lon, round(home_amsl * 1000),
                                                         boot_ms * 1000)

    def _asked_for(self, msg_id: int, boot_ms: int, s: V.VehicleState, dv: float,
                   wind: tuple[float, float]) -> Message:
        """What a ground station may ask for beside the streams the bridge uses, from the
        model: a coordinated turn at the pitch ATTITUDE reports (level), so the body's
        rates are the turn's and the accelerometer reads the tangential acceleration and
        the lift's load factor, with no side force."""
        i = self.index
        alt, th, v, w = s.alt[i], s.th[i], s.v[i], s.w[i]
        yaw = yaw_from_heading(th)
        roll = -math.atan(v * w / GRAVITY)  # NED: right wing down positive; w > 0 left
        amsl = self.geo.to_geodetic(s.x[i], s.y[i], alt)[2]
        if msg_id == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            return self._odometry(boot_ms, s, roll, yaw, wind)
        if msg_id == mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR:  # SIH's downward rangefinder
            agl = max(0.0, amsl - self.home_amsl)  # flat ground at home's altitude
            slant = agl / max(math.cos(roll), 0.1)
            return mavlink.MAVLink_distance_sensor_message(
                boot_ms, RANGE_CM[0], RANGE_CM[1], min(round(slant * 100), RANGE_CM[1] + 1),
                mavlink.MAV_DISTANCE_SENSOR_LASER, 0, mavlink.MAV_SENSOR_ROTATION_PITCH_270,
                255)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return mavlink.MAVLink_attitude_quaternion_message(
                boot_ms, *quaternion(roll, 0.0, yaw), 0.0, 0.0, -w, [0.0] * 4)
        if msg_id == mavlink.MAVLINK_MSG_ID_ALTITUDE:
            above_home = amsl - self.home_amsl  # flat ground at home's altitude
            return mavlink.MAVLink_altitude_message(
                boot_ms * 1000, amsl, amsl, above_home, above_home, above_home, -1.0)
        yaw_rate = -w  # NED
        gyro = (0.0, yaw_rate * math.sin(roll), yaw_rate * math.cos(roll))
        lift = -math.hypot(GRAVITY, v * w) if s.airborne[i] else -GRAVITY
        acc = (dv, 0.0, lift)
        if msg_id in (mavlink.MAVLINK_MSG_ID_SCALED_IMU, mavlink.MAVLINK_MSG_ID_RAW_IMU):
            mg = [round(a / GRAVITY * 1000) for a in acc]
            mrad = [round(g * 1000) for g in gyro]
            if msg_id == mavlink.MAVLINK_MSG_ID_RAW_IMU:  # as ArduPilot's: mG, mrad/s
                return mavlink.MAVLink_raw_imu_message(boot_ms * 1000, *mg, *mrad, 0, 0, 0,
                                                       0, 0)
            return mavlink.MAVLink_scaled_imu_message(boot_ms, *mg, *mrad, 0, 0, 0, 0)
        pressure, rho, temp = isa(amsl)
        dynamic = 0.5 * rho * v * v  # the pitot's: true airspeed v in the air at amsl
        if msg_id == mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE:
            return mavlink.MAVLink_scaled_pressure_message(
                boot_ms, pressure / 100.0, dynamic / 100.0, round((temp - 273.15) * 100), 0)
        return mavlink.MAVLink_highres_imu_message(
            boot_ms * 1000, *acc, *gyro, 0.0, 0.0, 0.0, pressure / 100.0, dynamic / 100.0,
            amsl, temp - 273.15, HIGHRES_FIELDS, 0)

    def _odometry(self, boot_ms: int, s: V.VehicleState, roll: float, yaw: float,
                  wind: tuple[float, float]) -> Message:
        """PX4's ODOMETRY: position NED from home, the attitude, and the velocity and rates
        in the body frame (FRD); covariances unknown."""
        i = self.index
        v, th, w = s.v[i], s.th[i], s.w[i]
        we, wn = wind if s.airborne[i] else (0.0, 0.0)
        ve, vn = v * math.cos(th) + we, v * math.sin(th) + wn
        vd = -self._climb_rate
        # NED to body: yaw, then roll (level pitch)
        fwd = vn * math.cos(yaw) + ve * math.sin(yaw)
        right = -vn * math.sin(yaw) + ve * math.cos(yaw)
        cr, sr = math.cos(roll), math.sin(roll)
        yaw_rate = -w
        nan21 = [math.nan] * 21
        return mavlink.MAVLink_odometry_message(
            boot_ms * 1000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
            float(s.y[i] - self.home[1]), float(s.x[i] - self.home[0]),
            float(self.home[2] - s.alt[i]), quaternion(roll, 0.0, yaw),
            fwd, right * cr + vd * sr, -right * sr + vd * cr,
            0.0, yaw_rate * sr, yaw_rate * cr, nan21, nan21, 0,
            mavlink.MAV_ESTIMATOR_TYPE_GPS_INS, 100)
