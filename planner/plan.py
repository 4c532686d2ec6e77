"""A plan: the horizons planned so far, as sampled reference trajectories.

Samples keep both ends of every horizon (the controls, hence the rates, may jump at a
boundary), so interpolation inside a horizon only uses that horizon's own data: cubic
Hermite on every state quantity, with the integrated rates as the derivatives.
"""

from __future__ import annotations

import bisect
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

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
# force, torque, climb rate: linear between samples (the rest is cubic Hermite)
_LINEAR = [FIELDS.index(k) - 1 for k in ("force", "torque", "climb_rate")]


def columns(states: np.ndarray, rates: np.ndarray, alts: np.ndarray,
            climbs: np.ndarray) -> np.ndarray:
    """States and rates (..., 5, 2, N), altitudes and climb rates (..., 2, N) to sample
    rows (..., 2, N, 9) in :data:`FIELDS` order without ``t``: x, y, heading, speed, turn
    rate, force, torque, altitude, climb rate."""
    return np.stack([states[..., X, :, :], states[..., Y, :, :], states[..., TH, :, :],
                     states[..., V, :, :], states[..., W, :, :], rates[..., V, :, :],
                     rates[..., W, :, :], alts, climbs], axis=-1)


_TERMS: OrderedDict[int, tuple[Horizon, np.ndarray]] = OrderedDict()
_TERMS_KEPT = 16  # horizons whose terms are kept (a live plan looks at its last few)


def _weights(u: Any) -> tuple[Any, Any, Any, Any]:  # a float or an array, alike
    """The four cubic Hermite weights at ``u`` in [0, 1] (h00, h10, h01, h11)."""
    u2, u3 = u * u, u * u * u
    return 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2


def _hermite_terms(h: Horizon) -> np.ndarray:
    """(K, 2, N, 4, 9): for each sample interval of ``h``, side (phantom copy, UAV) and
    lane, the cubic Hermite terms of every sample column: its value at the interval's
    start, its derivative there times the interval, the same at the end. Every state
    quantity and the altitude take their integrated rates as derivatives; force, torque
    and climb rate are linear between samples, so theirs is the interval's slope at both
    ends (a cubic Hermite with that slope at both ends is the straight line). Computed
    once per horizon."""
    hit = _TERMS.get(id(h))
    if hit is not None and hit[0] is h:
        _TERMS.move_to_end(id(h))
        return hit[1]
    dt = np.diff(h.times)[:, None, None, None]  # (K, 1, 1, 1)
    vals = columns(h.states, h.rates, h.alts, h.climbs)  # (K+1, 2, N, 9)
    ders = np.zeros_like(vals)
    ders[..., :5] = np.moveaxis(h.rates, 1, -1)
    ders[..., ALT] = h.climbs
    d0, d1 = ders[:-1] * dt, ders[1:] * dt
    slope = vals[1:, ..., _LINEAR] - vals[:-1, ..., _LINEAR]
    d0[..., _LINEAR] = slope
    d1[..., _LINEAR] = slope
    terms = np.stack([vals[:-1], d0, vals[1:], d1], axis=-2)
    _TERMS[id(h)] = (h, terms)
    while len(_TERMS) > _TERMS_KEPT:
        _TERMS.popitem(last=False)
    return terms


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
        t, hz, k, w = self._locate(t)
        terms = _hermite_terms(self.horizons[hz])[k]  # (2, N, 4, 9)
        h00, h10, h01, h11 = w
        cols = (h00 * terms[..., 0, :] + h10 * terms[..., 1, :] + h01 * terms[..., 2, :]
                + h11 * terms[..., 3, :])
        return Reference(t, cols[0, 0], cols[1])

    def uav(self, t: float, i: int) -> np.ndarray:
        """UAV ``i``'s reference at ``t`` (9,), as :meth:`at` (bit for bit) but for one
        lane only: the bridge asks once per setpoint, so the cost must not grow with the
        team. In floats, in :meth:`at`'s order of operations."""
        _, hz, k, (h00, h10, h01, h11) = self._locate(t)
        a, b, c, d = _hermite_terms(self.horizons[hz])[k, 1, i].tolist()
        return np.array([h00 * p + h10 * q + h01 * r + h11 * s
                         for p, q, r, s in zip(a, b, c, d, strict=True)])

    def uavs(self, ts: np.ndarray, lanes: np.ndarray) -> np.ndarray:
        """Many UAVs' references at once: lane ``lanes[j]`` at ``ts[j]``, (n, 9), each row
        as :meth:`uav` gives it (bit for bit: the same operations in the same order, on
        arrays). For the measurements of a whole team at one tick."""
        ts = np.asarray(ts, dtype=float)
        lanes = np.asarray(lanes, dtype=int)
        out = np.empty((len(ts), COLUMNS))
        if not len(ts):
            return out
        times = self._stacked[0]  # (H, K+1)
        t = np.minimum(np.maximum(ts, times[0, 0]), times[-1, -1])
        hz = np.searchsorted(times[:, 0], t, side="right") - 1
        np.minimum(np.maximum(hz, 0, out=hz), len(times) - 1, out=hz)
        first, last = int(hz.min()), int(hz.max())
        # the usual query (a slot's setpoints, a tick's team) lies in one horizon
        groups = [(first, slice(None))] if first == last else \
            [(int(h), np.nonzero(hz == h)[0]) for h in np.unique(hz)]
        for h, sel in groups:
            row = times[h]
            k = np.searchsorted(row, t[sel], side="right") - 1
            np.minimum(np.maximum(k, 0, out=k), len(row) - 2, out=k)
            w = _weights((t[sel] - row[k]) / (row[k + 1] - row[k]))
            terms = _hermite_terms(self.horizons[h])[k, 1, lanes[sel]]  # (m, 4, 9)
            out[sel] = (w[0][:, None] * terms[:, 0] + w[1][:, None] * terms[:, 1]
                        + w[2][:, None] * terms[:, 2] + w[3][:, None] * terms[:, 3])
        return out

    @cached_property
    def _times(self) -> tuple[list[float], list[list[float]]]:
        """Each horizon's start, and its sample times, as floats (bisected per query)."""
        times = self._stacked[0]
        return times[:, 0].tolist(), times.tolist()

    def _locate(self, t: float) -> tuple[float, int, int, tuple[float, float, float, float]]:
        """``t`` clamped to the plan, its horizon, its sample interval there and the four
        cubic Hermite weights at it."""
        starts, times = self._times
        t = min(max(float(t), times[0][0]), times[-1][-1])
        hz = min(max(bisect.bisect_right(starts, t) - 1, 0), len(starts) - 1)
        ts = times[hz]
        k = min(max(bisect.bisect_right(ts, t) - 1, 0), len(ts) - 2)
        return t, hz, k, _weights((t - ts[k]) / (ts[k + 1] - ts[k]))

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
