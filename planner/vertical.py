"""The third dimension: the phantom's altitude profile and each UAV's altitude on its 3-D
line of sight.

The planar problem is the paper's. A radar at ``(x_b, y_b, z_b)`` sees the phantom at
``(x, y, z_p)`` along the 3-D ray through its UAV when the UAV's altitude is
``z_i = z_b + rho (z_p - z_b)`` with ``rho = r_i / R_i`` the horizontal range ratio (the
horizontal ratio equals the 3-D one along a ray). The planar constraint already puts the
UAV on the ray's ground track, so altitude adds no dynamics: it follows from the planar
states, sample by sample, with its rate ``z_i' = rho' (z_p - z_b) + rho z_p'`` and
``rho' = (r_i' - rho R_i') / R_i``.

The phantom's altitude flies a straight 3-D line to the waypoint it is flying to: it climbs
at the rate that arrives at the waypoint's altitude with the horizontal distance,
``z_p' = (z_w - z_p) v / max(d, goal_radius)``, within its climb-rate limit, stepped with
the planar samples (``z_{k+1} = z_k + h z_k'``, so the samples and their rates agree
exactly). A UAV given a fixed altitude flies it (the paper's planar model) at zero climb.

Arrays: ``ys`` (K, 5, 2, M) as in :mod:`planner.dynamics`; altitudes m above the mission
origin; rates m/s, positive up.
"""

from __future__ import annotations

import numpy as np

from planner.dynamics import TH, V, X, Y


def phantom_altitude(z0: np.ndarray, ys: np.ndarray, waypoint: np.ndarray, z_waypoint: float,
                     h: float, climb_max: float, goal_radius: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The phantom copies' altitude and climb rate (K, M) over a horizon from ``z0`` (M,)."""
    x, y, v = ys[:, X, 0], ys[:, Y, 0], ys[:, V, 0]
    if np.all(z0 == z_waypoint):  # level flight (the common case): nothing to step
        return np.broadcast_to(z0, x.shape).copy(), np.zeros_like(x)
    dist = np.maximum(np.hypot(waypoint[0] - x, waypoint[1] - y), goal_radius)
    gain = v / dist
    # unclipped, the steps are a product: z_k - z_w = (z_0 - z_w) prod_{j<k} (1 - h gain_j)
    factor = np.cumprod(np.concatenate([np.ones_like(z0)[None], 1.0 - h * gain[:-1]]), axis=0)
    z = z_waypoint + (z0 - z_waypoint) * factor
    rate = (z_waypoint - z) * gain
    if np.all(np.abs(rate) <= climb_max):
        return z, rate
    z = np.empty_like(x)  # the climb rate saturates somewhere: step it
    rate = np.empty_like(x)
    z[0] = z0
    for k in range(len(x)):
        rate[k] = np.clip((z_waypoint - z[k]) * v[k] / dist[k], -climb_max, climb_max)
        if k + 1 < len(x):
            z[k + 1] = z[k] + h * rate[k]
    return z, rate


def uav_altitude(ys: np.ndarray, radar: np.ndarray, radar_alt: np.ndarray, zp: np.ndarray,
                 zp_rate: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each UAV's altitude and climb rate (K, M) on its 3-D line of sight; ``radar``
    (2, M), ``radar_alt`` (M,); ``fixed`` (M,): a UAV's own constant altitude, NaN for one
    on its line of sight."""
    bx, by = radar
    px, py = ys[:, X, 0] - bx, ys[:, Y, 0] - by  # phantom from the radar
    ux, uy = ys[:, X, 1] - bx, ys[:, Y, 1] - by  # UAV from the radar
    big_r, r = np.hypot(px, py), np.hypot(ux, uy)
    v, th = ys[:, V, 0], ys[:, TH, 0]
    vi, thi = ys[:, V, 1], ys[:, TH, 1]
    big_r_dot = (px * v * np.cos(th) + py * v * np.sin(th)) / big_r
    r_dot = (ux * vi * np.cos(thi) + uy * vi * np.sin(thi)) / r
    rho = r / big_r
    rho_dot = (r_dot - rho * big_r_dot) / big_r
    z = radar_alt + rho * (zp - radar_alt)
    rate = rho_dot * (zp - radar_alt) + rho * zp_rate
    on_los = np.isnan(fixed)
    return np.where(on_los, z, fixed), np.where(on_los, rate, 0.0)
