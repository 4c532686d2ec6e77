"""A plan: the horizons planned so far, as sampled reference trajectories.

Samples keep both ends of every horizon (the controls, hence the rates, may jump at a
boundary), so interpolation inside a horizon only uses that horizon's own data: cubic
Hermite on every state quantity, with the integrated rates as the derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from planner.dynamics import TH, V, W, X, Y, los_residual, velocity_residual
from planner.engine import Horizon, Stop
from planner.limits import LIMITS
from planner.model import Problem

# Columns of a vehicle's reference sample, SI units, heading CCW from east.
FIELDS = ("t", "x", "y", "heading", "speed", "turn_rate", "force", "torque")


def columns(states: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """States and rates (..., 5, 2, N) to sample rows (..., 2, N, 7) in :data:`FIELDS`
    order without ``t``: x, y, heading, speed, turn rate, force, torque."""
    return np.stack([states[..., X, :, :], states[..., Y, :, :], states[..., TH, :, :],
                     states[..., V, :, :], states[..., W, :, :], rates[..., V, :, :],
                     rates[..., W, :, :]], axis=-1)


@dataclass(frozen=True)
class Reference:
    """Reference state at one time: phantom scalars and per-UAV arrays (N,)."""

    t: float
    phantom: np.ndarray  # (7,): x, y, heading, speed, turn_rate, force, torque
    uavs: np.ndarray  # (N, 7)


@dataclass(frozen=True)
class Plan:
    """Planned horizons (those with a trajectory) and why planning stopped."""

    problem: Problem
    horizons: tuple[Horizon, ...]
    stop: Stop | None = None
    decisions: tuple[Horizon, ...] = field(default=())

    @classmethod
    def from_horizons(cls, problem: Problem, horizons: list[Horizon]) -> Plan:
        flown = tuple(h for h in horizons if h.times.size)
        stop = horizons[-1].stop if horizons else None
        return cls(problem, flown, stop, tuple(horizons))

    @cached_property
    def _stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.horizons:
            raise ValueError("the plan has no horizon yet")
        return (np.stack([h.times for h in self.horizons]),
                np.stack([h.states for h in self.horizons]),
                np.stack([h.rates for h in self.horizons]))

    @property
    def t_end(self) -> float:
        return float(self.horizons[-1].times[-1]) if self.horizons else 0.0

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distinct samples: ``times`` (S,), phantom (S, 7) from UAV 0's copy, UAVs (S, N, 7).

        Columns follow :data:`FIELDS` without ``t``.
        """
        times, states, rates = self._stacked
        keep = np.ones(times.shape, bool)
        keep[:-1, -1] = False  # a boundary sample is the next horizon's first
        cols = columns(states[keep], rates[keep])  # (S, 2, N, 7)
        return times[keep], cols[:, 0, 0], cols[:, 1]

    def at(self, t: float) -> Reference:
        """Reference at time ``t`` (clamped to the planned span), cubic Hermite."""
        t, cols = self._interpolate(t, slice(None))
        return Reference(t, cols[0, 0], cols[1])

    def uav(self, t: float, i: int) -> np.ndarray:
        """UAV ``i``'s reference at ``t`` (7,), as :meth:`at` but for one lane only: the
        bridge asks once per setpoint, so the cost must not grow with the team."""
        return self._interpolate(t, slice(i, i + 1))[1][1, 0]

    def _interpolate(self, t: float, lanes: slice) -> tuple[float, np.ndarray]:
        times, states, rates = self._stacked
        t = float(np.clip(t, times[0, 0], times[-1, -1]))
        hz = int(np.clip(np.searchsorted(times[:, 0], t, side="right") - 1, 0, len(times) - 1))
        ts = times[hz]
        k = int(np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2))
        dt = ts[k + 1] - ts[k]
        u = (t - ts[k]) / dt
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        s0, s1 = states[hz, k, ..., lanes], states[hz, k + 1, ..., lanes]
        d0, d1 = rates[hz, k, ..., lanes], rates[hz, k + 1, ..., lanes]
        s = h00 * s0 + h10 * dt * d0 + h01 * s1 + h11 * dt * d1
        d = (1 - u) * d0 + u * d1  # force and torque: linear between samples
        return t, columns(s, d)  # (2, n, 7)

    # -- figures of merit ----------------------------------------------------------------
    def los_deviation(self) -> float:
        """Largest distance (m) of any UAV from its line of sight over every sample."""
        _, states, _ = self._stacked
        return float(los_residual(states, self._radar).max())

    def velocity_residual(self) -> float:
        """Largest ``|v_i h_i - v h|`` (m^2/s) over every sample."""
        _, states, _ = self._stacked
        return float(np.abs(velocity_residual(states, self._radar)).max())

    @property
    def _radar(self) -> np.ndarray:
        return self.problem.radars.T

    def tightest(self) -> dict[str, tuple[str, float]]:
        """Per vehicle, its least normalised margin over the plan and the limit it belongs to."""
        marg = np.stack([h.margins for h in self.horizons]).min(axis=0)  # (4, 2, N)
        out = {}
        ph = marg[:, 0].min(axis=1)
        out["phantom"] = (LIMITS[int(np.argmin(ph))], float(ph.min()))
        for i, uid in enumerate(self.problem.uav_ids):
            m = marg[:, 1, i]
            out[uid] = (LIMITS[int(np.argmin(m))], float(m.min()))
        return out

    def counts(self) -> dict[str, int]:
        """Horizons by decision: ``goal``, ``feasible``, ``partial`` (graded, 0 < alpha < 1)."""
        out = {"goal": 0, "feasible": 0, "partial": 0}
        for h in self.horizons:
            out[h.mode if isinstance(h.mode, str) else "partial"] += 1
        return out
