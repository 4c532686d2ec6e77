"""Lockstep: the built-in simulator steps only when the bridge has answered.

As PX4 and ArduPilot SITL do with their simulators, the two sides take turns, so a flight
is the same on a loaded machine as on an idle one, and runs as fast as the two processes
can go. The handshake runs on each vehicle's own MAVLink link, in one documented message:
``SYSTEM_TIME`` sent by the *lockstep clock* component (:data:`COMPONENT`,
``MAV_COMP_ID_USER1``) of either side's system. Its ``time_boot_ms`` is the step clock:
milliseconds of simulated time since the simulator started stepping (the scale of its
vehicles' own ``time_boot_ms``); ``time_unix_usec`` is the sender's Unix time (the
simulator's: its start plus the simulated time over the speed-up).

- Simulator to bridge, ``time_boot_ms = T``: "what follows on this link was sent at T".
  It goes out before the first message of each physics step that sends any, and on every
  link when the simulator has reached its grant and stops ("I stand at T").
- Bridge to simulator, on every link, ``time_boot_ms = G``: "I have sent everything I
  send before G: step up to it". The bridge grants as soon as it has sent what is due, and
  does its own work (planning, metrics, the log) while the simulator steps.
- The simulator steps to the least grant over its links, and starts its clock only once
  every link has one: a flight starts from the same state whenever each side started.
- Either side repeats its last message every :data:`RESEND` wall seconds while it waits
  (a peer that started later, a datagram lost).

The bridge reads every link until each stands at its grant, then takes the messages in
the order they were sent (step, link, arrival), each dated by its step: no message is
early or late, and no real clock is read. Only the bridge's watchdog is on wall time: a
simulator that stops stepping for ``stall`` seconds ends the flight in one line.
"""

from __future__ import annotations

import selectors
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.clock import SteppedClock
from mavlink_bridge.errors import BridgeError, NoHeartbeat

COMPONENT = mavlink.MAV_COMP_ID_USER1  # 25: the lockstep clock, on both sides' systems
RESEND = 0.1  # wall s between repeats of a side's last step message while it waits


def is_step(msg: Message) -> bool:
    """A lockstep clock message (from either side)."""
    return msg.get_srcComponent() == COMPONENT and msg.get_type() == "SYSTEM_TIME"


def step_message(ms: int, unix: float) -> Message:
    return mavlink.MAVLink_system_time_message(int(unix * 1e6), ms & 0xFFFFFFFF)


class Link(Protocol):
    """What lockstep needs of one vehicle's session."""

    id: str
    index: int
    target: int
    ch: Channel

    @property
    def url(self) -> str: ...


Take = Callable[[Link, list[Message]], None]  # hand a link's messages to its session


