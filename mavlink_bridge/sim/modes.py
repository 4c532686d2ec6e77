"""What the simulated autopilot flies in each mode: take-off, hold, loiter, return, land,
go-to, and AUTO's uploaded mission, written into the fleet's command arrays (``cmd``)
for the vehicle's slot. Each function acts on one autopilot (:class:`.core.Core`).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Message
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.core import Core
from planner.model import GRAVITY

WP_RADIUS = 90.0  # m: a go-to point is reached inside this (ArduPlane's WP_RADIUS default)


def set_mode(ap: Core, custom: int, s: V.FleetState, cmd: V.FleetCommand) -> bool:
    """Enter ``custom``; False (with ArduPilot's STATUSTEXT) if the flavour has not got it."""
    if not ap.fl.mode_ok(custom):
        ap.text(mavlink.MAV_SEVERITY_WARNING, "Flight mode change failed")
        return False
    ap.custom_mode = custom
    ap.auto = None
    if not ap.armed:
        return True
    i = ap.index
    kind = ap.fl.kind(custom)
    if kind == "straight" and ap.started and s.airborne[i]:
        cmd.mode[i], cmd.alt_ref[i] = V.STRAIGHT, s.alt[i]
    elif kind == "auto":
        auto_start(ap, s, cmd)
    elif kind == "land":
        land(ap, s, cmd)
    elif custom == ap.fl.takeoff_mode:
        takeoff(ap, s, cmd)
    elif custom == ap.fl.rtl_mode:
        rtl(ap, s, cmd)
    elif not (ap.fl.offboard_waits and ap.guided) and ap.started and s.airborne[i]:
        # ArduPlane's GUIDED, LOITER, CIRCLE circle where it is; PX4's OFFBOARD waits
        # for its setpoints
        loiter_here(ap, s, cmd)
    return True


def takeoff(ap: Core, s: V.FleetState, cmd: V.FleetCommand) -> None:
    """Roll and climb on the runway heading to the take-off altitude above home."""
    i = ap.index
    if s.airborne[i]:
        hold(ap, s, cmd)
        return
    cmd.mode[i] = V.TAKEOFF
    cmd.alt_ref[i] = ap.home[2] + ap.takeoff_alt
    cmd.speed[i] = ap.param("airspeed_cruise")
    ap.started = True
    ap.text(mavlink.MAV_SEVERITY_INFO, f"Takeoff to {ap.takeoff_alt:.0f}m")


def hold(ap: Core, s: V.FleetState, cmd: V.FleetCommand) -> None:
    """Circle where it is (PX4: in AUTO.LOITER, as after a take-off)."""
    if ap.fl.hold_mode is not None:
        ap.custom_mode = ap.fl.hold_mode
    loiter_here(ap, s, cmd)


def loiter_here(ap: Core, s: V.FleetState, cmd: V.FleetCommand) -> None:
    """Circle counter-clockwise, entering tangentially from the current position."""
    i, r = ap.index, ap.loiter_radius
    th = s.th[i]
    cmd.mode[i] = V.LOITER
    cmd.cx[i], cmd.cy[i] = s.x[i] - r * math.sin(th), s.y[i] + r * math.cos(th)
    cmd.radius[i], cmd.turn[i] = r, 1.0
    cmd.alt_ref[i] = s.alt[i]


def go(ap: Core, mode: int, t: float, cmd: V.FleetCommand, px: float, py: float, alt: float,
       vx: float = 0.0, vy: float = 0.0, w_ref: float = 0.0) -> None:
    """Fly to (GOTO) or along (TRACK) a reference that holds from ``t``."""
    i = ap.index
    cmd.mode[i], cmd.px[i], cmd.py[i], cmd.alt_ref[i] = mode, px, py, alt
    cmd.vx[i], cmd.vy[i], cmd.w_ref[i], cmd.t_ref[i] = vx, vy, w_ref, t
    cmd.speed[i] = ap.goto_speed
    ap.last_setpoint = t
    if ap.armed:
        ap.started = True


def rtl(ap: Core, s: V.FleetState, cmd: V.FleetCommand) -> None:
    i = ap.index
    go(ap, V.GOTO, 0.0, cmd, px=ap.home[0], py=ap.home[1], alt=s.alt[i])
    cmd.speed[i] = ap.param("airspeed_cruise")


def land(ap: Core, s: V.FleetState, cmd: V.FleetCommand) -> None:
    """Land straight ahead: the course held, the approach airspeed (the band's low end
    plus a tenth), down to home's altitude at the vehicle's climb rate."""
    i = ap.index
    if not s.airborne[i]:
        return
    cmd.mode[i], cmd.course[i] = V.COURSE, math.atan2(
        s.v[i] * math.sin(s.th[i]) + ap.wind[1], s.v[i] * math.cos(s.th[i]) + ap.wind[0])
    cmd.speed[i] = 1.1 * ap.param("airspeed_min")
    cmd.accel[i], cmd.alt_ref[i] = GRAVITY, ap.home[2]
    ap.landing, ap.started = True, True
    ap.text(mavlink.MAV_SEVERITY_INFO, "Landing")


def set_airspeed(ap: Core, speed: float, cmd: V.FleetCommand) -> int:
    """Fly at ``speed`` (m/s of equivalent airspeed, as ArduPlane's DO_CHANGE_SPEED) from
    now on, if inside the airspeed band."""
    if not ap.param("airspeed_min") <= speed <= ap.param("airspeed_max"):
        return mavlink.MAV_RESULT_FAILED
    ap.goto_speed = float(speed)
    cmd.speed[ap.index] = ap.goto_speed
    return mavlink.MAV_RESULT_ACCEPTED


def orbit(ap: Core, m: Message, is_int: bool, s: V.FleetState, cmd: V.FleetCommand) -> int:
    """PX4's DO_ORBIT: circle a point (param1 radius, positive clockwise; the centre
    where the vehicle is when not given), in Hold."""
    i = ap.index
    lat, lon = (m.x * 1e-7, m.y * 1e-7) if is_int else (m.param5, m.param6)
    if (is_int and m.x == 0 and m.y == 0) or not (math.isfinite(lat) and math.isfinite(lon)):
        x, y = float(s.x[i]), float(s.y[i])
    else:
        x, y, _ = ap.geo.to_enu(lat, lon, ap.home_amsl)
    z = m.z if is_int else m.param7
    alt = ap.up_here(s, z) if math.isfinite(z) and z != 0 else float(s.alt[i])
    radius = m.param1 if math.isfinite(m.param1) and m.param1 != 0 else ap.loiter_radius
    if not ap.armed or not s.airborne[i]:
        return mavlink.MAV_RESULT_ACCEPTED  # PX4 on the ground: accepted, nothing done
    if ap.fl.hold_mode is not None:
        ap.custom_mode = ap.fl.hold_mode
    ap.auto = None
    cmd.mode[i], cmd.cx[i], cmd.cy[i], cmd.alt_ref[i] = V.LOITER, x, y, alt
    cmd.radius[i], cmd.turn[i] = abs(radius), -1.0 if radius > 0 else 1.0
    ap.started = True
    return mavlink.MAV_RESULT_ACCEPTED


# -- AUTO: flying the uploaded mission ------------------------------------------------
def item_target(ap: Core, it: Message, s: V.FleetState) -> tuple[float, float, float]:
    """A mission item's position (ENU x, y, alt above the origin): lat/lon 0/0 is where
    the vehicle is; altitude by the item's frame (AMSL, or above home; terrain frames as
    above home: there is no terrain here); 0 keeps the current altitude."""
    i = ap.index
    if it.x == 0 and it.y == 0:
        x, y = float(s.x[i]), float(s.y[i])
    else:
        x, y, _ = ap.geo.to_enu(it.x * 1e-7, it.y * 1e-7, ap.home_amsl)
    if it.z == 0 and it.command != mavlink.MAV_CMD_NAV_LAND:
        return x, y, float(s.alt[i])
    amsl = it.z if it.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT) \
        else ap.home_amsl + it.z
    return x, y, ap.up_here(s, amsl)


