"""What one simulated autopilot says and does on its MAVLink link, as a ground station
sees it: heartbeat and telemetry at their intervals, commands acknowledged, setpoints
honoured in GUIDED (ArduPlane) or OFFBOARD (PX4) mode.

Flight behaviour, for an air start: the vehicle waits at the mission's initial state,
frozen, until it is armed and receives its first setpoint or reposition (a start gate, so
every vehicle starts on the mission clock). After that it never stops: with no setpoint
for ``timeout`` it circles where it is, as ArduPlane does.

For a ground start it stands at its home as ArduPlane SITL does: arming is refused (with
the reason in a STATUSTEXT) until its checks pass ``ready_after`` seconds after boot; armed
in GUIDED on the ground it holds the throttle at zero; TAKEOFF (mode 13) rolls, lifts off
and climbs on the runway heading to ``TKOFF_ALT`` above home, then circles there; GUIDED in
the air circles the current position until told otherwise, and takes
GUIDED_CHANGE_HEADING / _SPEED (airspeed only) / _ALTITUDE; LOITER circles where it is; RTL
flies home and circles over it; MANUAL, STABILIZE, FBWA, FBWB and CRUISE (no pilot on the
sticks) fly straight and level; AUTO flies the uploaded mission (NAV_WAYPOINT, LOITER_UNLIM
/ _TURNS / _TIME, NAV_TAKEOFF, RTL, LAND, DO_CHANGE_SPEED; MISSION_ITEM_REACHED and
MISSION_CURRENT as it goes). Home is where it stands, or for an air start the ground below
where it booted.

The px4 flavour has PX4's lifecycle instead: it boots in AUTO.LOITER (Hold); arming is
allowed in any mode, and an armed vehicle still on the ground disarms itself after
``COM_DISARM_PRFLT`` seconds; MAV_CMD_NAV_TAKEOFF (param7 AMSL, or MIS_TAKEOFF_ALT above
home when NaN) switches to AUTO.TAKEOFF, climbs on the current heading and then holds in
AUTO.LOITER; OFFBOARD takes setpoints; AUTO.RTL flies home; AUTO.MISSION flies the mission;
NAV_LAND (AUTO.LAND) glides straight ahead to the ground, touches down and disarms 2 s
later; DO_ORBIT circles a point in Hold; DO_REPOSITION flies to a point in Hold; the manual
modes fly straight and level.

Parameters under the flavour's own names (:data:`.flavours.PARAM_NAMES`), each one the
simulator flies by: take-off altitude, loiter radius, airspeed band and cruise, bank limit
(it bounds the turn rate), system id.

The rooms: :mod:`.flavours` (the two families as data), :mod:`.core` (the state),
:mod:`.services` (mission, parameters, FTP, data streams), :mod:`.commands`,
:mod:`.modes`, :mod:`.setpoints` and :mod:`.telemetry`; this module dispatches and
supervises.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Message
from mavlink_bridge.sim import fence, modes, services
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.commands import answer
from mavlink_bridge.sim.core import Core
from mavlink_bridge.sim.setpoints import least, setpoint
from mavlink_bridge.sim.telemetry import telemetry

LANDED_DISARM = 2.0  # s on the ground after a landing before disarming (COM_DISARM_LAND)
_ADDRESSED = frozenset(("REQUEST_DATA_STREAM", "COMMAND_LONG", "COMMAND_INT",
                        "SET_POSITION_TARGET_GLOBAL_INT",
                        "SET_POSITION_TARGET_LOCAL_NED", "SET_MODE", "PARAM_SET",
                        "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "MISSION_REQUEST_LIST",
                        "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT",
                        "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL",
                        "MISSION_SET_CURRENT"))


class Autopilot(Core):
    """One vehicle's link behaviour (its state: :class:`.core.Core`)."""

    def reboot(self, t: float, silent: float, s: V.FleetState, cmd: V.FleetCommand) -> None:
        """Fault injection: restart at ``t``, silent for ``silent`` seconds, then up
        again disarmed in its boot mode with default rates and no setpoints (disarmed,
        it holds where it is, as every disarmed vehicle of this simulator does)."""
        self.boot_t, self.silent_until = t, t + silent
        self.armed = self.started = False
        self.custom_mode = self.fl.boot_mode
        self.intervals = self.fl.intervals
        self.changed_intervals.extend(self.intervals)
        self.gcs_offset = None
        self.sync_offsets.clear()
        self.prev_position = self.prev_velocity = None
        self.last_setpoint = None

    def handle(self, msg: Message, t: float, s: V.FleetState, cmd: V.FleetCommand) -> None:
        """React to one message at simulated time ``t``; may change ``cmd`` in place."""
        name = msg.get_type()
        src = msg.get_srcSystem()
        if name in _ADDRESSED and ((self.gcs_sysid is not None and src != self.gcs_sysid)
                                   or msg.target_system not in (0, self.sysid)):
            self.stats.ignored_commands += 1  # not the ground station, or not for us
            return
        if name == "COMMAND_LONG" or name == "COMMAND_INT":
            result = answer(self, msg, name == "COMMAND_INT", t, s, cmd)
            self.ch.send(mavlink.MAVLink_command_ack_message(
                msg.command, result, 0, 0, src, msg.get_srcComponent()))
        elif name == "SET_MODE":
            if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                modes.set_mode(self, msg.custom_mode, s, cmd)
        elif name.startswith("SET_POSITION_TARGET"):
            setpoint(self, msg, name.endswith("LOCAL_NED"), t, s, cmd)
        elif name.startswith("PARAM_"):
            self.outbox.extend(self.params.handle(msg, name))
        elif name == "TIMESYNC" and msg.tc1 == 0:  # a request: answer with our time
            self.outbox.append(mavlink.MAVLink_timesync_message(
                max(1, int((t - self.boot_t) * 1e9)), msg.ts1))  # time_boot_ms's base
            # the least per sender: that ground station's clock (a new one: it restarted)
            self.sync_offsets[src] = least(self.sync_offsets.get(src), t - msg.ts1 * 1e-9)
        elif name.startswith("MISSION_"):
            self.outbox.extend(self.missions.handle(msg, name, src))
        elif name == "REQUEST_DATA_STREAM" and self.fl.data_streams:
            self.changed_intervals.extend(services.data_stream(msg, self.intervals))
        elif name == "FILE_TRANSFER_PROTOCOL" and msg.target_system in (0, self.sysid):
            self.outbox.append(services.ftp(msg, src))

    def supervise(self, t: float, s: V.FleetState, cmd: V.FleetCommand) -> None:
        """Timeouts, arrival and the battery: called once per simulation tick."""
        i = self.index
        if self.battery.drain(t, self.amps(s)):
            self.text(mavlink.MAV_SEVERITY_WARNING, f"Battery 1 is low "
                      f"{self.battery.volts:.2f}V used {self.battery.consumed_mah:.0f} mAh")
        if self.fl.auto_disarm and self.armed and not s.airborne[i] \
                and cmd.mode[i] != V.TAKEOFF and self.armed_at is not None \
                and t - self.armed_at > self.param("disarm_preflight"):
            self.armed = self.started = False
            self.text(mavlink.MAV_SEVERITY_INFO, "Disarmed by auto preflight disarming")
        if not self.armed or not self.started:
            cmd.mode[i] = V.HOLD
            return
        fence.check(self, t, s, cmd)
        mode = cmd.mode[i]
        if self.landing and s.airborne[i] and s.alt[i] <= self.home[2] + 0.5:
            # touchdown: on the wheels, rolled out, disarmed a moment later
            s.airborne[i], s.alt[i], s.v[i], s.w[i] = False, self.home[2], 0.0, 0.0
            cmd.mode[i], self.landing, self.landed_at = V.HOLD, False, t
            self.text(mavlink.MAV_SEVERITY_INFO, "Landing detected")
        elif self.landed_at is not None and t - self.landed_at >= LANDED_DISARM:
            self.armed = self.started = False
            self.landed_at = None
            self.text(mavlink.MAV_SEVERITY_INFO, "Disarmed by landing")
        elif mode == V.TAKEOFF and s.airborne[i] and s.alt[i] >= cmd.alt_ref[i] - 1.0:
            self.text(mavlink.MAV_SEVERITY_INFO, "Takeoff complete")
            if self.auto is not None and self.auto[0] == "takeoff":
                modes.auto_next(self, s, cmd, t)
            else:
                modes.hold(self, s, cmd)
        elif modes.item_done(self, t, s, cmd):
            modes.auto_next(self, s, cmd, t)
        elif mode in (V.TRACK, V.LINE) and self.last_setpoint is not None \
                and t - self.last_setpoint > self.timeout:
            self.text(mavlink.MAV_SEVERITY_WARNING, "Setpoints stopped: loitering")
            modes.loiter_here(self, s, cmd)
        elif mode == V.GOTO and math.hypot(cmd.px[i] - s.x[i], cmd.py[i] - s.y[i]) \
                < modes.WP_RADIUS:
            # arrived: circle the target point, as ArduPlane does
            cmd.mode[i], cmd.cx[i], cmd.cy[i] = V.LOITER, cmd.px[i], cmd.py[i]
            cmd.radius[i], cmd.turn[i] = self.loiter_radius, 1.0

    def telemetry(self, msg_id: int, t: float, boot_ms: int, s: V.FleetState | V.Floats,
                  errors: int, rng_noise: tuple[float, float],
                  wind: tuple[float, float] = (0.0, 0.0), dv: float = 0.0) -> Message:
        """Message ``msg_id`` of the state ``s`` at ``t`` (:func:`.telemetry.telemetry`)."""
        return telemetry(self, msg_id, t, boot_ms, s, errors, rng_noise, wind, dv)
