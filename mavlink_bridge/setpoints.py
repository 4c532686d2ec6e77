"""Setpoints as plain data, and one encoder per autopilot profile.

``generic``    SET_POSITION_TARGET_GLOBAL_INT: position, velocity, yaw and yaw rate
``px4``        SET_POSITION_TARGET_GLOBAL_INT: position only (PX4 fixed-wing OFFBOARD)
``ardupilot``  ArduPlane GUIDED has no trajectory input: the bridge closes the loop
               (:mod:`planner.guidance`) and steers with COMMAND_INT
               GUIDED_CHANGE_HEADING (course over ground, every setpoint),
               GUIDED_CHANGE_SPEED (airspeed, when it changes) and
               GUIDED_CHANGE_ALTITUDE (AMSL, when it changes)

Global frames (lat/lon degE7, altitude AMSL) are built from the mission's geodetic origin,
never from a vehicle's own LOCAL_NED origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.frames import yaw_from_heading
from planner.geodesy import Geodetic

# POSITION_TARGET_TYPEMASK bits
IGNORE_POS = 1 | 2 | 4
IGNORE_VEL = 8 | 16 | 32
IGNORE_ACC = 64 | 128 | 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
MASK_GENERIC = IGNORE_ACC  # position, velocity, yaw, yaw rate
MASK_POSITION = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE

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


def px4_custom(main: int, sub: int) -> int:
    """PX4's ``custom_mode`` (as in its HEARTBEAT) for a main mode and sub-mode."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Setpoint:
    """A reference for one vehicle: ENU metres and m/s, heading CCW from east (rad),
    turn rate (rad/s), ``alt`` metres above the mission origin, ``t`` mission seconds."""

    t: float
    x: float
    y: float
    alt: float
    vx: float
    vy: float
    heading: float
    turn_rate: float = 0.0

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)


def position_target(sp: Setpoint, geo: Geodetic, target: int, time_boot_ms: int,
                    type_mask: int) -> mavlink.MAVLink_set_position_target_global_int_message:
    """SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_INT (altitude AMSL)."""
    lat, lon, alt = geo.to_int(sp.x, sp.y, sp.alt)
    return mavlink.MAVLink_set_position_target_global_int_message(
        time_boot_ms & 0xFFFFFFFF, target, 1, mavlink.MAV_FRAME_GLOBAL_INT, type_mask,
        lat, lon, alt, sp.vy, sp.vx, 0.0, 0.0, 0.0, 0.0,  # NED: north = y, east = x
        yaw_from_heading(sp.heading), -sp.turn_rate)


def change_airspeed(speed: float, target: int) -> mavlink.MAVLink_command_int_message:
    """COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED: airspeed (type 0, the only one ArduPlane
    takes) ``speed`` m/s, at the autopilot's largest acceleration (param3 = 0)."""
    return mavlink.MAVLink_command_int_message(
        target, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0,
        0.0, speed, 0.0, 0.0, 0, 0, 0.0)


def change_course(compass_deg: float, accel_limit: float, target: int
                  ) -> mavlink.MAVLink_command_int_message:
    """COMMAND_INT MAV_CMD_GUIDED_CHANGE_HEADING: course over ground (type 0) to
    ``compass_deg`` (degrees clockwise from north, in [0, 360)), lateral acceleration at
    most ``accel_limit`` m/s^2."""
    return mavlink.MAVLink_command_int_message(
        target, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 0,
        0.0, compass_deg % 360.0, accel_limit, 0.0, 0, 0, 0.0)


def change_altitude(alt_amsl: float, target: int) -> mavlink.MAVLink_command_int_message:
    """COMMAND_INT MAV_CMD_GUIDED_CHANGE_ALTITUDE to ``alt_amsl`` m (MAV_FRAME_GLOBAL), at
    the autopilot's largest climb rate (param3 = 0)."""
    return mavlink.MAVLink_command_int_message(
        target, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE, 0, 0,
        0.0, 0.0, 0.0, 0.0, 0, 0, alt_amsl)


@dataclass(frozen=True)
class Steer:
    """What the ardupilot profile sends for one setpoint: a course (degrees clockwise
    from north), an airspeed (m/s) and an altitude (m AMSL)."""

    compass_deg: float
    airspeed: float
    alt_amsl: float
    accel_limit: float = 9.8  # m/s^2 of lateral acceleration: about 45 degrees of bank


class Encoder:
    """Setpoints to MAVLink messages for one vehicle and one profile.

    ``lead``: seconds ahead on the reference for the ardupilot profile's reposition point
    (the caller samples the reference there and passes it as ``ahead``).
    """

    def __init__(self, profile: str, geo: Geodetic, target: int) -> None:
        if profile not in PROFILES:
            raise ValueError(f"unknown profile {profile!r}")
        self.profile, self.geo, self.target = profile, geo, target
        self._speed_sent: float | None = None
        self._alt_sent: float | None = None
        self._alt_t = -math.inf

    def encode(self, sp: Setpoint, time_boot_ms: int, steer: Steer | None = None
               ) -> list[mavlink.MAVLink_message]:
        """Messages for ``sp``; the ardupilot profile sends ``steer`` (nothing without
        one: no telemetry yet to close the loop on)."""
        if self.profile == "generic":
            return [position_target(sp, self.geo, self.target, time_boot_ms, MASK_GENERIC)]
        if self.profile == "px4":
            return [position_target(sp, self.geo, self.target, time_boot_ms, MASK_POSITION)]
        if steer is None:
            return []
        out: list[mavlink.MAVLink_message] = [
            change_course(steer.compass_deg, steer.accel_limit, self.target)]
        speed = round(steer.airspeed, 1)  # ArduPlane ignores a repeat of the same value
        if self._speed_sent is None or speed != self._speed_sent:
            out.append(change_airspeed(speed, self.target))
            self._speed_sent = speed
        if self._alt_sent is None or abs(steer.alt_amsl - self._alt_sent) > 0.5 \
                or sp.t - self._alt_t >= 5.0:
            out.append(change_altitude(steer.alt_amsl, self.target))
            self._alt_sent, self._alt_t = steer.alt_amsl, sp.t
        return out


PROFILES = ("generic", "px4", "ardupilot")