def auto_start(ap: Core, s: V.FleetState, cmd: V.FleetCommand) -> None:
    """Enter AUTO: fly the mission from its current item (not before the flavour's
    first: ArduPilot's item 0 is home)."""
    ap.missions.current = max(ap.missions.current, ap.fl.first_item)
    auto_item(ap, s, cmd, 0.0)


def auto_item(ap: Core, s: V.FleetState, cmd: V.FleetCommand, t: float) -> None:
    """Start the current item; DO_ items act and move on at once."""
    items, i = ap.missions.mission, ap.index
    while ap.missions.current < len(items):
        it = items[ap.missions.current]
        c = it.command
        if c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if it.param2 > 0:
                set_airspeed(ap, it.param2, cmd)
            auto_next(ap, s, cmd, t, reached=False)
            return
        x, y, alt = item_target(ap, it, s)
        if c == mavlink.MAV_CMD_NAV_WAYPOINT:
            go(ap, V.GOTO, t, cmd, px=x, py=y, alt=alt)
            ap.auto = ("goto", math.inf)
        elif c in (mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TURNS,
                   mavlink.MAV_CMD_NAV_LOITER_TIME):
            radius = abs(it.param3) or ap.loiter_radius
            cmd.mode[i], cmd.cx[i], cmd.cy[i], cmd.alt_ref[i] = V.LOITER, x, y, alt
            cmd.radius[i], cmd.turn[i] = radius, -1.0 if it.param3 < 0 else 1.0
            speed = max(float(s.v[i]), 1.0)
            lap = 2.0 * math.pi * radius / speed
            until = (math.inf if c == mavlink.MAV_CMD_NAV_LOITER_UNLIM else
                     t + it.param1 * lap if c == mavlink.MAV_CMD_NAV_LOITER_TURNS
                     else t + it.param1)
            ap.auto = ("hold", until)
        elif c == mavlink.MAV_CMD_NAV_TAKEOFF:
            if s.airborne[i] and s.alt[i] >= alt - 1.0:
                auto_next(ap, s, cmd, t)
                return
            ap.set_param("takeoff_alt", max(alt - ap.home[2], 5.0))
            takeoff(ap, s, cmd)
            ap.auto = ("takeoff", math.inf)
        elif c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            rtl(ap, s, cmd)
            ap.auto = None
        elif c == mavlink.MAV_CMD_NAV_LAND:
            land(ap, s, cmd)
            ap.auto = None
        else:  # not flown by this simulator: skipped
            ap.missions.current += 1
            continue
        return
    ap.auto = None
    ap.text(mavlink.MAV_SEVERITY_INFO, "Mission complete")
    loiter_here(ap, s, cmd)


def auto_next(ap: Core, s: V.FleetState, cmd: V.FleetCommand, t: float,
              reached: bool = True) -> None:
    if reached:
        ap.outbox.append(mavlink.MAVLink_mission_item_reached_message(ap.missions.current))
        ap.text(mavlink.MAV_SEVERITY_INFO, f"Reached waypoint #{ap.missions.current}")
    ap.missions.current += 1
    ap.outbox.append(mavlink.MAVLink_mission_current_message(ap.missions.current))
    auto_item(ap, s, cmd, t)


def item_done(ap: Core, t: float, s: V.FleetState, cmd: V.FleetCommand) -> bool:
    """Whether the current AUTO item is done: its waypoint reached, its loiter over."""
    if ap.auto is None:
        return False
    i = ap.index
    if ap.auto[0] == "goto":
        return cmd.mode[i] == V.GOTO and math.hypot(cmd.px[i] - s.x[i],
                                                    cmd.py[i] - s.y[i]) < WP_RADIUS
    return ap.auto[0] == "hold" and t >= ap.auto[1]
