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
from planner.limits import tightest
from planner.model import Problem

# Columns of a vehicle's reference sample, SI units, heading CCW from east, altitude m
# above the origin, climb rate m/s up.
FIELDS = ("t", "x", "y", "heading", "speed", "turn_rate", "force", "torque", "alt",
          "climb_rate")
COLUMNS = len(FIELDS) - 1
ALT = FIELDS.index("alt") - 1  # column of the altitude in a sample row


def columns(states: np.ndarray, rates: np.ndarray, alts: np.ndarray,
            climbs: np.ndarray) -> np.ndarray:
    """States and rates (..., 5, 2, N), altitudes and climb rates (..., 2, N) to sample
    rows (..., 2, N, 9) in :data:`FIELDS` order without ``t``: x, y, heading, speed, turn
    rate, force, torque, altitude, climb rate."""
    return np.stack([states[..., X, :, :], states[..., Y, :, :], states[..., TH, :, :],
                     states[..., V, :, :], states[..., W, :, :], rates[..., V, :, :],
                     rates[..., W, :, :], alts, climbs], axis=-1)


@dataclass(frozen=True)
class Reference:
    """Reference state at one time: phantom scalars and per-UAV arrays (N,)."""

    t: float
    phantom: np.ndarray  # (9,): x, y, heading, speed, turn_rate, force, torque, alt, climb
    uavs: np.ndarray  # (N, 9)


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
    def _stacked(self) -> tuple[np.ndarray, ...]:
        if not self.horizons:
            raise ValueError("the plan has no horizon yet")
        return tuple(np.stack([getattr(h, k) for h in self.horizons])
                     for k in ("times", "states", "rates", "alts", "climbs"))

    @property
    def t_end(self) -> float:
        return float(self.horizons[-1].times[-1]) if self.horizons else 0.0

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distinct samples: ``times`` (S,), phantom (S, 9) from UAV 0's copy, UAVs (S, N, 9).

        Columns follow :data:`FIELDS` without ``t``.
        """
        times, states, rates, alts, climbs = self._stacked
        keep = np.ones(times.shape, bool)
        keep[:-1, -1] = False  # a boundary sample is the next horizon's first
        cols = columns(states[keep], rates[keep], alts[keep], climbs[keep])  # (S, 2, N, 9)
        return times[keep], cols[:, 0, 0], cols[:, 1]

    def at(self, t: float) -> Reference:
        """Reference at time ``t`` (clamped to the planned span), cubic Hermite."""
        t, cols = self._interpolate(t, slice(None))
        return Reference(t, cols[0, 0], cols[1])

    def uav(self, t: float, i: int) -> np.ndarray:
        """UAV ``i``'s reference at ``t`` (9,), as :meth:`at` but for one lane only: the
        bridge asks once per setpoint, so the cost must not grow with the team."""
        return self._interpolate(t, slice(i, i + 1))[1][1, 0]

    def _interpolate(self, t: float, lanes: slice) -> tuple[float, np.ndarray]:
        times, states, rates, alts, climbs = self._stacked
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
        z0, z1 = alts[hz, k, :, lanes], alts[hz, k + 1, :, lanes]
        c0, c1 = climbs[hz, k, :, lanes], climbs[hz, k + 1, :, lanes]
        z = h00 * z0 + h10 * dt * c0 + h01 * z1 + h11 * dt * c1
        return t, columns(s, d, z, (1 - u) * c0 + u * c1)  # (2, n, 9)

    # -- figures of merit ----------------------------------------------------------------
    def los_deviation(self) -> float:
        """Largest distance (m) of any UAV from its line of sight over every sample."""
        states = self._stacked[1]
        return float(los_residual(states, self._radar).max())

    def los_deviation_3d(self) -> float:
        """Largest distance (m) of any UAV from its 3-D line of sight (the ray from its
        radar through the phantom) over every sample; UAVs at a fixed altitude count by
        their planar distance only."""
        states, alts = self._stacked[1], self._stacked[3]
        bx, by = self._radar
        bz = self.problem.radar_alts()
        p = np.stack([states[..., X, 0, :] - bx, states[..., Y, 0, :] - by,
                      alts[..., 0, :] - bz], axis=-1)
        u = np.stack([states[..., X, 1, :] - bx, states[..., Y, 1, :] - by,
                      alts[..., 1, :] - bz], axis=-1)
        on_los = np.isnan(self.problem.fixed_alts())
        if not on_los.any():
            return self.los_deviation()
        d = np.linalg.norm(np.cross(u, p), axis=-1) / np.linalg.norm(p, axis=-1)
        return float(max(d[..., on_los].max(), self.los_deviation()))

    def velocity_residual(self) -> float:
        """Largest ``|v_i h_i - v h|`` (m^2/s) over every sample."""
        states = self._stacked[1]
        return float(np.abs(velocity_residual(states, self._radar)).max())

    @property
    def _radar(self) -> np.ndarray:
        return self.problem.radars.T

    def tightest(self) -> dict[str, tuple[str, float]]:
        """Per vehicle, its least normalised margin over the plan and the limit it belongs to."""
        return tightest(self.least_margins(), self.problem.uav_ids)

    def least_margins(self) -> np.ndarray:
        """Every limit's least margin over the plan, per vehicle and lane (5, 2, N)."""
        return np.stack([h.margins for h in self.horizons]).min(axis=0)

    def counts(self) -> dict[str, int]:
        """Horizons by decision: ``goal``, ``feasible``, ``partial`` (graded, 0 < alpha < 1)."""
        out = {"goal": 0, "feasible": 0, "partial": 0}
        for h in self.horizons:
            out[h.mode if isinstance(h.mode, str) else "partial"] += 1
        return out
