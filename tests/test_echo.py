"""Echoes as the radars see them: zero errors on the line of sight, the lever arm R/r off it,
and the resolution-cell test."""

from __future__ import annotations

import numpy as np
import pytest

from planner.echo import echoes, in_cell

RADARS = np.array([[0.0, 0.0, 0.0], [12000.0, -4000.0, 50.0], [-6000.0, 6000.0, 0.0]])
PHANTOM = np.array([30000.0, 25000.0, 6000.0])


def on_los(rho: np.ndarray) -> np.ndarray:
    return RADARS + rho[:, None] * (PHANTOM - RADARS)


def test_uavs_on_their_lines_of_sight_echo_the_phantom_exactly():
    e = echoes(RADARS, PHANTOM, on_los(np.array([0.3, 0.22, 0.28])))
    np.testing.assert_allclose(e.points, np.tile(PHANTOM, (3, 1)), atol=1e-8)
    np.testing.assert_allclose(e.azimuth_error, 0.0, atol=1e-12)
    np.testing.assert_allclose(e.elevation_error, 0.0, atol=1e-12)
    assert e.spread < 1e-8


def test_a_uav_off_its_line_of_sight_moves_the_echo_by_the_lever_arm():
    uavs = on_los(np.array([0.25, 0.25, 0.25]))
    uavs[0, 2] += 2.0  # 2 m high
    e = echoes(RADARS, PHANTOM, uavs)
    r = np.linalg.norm(uavs[0] - RADARS[0])
    big_r = np.linalg.norm(PHANTOM - RADARS[0])
    horiz = np.hypot(*uavs[0, :2])
    el_expected = 2.0 * horiz / r**2  # d(elevation) for a vertical step at range r
    assert abs(e.elevation_error[0] - el_expected) < 1e-3 * el_expected
    assert abs(e.azimuth_error[0]) < 1e-12
    assert abs(e.cross_range[0] - big_r * el_expected) < 1e-3 * big_r * el_expected
    assert abs(e.spread - e.cross_range[0]) < 1e-6  # the others echo the phantom exactly


def test_the_cell_holds_echoes_within_half_a_beam_and_half_a_range_cell():
    uavs = on_los(np.array([0.25, 0.25, 0.25]))
    beam = np.radians(np.full(3, 1.0))
    cell = np.full(3, 150.0)
    e = echoes(RADARS, PHANTOM, uavs)
    assert in_cell(RADARS, PHANTOM, e.points, cell, beam).all()
    far = e.points.copy()
    far[1] += (PHANTOM - RADARS[1]) / np.linalg.norm(PHANTOM - RADARS[1]) * 100.0  # 100 m
    inside = in_cell(RADARS, PHANTOM, far, cell, beam)
    assert not inside[1]  # radar 2 sees its echo 100 m long: out of its 150 m cell
    unstated = in_cell(RADARS, PHANTOM, far, np.full(3, np.nan), np.full(3, np.nan))
    assert unstated.all()


@pytest.mark.parametrize("n", [64, 200, 1024])
@pytest.mark.parametrize("dim", [2, 3])
def test_a_large_teams_spread_on_its_hull_is_the_brute_force_one(n, dim):
    """The diameter searched on the convex hull (a large team) equals every pair's,
    also for flat, collinear and coincident sets (no hull: compared whole)."""
    from planner.echo import _brute_diameter, diameter

    rng = np.random.default_rng(n + dim)
    sets = [rng.normal(size=(n, dim)) * 1000.0,
            rng.uniform(-1, 1, size=(n, dim)) * np.array([5000.0, 10.0, 0.1][:dim])]
    flat = rng.normal(size=(n, dim))
    flat[:, -1] = 0.0  # coplanar (3-D) or collinear (2-D)
    sets += [flat, np.ones((n, dim)), np.outer(np.arange(n), np.ones(dim))]
    for p in sets:
        assert diameter(p) == pytest.approx(_brute_diameter(p), rel=1e-12, abs=1e-9)
