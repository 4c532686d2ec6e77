"""Setpoints as plain data, and their encoding as the vehicle's profile asks
(:mod:`mavlink_bridge.profiles`):

- a position target: SET_POSITION_TARGET_GLOBAL_INT with the profile's type mask (generic:
  position, velocity, yaw and yaw rate; px4: position only, PX4 fixed-wing OFFBOARD);
- steering, for a profile the bridge closes the loop for (ArduPlane GUIDED has no
  trajectory input: :mod:`planner.guidance`), with COMMAND_INT GUIDED_CHANGE_HEADING
  (course over ground, every setpoint), GUIDED_CHANGE_SPEED (airspeed, when it changes)
  and GUIDED_CHANGE_ALTITUDE (AMSL, when it changes).

Global frames (lat/lon degE7, altitude AMSL) are built from the mission's geodetic origin,
never from a vehicle's own LOCAL_NED origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import profiles, wire
from mavlink_bridge.frames import yaw_from_heading
from mavlink_bridge.profiles import IGNORE_ACC, Profile
from planner.geodesy import Geodetic


class Setpoint(NamedTuple):
    """A reference for one vehicle: ENU metres and m/s, heading CCW from east (rad),
    turn rate (rad/s), ``alt`` metres above the mission origin, ``t`` mission seconds.
    A named tuple: a large team makes tens of thousands a second (a frozen dataclass
    costs four times as much to make)."""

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


POSITION_TARGET = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT


def position_target_fields(sp: Setpoint, geo: Geodetic, target: int, time_boot_ms: int,
                           type_mask: int) -> tuple:
    """SET_POSITION_TARGET_GLOBAL_INT's fields (declared order) in MAV_FRAME_GLOBAL_INT
    (altitude AMSL)."""
    lat, lon, alt = geo.to_int(sp.x, sp.y, sp.alt)
    # the turn's acceleration, w x v, NED (north = w vx, east = -w vy), when it is flown
    w = 0.0 if type_mask & IGNORE_ACC == IGNORE_ACC else sp.turn_rate
    return (time_boot_ms & 0xFFFFFFFF, target, 1, mavlink.MAV_FRAME_GLOBAL_INT, type_mask,
            lat, lon, alt, sp.vy, sp.vx, 0.0,  # NED: north = y, east = x
            w * sp.vx + 0.0, 0.0 - w * sp.vy, 0.0,
            yaw_from_heading(sp.heading), -sp.turn_rate)


def position_target(sp: Setpoint, geo: Geodetic, target: int, time_boot_ms: int,
                    type_mask: int) -> mavlink.MAVLink_set_position_target_global_int_message:
    """SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_INT (altitude AMSL)."""
    return mavlink.MAVLink_set_position_target_global_int_message(
        *position_target_fields(sp, geo, target, time_boot_ms, type_mask))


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


PARAM_EVERY = 0.5  # mission s between two sets of the airspeed parameter
PARAM_REFRESH = 5.0  # mission s after which an unchanged value is set again


@dataclass(frozen=True)
class Steer:
    """The outer loop's answer for one setpoint: a course (degrees clockwise from north),
    an airspeed (m/s, equivalent) and an altitude (m AMSL). The ardupilot profile sends
    all three; the px4 profile the airspeed, as its speed parameter."""

    compass_deg: float
    airspeed: float
    alt_amsl: float
    accel_limit: float = 9.8  # m/s^2 of lateral acceleration: about 45 degrees of bank


class Encoder:
    """Setpoints to MAVLink messages for one vehicle and its profile."""

    def __init__(self, profile: str | Profile, geo: Geodetic, target: int) -> None:
        self.profile = profiles.get(profile)
        self.geo, self.target = geo, target
        self._speed_sent: float | None = None
        self._alt_sent: float | None = None
        self._alt_t = -math.inf
        self._param_sent: tuple[float, float] | None = None  # (value, mission t)

    def encode(self, sp: Setpoint, time_boot_ms: int, steer: Steer | None = None
               ) -> list[mavlink.MAVLink_message]:
        """Messages for ``sp``; a steered profile sends ``steer`` (nothing without one: no
        telemetry yet to close the loop on)."""
        return [wire.message(*m) if isinstance(m, tuple) else m
                for m in self.frames(sp, time_boot_ms, steer)]

    def frames(self, sp: Setpoint, time_boot_ms: int, steer: Steer | None = None
               ) -> list[mavlink.MAVLink_message | tuple[int, tuple]]:
        """:meth:`encode`, the position target as (id, fields): framed with no message
        object between (a large team sends thousands a second)."""
        mask = self.profile.mask
        if mask is not None:
            msgs: list[mavlink.MAVLink_message | tuple[int, tuple]] = [(
                POSITION_TARGET,
                position_target_fields(sp, self.geo, self.target, time_boot_ms, mask))]
            param = self.profile.speed_param
            if param is not None and steer is not None:
                msgs.extend(self._speed_param(param, steer.airspeed, sp.t))
            return msgs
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

    def _speed_param(self, name: str, airspeed: float, t: float
                     ) -> list[mavlink.MAVLink_message]:
        """PARAM_SET of the airspeed parameter (PX4's FW_AIRSPD_TRIM) to ``airspeed``
        (EAS, to a tenth): when it has moved by a tenth, at most every ``PARAM_EVERY``
        mission seconds, and again every ``PARAM_REFRESH`` (a lost PARAM_SET heals)."""
        value = round(airspeed, 1)
        last = self._param_sent
        if last is not None and (t - last[1] < PARAM_EVERY or (
                value == last[0] and t - last[1] < PARAM_REFRESH)):
            return []
        self._param_sent = (value, t)
        return [mavlink.MAVLink_param_set_message(self.target, 1, name.encode(), value,
                                                  mavlink.MAV_PARAM_TYPE_REAL32)]