class GroundLockstep:
    """The bridge's side: its clock (a :class:`SteppedClock`) follows the simulator's
    steps; :meth:`grant` lets the simulator run ahead, :meth:`wait` reads until it has."""

    def __init__(self, links: Sequence[Link], clock: SteppedClock, sel: selectors.BaseSelector,
                 stall: float, hint: Callable[[Any], str]) -> None:
        self.links, self.clock, self.sel, self.stall = list(links), clock, sel, stall
        self.hint = hint  # what the link did hear, for a simulator that never stepped
        self.at: int | None = None  # step clock the bridge stands at (None: not yet known)
        self.granted = -1
        self.link_ms: list[int | None] = [None] * len(self.links)
        self.unsteady = [0] * len(self.links)  # messages before the link's first step
        self.signed = [False] * len(self.links)  # the simulator signs its steps
        self._seq = 0
        self._unix_known = False

    def grant(self, wall_s: float) -> None:
        """Let the simulator step ``wall_s`` wall seconds past now (once the bridge knows
        where it stands; a wait of zero lets no time pass)."""
        if self.at is None:
            return
        target = self.clock.ms_after(wall_s)
        if target > self.granted:
            self.granted = target
            self._send_grant(self.links)

    def _send_grant(self, links: Sequence[Link]) -> None:
        msg = step_message(self.granted, self.clock.unix0 + self.granted
                           / (1000.0 * self.clock.speedup))
        for s in links:
            s.ch.send_as(msg, COMPONENT, tap=False)

    def poll(self, wall_s: float, take: Take) -> None:
        """Grant ``wall_s`` ahead (if not granted yet), wait until every link stands there,
        then hand on what arrived in the order it was sent, the clock on each message's
        step; the clock ends at the grant."""
        self.grant(wall_s)
        target = self.granted if self.at is not None else None
        pending = self._read(target)
        if self.at is None:  # the first steps: the bridge stands where the slowest link is
            self.at = min(ms for ms in self.link_ms if ms is not None)
            target = self.at
        pending.sort(key=lambda p: (p[0], p[1], p[2]))
        clock = self.clock
        for ms, i, _, data, msgs in pending:
            clock.set_ms(max(ms, clock.ms))
            s = self.links[i]
            if s.ch.tap is not None:
                s.ch.tap("in", data)
            if msgs:
                take(s, msgs)
        assert target is not None
        self.at = max(target, self.at)
        clock.set_ms(self.at)

    def _reached(self, target: int | None) -> bool:
        if target is None:
            return all(ms is not None for ms in self.link_ms)
        return all(ms is not None and ms >= target for ms in self.link_ms)

    def _read(self, target: int | None) -> list[tuple[int, int, int, bytes, list[Message]]]:
        pending: list[tuple[int, int, int, bytes, list[Message]]] = []
        index = {id(s): i for i, s in enumerate(self.links)}
        progress = resent = time.monotonic()
        while not self._reached(target):
            events = self.sel.select(RESEND)
            now = time.monotonic()
            for key, _ in events:
                i = index[id(key.data)]
                s = self.links[i]
                for data, msgs in s.ch.receive():
                    kept: list[Message] = []
                    for m in msgs:
                        if is_step(m) and m.get_srcSystem() == s.target:
                            ms = self.link_ms[i]
                            if ms is None or m.time_boot_ms > ms:  # a repeat is no news
                                self.link_ms[i] = m.time_boot_ms
                                progress = now
                            if not self._unix_known and m.time_unix_usec:
                                self._unix_known = True  # Unix times are the simulator's
                                self.clock.unix0 = m.time_unix_usec * 1e-6 - (
                                    m.time_boot_ms / (1000.0 * self.clock.speedup))
                            if m.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED:
                                self.signed[i] = True
                        else:
                            kept.append(m)
                    if self.link_ms[i] is None and kept:
                        self.unsteady[i] += 1
                    if msgs and not kept:
                        continue  # the simulator's clock alone: not the vehicle's traffic
                    self._seq += 1
                    pending.append((self.link_ms[i] or 0, i, self._seq, data, kept))
            if now - progress > self.stall:
                raise self._stalled(target)
            if target is not None and now - resent >= RESEND:
                resent = now
                self._send_grant([s for s, ms in zip(self.links, self.link_ms, strict=True)
                                  if ms is None or ms < target])
        return pending

    def _stalled(self, target: int | None) -> BridgeError:
        i = next(k for k, ms in enumerate(self.link_ms)
                 if ms is None or (target is not None and ms < target))
        s = self.links[i]
        if self.link_ms[i] is None:
            if self.unsteady[i]:
                return NoHeartbeat(
                    f"no lockstep step within {self.stall:g} s: the vehicle talks but its "
                    "simulator does not step in lockstep (start it with phantom sim "
                    "--lockstep, or fly without --lockstep)", s.id, s.url)
            return NoHeartbeat(f"no heartbeat within {self.stall:g} s: {self.hint(s)}",
                               s.id, s.url)
        return BridgeError(f"the simulator stopped stepping (lockstep): nothing for "
                           f"{self.stall:g} s at t={self.link_ms[i] / 1000:.2f} s of its "
                           f"clock{self._why(i)}", s.id, s.url)

    def _why(self, i: int) -> str:
        if self.signed[i] and self.links[i].ch.mav.signing.secret_key is None:
            return ("; the vehicle signs its messages and ignores unsigned ones: give its "
                    "signing key")
        return " (was it stopped?)"


class SimLockstep:
    """The simulator's side: where it stands, what each link has granted, and its step
    messages (:meth:`mark` before a link's first message of a step; :meth:`stand` once it
    has reached its grant)."""

    def __init__(self, channels: Sequence[Channel], clock: SteppedClock,
                 gcs_sysid: int | None = None) -> None:
        self.channels, self.clock, self.gcs_sysid = list(channels), clock, gcs_sysid
        self.grants: list[int | None] = [None] * len(self.channels)
        self.marked: list[int | None] = [None] * len(self.channels)
        self.started = False  # the clock runs once every link has granted

    def granted(self) -> int | None:
        """The least grant over the links; None while a link has none."""
        if any(g is None for g in self.grants):
            return None
        return min(g for g in self.grants if g is not None)

    def take(self, i: int, msg: Message) -> bool:
        """Whether ``msg`` (on link ``i``) is a grant, and if so keep it."""
        if not is_step(msg) or (self.gcs_sysid is not None
                                and msg.get_srcSystem() != self.gcs_sysid):
            return False
        g = self.grants[i]
        self.grants[i] = msg.time_boot_ms if g is None else max(g, msg.time_boot_ms)
        return True

    def mark(self, i: int, force: bool = False) -> None:
        """Say on link ``i`` that what follows is sent at the clock's step (once a step)."""
        ms = self.clock.ms
        if force or self.marked[i] != ms:
            self.marked[i] = ms
            self.channels[i].send_as(step_message(ms, self.clock.unix()), COMPONENT)

    def stand(self, force: bool = False) -> None:
        """Every link told where the simulator stands (``force``: again, while it waits)."""
        for i in range(len(self.channels)):
            self.mark(i, force)
