"""How the simulated autopilot takes its guidance in the setpoint mode: SET_POSITION_TARGET
(global or local; position, velocity, yaw rate), dated on the sender's clock, with an air
start's gate; and ArduPlane's GUIDED slew commands (course, airspeed, altitude).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Message
from mavlink_bridge.frames import heading_from_yaw
from mavlink_bridge.profiles import IGNORE_ACC, IGNORE_POS, IGNORE_VEL, IGNORE_YAW_RATE
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.core import Core
from mavlink_bridge.sim.modes import go, set_airspeed
from planner.guidance import eas2tas
from planner.model import GRAVITY

GCS_RESTART = 2.0  # s: a sender's clock offset this far above its least is a new clock
MAX_CATCH_UP = 3.0  # s of flight: the most an air start's gate moves a vehicle on
HEADING_TYPE_COG, HEADING_TYPE_HEADING = 0, 1
SPEED_TYPE_AIRSPEED = 0


def least(offset: float | None, sample: float) -> float:
    """The least clock offset seen (the least delay), started afresh when a sample is
    ``GCS_RESTART`` seconds above it: the sender's clock began again (a new ground station
    process), and the old least belongs to a clock that is gone."""
    if offset is None or sample < offset or sample > offset + GCS_RESTART:
        return sample
    return offset


def setpoint(ap: Core, m: Message, local: bool, t: float, s: V.FleetState,
             cmd: V.FleetCommand) -> None:
    """A SET_POSITION_TARGET_GLOBAL_INT or _LOCAL_NED, flown when armed in the setpoint
    mode: a position alone is flown to and circled, a velocity alone flown as a course,
    both tracked as a moving reference."""
    if not (ap.guided and ap.armed):
        return
    i = ap.index
    if local:
        if m.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED,
                                      mavlink.MAV_FRAME_LOCAL_OFFSET_NED):
            ap.stats.unsupported_commands += 1  # body frames: not flown
            return
        x, y, alt = ap.home[0] + m.y, ap.home[1] + m.x, ap.home[2] - m.z
    else:
        frame = m.coordinate_frame
        if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            amsl = m.alt
        elif frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                       mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            amsl = ap.home_amsl + m.alt  # above home
        else:  # terrain frames: this simulator has no terrain
            ap.stats.unsupported_commands += 1
            return
        x, y, alt = ap.geo.to_enu(m.lat_int * 1e-7, m.lon_int * 1e-7, amsl)
    ap.stats.setpoints += 1
    if ap.divert is not None and ap.divert[0] <= t < ap.divert[3]:  # flown elsewhere
        ap.last_setpoint = t
        go(ap, V.GOTO, t, cmd, px=ap.divert[1], py=ap.divert[2], alt=alt)
        return
    if m.type_mask & IGNORE_POS == IGNORE_POS:
        _velocity_only(ap, m, t, s, cmd)
        return
    # The setpoint holds at the sender's time_boot_ms; map that onto this clock by the
    # least offset seen (the least latency), so transport delay does not lag the
    # reference (it matters at high speed-ups).
    ap.gcs_offset = least(ap.gcs_offset, t - m.time_boot_ms * 1e-3)
    sync = ap.sync_offsets.get(m.get_srcSystem())
    if sync is not None and 0.0 < ap.gcs_offset - sync < GCS_RESTART:
        # TIMESYNC requests date the same clock, and many came first: their least
        # delay dates the first setpoints too (the start gate's included)
        ap.gcs_offset = sync
    if not ap.started and s.airborne[i]:
        catch_up(ap, t, m.time_boot_ms * 1e-3, x, y, sync, s)
    t = min(t, m.time_boot_ms * 1e-3 + ap.gcs_offset)
    if ap.fl.line_following:
        _npfg(ap, m, t, x, y, alt, cmd)
        return
    w_ref = 0.0 if m.type_mask & IGNORE_YAW_RATE else -m.yaw_rate
    vx: float | None
    vy: float | None
    if not m.type_mask & IGNORE_VEL:
        vx, vy = m.vy, m.vx  # NED to ENU
    elif ap.prev_position is not None and 0 < t - ap.prev_position[2] <= 2.0:
        # position only (PX4 fixed-wing OFFBOARD): the reference's velocity and turn
        # rate from successive setpoints
        px, py, pt = ap.prev_position
        vx, vy = (x - px) / (t - pt), (y - py) / (t - pt)
        if ap.prev_velocity is not None and m.type_mask & IGNORE_YAW_RATE:
            pvx, pvy, pvt = ap.prev_velocity
            turn = math.atan2(pvx * vy - pvy * vx, pvx * vx + pvy * vy)
            w_ref = turn / (t - pvt) if t > pvt else 0.0
        ap.prev_velocity = (vx, vy, t)
    else:
        vx = vy = None
    ap.prev_position = (x, y, t)
    ap.last_setpoint = t
    if vx is None or vy is None or (m.type_mask & IGNORE_VEL and math.hypot(vx, vy) < 1.0):
        # a position alone, or one that stands still: flown to and circled (ArduPlane)
        go(ap, V.GOTO, t, cmd, px=x, py=y, alt=alt)
        return
    go(ap, V.TRACK, t, cmd, px=x, py=y, alt=alt, vx=vx, vy=vy, w_ref=w_ref)


def _npfg(ap: Core, m: Message, t: float, x: float, y: float, alt: float,
          cmd: V.FleetCommand) -> None:
    """PX4's fixed-wing offboard (NPFG): a position alone is flown straight at, at trim
    airspeed, and orbited on arrival; with a velocity, the line through the point along it
    is followed, curved by the acceleration's normal part (``|v x a| / |v|^3``), at trim
    airspeed: the velocity's magnitude is not flown."""
    trim = ap.param("airspeed_cruise")  # FW_AIRSPD_TRIM, read at every setpoint
    if m.type_mask & IGNORE_VEL == IGNORE_VEL:
        go(ap, V.GOTO, t, cmd, px=x, py=y, alt=alt)
    else:
        vx, vy = m.vy, m.vx  # NED to ENU
        w_ref = 0.0
        if m.type_mask & IGNORE_ACC != IGNORE_ACC:
            ax, ay = m.afy, m.afx
            w_ref = (vx * ay - vy * ax) / max(vx * vx + vy * vy, 1.0)
        go(ap, V.LINE, t, cmd, px=x, py=y, alt=alt, vx=vx, vy=vy, w_ref=w_ref)
    cmd.speed[ap.index] = trim


