"""Coherence as the radars see it: the echo each UAV produces, in range, azimuth and
elevation, against the planned phantom.

A UAV engaging radar ``b`` returns a delayed echo: the radar measures it at the range the
UAV's delay encodes (the planned phantom range ``R``, by construction) and in the direction
the radar receives it from, the UAV's direction. The echo sits at
``b + R (u - b) / |u - b|``. Its errors against the planned phantom ``p``: azimuth and
elevation (rad) and the cross-range distance between the two points (m). The team's
coherence is the spread of its echoes in 3-D (the largest distance between two), and a
network fuses them into one track when, for every radar, every echo falls in one
resolution cell around the phantom (half a range cell in range, half a beam width in
azimuth and elevation, measured from that radar).

Arrays: radars, UAVs (N, 3) ENU m (altitude m above the origin); phantom (3,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Echoes:
    points: np.ndarray  # (N, 3): each radar's echo
    azimuth_error: np.ndarray  # (N,) rad, echo less phantom, wrapped
    elevation_error: np.ndarray  # (N,) rad
    cross_range: np.ndarray  # (N,) m: echo to phantom

    @property
    def spread(self) -> float:
        """Largest distance (m) between two echoes, in 3-D."""
        return diameter(self.points)


HULL_FROM = 64  # points: from this many the diameter is searched on the convex hull


def _brute_diameter(points: np.ndarray) -> float:
    d = points[:, None, :] - points[None, :, :]
    return float(np.sqrt((d * d).sum(-1)).max())


def diameter(points: np.ndarray) -> float:
    """The largest distance between two of ``points`` (M, 2 or 3). The farthest pair lies
    on the convex hull: for a large team only its vertices are compared (O(M log M), not
    O(M^2)); the same distances, so the same figure. A flat or degenerate set (no hull in
    its dimension) is compared whole."""
    if len(points) < HULL_FROM:
        return _brute_diameter(points)
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        return _brute_diameter(points)
    return _brute_diameter(points[hull.vertices])


def planar_spread(radars: np.ndarray, phantom: np.ndarray, uavs: np.ndarray) -> np.ndarray:
    """The paper's coherence figure: the largest distance between the phantoms the radars
    see from the UAVs, in the plane (each on the ray radar -> UAV at the planned phantom
    range). Radars and UAVs (..., N, 2), phantom (..., N, 2) or broadcastable; returns the
    spread over the N of each leading index (...)."""
    to_p = phantom - radars
    to_u = uavs - radars
    rng = np.hypot(to_p[..., 0], to_p[..., 1])
    seen = radars + (rng / np.hypot(to_u[..., 0], to_u[..., 1]))[..., None] * to_u
    if seen.ndim == 2 and len(seen) >= HULL_FROM:  # one team, a large one: on its hull
        return np.array(diameter(seen))
    d = seen[..., :, None, :] - seen[..., None, :, :]
    return np.hypot(d[..., 0], d[..., 1]).max(axis=(-2, -1))


def _az_el(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.arctan2(v[..., 1], v[..., 0]), np.arctan2(v[..., 2], np.hypot(v[..., 0],
                                                                            v[..., 1]))


def echoes(radars: np.ndarray, phantom: np.ndarray, uavs: np.ndarray) -> Echoes:
    """The echo each UAV produces at its radar, and its errors against ``phantom``."""
    to_p = phantom[None, :] - radars
    rng = np.linalg.norm(to_p, axis=1)
    to_u = uavs - radars
    points = radars + rng[:, None] * to_u / np.linalg.norm(to_u, axis=1)[:, None]
    az_p, el_p = _az_el(to_p)
    az_u, el_u = _az_el(to_u)
    az_err = np.arctan2(np.sin(az_u - az_p), np.cos(az_u - az_p))
    return Echoes(points, az_err, el_u - el_p, np.linalg.norm(points - phantom, axis=1))


def in_cell(radars: np.ndarray, phantom: np.ndarray, points: np.ndarray,
            range_cell: np.ndarray, beam_width: np.ndarray) -> np.ndarray:
    """(N,) bool: whether every echo lies in radar j's resolution cell around the phantom
    (``range_cell`` m and ``beam_width`` rad per radar, NaN for a radar that states none:
    counted as inside)."""
    out = np.ones(len(radars), bool)
    for j, b in enumerate(radars):
        if np.isnan(range_cell[j]) and np.isnan(beam_width[j]):
            continue
        to_p, to_e = phantom - b, points - b
        d_rng = np.abs(np.linalg.norm(to_e, axis=1) - np.linalg.norm(to_p))
        az_p, el_p = _az_el(to_p)
        az_e, el_e = _az_el(to_e)
        d_az = np.abs(np.arctan2(np.sin(az_e - az_p), np.cos(az_e - az_p)))
        d_el = np.abs(el_e - el_p)
        ok = np.ones(len(points), bool)
        if not np.isnan(range_cell[j]):
            ok &= d_rng <= 0.5 * range_cell[j]
        if not np.isnan(beam_width[j]):
            ok &= (d_az <= 0.5 * beam_width[j]) & (d_el <= 0.5 * beam_width[j])
        out[j] = bool(ok.all())
    return out
