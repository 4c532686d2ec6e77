"""The two autopilot families the simulator speaks as, as data: their modes, parameter
names, streams, and the way each answers what it parses but does not do, as measured on
ArduPlane 4.7 SITL and PX4 1.16 SIH. The autopilot asks its :class:`Flavour`; nothing
tests a flavour's name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.profiles import (
    ARDUPLANE_GUIDED,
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

# ArduPlane mode numbers this simulator flies; PX4 main modes are in bits 16-23.
ARDUPLANE_MANUAL, ARDUPLANE_CIRCLE, ARDUPLANE_RTL, ARDUPLANE_LOITER = 0, 1, 11, 12
ARDUPLANE_TAKEOFF, ARDUPLANE_AUTO = 13, 10
# with no pilot on the sticks, these fly straight and level on the current heading
ARDUPLANE_STRAIGHT = (ARDUPLANE_MANUAL, 2, 5, 6, 7)  # MANUAL, STABILIZE, FBWA, FBWB, CRUISE
ARDUPLANE_MODES = (*ARDUPLANE_STRAIGHT, ARDUPLANE_CIRCLE, ARDUPLANE_AUTO, ARDUPLANE_RTL,
                   ARDUPLANE_LOITER, ARDUPLANE_TAKEOFF, ARDUPLANE_GUIDED)
PX4_HOLD = px4_custom(PX4_AUTO_MAIN, PX4_LOITER_SUB)
PX4_TAKEOFF = px4_custom(PX4_AUTO_MAIN, PX4_TAKEOFF_SUB)
PX4_RTL = px4_custom(PX4_AUTO_MAIN, PX4_RTL_SUB)
PX4_MISSION = px4_custom(PX4_AUTO_MAIN, PX4_MISSION_SUB)
PX4_LAND = px4_custom(PX4_AUTO_MAIN, PX4_LAND_SUB)
PX4_MAIN_MODES = range(1, 9)  # MANUAL .. RATTITUDE: another main mode is ignored (ACCEPTED)
PX4_AUTO_SUBS = (0, PX4_LOITER_SUB, PX4_RTL_SUB, PX4_TAKEOFF_SUB, PX4_MISSION_SUB, PX4_LAND_SUB)
PX4_AUTO_DISARM = 10.0  # s armed on the ground without a take-off (PX4's COM_DISARM_PRFLT)
ARM_WAITING = "Arm: AHRS: waiting for home"  # what ArduPlane SITL says while it settles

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
    # the autopilot's own fence (:mod:`.fence`)
    "fence_enable": ("FENCE_ENABLE", None),
    "fence_type": ("FENCE_TYPE", None),  # bits: 1 max altitude, 4 polygons, 8 min altitude
    "fence_action": ("FENCE_ACTION", "GF_ACTION"),  # ArduPlane 1: RTL; PX4 2 hold, 3 RTL
    "fence_alt_max": ("FENCE_ALT_MAX", "GF_MAX_VER_DIST"),  # m above home (PX4 0: none)
    "fence_alt_min": ("FENCE_ALT_MIN", None),
}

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
# sent when a ground station asks (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, a data stream):
# the attitude as a quaternion, the altitudes, and the IMU, from the model's state and rates
ON_ASKING = frozenset({
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_ALTITUDE,
    mavlink.MAVLINK_MSG_ID_SCALED_IMU, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
    mavlink.MAVLINK_MSG_ID_RAW_IMU, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE,
    mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR})
ON_REQUEST = frozenset({mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION})  # asked for, not streamed

# An answer: the COMMAND_ACK result (None: unsupported) and a STATUSTEXT (critical) or None
Answer = tuple[int | None, str | None]
Said = tuple[int, str] | None  # a STATUSTEXT: severity, text


@dataclass(frozen=True)
class Flavour:
    """What one autopilot family does on its link. ``column``: its column of
    :data:`PARAM_NAMES`; ``streams``: what it streams unasked beside the common ones
    (here at a second or a quarter of one: theirs are 1 Hz and 10-50 Hz);
    ``streamable``: what it sends when asked; ``no_such_message``: how it refuses a
    message it has not got, to (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE); ``refusals``:
    per command it parses but this simulator does not fly, the answer (disarmed, armed).
    The booleans name the commands and behaviours only one family has."""

    name: str
    autopilot: int  # HEARTBEAT's MAV_AUTOPILOT
    version: int  # AUTOPILOT_VERSION's flight_sw_version
    column: int
    boot_mode: int
    takeoff_mode: int
    rtl_mode: int
    auto_mode: int
    reposition_mode: int  # where DO_REPOSITION's change-mode flag takes it
    hold_mode: int | None  # the mode it holds in after a take-off (None: stays)
    bank_default: float  # degrees
    streams: Mapping[int, float]
    streamable: frozenset[int]
    no_such_message: tuple[int, int]
    refusals: Mapping[int, tuple[Answer, Answer]] = field(default_factory=dict)
    disarm_in_flight: Answer = (mavlink.MAV_RESULT_FAILED, None)
    first_item: int = 0  # AUTO's first item (ArduPilot's item 0 is home)
    data_streams: bool = False  # REQUEST_DATA_STREAM
    unknown_interval_text: bool = False  # "No ap_message for mavlink id (N)"
    takeoff_command: bool = False  # NAV_TAKEOFF: AUTO.TAKEOFF
    land_command: bool = False  # NAV_LAND: AUTO.LAND
    orbit_command: bool = False  # DO_ORBIT
    loiter_command: bool = False  # NAV_LOITER_UNLIM: LOITER
    slew_commands: bool = False  # GUIDED_CHANGE_SPEED / _HEADING / _ALTITUDE
    speed_modes: tuple[int, ...] | None = None  # DO_CHANGE_SPEED only in these (None: any)
    mission_range: bool = True  # MISSION_START's first/last items (else DENIED)
    empty_mission_rtl: bool = False  # MISSION_START with no mission: RTL (else DENIED)
    reposition_long: bool = True  # DO_REPOSITION as COMMAND_LONG
    reposition_needs_guided: bool = False  # without the change-mode flag: only in GUIDED
    rtl_text: str | None = None
    offboard_waits: bool = False  # the setpoint mode waits for setpoints (else circles)
    auto_disarm: bool = False  # armed on the ground too long without a take-off: disarm
    line_following: bool = False  # offboard setpoints as PX4's NPFG flies them

    @property
    def intervals(self) -> dict[int, float]:
        """What it streams after boot, at which intervals (s)."""
        return DEFAULT_INTERVALS | dict(self.streams)

    @property
    def params(self) -> dict[str, str]:
        """Its parameter name of each role it has."""
        return {role: names[self.column] for role, names in PARAM_NAMES.items()
                if names[self.column] is not None}  # type: ignore[misc]

    def guided(self, custom: int) -> bool:
        """Whether ``custom`` is the setpoint mode (GUIDED, OFFBOARD)."""
        raise NotImplementedError

    def mode_ok(self, custom: int) -> bool:
        raise NotImplementedError

    def kind(self, custom: int) -> str:
        """What a custom mode flies: straight, auto (the mission), land, or other."""
        raise NotImplementedError

    def requested_mode(self, param2: float, param3: float) -> tuple[int | None, int, Said]:
        """DO_SET_MODE's custom mode (None: not entered), the answer when not entered, and
        what it says (severity, text) or None."""
        raise NotImplementedError


class ArduPlane(Flavour):
    def guided(self, custom: int) -> bool:
        return custom == ARDUPLANE_GUIDED

    def mode_ok(self, custom: int) -> bool:
        return custom in ARDUPLANE_MODES

    def kind(self, custom: int) -> str:
        return ("straight" if custom in ARDUPLANE_STRAIGHT else
                "auto" if custom == ARDUPLANE_AUTO else "other")

    def requested_mode(self, param2: float, param3: float) -> tuple[int | None, int, Said]:
        """A mode it has not got: FAILED, "No such mode N"."""
        custom = int(param2)
        if not self.mode_ok(custom):
            return None, mavlink.MAV_RESULT_FAILED, (mavlink.MAV_SEVERITY_WARNING,
                                                     f"No such mode {custom}")
        return custom, mavlink.MAV_RESULT_ACCEPTED, None


class PX4(Flavour):
    def guided(self, custom: int) -> bool:
        return (custom >> 16) & 0xFF == PX4_OFFBOARD_MAIN

    def mode_ok(self, custom: int) -> bool:
        main = (custom >> 16) & 0xFF
        return main == PX4_OFFBOARD_MAIN or main in PX4_MANUAL_MAINS or (
            main == PX4_AUTO_MAIN and (custom >> 24) & 0xFF in PX4_AUTO_SUBS)

    def kind(self, custom: int) -> str:
        if (custom >> 16) & 0xFF in PX4_MANUAL_MAINS:
            return "straight"
        return {PX4_MISSION: "auto", PX4_LAND: "land"}.get(custom, "other")

    def requested_mode(self, param2: float, param3: float) -> tuple[int | None, int, Said]:
        """An unknown main mode is ignored (ACCEPTED, no change), an unknown AUTO sub-mode
        refused (TEMPORARILY_REJECTED, "Unsupported auto mode")."""
        main, sub = int(param2), int(param3)
        custom = (main << 16) | (sub << 24)
        if main not in PX4_MAIN_MODES:
            return None, mavlink.MAV_RESULT_ACCEPTED, None
        if main == PX4_AUTO_MAIN and not self.mode_ok(custom):
            return None, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, (
                mavlink.MAV_SEVERITY_CRITICAL, "Unsupported auto mode")
        return custom, mavlink.MAV_RESULT_ACCEPTED, None


# what each streams when asked (measured there): ArduPlane has no ALTITUDE, WIND_COV,
# ODOMETRY or rangefinder (DISTANCE_SENSOR: SIH has one); PX4 no WIND and no RAW_IMU
ARDUPILOT = ArduPlane(
    "ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, (4 << 24) | (5 << 16), 0,
    boot_mode=ARDUPLANE_MANUAL, takeoff_mode=ARDUPLANE_TAKEOFF, rtl_mode=ARDUPLANE_RTL,
    auto_mode=ARDUPLANE_AUTO, reposition_mode=ARDUPLANE_GUIDED, hold_mode=None,
    bank_default=45.0,
    streams={mavlink.MAVLINK_MSG_ID_WIND: 1.0, mavlink.MAVLINK_MSG_ID_RAW_IMU: 1.0,
             mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0},
    streamable=frozenset(DEFAULT_INTERVALS) | {mavlink.MAVLINK_MSG_ID_WIND} | ON_ASKING - {
        mavlink.MAVLINK_MSG_ID_ALTITUDE, mavlink.MAVLINK_MSG_ID_ODOMETRY,
        mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR},
    no_such_message=(mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_FAILED),
    refusals={
        mavlink.MAV_CMD_PREFLIGHT_CALIBRATION: (
            (None, None), (mavlink.MAV_RESULT_FAILED, "Disarm to allow calibration")),
        mavlink.MAV_CMD_DO_FLIGHTTERMINATION: (
            (mavlink.MAV_RESULT_FAILED, "AFS not enabled, can't terminate the vehicle"),) * 2,
        mavlink.MAV_CMD_DO_MOTOR_TEST: ((mavlink.MAV_RESULT_FAILED, None),) * 2,  # no Q
        mavlink.MAV_CMD_DO_SET_SERVO: ((mavlink.MAV_RESULT_ACCEPTED, None),) * 2},
    first_item=1, data_streams=True, unknown_interval_text=True, loiter_command=True,
    slew_commands=True, speed_modes=(ARDUPLANE_GUIDED, ARDUPLANE_AUTO), mission_range=False,
    empty_mission_rtl=True, reposition_long=False, reposition_needs_guided=True)

PX4_SIH = PX4(
    "px4", mavlink.MAV_AUTOPILOT_PX4, (1 << 24) | (14 << 16), 1,
    boot_mode=PX4_HOLD, takeoff_mode=PX4_TAKEOFF, rtl_mode=PX4_RTL, auto_mode=PX4_MISSION,
    reposition_mode=PX4_HOLD, hold_mode=PX4_HOLD, bank_default=50.0,
    streams={mavlink.MAVLINK_MSG_ID_WIND_COV: 1.0,
             mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.25,
             mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 0.25, mavlink.MAVLINK_MSG_ID_ODOMETRY: 0.25,
             mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0, mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
             mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 1.0},
    streamable=frozenset(DEFAULT_INTERVALS) | {mavlink.MAVLINK_MSG_ID_WIND_COV} | ON_ASKING - {
        mavlink.MAVLINK_MSG_ID_RAW_IMU},
    no_such_message=(mavlink.MAV_RESULT_FAILED, mavlink.MAV_RESULT_DENIED),
    refusals={
        mavlink.MAV_CMD_PREFLIGHT_CALIBRATION: (
            (mavlink.MAV_RESULT_ACCEPTED, None),  # nothing to do
            (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, None)),
        mavlink.MAV_CMD_DO_FLIGHTTERMINATION: ((mavlink.MAV_RESULT_DENIED, None),) * 2},
    disarm_in_flight=(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Disarming denied: not landed"),
    takeoff_command=True, land_command=True, orbit_command=True,
    rtl_text="Returning to launch", offboard_waits=True, auto_disarm=True,
    line_following=True)

FLAVOURS = {f.name: f for f in (ARDUPILOT, PX4_SIH)}


def get(name: str) -> Flavour:
    """The flavour of this name (ValueError naming the choices otherwise)."""
    try:
        return FLAVOURS[name]
    except KeyError:
        raise ValueError(f"unknown flavour {name!r} (one of {', '.join(FLAVOURS)})") from None
