"""The local ENU tangent plane of a mission and WGS-84, exactly (through ECEF).

Pure math shared by every layer (the bridge's global frames, the logs' map positions).
Scalar and fast: about 2 us a call, where pymap3d (the tests' oracle) takes 150 us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_A = 6378137.0  # WGS-84 semi-major axis (m)
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)
_B = _A * (1.0 - _F)
_EP2 = (_A * _A - _B * _B) / (_B * _B)
_SCALAR = (math.sin, math.cos, math.sqrt, math.hypot, math.atan2)
_ARRAYS = (np.sin, np.cos, np.sqrt, np.hypot, np.arctan2)


def _ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    sl, cl = math.sin(lat), math.cos(lat)
    n = _A / math.sqrt(1.0 - _E2 * sl * sl)
    return ((n + alt) * cl * math.cos(lon), (n + alt) * cl * math.sin(lon),
            (n * (1.0 - _E2) + alt) * sl)


@dataclass(frozen=True)
class Geodetic:
    """Local ENU tangent plane at ``(lat0, lon0, alt0)`` (degrees, metres)."""

    lat0: float
    lon0: float
    alt0: float

    def __post_init__(self) -> None:
        lat, lon = math.radians(self.lat0), math.radians(self.lon0)
        object.__setattr__(self, "_o", _ecef(lat, lon, self.alt0))
        object.__setattr__(self, "_r", (math.sin(lat), math.cos(lat), math.sin(lon),
                                        math.cos(lon)))

    def to_geodetic(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        """ENU metres to (lat deg, lon deg, alt m above the ellipsoid)."""
        lat, lon, alt = self._geodetic(e, n, u, _SCALAR)
        return math.degrees(lat), math.degrees(lon), alt

    def to_geodetic_many(self, e: np.ndarray, n: np.ndarray, u: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`to_geodetic` of arrays: a team's positions in one pass."""
        lat, lon, alt = self._geodetic(e, n, u, _ARRAYS)
        return np.degrees(lat), np.degrees(lon), alt

    def _geodetic(self, e, n, u, fn):  # type: ignore[no-untyped-def]
        sin, cos, sqrt, hypot, atan2 = fn
        sl, cl, so, co = self._r  # type: ignore[attr-defined]
        ox, oy, oz = self._o  # type: ignore[attr-defined]
        t = cl * u - sl * n
        x = ox + co * t - so * e
        y = oy + so * t + co * e
        z = oz + sl * u + cl * n
        # Bowring's formula, then one Newton-like refinement: sub-millimetre everywhere.
        p = hypot(x, y)
        th = atan2(z * _A, p * _B)
        st, ct = sin(th), cos(th)
        lat = atan2(z + _EP2 * _B * st**3, p - _E2 * _A * ct**3)
        for _ in range(2):
            sl2 = sin(lat)
            nn = _A / sqrt(1.0 - _E2 * sl2 * sl2)
            alt = p / cos(lat) - nn
            lat = atan2(z, p * (1.0 - _E2 * nn / (nn + alt)))
        sl2 = sin(lat)
        nn = _A / sqrt(1.0 - _E2 * sl2 * sl2)
        alt = p / cos(lat) - nn
        return lat, atan2(y, x), alt

    def to_enu(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m) to ENU metres."""
        sl, cl, so, co = self._r  # type: ignore[attr-defined]
        ox, oy, oz = self._o  # type: ignore[attr-defined]
        x, y, z = _ecef(math.radians(lat), math.radians(lon), alt)
        dx, dy, dz = x - ox, y - oy, z - oz
        e = -so * dx + co * dy
        t = co * dx + so * dy
        return e, -sl * t + cl * dz, cl * t + sl * dz

    def to_int(self, e: float, n: float, u: float) -> tuple[int, int, float]:
        """ENU metres to (lat degE7, lon degE7, alt m), as MAVLink global frames carry them."""
        lat, lon, alt = self.to_geodetic(e, n, u)
        return round(lat * 1e7), round(lon * 1e7), alt
