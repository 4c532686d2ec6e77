"""Limit checks over whole horizons, dense in time (every integration step).

Margins are normalised so that 1 is the most comfortable value and 0 the bound itself:
speed ``min(v - v_min, v_max - v) / half band``; turn rate ``1 - |w| / w_bound(v)``;
force ``1 - f / f_max`` (or ``1 - |f| / decel_max`` when braking); torque
``1 - |tau| / tau_max``; climb rate ``1 - |z'| / climb_max``. Negative is a violation. A
non-finite state (a geometric singularity) counts as a violation of every limit.

In wind the UAVs' limits are an airframe's: they bound the air-relative motion. The plan is
ground-relative (the radar sees the ground track), so each UAV's quantities are converted
with the wind ``W`` (constant, or per sample and lane where it varies with altitude) before
they are checked: airspeed ``a = |v_g - W|``, air heading
``psi = atan2(v_g - W)``, and their rates ``a' = (v_a . A) / a`` (force) and
``psi' = (v_a x A) / a^2`` (turn rate), ``A`` the ground acceleration; the torque ``psi''``
is differentiated over the horizon's samples. The phantom stays ground-relative. Without
wind the conversion is the identity and is skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.dynamics import V, W
from planner.model import GRAVITY, Limits

LIMITS = ("speed", "turn_rate", "force", "torque", "climb_rate")
UNITS = ("m/s", "rad/s", "m/s^2", "rad/s^2", "m/s")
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
    climb_max: np.ndarray
    g_tan_bank: np.ndarray  # g tan(bank_max), m/s^2 (inf: no bank limit)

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
            climb_max=pair(lambda lim: np.inf if lim.climb_rate_max is None
                           else lim.climb_rate_max),
            g_tan_bank=pair(lambda lim: np.inf if lim.bank_max is None
                            else GRAVITY * np.tan(lim.bank_max)),
        )

    def take(self, lanes: np.ndarray) -> LimitTable:
        """The table for a subset (or repetition) of lanes."""
        return LimitTable(*(a[:, lanes] for a in (
            self.v_min, self.v_max, self.w_max, self.inv_radius, self.f_max,
            self.decel_max, self.tau_max, self.climb_max, self.g_tan_bank)))

    def turn_bound(self, v: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            by_radius = np.where(self.inv_radius > 0.0, v * self.inv_radius, np.inf)
            by_bank = self.g_tan_bank / v
        return np.minimum(np.minimum(self.w_max, by_radius), by_bank)


Wind = tuple  # (east, north): two floats, or arrays broadcasting to (K, M)


def calm(wind: Wind) -> bool:
    return not (np.any(wind[0]) or np.any(wind[1]))


def quantities(ys: np.ndarray, dys: np.ndarray, wind: Wind = (0.0, 0.0),
               h: float = 0.0, climbs: np.ndarray | None = None) -> np.ndarray:
    """The limited quantities (5, K, 2, M): speed, turn rate, force, torque, climb rate of
    each vehicle at samples ``ys``, ``dys`` (K, 5, 2, M), ``h`` s apart; the UAVs'
    air-relative in ``wind`` (m/s east, north); ``climbs`` (K, 2, M), zero if not given."""
    q = np.stack([ys[:, V], ys[:, W], dys[:, V], dys[:, W],
                  np.zeros_like(ys[:, V]) if climbs is None else climbs])
    if calm(wind):
        return q
    we, wn = wind
    v, th, w, f = ys[:, V, 1], ys[:, 2, 1], ys[:, W, 1], dys[:, V, 1]
    c, s = np.cos(th), np.sin(th)
    ax, ay = v * c - we, v * s - wn  # air velocity
    gx, gy = f * c - v * w * s, f * s + v * w * c  # ground acceleration (= air, W constant)
    a2 = ax * ax + ay * ay
    # a lane in calm air all horizon keeps its ground values (its integrated torque, not
    # one differentiated over the samples), as a mission without wind does
    windy = (np.any(np.broadcast_to(we, v.shape) != 0.0, axis=0)
             | np.any(np.broadcast_to(wn, v.shape) != 0.0, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.sqrt(a2)
        q[0, :, 1] = np.where(windy, speed, q[0, :, 1])
        q[1, :, 1] = np.where(windy, (ax * gy - ay * gx) / a2, q[1, :, 1])
        q[2, :, 1] = np.where(windy, (ax * gx + ay * gy) / speed, q[2, :, 1])
    if ys.shape[0] > 1 and h > 0.0:
        q[3, :, 1] = np.where(windy, np.gradient(q[1, :, 1], h, axis=0), q[3, :, 1])
    return q


def margins(ys: np.ndarray, dys: np.ndarray, table: LimitTable,
            wind: Wind = (0.0, 0.0), h: float = 0.0,
            climbs: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
    """Normalised margins (K, 5, 2, M) for samples ``ys``, ``dys`` (K, 5, 2, M), ``h`` s
    apart, the UAVs' air-relative in ``wind``, with climb rates ``climbs`` (K, 2, M). In
    calm air by the compiled :func:`planner.kernel.calm_margins` (a twentieth of the time;
    into ``out`` if given), else as :func:`numpy_margins`."""
    if not calm(wind):
        return numpy_margins(ys, dys, table, wind, h, climbs)
    if out is None:
        out = np.empty((ys.shape[0], len(LIMITS), *ys.shape[2:]))
    from planner import kernel  # numba: loaded by the first check, not by an import

    kernel.calm_margins(ys, dys, np.zeros(ys[:, V].shape) if climbs is None else climbs,
                        table.v_min, table.v_max, table.w_max, table.inv_radius,
                        table.f_max, table.decel_max, table.tau_max, table.climb_max,
                        table.g_tan_bank, out)
    return out


def numpy_margins(ys: np.ndarray, dys: np.ndarray, table: LimitTable,
                  wind: Wind = (0.0, 0.0), h: float = 0.0,
                  climbs: np.ndarray | None = None) -> np.ndarray:
    """:func:`margins` in numpy, in any wind: the readable reference."""
    if calm(wind):  # as quantities() gives them, without a copy
        v, w, f, tau = ys[:, V], ys[:, W], dys[:, V], dys[:, W]
        climb = np.zeros_like(v) if climbs is None else climbs
    else:
        v, w, f, tau, climb = quantities(ys, dys, wind, h, climbs)
    out = np.empty((ys.shape[0], len(LIMITS), *ys.shape[2:]))
    half_band = 0.5 * (table.v_max - table.v_min)
    out[:, 0] = np.minimum(v - table.v_min, table.v_max - v) / half_band
    out[:, 1] = 1.0 - np.abs(w) / table.turn_bound(v)
    out[:, 2] = 1.0 - np.maximum(f / table.f_max, -f / table.decel_max)
    out[:, 3] = 1.0 - np.abs(tau) / table.tau_max
    out[:, 4] = 1.0 - np.abs(climb) / table.climb_max
    return np.nan_to_num(out, nan=-np.inf)


@dataclass(frozen=True)
class LimitFailure:
    """The first limit a vehicle broke in a horizon: ``value`` in the limit's SI unit."""

    vehicle: str
    limit: str
    t: float
    value: float
    margin: float
    bound: float = float("nan")  # the bound it crossed, signed as the value
    wind: tuple[float, float] | None = None  # set when the value is air-relative

    def describe(self) -> str:
        """``U2 airspeed 78.4 m/s below its minimum 85 at t=41.20 s in wind (20, 0)``."""
        k = LIMITS.index(self.limit)
        what = self.limit.replace("_", " ")
        if self.wind is not None:
            what = "airspeed" if k == 0 else f"air-relative {what}"
        if not np.isfinite(self.value):
            return (f"{self.vehicle} {what} not finite at t={self.t:.2f} s (a singular "
                    "geometry: the UAV at its radar or on the phantom)" + self._in_wind())
        side = "below its minimum" if abs(self.value) < abs(self.bound) else "above its maximum"
        if k in (1, 3, 4):
            side = "beyond its bound"
        elif k == 2 and self.value < 0:
            side = "beyond its deceleration bound"
        digits = 4  # enough to tell the value from the bound it crossed
        while digits < 10 and f"{abs(self.value):.{digits}g}" == f"{abs(self.bound):.{digits}g}":
            digits += 1
        return (f"{self.vehicle} {what} {self.value:.{digits}g} {UNITS[k]} {side} "
                f"{abs(self.bound):.4g} at t={self.t:.2f} s" + self._in_wind())

    def _in_wind(self) -> str:
        return "" if self.wind is None else f" in wind ({self.wind[0]:g}, {self.wind[1]:g})"


