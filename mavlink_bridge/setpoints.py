"""Setpoints as plain data, and one encoder per autopilot profile (DESIGN §4-5).

``generic``    SET_POSITION_TARGET_GLOBAL_INT: position, velocity, yaw and yaw rate
``px4``        SET_POSITION_TARGET_GLOBAL_INT: position only (PX4 fixed-wing OFFBOARD)
``ardupilot``  COMMAND_INT DO_REPOSITION to a point ahead on the reference, plus
               COMMAND_LONG GUIDED_CHANGE_SPEED when the speed changes (ArduPlane GUIDED)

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
IGNORE_VEL = 8 | 16 | 32
IGNORE_ACC = 64 | 128 | 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
MASK_GENERIC = IGNORE_ACC  # position, velocity, yaw, yaw rate
MASK_POSITION = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE

# Custom modes: ArduPlane GUIDED; PX4 main mode OFFBOARD in bits 16-23 of custom_mode.
ARDUPLANE_GUIDED = 15
PX4_OFFBOARD_MAIN = 6
PX4_OFFBOARD = PX4_OFFBOARD_MAIN << 16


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


def reposition(sp: Setpoint, geo: Geodetic, target: int
               ) -> mavlink.MAVLink_command_int_message:
    """COMMAND_INT MAV_CMD_DO_REPOSITION to ``sp`` (switching to GUIDED if needed)."""
    lat, lon, alt = geo.to_int(sp.x, sp.y, sp.alt)
    return mavlink.MAVLink_command_int_message(
        target, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
        -1.0, float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0.0, math.nan,
        lat, lon, alt)


def change_speed(speed: float, target: int) -> mavlink.MAVLink_command_long_message:
    """COMMAND_LONG MAV_CMD_GUIDED_CHANGE_SPEED: ground speed ``speed`` m/s, at once."""
    return mavlink.MAVLink_command_long_message(
        target, 1, mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 1.0, speed, 0.0, 0, 0, 0, 0)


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
        self._speed_t = -math.inf

    def encode(self, sp: Setpoint, time_boot_ms: int, ahead: Setpoint | None = None,
               speed: float | None = None) -> list[mavlink.MAVLink_message]:
        """Messages for ``sp``; ardupilot flies to ``ahead`` at ``speed`` (default the
        reference's speed)."""
        if self.profile == "generic":
            return [position_target(sp, self.geo, self.target, time_boot_ms, MASK_GENERIC)]
        if self.profile == "px4":
            return [position_target(sp, self.geo, self.target, time_boot_ms, MASK_POSITION)]
        out: list[mavlink.MAVLink_message] = [reposition(ahead or sp, self.geo, self.target)]
        speed = sp.speed if speed is None else speed
        if (self._speed_sent is None or abs(speed - self._speed_sent) > 0.2
                or sp.t - self._speed_t >= 1.0):
            out.append(change_speed(speed, self.target))
            self._speed_sent, self._speed_t = speed, sp.t
        return out


PROFILES = ("generic", "px4", "ardupilot")
LEAD_S = {"generic": 0.0, "px4": 0.0, "ardupilot": 3.0}
