"""The mission clock: seconds since mission start, running ``speedup`` times wall time."""

from __future__ import annotations

import time


class Clock:
    """``now()`` is ``(monotonic - start) * speedup``; :meth:`start` sets t = ``t0``."""

    def __init__(self, speedup: float = 1.0) -> None:
        if not speedup > 0:
            raise ValueError("speedup must be > 0")
        self.speedup = speedup
        self._wall0 = time.monotonic()
        self._t0 = 0.0

    def start(self, t0: float = 0.0) -> None:
        self._wall0, self._t0 = time.monotonic(), t0

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._wall0) * self.speedup

    def wall_until(self, t: float) -> float:
        """Wall seconds from now until mission time ``t`` (negative when past)."""
        return (t - self.now()) / self.speedup
