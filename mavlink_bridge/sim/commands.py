"""COMMAND_LONG and COMMAND_INT as the simulated autopilot answers them: one handler per
MAV_CMD (:data:`HANDLERS`), each returning its COMMAND_ACK result, or None where the
flavour has not got the command; then the flavour's refusals of what it parses but this
simulator does not fly; anything else is UNSUPPORTED. Where the two autopilots differ, the
handler asks the flavour.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Message
from mavlink_bridge.sim import fence, modes
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.core import Core
from mavlink_bridge.sim.flavours import ARDUPLANE_LOITER, ARM_WAITING, ON_REQUEST, PX4_LAND
from mavlink_bridge.sim.services import clamp_interval
from mavlink_bridge.sim.setpoints import slew

FORCE = 21196  # ARM_DISARM param2: force (disarm in flight)
Handler = Callable[[Core, Message, bool, float, V.FleetState, V.FleetCommand], "int | None"]
HANDLERS: dict[int, Handler] = {}


def answer(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
           cmd: V.FleetCommand) -> int:
    """The COMMAND_ACK result of command ``m`` (a NaN or infinity where a number is due:
    DENIED, "supported, invalid parameters")."""
    handler = HANDLERS.get(m.command)
    try:
        result = handler(ap, m, is_int, t, s, cmd) if handler is not None else None
    except (ValueError, OverflowError):
        return mavlink.MAV_RESULT_DENIED
    if result is not None:
        return result
    refusal = ap.fl.refusals.get(m.command)
    if refusal is not None:
        result, text = refusal[ap.armed]
        if text is not None:
            ap.text(mavlink.MAV_SEVERITY_CRITICAL, text)
        if result is not None:
            return result
    ap.stats.unsupported_commands += 1
    return mavlink.MAV_RESULT_UNSUPPORTED


def handles(*commands: int) -> Callable[[Handler], Handler]:
    def register(f: Handler) -> Handler:
        for c in commands:
            HANDLERS[c] = f
        return f
    return register


def _result(ok: bool, refused: int = mavlink.MAV_RESULT_DENIED) -> int:
    return mavlink.MAV_RESULT_ACCEPTED if ok else refused


@handles(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
def arm_disarm(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
               cmd: V.FleetCommand) -> int:
    i = ap.index
    arm = m.param1 >= 0.5
    if not arm and ap.armed and s.airborne[i] and m.param2 != FORCE:
        result, text = ap.fl.disarm_in_flight  # only forced (21196) in flight
        if text is not None:
            ap.text(mavlink.MAV_SEVERITY_CRITICAL, text)
        assert result is not None
        return result
    if arm and not ap.armed and (t < ap.ready_after or ap.refuse_arm):
        ap.text(mavlink.MAV_SEVERITY_CRITICAL, f"Arm: {ap.refuse_arm}"
                if ap.refuse_arm else ARM_WAITING)
        return mavlink.MAV_RESULT_FAILED
    if arm and not ap.armed:
        ap.armed_at = t
    ap.armed = arm
    if not ap.armed:
        cmd.mode[i] = V.HOLD
        ap.started = False
    elif ap.custom_mode == ap.fl.takeoff_mode:
        modes.takeoff(ap, s, cmd)
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_NAV_TAKEOFF)
def nav_takeoff(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                cmd: V.FleetCommand) -> int:
    """PX4: AUTO.TAKEOFF, armed or not (it takes off once armed), to param7 AMSL or the
    take-off altitude. ArduPlane takes off so only as a QuadPlane (FAILED here); a
    COMMAND_INT's frame must be LOCAL_OFFSET_NED, where it converts a COMMAND_LONG's (else
    DENIED)."""
    if not ap.fl.takeoff_command:
        return mavlink.MAV_RESULT_DENIED if is_int and m.frame \
            != mavlink.MAV_FRAME_LOCAL_OFFSET_NED else mavlink.MAV_RESULT_FAILED
    alt = m.z if is_int else m.param7
    if math.isfinite(alt):
        ap.set_param("takeoff_alt", alt - ap.home_amsl)
    else:
        ap.text(mavlink.MAV_SEVERITY_INFO, "Using default takeoff altitude: "
                f"{ap.takeoff_alt:.1f} m")
    ap.custom_mode = ap.fl.takeoff_mode
    if ap.armed:
        modes.takeoff(ap, s, cmd)
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_DO_SET_MODE)
def do_set_mode(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                cmd: V.FleetCommand) -> int:
    if not int(m.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return mavlink.MAV_RESULT_DENIED
    custom, result, said = ap.fl.requested_mode(m.param2, m.param3)
    if said is not None:
        ap.text(*said)
    if custom is None:
        return result
    refused = fence.refuses(ap, custom)
    if refused is not None:
        ap.text(mavlink.MAV_SEVERITY_NOTICE, refused)
        return mavlink.MAV_RESULT_FAILED
    return _result(modes.set_mode(ap, custom, s, cmd))


@handles(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
def set_message_interval(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                         cmd: V.FleetCommand) -> int:
    msg_id, interval = int(m.param1), m.param2
    if msg_id not in ap.fl.streamable:
        if ap.fl.unknown_interval_text:
            ap.text(mavlink.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})")
        return ap.fl.no_such_message[0]
    if interval == 0:
        ap.intervals[msg_id] = ap.fl.intervals.get(msg_id, math.inf)
    elif interval < 0:
        ap.intervals[msg_id] = math.inf
    elif not math.isfinite(interval):
        return mavlink.MAV_RESULT_DENIED
    else:
        ap.intervals[msg_id] = clamp_interval(interval * 1e-6)
    ap.changed_intervals.append(msg_id)
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_REQUEST_MESSAGE)
def request_message(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                    cmd: V.FleetCommand) -> int:
    msg_id = int(m.param1)
    if msg_id not in ap.fl.streamable and msg_id not in ON_REQUEST:
        return ap.fl.no_such_message[1]
    if msg_id == mavlink.MAVLINK_MSG_ID_WIND_COV and not s.airborne[ap.index]:
        return mavlink.MAV_RESULT_DENIED  # PX4: no wind estimate on the ground
    ap.pending_requests.append(msg_id)
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_GET_HOME_POSITION)
def request_legacy(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                   cmd: V.FleetCommand) -> int:
    ap.pending_requests.append(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                               if m.command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
                               else mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_NAV_LOITER_UNLIM)
def loiter_unlim(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                 cmd: V.FleetCommand) -> int | None:
    if not ap.fl.loiter_command:
        return None
    return _result(modes.set_mode(ap, ARDUPLANE_LOITER, s, cmd), mavlink.MAV_RESULT_FAILED)


@handles(mavlink.MAV_CMD_DO_CHANGE_SPEED)
def change_speed(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                 cmd: V.FleetCommand) -> int:
    if ap.fl.speed_modes is not None and ap.custom_mode not in ap.fl.speed_modes:
        return mavlink.MAV_RESULT_FAILED  # ArduPlane: only in GUIDED or AUTO
    # speed -1 or 0: unchanged
    return modes.set_airspeed(ap, m.param2, cmd) if m.param2 > 0 \
        else mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_NAV_LAND)
def nav_land(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
             cmd: V.FleetCommand) -> int | None:
    """PX4's AUTO.LAND (ArduPlane lands only from a mission: UNSUPPORTED)."""
    if not ap.fl.land_command:
        return None
    if not modes.set_mode(ap, PX4_LAND, s, cmd):
        return mavlink.MAV_RESULT_DENIED
    ap.text(mavlink.MAV_SEVERITY_INFO, "Landing at current position")
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_DO_ORBIT)
def do_orbit(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
             cmd: V.FleetCommand) -> int | None:
    return modes.orbit(ap, m, is_int, s, cmd) if ap.fl.orbit_command else None


