"""The third dimension: each UAV on its 3-D line of sight, the phantom's altitude profile,
and the climb-rate limit."""

from __future__ import annotations

import numpy as np
import pytest

import planner
from mission import scenarios
from mission.loader import load, parse


def _paper(old: str = "", new: str = "") -> str:
    text = scenarios.text("paper")
    assert old in text
    return text.replace(old, new, 1)


def test_every_uav_stays_on_its_3d_line_of_sight_over_the_paper_run(paper_plan):
    assert paper_plan.los_deviation_3d() < 1e-3  # well inside the 1 m target
    _times, phantom, uavs = paper_plan.samples()
    radars = paper_plan.problem.radars
    bz = paper_plan.problem.radar_alts()
    for i in range(paper_plan.problem.n):
        bx, by = radars[i]
        el_uav = np.arctan2(uavs[:, i, 7] - bz[i], np.hypot(uavs[:, i, 0] - bx,
                                                            uavs[:, i, 1] - by))
        el_phantom = np.arctan2(phantom[:, 7] - bz[i], np.hypot(phantom[:, 0] - bx,
                                                                phantom[:, 1] - by))
        assert np.abs(el_uav - el_phantom).max() < 1e-6  # rad: the radar's elevation agrees
    assert np.ptp(uavs[:, :, 7], axis=0).max() > 100.0  # they do climb and descend


def test_climb_rates_are_the_altitudes_derivatives(paper_plan):
    for h in paper_plan.horizons[::7]:
        dt = h.times[1] - h.times[0]
        fd = np.diff(h.alts, axis=0) / dt
        mid = 0.5 * (h.climbs[1:] + h.climbs[:-1])
        np.testing.assert_allclose(fd, mid, atol=2e-3)  # m/s: trapezoid vs exact rate


def test_the_phantom_climbs_to_its_waypoint_within_its_climb_rate():
    text = _paper("[[phantom.waypoints]]\nx = 60000.0\ny = 45000.0\n",
                  "[[phantom.waypoints]]\nx = 60000.0\ny = 45000.0\nalt = 6300.0\n")
    text = text.replace("torque_max = 0.04      # rad/s^2 (unit inertia)\n",
                        "torque_max = 0.04      # rad/s^2 (unit inertia)\n"
                        "climb_rate_max = 4.0\n", 1)
    text = text.replace("climb_rate_max = 5.0", "climb_rate_max = 8.0")  # the UAVs'
    m = parse(text, "climb.toml")
    result = planner.plan(m.problem())
    assert result.stop.kind == "reached"
    _, phantom, _uavs = result.samples()
    assert np.abs(phantom[:, 8]).max() <= 4.0 + 1e-12
    assert abs(phantom[-1, 7] - 6300.0) < 25.0  # arrived (within the goal radius's share)
    assert np.all(np.diff(phantom[:, 7]) >= 0.0)  # a climb, never a dip
    assert result.los_deviation_3d() < 1e-3


def test_a_uav_that_cannot_climb_fast_enough_is_named():
    text = _paper("climb_rate_max = 5.0", "climb_rate_max = 1.0")
    result = planner.plan(parse(text, "slow.toml").problem())
    assert result.stop.kind == "infeasible"
    f = result.stop.failure
    assert f.limit == "climb_rate" and f.vehicle.startswith("U") and abs(f.value) > 1.0
    assert "climb rate" in result.stop.message and "beyond its bound 1" in result.stop.message


def test_a_uav_given_an_altitude_flies_it_level():
    text = _paper('los_fraction = 0.30    # r/R at t = 0\n',
                  'los_fraction = 0.30    # r/R at t = 0\nalt = 1234.0\n')
    m = parse(text, "fixed.toml")
    assert m.uavs[0].alt == 1234.0 and m.uavs[1].alt is None
    _, _, uavs = planner.plan(m.problem()).samples()
    np.testing.assert_array_equal(uavs[:, 0, 7], 1234.0)
    np.testing.assert_array_equal(uavs[:, 0, 8], 0.0)
    assert m.start_alt(1) == pytest.approx(0.22 * 6000.0)


def test_radar_altitudes_move_the_lines_of_sight():
    text = _paper('id = "R1"\nx = 0.0\ny = 0.0\n', 'id = "R1"\nx = 0.0\ny = 0.0\nalt = 800.0\n')
    m = parse(text, "radar.toml")
    assert m.start_alt(0) == pytest.approx(800.0 + 0.3 * (6000.0 - 800.0))
    result = planner.plan(m.problem())
    assert result.los_deviation_3d() < 1e-3


def test_the_reference_carries_the_altitude_to_the_setpoints(paper_plan):
    m = load("paper")
    ref = paper_plan.uav(0.0, 0)
    assert ref[7] == pytest.approx(m.start_alt(0))


@pytest.mark.parametrize("z_waypoint, climb_max", [(6000.0, np.inf), (6400.0, np.inf),
                                                   (5000.0, 3.0)])
def test_the_compiled_altitudes_equal_the_readable_reference(paper_plan, z_waypoint, climb_max):
    from planner import kernel, vertical

    h = paper_plan.horizons[30]
    prob = paper_plan.problem
    ys = np.ascontiguousarray(h.states)
    zp0 = h.alts[0, 0] + 1.0
    step = h.times[1] - h.times[0]
    fixed = np.array([np.nan, 1234.0, np.nan, np.nan])
    bz = np.array([0.0, 10.0, 20.0, 30.0])
    zp, zp_rate = vertical.phantom_altitude(zp0, ys, prob.waypoints[0], z_waypoint, step,
                                            climb_max, 1000.0)
    zu, zu_rate = vertical.uav_altitude(ys, prob.radars.T, bz, zp, zp_rate, fixed)
    alts, climbs = np.empty((len(ys), 2, prob.n)), np.empty((len(ys), 2, prob.n))
    n = prob.n
    kernel.altitudes(ys, np.ascontiguousarray(prob.radars.T), bz, fixed, zp0,
                     np.repeat(prob.waypoints[0][:, None], n, axis=1), np.full(n, z_waypoint),
                     step, np.full(n, climb_max), np.full(n, 1000.0), alts, climbs)
    np.testing.assert_allclose(alts, np.stack([zp, zu], axis=1), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(climbs, np.stack([zp_rate, zu_rate], axis=1), rtol=1e-9,
                               atol=1e-9)