def _velocity_only(ap: Core, m: Message, t: float, s: V.FleetState,
                   cmd: V.FleetCommand) -> None:
    """Fly that velocity (its course, at its speed), where it is."""
    if m.type_mask & IGNORE_VEL == IGNORE_VEL:
        return  # nothing to fly
    i = ap.index
    ve, vn = m.vy, m.vx
    if math.hypot(ve, vn) > 0.1:
        cmd.mode[i], cmd.course[i] = V.COURSE, math.atan2(vn, ve)
        # a speed over the ground, not an airspeed: as the equivalent airspeed that
        # flies it here (cmd.speed is EAS)
        cmd.speed[i] = math.hypot(ve, vn) / eas2tas(ap.geo.alt0 + s.alt[i])
        cmd.accel[i] = GRAVITY
        cmd.alt_ref[i] = s.alt[i]
        ap.last_setpoint = t
        if ap.armed:
            ap.started = True


def catch_up(ap: Core, now: float, stamp: float, x: float, y: float, sync: float | None,
             s: V.FleetState) -> None:
    """An air start's gate. The vehicle waits at its start state (flying it, as far as the
    mission is concerned) for its first setpoint, whose position ``(x, y)`` holds from
    ``stamp`` (the sender's clock; dated by the ground station's clock as its TIMESYNC
    requests show it, when known). It goes on from there: moved along its start heading
    abreast of that position, plus what it flew while the setpoint was on its way. So
    neither the link's delay nor the ground station's start lead makes it start late or
    early; across track it is not moved. A setpoint more than ``MAX_CATCH_UP`` seconds of
    flight away along track opens the gate where the vehicle is."""
    i = ap.index
    late = 0.0
    if sync is not None:
        late = min(max(now - (stamp + sync), 0.0), MAX_CATCH_UP)
    # along its ground track: the air velocity plus the wind
    gx = s.v[i] * math.cos(s.th[i]) + ap.wind[0]
    gy = s.v[i] * math.sin(s.th[i]) + ap.wind[1]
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


def slew(ap: Core, m: Message, is_int: bool, s: V.FleetState, cmd: V.FleetCommand) -> int:
    """ArduPlane's GUIDED slew commands: airspeed, altitude, course."""
    if not ap.guided:
        return mavlink.MAV_RESULT_FAILED
    i, c = ap.index, m.command
    if c == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
        if int(m.param1) != SPEED_TYPE_AIRSPEED:
            return mavlink.MAV_RESULT_DENIED
        return set_airspeed(ap, m.param2, cmd)
    if c == mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
        z = m.z if is_int else m.param7
        frame = m.frame if is_int else mavlink.MAV_FRAME_GLOBAL
        if z in (0.0, -1.0):
            return mavlink.MAV_RESULT_DENIED
        if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            cmd.alt_ref[i] = ap.up_here(s, z)
        elif frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                       mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            cmd.alt_ref[i] = ap.up_here(s, ap.home_amsl + z)
        else:
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED
    if not 0.0 <= m.param2 < 360.0 or int(m.param1) not in (HEADING_TYPE_COG,
                                                              HEADING_TYPE_HEADING):
        return mavlink.MAV_RESULT_DENIED
    cmd.mode[i], cmd.course[i] = V.COURSE, heading_from_yaw(math.radians(m.param2))
    cmd.accel[i] = max(m.param3, 0.05)  # ArduPlane's floor
    if ap.armed:
        ap.started = True  # an air start's gate opens on the first steering command
    if cmd.speed[i] <= 0:
        cmd.speed[i] = s.v[i]
    return mavlink.MAV_RESULT_ACCEPTED