@handles(mavlink.MAV_CMD_MISSION_START)
def mission_start(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                  cmd: V.FleetCommand) -> int:
    if not ap.fl.mission_range and (m.param1 != 0 or m.param2 != 0):
        return mavlink.MAV_RESULT_DENIED  # ArduPlane: first/last item unsupported
    if not ap.missions.mission:
        if not ap.fl.empty_mission_rtl:
            ap.text(mavlink.MAV_SEVERITY_CRITICAL, "Mission start denied! No valid mission")
            return mavlink.MAV_RESULT_DENIED
        # ArduPlane: AUTO, at once done, and RTL
        ap.text(mavlink.MAV_SEVERITY_INFO, "Mission complete, changing mode to RTL")
        return _result(modes.set_mode(ap, ap.fl.rtl_mode, s, cmd), mavlink.MAV_RESULT_FAILED)
    if m.param1 > 0:
        ap.missions.current = int(m.param1)
    return _result(modes.set_mode(ap, ap.fl.auto_mode, s, cmd))


@handles(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
def return_to_launch(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                     cmd: V.FleetCommand) -> int:
    if not modes.set_mode(ap, ap.fl.rtl_mode, s, cmd):
        return mavlink.MAV_RESULT_DENIED
    if ap.fl.rtl_text is not None:
        ap.text(mavlink.MAV_SEVERITY_INFO, ap.fl.rtl_text)
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_DO_REPOSITION)
def reposition(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
               cmd: V.FleetCommand) -> int | None:
    """Fly to a point: ArduPlane in GUIDED (COMMAND_INT only), PX4 in Hold."""
    if not is_int and not ap.fl.reposition_long:
        return None
    lat, lon = (m.x * 1e-7, m.y * 1e-7) if is_int else (m.param5, m.param6)
    z = m.z if is_int else m.param7
    if is_int and m.frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                              mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        z += ap.home_amsl  # above home (MAVProxy's guided)
    elif is_int and m.frame not in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
        return mavlink.MAV_RESULT_DENIED  # terrain frames: no terrain here
    x, y, alt = ap.geo.to_enu(lat, lon, z)
    change = int(m.param2) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    if ap.fl.reposition_needs_guided and not change and not ap.guided:
        return mavlink.MAV_RESULT_FAILED  # ArduPlane: in GUIDED, or told to enter it
    if change:
        modes.set_mode(ap, ap.fl.reposition_mode, s, cmd)
    if m.param1 > 0:
        ap.goto_speed = float(m.param1)
    modes.go(ap, V.GOTO, t, cmd, px=x, py=y, alt=alt)
    return mavlink.MAV_RESULT_ACCEPTED


