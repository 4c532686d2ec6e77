"""One vehicle's clock as the bridge estimates it from its link: the offset between the
vehicle's ``time_boot_ms`` and the mission clock, the one-way delay (TIMESYNC, or command
round trips), and the faults of that clock (a reboot, a jump, another speed-up).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable

REBOOT_BACK = 1.0  # s: time_boot_ms going back this far is a reboot (not reordering)
CLOCK_JUMP = 1.0  # s: a clock offset this far below the one believed is a jump
RATE_WINDOW = 4.0  # mission s from the first dated message to the rate check's second span
RATE_SETTLE = 1.0  # mission s of receipts in each of its two spans: the least offset of a
# span is a prompt read's when the bridge read promptly at all in it (1,024 vehicles' links
# read 1.9 s behind once at the check's moment, where one sample each side read 0.55x)
RATE_BAND = (0.5, 2.0)  # the vehicle's clock rate / the mission's, outside: a fault
MAX_RTT = 10.0  # wall s: a longer "round trip" is not one
SYNC_PENDING = 32  # TIMESYNC requests remembered while unanswered
# mission s over which the least offset is taken: a SITL's clock drifts from the mission's
# (PX4 SIH at --speedup 2 runs at 0.985 of it: 1.5 s of lag in 100 s), so the least of all
# time would date its positions ever earlier; over 5 s the drift is a few hundredths
OFFSET_WINDOW = 5.0
RATE_SPAN = 10.0  # wall s of positions over which the vehicle's clock rate is taken


class WindowMin:
    """The least of the samples of the last ``window`` seconds (a monotonic deque)."""

    def __init__(self, window: float = OFFSET_WINDOW) -> None:
        self.window = window
        self._q: deque[tuple[float, float]] = deque()  # (t, value), values increasing
        # the least, None with no sample: it changes only as samples come (it is read
        # several times a message: a large team's intake asked the deque each time)
        self.value: float | None = None

    def add(self, t: float, value: float) -> float:
        q = self._q
        while q and q[-1][1] >= value:
            q.pop()
        q.append((t, value))
        while q[0][0] < t - self.window:
            q.popleft()
        least = self.value = q[0][1]
        return least

    def shift(self, dt: float, dv: float) -> None:
        """Move every sample by ``dt`` in time and ``dv`` in value (a clock restart)."""
        self._q = deque((t + dt, v + dv) for t, v in self._q)
        self.value = self._q[0][1] if self._q else None

    def clear(self) -> None:
        self._q.clear()
        self.value = None


class LinkClock:
    """The vehicle's clock against the mission's (``wall``: the bridge's clock's wall
    time; ``speedup``: mission seconds per wall second, set by the bridge)."""

    def __init__(self, window: float = math.inf) -> None:
        # the least (mission time - vehicle boot time) and (vehicle clock - mission time,
        # from TIMESYNC) of the last ``window`` mission seconds: of all time for a clock
        # that cannot drift (the built-in simulator's is the mission's, in lockstep its
        # steps'), OFFSET_WINDOW for a SITL keeping its own (see drifting())
        self._down, self._up = WindowMin(window), WindowMin(window)
        self.rtt: float | None = None  # the least command round trip (wall s)
        self.last_boot: float | None = None  # the latest time_boot_ms seen (s)
        self.fault: str | None = None  # a reboot or a jumped clock: the flight fails
        self.speedup = 1.0
        self.wall: Callable[[], float] = time.monotonic
        # the rate check's two spans: each one's start (mission t of receipt) and least
        # offset (t - boot)
        self._rate_t = [math.nan, math.nan]
        self._rate_off = [math.inf, math.inf]
        self._rate_checked = False
        self._cmd_sent: dict[int, float | None] = {}  # command -> wall time it went out
        self._sync_sent: dict[int, float] = {}  # unanswered TIMESYNC: ts1 -> wall sent
        self._rate_samples: deque[tuple[float, float]] = deque()  # (wall, boot) of late

    def drifting(self) -> None:
        """The vehicle keeps its own clock, which may drift from the mission's: the least
        offsets are taken over the last OFFSET_WINDOW mission seconds from now on."""
        self._down.window = self._up.window = OFFSET_WINDOW

    @property
    def offset(self) -> float | None:
        """The least (mission time - vehicle boot time) of late, s: the clock estimate."""
        return self._down.value

    @property
    def uplink(self) -> float | None:
        """The least (vehicle clock - mission time) of late, from TIMESYNC, s."""
        return self._up.value

    @property
    def one_way(self) -> float:
        """The link's one-way delay in mission seconds. With TIMESYNC answers: half the
        sum of the least uplink offset (vehicle clock - mission time, from TIMESYNC) and
        the least downlink offset (mission time - vehicle clock, from every dated
        message): the least delay each way, each taken over its own samples, the clock
        difference cancelling. Else half the least round trip of a command and its
        acknowledgement; 0 until either is measured."""
        up, down = self.uplink, self.offset
        if up is not None and down is not None:
            return max(0.0, 0.5 * (up + down))
        return 0.0 if self.rtt is None else 0.5 * self.rtt * self.speedup

    def reset(self) -> None:
        """Start the estimates again (the handshake found the vehicle: what every
        candidate sent before it may have set them)."""
        self._down.clear()
        self._up.clear()
        self.rtt = self.last_boot = None
        self._rate_t, self._rate_off = [math.nan, math.nan], [math.inf, math.inf]
        self._rate_checked = False
        self._sync_sent.clear()
        self._rate_samples.clear()

    def dated(self, boot: float, t: float, wall: float | None = None) -> float:
        """A position dated ``boot`` on the vehicle's clock, received at mission time
        ``t`` (``wall``: then, on the bridge's wall clock; read now if not given): the
        least offset is the best clock estimate; returns the mission time the position
        held at (the least offset still holds the least downlink delay: the one-way delay
        is taken off)."""
        offset = self._down.add(t, t - boot)
        if wall is None:
            wall = self.wall()
        rates = self._rate_samples
        rates.append((wall, boot))
        while rates[0][0] < wall - RATE_SPAN:
            rates.popleft()
        return boot + offset - self.one_way

    @property
    def rate_checked(self) -> bool:
        """Whether the once-only rate check has passed (a wrong speed-up is a fault)."""
        return self._rate_checked and self.fault is None

    def rate(self) -> float | None:
        """The vehicle's clock rate, vehicle seconds per wall second, over the last
        ``RATE_SPAN`` wall seconds of positions (None with less than half of that)."""
        if not self._rate_samples:
            return None
        (w0, b0), (w1, b1) = self._rate_samples[0], self._rate_samples[-1]
        return (b1 - b0) / (w1 - w0) if w1 - w0 >= 0.5 * RATE_SPAN else None

    def command_sent(self, command: int) -> None:
        # a command sent again makes its acknowledgement's round trip ambiguous
        self._cmd_sent[command] = None if command in self._cmd_sent else self.wall()

    def command_acked(self, command: int, wall: float) -> None:
        sent = self._cmd_sent.pop(command, None)
        if sent is not None:
            self._round_trip(wall - sent)

    def timesync_sent(self, ts1: int) -> None:
        """A TIMESYNC request left (``ts1``: the bridge's clock in ns). At most
        ``SYNC_PENDING`` are outstanding (the oldest unanswered is forgotten)."""
        if len(self._sync_sent) >= SYNC_PENDING:
            del self._sync_sent[next(iter(self._sync_sent))]
        self._sync_sent[ts1] = self.wall()

    def timesync_answered(self, tc1: int, ts1: int, t: float, wall: float) -> None:
        """An answer to ours: ``tc1`` is the vehicle's time, ``ts1`` our send time echoed."""
        sent = self._sync_sent.pop(ts1, None) if tc1 != 0 else None
        if sent is None:
            return
        self._round_trip(wall - sent)
        # the uplink's offset: the vehicle's clock when our request arrived, less the
        # mission time when it left (its least: plus the least uplink delay)
        self._up.add(t, tc1 * 1e-9 - (t - (wall - sent) * self.speedup))

    def _round_trip(self, rtt: float) -> None:
        if 0.0 <= rtt < MAX_RTT:
            self.rtt = rtt if self.rtt is None else min(self.rtt, rtt)

    def believe(self, boot: float, t: float) -> tuple[bool, str | None]:
        """Watch the vehicle's ``time_boot_ms`` (``boot`` s, received at mission time
        ``t``): going back by more than ``REBOOT_BACK`` is a reboot; an offset from the
        mission clock ``CLOCK_JUMP`` below the one believed so far (the vehicle's clock
        ran ahead of the link) is a jumped clock; a rate outside ``RATE_BAND`` another
        speed-up. Either is a fault (``fault`` set; the flight fails): the vehicle's state
        and clock are no longer those of the mission. Returns whether the message can be
        believed, and the fault when it has just been found."""
        if self.fault is not None:
            return False, None
        last = self.last_boot
        if last is not None and boot < last - REBOOT_BACK:
            self.fault = (f"rebooted (time_boot_ms went back from {last:.1f} s to "
                          f"{boot:.1f} s)")
        elif (offset := self.offset) is not None and t - boot < offset - CLOCK_JUMP:
            self.fault = (f"clock jumped {offset - (t - boot):.1f} s ahead "
                          "(time_boot_ms no longer matches the link)")
        if self.fault is None and not self._rate_checked:
            self._check_rate(boot, t)
        if self.fault is not None:
            return False, self.fault
        self.last_boot = boot if last is None else max(last, boot)
        return True, None

    def _check_rate(self, boot: float, t: float) -> None:
        """Once: the vehicle's clock against the mission's, from the least offset (mission
        time of receipt - vehicle time) over ``RATE_SETTLE`` of receipts from the first
        dated message and over as long from ``RATE_WINDOW`` after it: the offset drifts by
        (1 - rate) a second, and a late read only raises it (a backlog read at once is
        one moment of a span, not all of it). Outside ``RATE_BAND`` they run at different
        speed-ups (a simulator started at another --speedup): a fault."""
        starts, offs = self._rate_t, self._rate_off
        if math.isnan(starts[0]):
            starts[0] = t
        span = 0 if t - starts[0] < RATE_SETTLE else 1 if t - starts[0] >= RATE_WINDOW \
            else None
        if span is None:
            return
        if span == 1 and math.isnan(starts[1]):
            starts[1] = t
        offs[span] = min(offs[span], t - boot)
        if span == 0 or t - starts[1] < RATE_SETTLE:
            return
        self._rate_checked = True
        ratio = 1.0 - (offs[1] - offs[0]) / (starts[1] - starts[0])
        if not RATE_BAND[0] <= ratio <= RATE_BAND[1]:
            slow = " or a simulator that cannot keep up (too many vehicles for the " \
                "machine)" if ratio < 1.0 else ""
            self.fault = (f"clock runs at {ratio:.2f}x the mission's: is it at another "
                          f"--speedup than this flight ({self.speedup:g}){slow}?")

    def shift(self, jump: float) -> None:
        """The mission clock jumped by ``jump`` seconds: move every estimate along."""
        self._down.shift(jump, jump)
        self._up.shift(jump, -jump)
        self._rate_t = [x + jump for x in self._rate_t]
        self._rate_off = [o + jump for o in self._rate_off]