def tightest(marg: np.ndarray, uav_ids) -> dict[str, tuple[str, float]]:
    """Per vehicle (``phantom``, over every lane's copy, and each UAV id), its least
    margin in ``marg`` (5, 2, N) and the limit it belongs to."""
    ph = marg[:, 0].min(axis=1)
    out = {"phantom": (LIMITS[int(np.argmin(ph))], float(ph.min()))}
    for i, uid in enumerate(uav_ids):
        m = marg[:, 1, i]
        out[uid] = (LIMITS[int(np.argmin(m))], float(m.min()))
    return out


def feasible(marg: np.ndarray) -> np.ndarray:
    """Lanes (M,) whose every sample respects every limit."""
    return np.asarray(~(marg < -TOLERANCE).any(axis=(0, 1, 2)))


def first_failure(marg: np.ndarray, ys: np.ndarray, dys: np.ndarray, times: np.ndarray,
                  lane: int, uav_id: str, table: LimitTable | None = None,
                  wind: Wind = (0.0, 0.0), h: float = 0.0,
                  climbs: np.ndarray | None = None) -> LimitFailure | None:
    """The earliest violation in ``lane``, with the limit that was worst at that sample
    (its value as checked: air-relative for a UAV in wind)."""
    bad = (marg[:, :, :, lane] < -TOLERANCE).any(axis=(1, 2))
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    limit, vehicle = np.unravel_index(np.argmin(marg[k, :, :, lane]), (len(LIMITS), 2))
    q = quantities(ys, dys, wind, h, climbs)
    value = float(q[limit, k, vehicle, lane])
    bound = float("nan")
    if table is not None:
        col = (vehicle, lane)
        if limit == 0:
            lo, hi = table.v_min[col], table.v_max[col]
            bound = lo if value < 0.5 * (lo + hi) else hi
        elif limit == 1:  # the table's own rule, at the speed as checked
            speed = np.full(table.w_max.shape, q[0, k, vehicle, lane])
            bound = table.turn_bound(speed)[col]
        elif limit == 2:
            bound = table.f_max[col] if value >= 0 else -table.decel_max[col]
        elif limit == 3:
            bound = table.tau_max[col]
        else:
            bound = table.climb_max[col]
    here = tuple(float(np.broadcast_to(c, (marg.shape[0], marg.shape[3]))[k, lane])
                 for c in wind)  # the wind at that sample, for that lane
    air = vehicle == 1 and limit < 4 and not calm(wind)
    return LimitFailure(
        vehicle="phantom" if vehicle == 0 else uav_id, limit=LIMITS[limit],
        t=float(times[k]), value=value, margin=float(marg[k, limit, vehicle, lane]),
        bound=float(bound), wind=(here[0], here[1]) if air else None)
