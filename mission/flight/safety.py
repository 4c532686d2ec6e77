"""The safety envelope watched in flight, from telemetry: the least separation between any
two airborne vehicles, and each one's margin to the fence (from the launch on) and to the
altitude band (from the join-up on: a take-off starts below any ``alt_min``).

Pure of I/O: the conductor feeds it the vehicles' latest states at each tick, writes what
it returns to the log (``/safety``) and stops the flight on a breach.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mission.safety import breach_words
from planner.safety import Envelope, Margin, edge_names, margins, nearest_pair

AIRBORNE_AGL = 10.0  # m: a vehicle this high above its home is flying (separation counts)
SAMPLE_EVERY = 1.0  # mission s between two /safety samples


def when(t: float, phase: str) -> str:
    """``at t=12.3 s (run)``; before the join-up the mission clock is not running yet:
    ``during the launch``."""
    return f"during the {phase}" if t < -1e5 else f"at t={t:.1f} s ({phase})"


@dataclass
class Least:
    """The least of a figure over the flight so far: ``value`` m, who, when."""

    value: float = float("inf")
    who: str = ""
    t: float = 0.0
    phase: str = ""

    def take(self, value: float, who: str, t: float, phase: str) -> None:
        if value < self.value:
            self.value, self.who, self.t, self.phase = value, who, t, phase


class SafetyWatch:
    """``watch(t, phase, ids, pos, agl)`` at each tick: the latest states' separation
    and margins; a breach line (the flight stops) or None."""

    def __init__(self, env: Envelope) -> None:
        self.env = env
        self._unbanded = dataclasses.replace(env, alt_min=None, alt_max=None)  # before
        # the join-up
        self.separation = Least()
        self.margin = Least()
        self.latest: dict | None = None  # the last sample: for the status line and log
        self._next_sample = -float("inf")
        self.breach: str | None = None
        self.out_of_fence: str | None = None  # the vehicle of a fence or band breach

    @property
    def active(self) -> bool:
        return self.env.active

    def watch(self, t: float, phase: str, ids: list[str], pos: np.ndarray,
              agl: np.ndarray) -> str | None:
        """``pos`` (N, 3) ENU m of the vehicles ``ids`` with a position, ``agl`` (N,) m
        above their homes, in flight ``phase`` (the altitude band applies from the
        join-up on)."""
        if not self.active or len(ids) == 0 or self.breach is not None:
            return self.breach
        sample: dict = {"t": t}
        env = self.env
        flying = np.nonzero(agl >= AIRBORNE_AGL)[0]
        if len(flying) >= 2:
            a, b, dist = nearest_pair(pos[flying])
            pair = (ids[flying[a]], ids[flying[b]])
            self.separation.take(dist, f"{pair[0]} and {pair[1]}", t, phase)
            sample.update(least_separation=dist, pair=list(pair))
            if dist < env.separation_min:
                self.breach = (f"{pair[0]} and {pair[1]} {dist:.1f} m apart "
                               f"(separation_min {env.separation_min:g} m) {when(t, phase)}")
        banded = phase in ("join-up", "run")
        bounded = env if banded else self._unbanded
        if bounded.fenced or bounded.banded:
            m, what = margins(bounded, pos)
            k = int(np.argmin(m))
            edge = edge_names(bounded)[what[k]]
            self.margin.take(float(m[k]), f"{ids[k]} to {edge}", t, phase)
            sample.update(least_margin=float(m[k]), vehicle=ids[k], edge=edge)
            if m[k] < 0.0 and self.breach is None:
                words = breach_words(env, Margin(float(m[k]), k, t, edge))
                self.breach = f"{ids[k]} {words} {when(t, phase)}"
                self.out_of_fence = ids[k]
        self.latest = sample
        return self.breach

    def reset_schedule(self) -> None:
        """The next sample is due at once (the clock was set back)."""
        self._next_sample = -float("inf")

    def sample_due(self, t: float) -> dict | None:
        """The latest sample, once every ``SAMPLE_EVERY`` mission s (for the log)."""
        if self.latest is None or t < self._next_sample:
            return None
        self._next_sample = t + SAMPLE_EVERY
        return self.latest

    def status(self) -> str:
        """The status line's part: the least separation now."""
        s = self.latest
        if s is None or "least_separation" not in s:
            return ""
        return f" sep {s['least_separation']:.0f}m"

    def lines(self, planned: list[str]) -> list[str]:
        """The summary's lines: planned (from the plan) and flown."""
        out = [f"  planned {line}" for line in planned]
        if self.separation.value < float("inf"):
            sep = self.separation
            out.append(f"  flown separation: least {sep.value:.1f} m, {sep.who} "
                       f"{when(sep.t, sep.phase)}")
        if self.margin.value < float("inf"):
            mar = self.margin
            out.append(f"  flown fence and altitude band: least margin {mar.value:.1f} m, "
                       f"{mar.who} {when(mar.t, mar.phase)}")
        return out
