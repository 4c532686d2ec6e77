"""The mission clock: seconds since mission start, running ``speedup`` times wall time.

:class:`Clock` reads the machine's monotonic clock. :class:`SteppedClock` is lockstep's:
its wall time is virtual and moves only when it is told (:meth:`SteppedClock.set_ms`), in
whole milliseconds of simulated time, so a lockstepped flight reads no real clock at all.
"""

from __future__ import annotations

import time


class Clock:
    """``now()`` is ``t0 + (wall() - wall0) * speedup``; :meth:`start` sets t = ``t0``."""

    stepped = False

    def __init__(self, speedup: float = 1.0) -> None:
        if not speedup > 0:
            raise ValueError("speedup must be > 0")
        self.speedup = speedup
        self._wall0 = self.wall()
        self._t0 = 0.0

    def wall(self) -> float:
        """Wall seconds, on an arbitrary base (the machine's monotonic clock)."""
        return time.monotonic()

    def unix(self) -> float:
        """The Unix time now."""
        return time.time()

    def start(self, t0: float = 0.0) -> None:
        self._wall0, self._t0 = self.wall(), t0

    def now(self) -> float:
        return self._t0 + (self.wall() - self._wall0) * self.speedup

    def wall_until(self, t: float) -> float:
        """Wall seconds from now until mission time ``t`` (negative when past)."""
        return (t - self.now()) / self.speedup

    def set_rate(self, speedup: float) -> None:
        """Run at ``speedup`` from now on, the mission time going on from where it is (the
        clock following vehicles whose own clocks run slower or faster)."""
        self._t0, self._wall0 = self.now(), self.wall()
        self.speedup = speedup


class SteppedClock(Clock):
    """A lockstep clock: ``ms`` milliseconds of simulated time (the simulator's step
    clock, on the scale of its vehicles' ``time_boot_ms``) stand for ``ms / speedup``
    wall milliseconds. Mission time is counted in whole milliseconds from :meth:`start`,
    so it is exact; :meth:`unix` is ``unix0`` plus the virtual wall time."""

    stepped = True

    def __init__(self, speedup: float = 1.0, unix0: float | None = None) -> None:
        self.ms = 0
        self._ms0 = 0
        self.unix0 = time.time() if unix0 is None else unix0
        super().__init__(speedup)

    def set_ms(self, ms: int) -> None:
        self.ms = ms

    def wall(self) -> float:
        return self.ms / (1000.0 * self.speedup)

    def unix(self) -> float:
        return self.unix0 + self.wall()

    def start(self, t0: float = 0.0) -> None:
        self._ms0, self._t0 = self.ms, t0

    def now(self) -> float:
        return self._t0 + (self.ms - self._ms0) / 1000.0

    def ms_after(self, wall_s: float) -> int:
        """The step clock ``wall_s`` wall seconds from now: at least a millisecond on for
        any positive wait (so a wait always lets time pass), none for the rest."""
        if not wall_s > 0:
            return self.ms
        wall_s = min(wall_s, 3600.0)  # an hour of wall time at most in one wait
        return self.ms + max(1, _ceil(wall_s * self.speedup * 1000.0 - 1e-6))


def _ceil(x: float) -> int:
    n = int(x)
    return n + 1 if n < x else n
