"""The acknowledged-command protocols of the bridge, to every vehicle at once: a command
resent with back-off until each vehicle accepts it (or refuses it: the autopilot's reason
named), a parameter set until its PARAM_VALUE echo confirms it, arming retried until the
autopilot's checks pass, modes by the profile's numbers, the take-off, and the best-effort
release at the end. Mixed into :class:`~mavlink_bridge.bridge.Bridge`, whose loop
(``poll``, ``heartbeat``, ``check_lost``) they wait on.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.clock import Clock
from mavlink_bridge.errors import BridgeError, CommandRejected
from mavlink_bridge.profiles import Profile
from mavlink_bridge.session import VehicleSession
from mavlink_bridge.wire import param_wire

# what the bridge reads or answers, kept whatever a vehicle streams (with TELEMETRY_HZ)
KEPT = frozenset((mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_STATUSTEXT,
                  mavlink.MAVLINK_MSG_ID_COMMAND_ACK, mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
                  mavlink.MAVLINK_MSG_ID_TIMESYNC, mavlink.MAVLINK_MSG_ID_WIND,
                  mavlink.MAVLINK_MSG_ID_WIND_COV, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                  mavlink.MAVLINK_MSG_ID_HOME_POSITION, mavlink.MAVLINK_MSG_ID_MISSION_ACK,
                  mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                  mavlink.MAVLINK_MSG_ID_MISSION_REQUEST))
QUIET_LISTEN = 0.5  # wall s of listening for the streams to turn off
MODE_HEARD = 2.5  # mission s: heartbeats (1 Hz) that must show a mode before it is asked again
MIN_LOST_WALL = 0.3  # wall s: the least wait for anything (a scheduling hiccup is not loss)
COMMAND_TIMEOUT = 5.0  # wall s for every vehicle to accept a command ...
RETRY_FIRST, RETRY_MAX = 0.25, 0.5  # ... resent after these waits (wall s), growing 1.5x:
# 11 tries in the 5 s, so a link losing 20 % each way fails one in 10^5 commands
UPLOAD_TIMEOUT = 15.0  # wall s for every vehicle to take a whole mission-protocol upload
# one mission item: (frame, command, param1-4, x, y, z) as MISSION_ITEM_INT carries it
Item = tuple[int, int, float, float, float, float, int, int, float]


class AcknowledgedCommands:
    """Commands, parameters and modes on every vehicle, each confirmed."""

    sessions: list[VehicleSession]
    clock: Clock
    profile: Profile

    def poll(self, timeout: float) -> None:
        raise NotImplementedError

    def heartbeat(self) -> None:
        raise NotImplementedError

    def check_lost(self) -> list[VehicleSession]:
        raise NotImplementedError

    def command_all(self, make: Callable[[VehicleSession], mavlink.MAVLink_message],
                    what: str, timeout: float = COMMAND_TIMEOUT,
                    sessions: list[VehicleSession] | None = None,
                    keep: Callable[[], None] | None = None) -> None:
        """Send a command to every vehicle (or ``sessions``) and wait for each one's
        acceptance, resending to those that have not answered with back-off (from
        ``RETRY_FIRST`` wall seconds, times 1.5, at most ``RETRY_MAX``) until ``timeout``
        wall seconds: a lossy link loses commands and acknowledgements."""
        pending = {s.id: s for s in (self.sessions if sessions is None else sessions)}
        start = self.clock.wall()
        deadline, wait = start + timeout, RETRY_FIRST
        cmd_id = None
        sent = 0
        while pending:
            for s in pending.values():
                msg = make(s)
                cmd_id = msg.command
                if sent == 0:
                    s.stats.acks.pop(cmd_id, None)
                s.send(msg)
            sent += 1
            until = min(self.clock.wall() + wait, deadline)
            wait = min(wait * 1.5, RETRY_MAX)
            while pending and self.clock.wall() < until:
                self.poll(0.01)
                self.heartbeat()
                if keep is not None:
                    keep()
                for vid, s in list(pending.items()):
                    result = s.stats.acks.get(cmd_id)
                    if result == mavlink.MAV_RESULT_ACCEPTED:
                        del pending[vid]
                    elif result is not None and result != mavlink.MAV_RESULT_IN_PROGRESS:
                        mismatch = s.encoder.profile.hint(s.autopilot or 0)
                        raise CommandRejected(f"{what} refused (MAV_RESULT {result})"
                                              + (f"; {mismatch}" if mismatch else ""),
                                              s.id, s.url)
            if pending and self.clock.wall() >= deadline:
                s = next(iter(pending.values()))
                hint = ""
                mismatch = s.encoder.profile.hint(s.autopilot or 0)
                if mismatch:
                    hint = f"; {mismatch}"
                elif s.signed_seen and s.ch.mav.signing.secret_key is None:
                    hint = ("; the vehicle signs its messages and ignores unsigned commands: "
                            "give its signing key")
                raise CommandRejected(f"{what} not acknowledged within {timeout:g} s "
                                      f"({sent} tries){hint}", s.id, s.url)

    def wait_for(self, done: Callable[[VehicleSession], bool], timeout: float, what: str,
                 on_tick: Callable[[], None] | None = None) -> None:
        """Poll until ``done(s)`` holds for every vehicle, for at most ``timeout`` mission
        seconds; :class:`BridgeError` names the first vehicle that did not get there (with
        the autopilot's latest warning) or that was lost."""
        deadline = self.clock.wall() + max(timeout / self.clock.speedup, MIN_LOST_WALL)
        while True:
            pending = [s for s in self.sessions if not done(s)]
            if not pending:
                return
            self.check_lost()
            lost = next((s for s in self.sessions if s.lost), None)
            if lost is not None:
                raise BridgeError(f"lost while waiting: {what}", lost.id, lost.url)
            if self.clock.wall() > deadline:
                s = pending[0]
                said = f" (autopilot: {s.last_text})" if s.last_text else ""
                raise BridgeError(f"not {what} within {timeout:g} s{said}", s.id, s.url)
            self.poll(0.05)
            self.heartbeat()
            if on_tick is not None:
                on_tick()

    def set_param(self, name: str, value: float | Callable[[VehicleSession], float],
                  timeout: float = COMMAND_TIMEOUT, integer: bool = False) -> None:
        """PARAM_SET on every vehicle (``value``, or ``value(s)`` for each its own), each
        confirmed by its PARAM_VALUE echo; ``integer``: an integer parameter (sent as
        INT32, the profile's way: :func:`~mavlink_bridge.profiles.param_wire`)."""
        for s in self.sessions:
            s.params.pop(name, None)
        want = {s.id: float(value(s) if callable(value) else value) for s in self.sessions}
        pid = name.encode()
        sent_wall = -math.inf
        deadline = self.clock.wall() + timeout
        while True:
            pending = [s for s in self.sessions if s.params.get(name) is None
                       or abs(s.params[name] - want[s.id]) > 1e-3 * max(1.0, abs(want[s.id]))]
            if not pending:
                return
            if self.clock.wall() > deadline:
                s = pending[0]
                raise CommandRejected(f"parameter {name} = {want[s.id]:g} not confirmed "
                                      f"within {timeout:g} s", s.id, s.url)
            if self.clock.wall() - sent_wall > RETRY_MAX / 2:
                sent_wall = self.clock.wall()
                for s in pending:
                    wire, ptype = param_wire(want[s.id], integer, self.profile.bytewise_params)
                    s.send(mavlink.MAVLink_param_set_message(s.target, 1, pid, wire, ptype))
            self.poll(0.02)
            self.heartbeat()

    def upload(self, kind: int, items_of: Callable[[VehicleSession], list[Item]], what: str,
               timeout: float = UPLOAD_TIMEOUT) -> None:
        """The mission protocol's upload to every vehicle at once (``kind`` a
        MAV_MISSION_TYPE): MISSION_COUNT, each item as the vehicle asks for it
        (MISSION_REQUEST_INT, or the older MISSION_REQUEST), until its MISSION_ACK. The
        count is sent again while a vehicle asks for nothing (a lost count or request)."""
        items = {s.id: items_of(s) for s in self.sessions}
        pending = {s.id: s for s in self.sessions}
        heard = {s.id: -math.inf for s in self.sessions}
        for s in self.sessions:
            s.mission_inbox.clear()
        deadline = self.clock.wall() + timeout
        while pending:
            wall = self.clock.wall()
            for vid, s in list(pending.items()):
                for m in s.mission_inbox:
                    if getattr(m, "mission_type", 0) != kind:
                        continue
                    heard[vid] = wall
                    if m.get_type() == "MISSION_ACK":
                        if m.type != mavlink.MAV_MISSION_ACCEPTED:
                            raise CommandRejected(f"{what} refused (MAV_MISSION_RESULT "
                                                  f"{m.type})", s.id, s.url)
                        del pending[vid]
                        break
                    if 0 <= m.seq < len(items[vid]):
                        frame, cmd, p1, p2, p3, p4, x, y, z = items[vid][m.seq]
                        s.send(mavlink.MAVLink_mission_item_int_message(
                            s.target, 1, m.seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z,
                            kind))
                s.mission_inbox.clear()
                if vid in pending and wall - heard[vid] > RETRY_MAX:
                    heard[vid] = wall
                    s.send(mavlink.MAVLink_mission_count_message(
                        s.target, 1, len(items[vid]), kind))
            if pending and wall > deadline:
                s = next(iter(pending.values()))
                raise CommandRejected(f"{what} not acknowledged within {timeout:g} s", s.id,
                                      s.url)
            self.poll(0.02)
            self.heartbeat()

    def request_param(self, name: str) -> None:
        """PARAM_REQUEST_READ of ``name`` from every vehicle; the answers land in each
        session's ``params`` (an autopilot without it stays silent)."""
        for s in self.sessions:
            s.send(mavlink.MAVLink_param_request_read_message(s.target, 1, name.encode(), -1))

    def mode_numbers(self, name: str) -> tuple[int, int, int]:
        """DO_SET_MODE's param2 and param3 for the bridge's mode ``name`` on this profile,
        and the ``custom_mode`` the vehicle then reports."""
        p2, p3 = self.profile.modes[name]
        return p2, p3, self.profile.custom[name]

    def set_mode(self, name: str, only: list[VehicleSession] | None = None,
                 timeout: float = COMMAND_TIMEOUT, confirm: bool = True,
                 keep: Callable[[], None] | None = None) -> None:
        """DO_SET_MODE to ``name`` (GUIDED, LOITER, RTL, TAKEOFF: see
        :meth:`mode_numbers`) on every vehicle (or ``only``), each accepted and, with
        ``confirm``, shown by its heartbeat. ``keep()`` runs on every pass of the waits
        (PX4 leaves OFFBOARD when its setpoints stop for COM_OF_LOSS_T, 1 s: they must
        stream while the mode is asked for and confirmed)."""
        p2, p3, custom = self.mode_numbers(name)
        shown = self.profile.mode_name(name)

        def command(s: VehicleSession) -> mavlink.MAVLink_message:
            return mavlink.MAVLink_command_long_message(
                s.target, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2, p3, 0, 0, 0, 0)
        self.command_all(command, f"DO_SET_MODE {shown}", timeout, sessions=only, keep=keep)
        if not confirm or self.clock.stepped:
            return  # (the built-in simulator in lockstep enters an accepted mode at once)
        # accepted is not entered: PX4 accepts OFFBOARD in AUTO.TAKEOFF, then ends the
        # take-off in AUTO.LOITER. Each vehicle's heartbeat must show the mode; the command
        # goes again to one that does not, once a heartbeat period has passed.
        group = self.sessions if only is None else only
        deadline = self.clock.wall() + timeout
        resend = self.clock.wall() + MODE_HEARD / self.clock.speedup
        while True:
            off = [s for s in group if s.custom_mode != custom and not s.lost]
            if not off:
                return
            wall = self.clock.wall()
            if wall > deadline:
                s = off[0]
                raise CommandRejected(f"DO_SET_MODE {shown} accepted, but the vehicle stays in"
                                      f" {s.mode} ({timeout:g} s)", s.id, s.url)
            if wall > resend:
                resend = wall + MODE_HEARD / self.clock.speedup
                for s in off:
                    s.send(command(s))
            self.poll(0.02)
            self.heartbeat()
            if keep is not None:
                keep()

    def takeoff(self, alt: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to ``alt`` metres above each vehicle's home (PX4's take-off:
        AUTO.TAKEOFF, then AUTO.LOITER at the altitude). param7 is AMSL: the vehicle's
        altitude less its height above home, plus ``alt``."""
        def make(s: VehicleSession) -> mavlink.MAVLink_message:
            if s.amsl is None or s.rel_alt is None:
                raise BridgeError("no position for the take-off", s.id, s.url)
            amsl = s.amsl - s.rel_alt + alt
            nan = math.nan
            return mavlink.MAVLink_command_long_message(
                s.target, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan, amsl)
        self.command_all(make, "NAV_TAKEOFF")

    def arm(self, timeout: float, retry: float = 2.0) -> None:
        """Arm every vehicle, retrying a refused arm every ``retry`` mission seconds until
        ``timeout``; then fail with the autopilot's own reason (its STATUSTEXT)."""
        deadline = self.clock.wall() + max(timeout / self.clock.speedup, 1.0)
        every = max(retry / self.clock.speedup, 0.5)
        pending = {s.id: s for s in self.sessions if not s.armed}
        arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        while pending:
            for s in pending.values():
                s.stats.acks.pop(arm, None)
                s.send(mavlink.MAVLink_command_long_message(s.target, 1, arm, 0, 1, 0, 0, 0,
                                                            0, 0, 0))
            until = min(self.clock.wall() + every, deadline)
            while pending and self.clock.wall() < until:
                self.poll(0.02)
                self.heartbeat()
                for vid, s in list(pending.items()):
                    if s.stats.acks.get(arm) == mavlink.MAV_RESULT_ACCEPTED:
                        del pending[vid]
            if pending and self.clock.wall() >= deadline:
                s = next(iter(pending.values()))
                result = s.stats.acks.get(arm)
                why = f"autopilot: {s.last_text}" if s.last_text else (
                    "no answer" if result is None else f"MAV_RESULT {result}")
                raise CommandRejected(f"arming refused for {timeout:g} s ({why})", s.id,
                                      s.url)

    def release(self, name: str, skip: frozenset[str] = frozenset()) -> list[str]:
        """Best effort at the end or on abort: every vehicle still heard (but ``skip``) to
        mode ``name`` (LOITER, RTL). Returns the ids that did not confirm; never raises."""
        live = [s for s in self.sessions if not s.lost and s.id not in skip]
        custom = self.mode_numbers(name)[2]
        with contextlib.suppress(BridgeError):
            self.set_mode(name, only=live, confirm=False)
        return [s.id for s in live if s.custom_mode != custom
                and s.stats.acks.get(mavlink.MAV_CMD_DO_SET_MODE)
                != mavlink.MAV_RESULT_ACCEPTED]

    def quiet_streams(self, wanted: set[int], listen: float = QUIET_LISTEN) -> None:
        """SET_MESSAGE_INTERVAL -1 (off) for every message id each vehicle has sent in
        ``listen`` wall seconds that is neither ``wanted`` nor one the bridge reads
        (:data:`KEPT`): a stream nobody asked for. Best effort: sent twice, the answers
        not waited for (an autopilot may refuse one that is not a stream)."""
        until = self.clock.wall() + listen
        while self.clock.wall() < until:
            self.poll(0.05)
            self.heartbeat()
        keep = wanted | KEPT
        for s in self.sessions:
            s.tolerated.add(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
            heard = {getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
                     for name in s.ch.counters.by_type} | set(s.ch.counters.unknown_ids)
            off = sorted(i for i in heard if i is not None and i not in keep)
            for msg_id in off * 2:
                s.send(mavlink.MAVLink_command_long_message(
                    s.target, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, -1,
                    0, 0, 0, 0, 0))
            if off:
                s.event("info", f"streams off: {', '.join(map(str, off))}")
        until = self.clock.wall() + 0.3
        while self.clock.wall() < until:
            self.poll(0.05)
        for s in self.sessions:
            s.tolerated.discard(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
