"""What the simulated autopilot sends: each telemetry message from the model's state, in
the units and frames its autopilot family uses (ArduPilot's WIND, PX4's WIND_COV and
ODOMETRY), and on asking the IMU, pressure, altitudes and rangefinder of a coordinated
turn.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Message
from mavlink_bridge.frames import yaw_from_heading
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.core import BATTERY_LOW, BATTERY_MAH, CELLS, Core
from mavlink_bridge.sim.flavours import ON_ASKING
from mavlink_bridge.wire import message
from planner.guidance import eas2tas
from planner.model import GRAVITY

ISA_T0, ISA_P0, ISA_LAPSE, GAS_R = 288.15, 101325.0, 0.0065, 287.053  # K, Pa, K/m, J/(kg K)
# HIGHRES_IMU's fields_updated: accelerations and rates (bits 0-5), absolute and
# differential pressure, pressure altitude and temperature (bits 9-12); no magnetometer
HIGHRES_FIELDS = 0b1_1110_0011_1111
RANGE_CM = (0, 10000)  # the rangefinder's span (SIH's: 0-100 m); beyond it, max + 1 cm
# what this simulator does, as AUTOPILOT_VERSION's capability bits say it
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)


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


GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
FIELDS = frozenset((GLOBAL_POSITION_INT, _ATTITUDE))  # the streams :func:`fields` makes


def fields(ap: Core, msg_id: int, t: float, boot_ms: int, s: V.FleetState | V.Floats,
           rng_noise: tuple[float, float], wind: tuple[float, float] = (0.0, 0.0),
           fix: tuple[int, int, float] | None = None) -> tuple:
    """The fields (declared order) of GLOBAL_POSITION_INT or ATTITUDE (``FIELDS``), as
    :func:`telemetry` makes them: the high-rate streams are framed from these, with no
    message object between. ``fix``: the vehicle's (lat degE7, lon degE7, alt m) if known
    (the team's, converted at once), with no noise."""
    i = ap.index
    th, v = s.th[i], s.v[i]
    yaw = yaw_from_heading(th)
    if msg_id == _ATTITUDE:
        ap.climb(t, s.alt[i])  # every stream samples the climb, as telemetry() does
        w = s.w[i]
        roll = math.atan(v * w / GRAVITY)  # coordinated turn, banked left for w > 0
        return (boot_ms, -roll, 0.0, yaw, 0.0, 0.0, -w)
    x, y = s.x[i] + rng_noise[0], s.y[i] + rng_noise[1]
    alt = s.alt[i]
    # ground velocity: the air velocity plus the wind, once in the air
    we, wn = wind if s.airborne[i] else (0.0, 0.0)
    ve, vn = v * math.cos(th) + we, v * math.sin(th) + wn
    climb = ap.climb(t, alt)
    lat, lon, alt_amsl = fix or ap.geo.to_int(x, y, alt)
    return (boot_ms, lat, lon, round(alt_amsl * 1000), round((alt_amsl - ap.home_amsl) * 1000),
            round(vn * 100), round(ve * 100), round(-climb * 100),
            round(math.degrees(yaw) % 360 * 100) % 36000)


def telemetry(ap: Core, msg_id: int, t: float, boot_ms: int, s: V.FleetState | V.Floats,
              errors: int, rng_noise: tuple[float, float],
              wind: tuple[float, float] = (0.0, 0.0), dv: float = 0.0) -> Message:
    """Message ``msg_id`` of the state ``s`` at ``t`` (``dv``: the vehicle's airspeed
    rate, m/s^2, for the IMU)."""
    if msg_id in FIELDS:
        return message(msg_id, fields(ap, msg_id, t, boot_ms, s, rng_noise, wind))
    if msg_id in ON_ASKING:
        return _asked_for(ap, msg_id, boot_ms, s, dv, wind)
    i = ap.index
    x, y = s.x[i] + rng_noise[0], s.y[i] + rng_noise[1]
    alt, th, v = s.alt[i], s.th[i], s.v[i]
    yaw = yaw_from_heading(th)
    # ground velocity: the air velocity plus the wind, once in the air
    we, wn = wind if s.airborne[i] else (0.0, 0.0)
    ve, vn = v * math.cos(th) + we, v * math.sin(th) + wn
    climb = ap.climb(t, alt)
    if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
        lat, lon, alt_amsl = ap.geo.to_int(x, y, alt)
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
            ap.geo.to_geodetic(x, y, alt)[2], 0.3, 0.3)
    if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return mavlink.MAVLink_extended_sys_state_message(
            mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_IN_AIR
            if s.airborne[i] else mavlink.MAV_LANDED_STATE_ON_GROUND)
    if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
        return mavlink.MAVLink_system_time_message(int(ap.unix() * 1e6), boot_ms)
    if msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
        return mavlink.MAVLink_mission_current_message(ap.missions.current)
    if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, ap.fl.version, 0, 0, 0,
            list(b"phantom\0"), [0] * 8, [0] * 8, 0, 0, ap.sysid)
    if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)
        if ap.guided:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING,
            ap.fl.autopilot, base, ap.custom_mode,
            mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY, 3)
    if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return mavlink.MAVLink_local_position_ned_message(
            boot_ms, y - ap.home[1], x - ap.home[0], ap.home[2] - alt, vn, ve, -climb)
    if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
        amsl = ap.geo.to_geodetic(x, y, alt)[2]  # the same AMSL as the GPS
        return mavlink.MAVLink_vfr_hud_message(
            v / eas2tas(amsl),  # equivalent airspeed, as ArduPlane's
            math.hypot(ve, vn), round(math.degrees(yaw)) % 360,
            60 if ap.armed and (s.airborne[i] or v > 0) else 0, amsl, climb)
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
        health = sensors | (prearm if t >= ap.ready_after else 0)
        return mavlink.MAVLink_sys_status_message(
            sensors | prearm | fence, sensors | prearm, health | fence, 150,
            round(ap.battery.volts * 1000), round(ap.amps(s) * 100),
            round(100 * ap.battery.remaining), 0, min(errors, 65535), 0, 0, 0, 0, 0, 0, 0)
    if msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
        cell = round(ap.battery.volts / CELLS * 1000)
        amps = ap.amps(s)
        left = ap.battery.remaining
        return mavlink.MAVLink_battery_status_message(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
            [cell] * CELLS + [65535] * (10 - CELLS), round(amps * 100),
            round(ap.battery.consumed_mah), -1, round(100 * left),
            round(left * BATTERY_MAH * 3.6 / amps),
            mavlink.MAV_BATTERY_CHARGE_STATE_OK if left >= BATTERY_LOW
            else mavlink.MAV_BATTERY_CHARGE_STATE_LOW, [0] * 4, 0, 0)
    lat, lon, home_amsl = ap.geo.to_int(*ap.home)
    if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
        return mavlink.MAVLink_home_position_message(
            lat, lon, round(home_amsl * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, boot_ms * 1000)
    return mavlink.MAVLink_gps_global_origin_message(lat, lon, round(home_amsl * 1000),
                                                     boot_ms * 1000)

def _asked_for(ap: Core, msg_id: int, boot_ms: int, s: V.FleetState | V.Floats, dv: float,
               wind: tuple[float, float]) -> Message:
    """What a ground station may ask for beside the streams the bridge uses, from the
    model: a coordinated turn at the pitch ATTITUDE reports (level), so the body's
    rates are the turn's and the accelerometer reads the tangential acceleration and
    the lift's load factor, with no side force."""
    i = ap.index
    alt, th, v, w = s.alt[i], s.th[i], s.v[i], s.w[i]
    yaw = yaw_from_heading(th)
    roll = -math.atan(v * w / GRAVITY)  # NED: right wing down positive; w > 0 left
    amsl = ap.geo.to_geodetic(s.x[i], s.y[i], alt)[2]
    if msg_id == mavlink.MAVLINK_MSG_ID_ODOMETRY:
        return _odometry(ap, boot_ms, s, roll, yaw, wind)
    if msg_id == mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR:  # SIH's downward rangefinder
        agl = max(0.0, amsl - ap.home_amsl)  # flat ground at home's altitude
        slant = agl / max(math.cos(roll), 0.1)
        return mavlink.MAVLink_distance_sensor_message(
            boot_ms, RANGE_CM[0], RANGE_CM[1], min(round(slant * 100), RANGE_CM[1] + 1),
            mavlink.MAV_DISTANCE_SENSOR_LASER, 0, mavlink.MAV_SENSOR_ROTATION_PITCH_270,
            255)
    if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        return mavlink.MAVLink_attitude_quaternion_message(
            boot_ms, *quaternion(roll, 0.0, yaw), 0.0, 0.0, -w, [0.0] * 4)
    if msg_id == mavlink.MAVLINK_MSG_ID_ALTITUDE:
        above_home = amsl - ap.home_amsl  # flat ground at home's altitude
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

def _odometry(ap: Core, boot_ms: int, s: V.FleetState | V.Floats, roll: float, yaw: float,
              wind: tuple[float, float]) -> Message:
    """PX4's ODOMETRY: position NED from home, the attitude, and the velocity and rates
    in the body frame (FRD); covariances unknown."""
    i = ap.index
    v, th, w = s.v[i], s.th[i], s.w[i]
    we, wn = wind if s.airborne[i] else (0.0, 0.0)
    ve, vn = v * math.cos(th) + we, v * math.sin(th) + wn
    vd = -ap.climb_rate
    # NED to body: yaw, then roll (level pitch)
    fwd = vn * math.cos(yaw) + ve * math.sin(yaw)
    right = -vn * math.sin(yaw) + ve * math.cos(yaw)
    cr, sr = math.cos(roll), math.sin(roll)
    yaw_rate = -w
    nan21 = [math.nan] * 21
    return mavlink.MAVLink_odometry_message(
        boot_ms * 1000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
        float(s.y[i] - ap.home[1]), float(s.x[i] - ap.home[0]),
        float(ap.home[2] - s.alt[i]), quaternion(roll, 0.0, yaw),
        fwd, right * cr + vd * sr, -right * sr + vd * cr,
        0.0, yaw_rate * sr, yaw_rate * cr, nan21, nan21, 0,
        mavlink.MAV_ESTIMATOR_TYPE_GPS_INS, 100)