@handles(mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_GUIDED_CHANGE_HEADING,
         mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE)
def guided_slew(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
                cmd: V.FleetCommand) -> int | None:
    return slew(ap, m, is_int, s, cmd) if ap.fl.slew_commands else None


@handles(mavlink.MAV_CMD_DO_SET_HOME)
def set_home(ap: Core, m: Message, is_int: bool, t: float, s: V.FleetState,
             cmd: V.FleetCommand) -> int:
    """DO_SET_HOME: here (param1 1), or the given point (AMSL); ACCEPTED, as both
    autopilots answer. RTL, HOME_POSITION and the altitude above home follow it."""
    i = ap.index
    if m.param1 >= 0.5:
        ap.home = (float(s.x[i]), float(s.y[i]), float(s.alt[i]))
        return mavlink.MAV_RESULT_ACCEPTED
    lat, lon = (m.x * 1e-7, m.y * 1e-7) if is_int else (m.param5, m.param6)
    z = m.z if is_int else m.param7
    if not all(math.isfinite(v) for v in (lat, lon, z)) or not (
            -90 <= lat <= 90 and -180 <= lon <= 180):
        return mavlink.MAV_RESULT_DENIED
    ap.home = ap.geo.to_enu(lat, lon, z)
    return mavlink.MAV_RESULT_ACCEPTED
