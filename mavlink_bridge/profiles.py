"""One profile per autopilot family: everything the bridge does differently for each, in
one object that the bridge, the phases and the encoder ask (none of them tests a name).

``generic``    SET_POSITION_TARGET_GLOBAL_INT with position, velocity, yaw and yaw rate;
               ArduPilot's mode numbers; the wind estimated from airspeed and ground speed
``px4``        PX4 fixed-wing OFFBOARD: lines to follow (position, velocity and the normal
               acceleration of the turn), streamed before OFFBOARD is entered, the
               along-track loop closed by the bridge through FW_AIRSPD_TRIM; PX4's modes
               (main and sub-mode); WIND_COV; take-off by NAV_TAKEOFF after arming
``ardupilot``  ArduPlane GUIDED: no trajectory input, so the bridge closes the loop
               (:mod:`planner.guidance`) and steers with course, airspeed and altitude
               commands; WIND; take-off in TAKEOFF mode at TKOFF_ALT; GUIDED_P read for the
               outer loop

Mode names are the bridge's own: ``GUIDED`` (the setpoint mode: GUIDED, or OFFBOARD),
``LOITER``, ``RTL``, ``TAKEOFF``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# POSITION_TARGET_TYPEMASK bits
IGNORE_POS = 1 | 2 | 4
IGNORE_VEL = 8 | 16 | 32
IGNORE_ACC = 64 | 128 | 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
MASK_GENERIC = IGNORE_ACC  # position, velocity, yaw, yaw rate
MASK_POSITION = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE
# a line to follow: a point on it, its direction (the velocity) and its curvature (the
# acceleration normal to the velocity); PX4's fixed-wing NPFG follows that line
MASK_LINE = IGNORE_YAW | IGNORE_YAW_RATE

# Custom modes: ArduPlane's numbers; PX4's main mode in bits 16-23 of custom_mode and its
# sub-mode in bits 24-31 (DO_SET_MODE takes them as param2 and param3).
ARDUPLANE_GUIDED = 15
ARDUPLANE_MODES = {"GUIDED": ARDUPLANE_GUIDED, "LOITER": 12, "RTL": 11, "TAKEOFF": 13}
PX4_OFFBOARD_MAIN = 6
PX4_OFFBOARD = PX4_OFFBOARD_MAIN << 16
PX4_AUTO_MAIN = 4
PX4_TAKEOFF_SUB, PX4_LOITER_SUB, PX4_MISSION_SUB, PX4_RTL_SUB, PX4_LAND_SUB = 2, 3, 4, 5, 6
# PX4's manual main modes (a fixed-wing with no stick input flies straight and level)
PX4_MANUAL_MAINS = (1, 2, 3, 5, 7)  # MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED
# the bridge's mode names on PX4: GUIDED is OFFBOARD, LOITER is AUTO.LOITER (Hold)
PX4_MODES = {"GUIDED": (PX4_OFFBOARD_MAIN, 0), "LOITER": (PX4_AUTO_MAIN, PX4_LOITER_SUB),
             "RTL": (PX4_AUTO_MAIN, PX4_RTL_SUB), "TAKEOFF": (PX4_AUTO_MAIN, PX4_TAKEOFF_SUB)}

START_LEAD = 1.0  # mission s: an air start's first setpoints go out this early (jitter)


def px4_custom(main: int, sub: int) -> int:
    """PX4's ``custom_mode`` (as in its HEARTBEAT) for a main mode and sub-mode."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class FenceParams:
    """An autopilot's own fence: the parameters that enable it (``enable``, 1) and select
    its kinds (``kinds``: ArduPilot's FENCE_TYPE bits, ``FENCE_*`` below), its action on a
    breach (name, value: RTL), and its altitude band in metres above home (None: the
    autopilot has no such bound)."""

    enable: str | None
    kinds: str | None
    action: tuple[str, float]
    alt_max: str | None
    alt_min: str | None
    integers: frozenset[str] = frozenset()  # which of them are integer parameters


FENCE_ALT_MAX, FENCE_POLYGON, FENCE_ALT_MIN = 1, 4, 8  # FENCE_TYPE bits (2: home circle)
# ArduPlane: FENCE_ACTION 1 is RTL; PX4: GF_ACTION 3 is Return, its altitude bound the
# greatest height above home (GF_MAX_VER_DIST; it has no floor)
ARDUPILOT_FENCE = FenceParams("FENCE_ENABLE", "FENCE_TYPE", ("FENCE_ACTION", 1.0),
                              "FENCE_ALT_MAX", "FENCE_ALT_MIN",
                              frozenset({"FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION"}))
PX4_FENCE = FenceParams(None, None, ("GF_ACTION", 3.0), "GF_MAX_VER_DIST", None,
                        frozenset({"GF_ACTION"}))


