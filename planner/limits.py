"""Limit checks over whole horizons, dense in time (every integration step).

Margins are normalised so that 1 is the most comfortable value and 0 the bound itself:
speed ``min(v - v_min, v_max - v) / half band``; turn rate ``1 - |w| / w_bound(v)``;
force ``1 - f / f_max`` (or ``1 - |f| / decel_max`` when braking); torque
``1 - |tau| / tau_max``. Negative is a violation. A non-finite state (a geometric
singularity) counts as a violation of every limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.dynamics import V, W
from planner.model import Limits

LIMITS = ("speed", "turn_rate", "force", "torque")
VEHICLES = ("phantom", "uav")
# Saturated controls sit exactly on their bound and v' = f - h*lam carries the
# multiplier's integration error (~1e-7 relative at worst): allow that, nothing more.
TOLERANCE = 1e-5


@dataclass(frozen=True)
class LimitTable:
    """Bounds per (vehicle, lane), each (2, M): row 0 the phantom copy, row 1 the UAV."""

    v_min: np.ndarray
    v_max: np.ndarray
    w_max: np.ndarray
    inv_radius: np.ndarray
    f_max: np.ndarray
    decel_max: np.ndarray
    tau_max: np.ndarray

    @classmethod
    def build(cls, phantom: Limits, uavs: tuple[Limits, ...] | list[Limits]) -> LimitTable:
        def pair(get) -> np.ndarray:
            return np.array([[get(phantom)] * len(uavs), [get(u) for u in uavs]], float)

        return cls(
            v_min=pair(lambda lim: lim.speed_min),
            v_max=pair(lambda lim: lim.speed_max),
            w_max=pair(lambda lim: np.inf if lim.turn_rate_max is None else lim.turn_rate_max),
            inv_radius=pair(lambda lim: 0.0 if lim.min_turn_radius is None
                            else 1.0 / lim.min_turn_radius),
            f_max=pair(lambda lim: lim.force_max),
            decel_max=pair(lambda lim: lim.decel_max),
            tau_max=pair(lambda lim: lim.torque_max),
        )

    def take(self, lanes: np.ndarray) -> LimitTable:
        """The table for a subset (or repetition) of lanes."""
        return LimitTable(*(a[:, lanes] for a in (
            self.v_min, self.v_max, self.w_max, self.inv_radius, self.f_max,
            self.decel_max, self.tau_max)))

    def turn_bound(self, v: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            by_radius = np.where(self.inv_radius > 0.0, v * self.inv_radius, np.inf)
        return np.minimum(self.w_max, by_radius)


def margins(ys: np.ndarray, dys: np.ndarray, table: LimitTable) -> np.ndarray:
    """Normalised margins (K, 4, 2, M) for samples ``ys``, ``dys`` (K, 5, 2, M)."""
    v, w = ys[:, V], ys[:, W]
    f, tau = dys[:, V], dys[:, W]
    out = np.empty((ys.shape[0], 4, *ys.shape[2:]))
    half_band = 0.5 * (table.v_max - table.v_min)
    out[:, 0] = np.minimum(v - table.v_min, table.v_max - v) / half_band
    out[:, 1] = 1.0 - np.abs(w) / table.turn_bound(v)
    out[:, 2] = 1.0 - np.maximum(f / table.f_max, -f / table.decel_max)
    out[:, 3] = 1.0 - np.abs(tau) / table.tau_max
    return np.nan_to_num(out, nan=-np.inf)


@dataclass(frozen=True)
class LimitFailure:
    """The first limit a vehicle broke in a horizon: ``value`` in the limit's SI unit."""

    vehicle: str
    limit: str
    t: float
    value: float
    margin: float

    def describe(self) -> str:
        return (f"{self.vehicle} broke its {self.limit} limit at t={self.t:.2f} s "
                f"(value {self.value:.6g}, margin {self.margin:.3g})")


def feasible(marg: np.ndarray) -> np.ndarray:
    """Lanes (M,) whose every sample respects every limit."""
    return np.asarray(~(marg < -TOLERANCE).any(axis=(0, 1, 2)))


def first_failure(marg: np.ndarray, ys: np.ndarray, dys: np.ndarray, times: np.ndarray,
                  lane: int, uav_id: str) -> LimitFailure | None:
    """The earliest violation in ``lane``, with the limit that was worst at that sample."""
    bad = (marg[:, :, :, lane] < -TOLERANCE).any(axis=(1, 2))
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    limit, vehicle = np.unravel_index(np.argmin(marg[k, :, :, lane]), (4, 2))
    field = (ys[k, V], ys[k, W], dys[k, V], dys[k, W])[limit][vehicle, lane]
    return LimitFailure(
        vehicle="phantom" if vehicle == 0 else uav_id, limit=LIMITS[limit],
        t=float(times[k]), value=float(field), margin=float(marg[k, limit, vehicle, lane]))
