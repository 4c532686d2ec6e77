"""Frames at the MAVLink edge: exact geodesy (pymap3d as the oracle), ENU/NED, yaw."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mavlink_bridge.frames import heading_from_yaw, yaw_from_heading
from planner.geodesy import Geodetic

ORIGIN = (47.397742, 8.545594, 488.0)


@given(st.floats(-2e5, 2e5), st.floats(-2e5, 2e5), st.floats(-500, 1e4))
def test_enu_to_geodetic_matches_pymap3d(e, n, u):
    geo = Geodetic(*ORIGIN)
    lat, lon, alt = geo.to_geodetic(e, n, u)
    lat2, lon2, alt2 = pymap3d.enu2geodetic(e, n, u, *ORIGIN)
    assert lat == pytest.approx(float(lat2), abs=1e-10)
    assert lon == pytest.approx(float(lon2), abs=1e-10)
    assert alt == pytest.approx(float(alt2), abs=1e-6)
    back = geo.to_enu(lat, lon, alt)
    assert back == pytest.approx((e, n, u), abs=1e-6)


def test_a_teams_positions_convert_at_once_as_each_alone():
    geo = Geodetic(*ORIGIN)
    rng = np.random.default_rng(7)
    e, n = rng.uniform(-2e5, 2e5, (2, 2000))
    u = rng.uniform(-500, 1e4, 2000)
    lat, lon, alt = geo.to_geodetic_many(e, n, u)
    one = np.array([geo.to_geodetic(*p) for p in zip(e.tolist(), n.tolist(), u.tolist(),
                                                     strict=True)])
    assert np.abs(lat - one[:, 0]).max() < 1e-12  # degrees: well under a degE7's 1e-7
    assert np.abs(lon - one[:, 1]).max() < 1e-12
    assert np.abs(alt - one[:, 2]).max() < 1e-7


def test_degE7_rounding_is_centimetric():
    geo = Geodetic(*ORIGIN)
    lat, lon, alt = geo.to_int(30000.0, 25000.0, 1200.0)
    e, n, _ = geo.to_enu(lat * 1e-7, lon * 1e-7, alt)
    assert abs(e - 30000.0) < 0.01 and abs(n - 25000.0) < 0.015


@pytest.mark.parametrize(("heading", "yaw"), [
    (0.0, math.pi / 2),           # east
    (math.pi / 2, 0.0),           # north
    (math.pi, -math.pi / 2),      # west
    (-math.pi / 2, math.pi),      # south
    (math.pi / 4, math.pi / 4),   # north-east
])
def test_heading_to_yaw(heading, yaw):
    assert yaw_from_heading(heading) == pytest.approx(yaw)
    assert math.cos(heading_from_yaw(yaw) - heading) == pytest.approx(1.0)