@dataclass(frozen=True)
class Profile:
    """What one autopilot family needs from the bridge.

    ``modes``: the bridge's mode name to DO_SET_MODE's (param2, param3); ``custom``: the
    ``custom_mode`` the vehicle then reports. ``mask``: the SET_POSITION_TARGET type mask
    of its setpoints, or None when the bridge steers it (ArduPlane). ``wind``: the message
    of the autopilot's wind estimate and its rate (Hz), or None. ``autopilot``: the
    HEARTBEAT autopilot it is made for (None: any)."""

    name: str
    modes: Mapping[str, tuple[int, int]]
    custom: Mapping[str, int]
    mask: int | None
    wind: tuple[int, float] | None
    autopilot: int | None
    flavour: str = "ardupilot"  # the built-in simulator's flavour that speaks it
    shown: Mapping[str, str] = field(default_factory=dict)  # mode names as a GCS shows them
    prime_setpoints: bool = False  # setpoints stream before the setpoint mode (OFFBOARD)
    takeoff_command: bool = False  # NAV_TAKEOFF after arming, not a TAKEOFF mode first
    takeoff_param: str | None = "TKOFF_ALT"  # set to the take-off altitude before launch
    heading_gain_param: str | None = None  # read for the outer loop (GUIDED_P)
    start_lead: float = START_LEAD  # an air start's clock lead (mission s)
    # the airspeed parameter the along-track loop sets (PX4's FW_AIRSPD_TRIM: its
    # offboard flies at trim airspeed, whatever the setpoint's speed), or None
    speed_param: str | None = None
    # every stream the bridge does not read is turned off on every flight but a lockstep
    # one; with this, on a lockstep one too (PX4's onboard link floods the log otherwise)
    quiet_streams: bool = False
    # a real autopilot (SITL) keeps its own clock: the mission clock follows its rate
    own_clock: bool = False
    # a path follower (PX4's NPFG): sent the reference where the vehicle is, not where it
    # should be (the along-track loop makes up the difference)
    follows_paths: bool = False
    fence: FenceParams = ARDUPILOT_FENCE  # how the autopilot's own fence is set up
    # integer parameters travel bytewise in PARAM_SET/PARAM_VALUE's float (PX4), not as
    # the float of their value (ArduPilot's C cast)
    bytewise_params: bool = False

    @property
    def steers(self) -> bool:
        """Whether the bridge closes the loop itself (course, airspeed, altitude)."""
        return self.mask is None

    @property
    def closes_loop(self) -> bool:
        """Whether the bridge computes an outer loop from telemetry: all of it (ArduPlane),
        or the along-track speed (PX4)."""
        return self.steers or self.speed_param is not None

    def mode_name(self, name: str) -> str:
        return self.shown.get(name, name)

    def hint(self, autopilot: int) -> str | None:
        """A warning when a vehicle's HEARTBEAT names another autopilot than this profile
        was made for."""
        if self.autopilot is None or autopilot == self.autopilot:
            return None
        other = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: ("ArduPilot", "ardupilot"),
                 mavlink.MAV_AUTOPILOT_PX4: ("PX4", "px4")}.get(autopilot)
        if other is None:
            return None
        return (f"the vehicle is {other[0]} but the profile is {self.name}: try --profile "
                f"{other[1]}")


_ARDU_MODES = {k: (v, 0) for k, v in ARDUPLANE_MODES.items()}
GENERIC = Profile("generic", _ARDU_MODES, dict(ARDUPLANE_MODES), MASK_GENERIC, None, None)
PX4 = Profile("px4", PX4_MODES, {k: px4_custom(*v) for k, v in PX4_MODES.items()},
              MASK_LINE, (mavlink.MAVLINK_MSG_ID_WIND_COV, 1.0),
              mavlink.MAV_AUTOPILOT_PX4, "px4", shown={"GUIDED": "OFFBOARD"},
              prime_setpoints=True, takeoff_command=True, takeoff_param=None,
              speed_param="FW_AIRSPD_TRIM", quiet_streams=True, own_clock=True,
              follows_paths=True, fence=PX4_FENCE, bytewise_params=True)
ARDUPILOT = Profile("ardupilot", _ARDU_MODES, dict(ARDUPLANE_MODES), None,
                    (mavlink.MAVLINK_MSG_ID_WIND, 1.0), mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    heading_gain_param="GUIDED_P", start_lead=0.0, own_clock=True)
PROFILES = {p.name: p for p in (GENERIC, PX4, ARDUPILOT)}
NAMES = tuple(PROFILES)


def get(name: str | Profile) -> Profile:
    """The profile called ``name`` (a profile is itself); ValueError for another name."""
    if isinstance(name, Profile):
        return name
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r} (one of {', '.join(NAMES)})") from None
