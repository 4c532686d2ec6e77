"""What one simulated autopilot says and does on its MAVLink link, as a ground station
sees it: heartbeat and telemetry at their intervals, commands acknowledged, setpoints
honoured in GUIDED (ArduPlane) or OFFBOARD (PX4) mode.

Flight behaviour: the vehicle waits at the mission's initial state, frozen, until it is
armed and receives its first setpoint or reposition (a start gate, so every vehicle starts
on the mission clock). After that it never stops: with no setpoint for ``timeout`` it
circles where it is, as ArduPlane does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.frames import yaw_from_heading
from mavlink_bridge.setpoints import (
    ARDUPLANE_GUIDED,
    IGNORE_VEL,
    IGNORE_YAW_RATE,
    PX4_OFFBOARD_MAIN,
)
from mavlink_bridge.sim import vehicle as V
from planner.geodesy import Geodetic

# ArduPlane mode numbers this simulator flies; PX4 main modes are in bits 16-23.
ARDUPLANE_LOITER, ARDUPLANE_CIRCLE = 12, 1
PX4_AUTO_MAIN, PX4_LOITER_SUB = 4, 3
GRAVITY = 9.80665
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
}
STREAMABLE = set(DEFAULT_INTERVALS)
_ADDRESSED = frozenset(("COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_GLOBAL_INT",
                        "SET_POSITION_TARGET_LOCAL_NED", "SET_MODE"))


@dataclass
class Stats:
    ignored_commands: int = 0  # from a system other than the ground station, or not for us
    unsupported_commands: int = 0
    setpoints: int = 0


class Autopilot:
    """One vehicle's link behaviour. ``index`` is its slot in the vectorised state."""

    def __init__(self, index: int, ident: str, sysid: int, channel: Channel, geo: Geodetic,
                 gcs_sysid: int, flavour: str, home: tuple[float, float, float],
                 timeout: float, loiter_radius: float) -> None:
        self.index, self.id, self.sysid, self.ch, self.geo = index, ident, sysid, channel, geo
        self.gcs_sysid, self.flavour, self.timeout = gcs_sysid, flavour, timeout
        self.home = home  # ENU (x, y, alt above origin) of the local NED origin
        self.loiter_radius = loiter_radius
        self.armed = False
        self.custom_mode = 0 if flavour == "ardupilot" else (PX4_AUTO_MAIN << 16)
        self.intervals = dict(DEFAULT_INTERVALS)
        self.started = False
        self.last_setpoint: float | None = None
        self._prev_position: tuple[float, float, float] | None = None
        self._prev_velocity: tuple[float, float, float] | None = None
        self.goto_speed = 0.0
        self.gcs_offset: float | None = None
        self.pending_requests: list[int] = []
        self.changed_intervals: list[int] = []
        self.stats = Stats()

    # -- modes -----------------------------------------------------------------------
    @property
    def guided(self) -> bool:
        if self.flavour == "ardupilot":
            return self.custom_mode == ARDUPLANE_GUIDED
        return (self.custom_mode >> 16) & 0xFF == PX4_OFFBOARD_MAIN

    def _mode_ok(self, custom: int) -> bool:
        if self.flavour == "ardupilot":
            return custom in (ARDUPLANE_GUIDED, ARDUPLANE_LOITER, ARDUPLANE_CIRCLE)
        main = (custom >> 16) & 0xFF
        return main == PX4_OFFBOARD_MAIN or (main == PX4_AUTO_MAIN and
                                             (custom >> 24) & 0xFF in (0, PX4_LOITER_SUB))

    # -- incoming ----------------------------------------------------------------------
    def handle(self, msg: Message, t: float, s: V.VehicleState, cmd: V.Command) -> None:
        """React to one message at simulated time ``t``; may change ``cmd`` in place."""
        name = msg.get_type()
        if name in _ADDRESSED and (msg.get_srcSystem() != self.gcs_sysid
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

    def _command(self, m: Message, is_int: bool, t: float, s: V.VehicleState,
                 cmd: V.Command) -> int:
        c = m.command
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 >= 0.5
            if not self.armed:
                cmd.mode[self.index] = V.HOLD
                self.started = False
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
                self.intervals[msg_id] = DEFAULT_INTERVALS[msg_id]
            elif interval < 0:
                self.intervals[msg_id] = math.inf
            else:
                self.intervals[msg_id] = interval * 1e-6
            self.changed_intervals.append(msg_id)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(m.param1)
            if msg_id not in STREAMABLE:
                return mavlink.MAV_RESULT_DENIED
            self.pending_requests.append(msg_id)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_REPOSITION:
            if is_int:
                lat, lon = m.x * 1e-7, m.y * 1e-7
            else:
                lat, lon = m.param5, m.param6
            x, y, alt = self.geo.to_enu(lat, lon, m.z if is_int else m.param7)
            if int(m.param2) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                self._set_mode(ARDUPLANE_GUIDED if self.flavour == "ardupilot"
                               else PX4_OFFBOARD_MAIN << 16, s, cmd)
            if m.param1 > 0:
                self.goto_speed = float(m.param1)
            self._go(V.GOTO, t, cmd, px=x, py=y, alt=alt)
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
            if m.param2 > 0:
                self.goto_speed = float(m.param2)
                cmd.speed[self.index] = self.goto_speed
            return mavlink.MAV_RESULT_ACCEPTED
        self.stats.unsupported_commands += 1
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, custom: int, s: V.VehicleState, cmd: V.Command) -> bool:
        if not self._mode_ok(custom):
            return False
        self.custom_mode = custom
        if not self.guided and self.armed:
            self.loiter_here(s, cmd)
        return True

    def _setpoint(self, m: Message, local: bool, t: float, s: V.VehicleState,
                  cmd: V.Command) -> None:
        if not (self.guided and self.armed):
            return
        self.stats.setpoints += 1
        if local:
            x, y, alt = self.home[0] + m.y, self.home[1] + m.x, self.home[2] - m.z
        else:
            x, y, alt = self.geo.to_enu(m.lat_int * 1e-7, m.lon_int * 1e-7, m.alt)
        # The setpoint holds at the sender's time_boot_ms; map that onto this clock by the
        # least offset seen (the least latency), so transport delay does not lag the
        # reference (it matters at high speed-ups).
        sample = t - m.time_boot_ms * 1e-3
        if self.gcs_offset is None or sample < self.gcs_offset:
            self.gcs_offset = sample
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
        if vx is None:
            self._go(V.GOTO, t, cmd, px=x, py=y, alt=alt)
            return
        self._go(V.TRACK, t, cmd, px=x, py=y, alt=alt, vx=vx, vy=vy, w_ref=w_ref)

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
        if not self.armed or not self.started:
            cmd.mode[i] = V.HOLD
            return
        mode = cmd.mode[i]
        if mode == V.TRACK and self.last_setpoint is not None \
                and t - self.last_setpoint > self.timeout:
            self.loiter_here(s, cmd)
        elif mode == V.GOTO and math.hypot(cmd.px[i] - s.x[i], cmd.py[i] - s.y[i]) \
                < WP_RADIUS:
            # arrived: circle the target point, as ArduPlane does
            cmd.mode[i], cmd.cx[i], cmd.cy[i] = V.LOITER, cmd.px[i], cmd.py[i]
            cmd.radius[i], cmd.turn[i] = self.loiter_radius, 1.0

    # -- outgoing ----------------------------------------------------------------------
    def telemetry(self, msg_id: int, t: float, boot_ms: int, s: V.VehicleState,
                  errors: int, rng_noise: tuple[float, float]) -> Message:
        i = self.index
        x, y = s.x[i] + rng_noise[0], s.y[i] + rng_noise[1]
        alt, th, v, w = s.alt[i], s.th[i], s.v[i], s.w[i]
        yaw = yaw_from_heading(th)
        origin_alt = self.geo.alt0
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
            vn, ve = v * math.sin(th), v * math.cos(th)
            return mavlink.MAVLink_global_position_int_message(
                boot_ms, lat, lon, round(alt_amsl * 1000), round((alt - self.home[2]) * 1000),
                round(vn * 100), round(ve * 100), 0, round(math.degrees(yaw) % 360 * 100) % 36000)
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mavlink.MAVLink_local_position_ned_message(
                boot_ms, y - self.home[1], x - self.home[0], self.home[2] - alt,
                v * math.sin(th), v * math.cos(th), 0.0)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            roll = math.atan(v * w / GRAVITY)  # coordinated turn, banked left for w > 0
            return mavlink.MAVLink_attitude_message(boot_ms, -roll, 0.0, yaw, 0.0, 0.0, -w)
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            return mavlink.MAVLink_vfr_hud_message(
                v, v, round(math.degrees(yaw)) % 360, 60 if self.armed else 0,
                origin_alt + alt, 0.0)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                       | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
            return mavlink.MAVLink_sys_status_message(
                sensors, sensors, sensors, 150, 12600, 1000, 95, 0, min(errors, 65535),
                0, 0, 0, 0, 0, 0, 0)
        lat, lon, home_amsl = self.geo.to_int(*self.home)
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return mavlink.MAVLink_home_position_message(
                lat, lon, round(home_amsl * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0, boot_ms * 1000)
        return mavlink.MAVLink_gps_global_origin_message(lat, lon, round(home_amsl * 1000),
                                                         boot_ms * 1000)

