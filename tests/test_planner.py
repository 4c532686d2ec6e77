"""Invariants of the planned trajectories (paper Figs. 4-8) and the receding-horizon loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import planner
from mission.loader import load
from planner import kernel
from planner.dynamics import los_residual, velocity_residual
from planner.limits import TOLERANCE

STALL = "tests/missions/stall.toml"


def test_paper_reaches_its_waypoint_after_a_turn(paper_plan):
    assert paper_plan.stop.kind == "reached"
    assert 80.0 <= paper_plan.stop.t <= 100.0  # "about 90 s of track"
    _, phantom, _ = paper_plan.samples()
    assert np.ptp(phantom[:, 2]) > 0.5  # heading changed by more than ~30 degrees
    assert paper_plan.counts()["goal"] == len(paper_plan.horizons)


def test_line_of_sight_holds_over_the_paper_run(paper_plan):
    states = np.concatenate([h.states for h in paper_plan.horizons])
    radar = paper_plan.problem.radars.T
    assert los_residual(states, radar).max() < 1e-3  # below a millimetre
    # v_i h_i - v h relative to its terms (v R ~ 1e7 m^2/s): integration level
    vref = states[:, 3, 0] * np.hypot(states[:, 0, 0] - radar[0], states[:, 1, 0] - radar[1])
    assert (np.abs(velocity_residual(states, radar)) / vref).max() < 1e-9


def test_speed_ratio_is_constant_in_closed_loop(paper_plan):
    _, phantom, uavs = paper_plan.samples()
    ratio = uavs[:, :, 3] / phantom[:, None, 3]
    np.testing.assert_allclose(ratio, np.broadcast_to(paper_plan.problem.speed_ratio, ratio.shape),
                               rtol=1e-6)
    # and f_i / f = v_i / v wherever the phantom accelerates
    # (a control switch inside an integration step leaves an O(h) blip: 1e-4, not 1e-6)
    accel = np.abs(phantom[:, 5]) > 1e-3
    np.testing.assert_allclose(uavs[accel, :, 5] / phantom[accel, None, 5],
                               ratio[accel], rtol=1e-4)


def _check_limits(values, lim, what):
    v, w, f, tau = values
    tol = TOLERANCE
    assert (v >= lim.speed_min * (1 - tol)).all() and (v <= lim.speed_max * (1 + tol)).all(), what
    bound = np.minimum(np.inf if lim.turn_rate_max is None else lim.turn_rate_max,
                       v / lim.min_turn_radius)
    assert (np.abs(w) <= bound * (1 + tol)).all(), what
    assert (f <= lim.force_max * (1 + tol)).all() and (f >= -lim.decel_max * (1 + tol)).all()
    assert (np.abs(tau) <= lim.torque_max * (1 + tol)).all(), what


def test_every_limit_holds_over_the_whole_paper_run(paper_plan):
    prob = paper_plan.problem
    states = np.concatenate([h.states for h in paper_plan.horizons])
    rates = np.concatenate([h.rates for h in paper_plan.horizons])
    for lane in range(prob.n):
        phantom = (states[:, 3, 0, lane], states[:, 4, 0, lane], rates[:, 3, 0, lane],
                   rates[:, 4, 0, lane])
        _check_limits(phantom, prob.phantom_limits, f"phantom copy {lane}")
        uav = (states[:, 3, 1, lane], states[:, 4, 1, lane], rates[:, 3, 1, lane],
               rates[:, 4, 1, lane])
        _check_limits(uav, prob.uav_limits[lane], prob.uav_ids[lane])


def test_phantom_copies_agree(paper_plan):
    states = np.concatenate([h.states for h in paper_plan.horizons])
    phantom = states[:, :, 0, :]  # (S, 5, N): each UAV's own copy
    spread = np.ptp(phantom, axis=-1)
    assert spread[:, :2].max() < 1e-3  # metres
    assert spread[:, 2].max() < 1e-8 and spread[:, 3].max() < 1e-5  # rad, m/s


def test_parallel_formation_is_the_radar_network_shrunk(parallel_plan):
    prob = parallel_plan.problem
    k = prob.speed_ratio[0]
    _, phantom, uavs = parallel_plan.samples()
    for s in range(0, len(phantom), 50):
        rel_uav = uavs[s, :, :2] - uavs[s, :1, :2]
        rel_radar = prob.radars - prob.radars[:1]
        np.testing.assert_allclose(rel_uav, (1 - k) * rel_radar, atol=1e-3)
        np.testing.assert_allclose(np.cos(uavs[s, :, 2] - phantom[s, 2]), 1.0, atol=1e-9)
    assert np.ptp(phantom[:, 2]) > 0.5  # ... through the turn too


def test_los_fraction_tends_to_speed_ratio_while_receding():
    m = load("paper")
    far = dataclasses.replace(m.phantom, waypoints=((230000.0, 25000.0),))
    m = dataclasses.replace(m, phantom=far,
                            settings=dataclasses.replace(m.settings, max_time=800.0))
    result = planner.plan(m.problem())
    _, phantom, uavs = result.samples()
    radars = m.problem().radars
    big_r = np.hypot(phantom[:, None, 0] - radars[:, 0], phantom[:, None, 1] - radars[:, 1])
    r = np.hypot(uavs[:, :, 0] - radars[:, 0], uavs[:, :, 1] - radars[:, 1])
    gap = np.abs(r / big_r - 0.25)
    assert result.stop.kind == "reached"
    assert (np.diff(gap, axis=0) <= 1e-12).all()  # monotone convergence for every UAV
    assert (gap[-1] < 0.5 * gap[0]).all()


def test_binary_vote_stalls_and_graded_does_not():
    m = load(STALL)
    binary = planner.plan(m.problem())
    assert binary.stop.kind == "max_time"
    assert binary.counts()["goal"] == 0  # feasibility won every horizon: no turn at all
    _, phantom, _ = binary.samples()
    assert np.ptp(phantom[:, 2]) < 1e-9
    first = binary.decisions[0]
    assert first.failures["U1"] is not None and first.failures["U1"].limit == "torque"
    graded = planner.plan(dataclasses.replace(m, settings=dataclasses.replace(
        m.settings, vote="graded")).problem())
    assert graded.stop.kind == "reached"
    assert graded.counts()["partial"] >= 1


def test_no_feasible_choice_stops_with_the_culprit():
    m = load("paper")
    weak = dataclasses.replace(m.uavs[0].limits, torque_max=1e-4)  # it needs 3e-4
    m = dataclasses.replace(m, uavs=(dataclasses.replace(m.uavs[0], limits=weak), *m.uavs[1:]))
    result = planner.plan(m.problem())
    assert result.stop.kind == "infeasible"
    f = result.stop.failure
    assert (f.vehicle, f.limit) == ("U1", "torque") and abs(f.value) > 1e-4
    assert result.stop.t == 0.0
    assert "U1" in result.stop.message and "torque" in result.stop.message


def test_stepwise_planning_equals_the_whole_plan(paper_plan):
    p = planner.Planner(paper_plan.problem)
    for h in paper_plan.horizons[:10]:
        step = p.step()
        np.testing.assert_array_equal(step.states, h.states)
        assert step.votes == h.votes


def test_interpolation_is_exact_at_samples_and_accurate_between(paper_plan):
    times, phantom, uavs = paper_plan.samples()
    for k in (0, 7, 133, len(times) - 1):
        ref = paper_plan.at(float(times[k]))
        np.testing.assert_allclose(ref.phantom[:2], phantom[k, :2], atol=1e-9)
        np.testing.assert_allclose(ref.uavs[:, :5], uavs[k, :, :5], atol=1e-9)
        for i in range(paper_plan.problem.n):  # one lane alone gives the same
            np.testing.assert_array_equal(paper_plan.uav(float(times[k]) + 0.03, i),
                                          paper_plan.at(float(times[k]) + 0.03).uavs[i])
    # between samples: against a direct integration of half a step from the sample before
    prob = paper_plan.problem
    p = planner.Planner(prob)
    h = prob.settings.dt / prob.settings.samples
    for hz in (3, 40, 80):
        horizon = paper_plan.horizons[hz]
        for k in (0, 4, 9):
            ys, dys = np.empty((2, 5, 2, prob.n)), np.empty((2, 5, 2, prob.n))
            kernel.integrate(np.ascontiguousarray(horizon.states[k]), p._radar,
                             np.full(prob.n, horizon.alpha), p._wp_lanes[horizon.waypoint],
                             p._par, h / 2, 1, ys, dys)
            ref = paper_plan.at(float(horizon.times[k]) + h / 2)
            np.testing.assert_allclose(ref.phantom[:2], ys[1, :2, 0, 0], atol=1e-4)
            np.testing.assert_allclose(ref.uavs[:, :2], ys[1, :2, 1].T, atol=1e-4)
            np.testing.assert_allclose(ref.uavs[:, 3], ys[1, 3, 1], rtol=1e-6)


@pytest.mark.parametrize("n", [16])
def test_generated_teams_hold_the_invariants(n):
    from mission.loader import parse
    from mission.synthetic import mission_text

    result = planner.plan(parse(mission_text(n, seed=3), "<synthetic>").problem())
    assert result.stop.kind == "reached"
    assert result.los_deviation() < 1e-3
    assert min(m for _, m in result.tightest().values()) >= -TOLERANCE


def test_the_plan_agrees_with_an_independent_dop853_integration(paper_plan):
    """The fixed-step kernel (split at the heading switch) against scipy's DOP853 with
    events at every switch, over the whole run: within a tenth of a metre (2.75 m before
    the step was split at the switch)."""
    from planner.verify import verify

    v = verify(paper_plan)
    assert v.switches >= 1  # the run does cross a switch
    assert v.max_error <= 0.1, v.line()


def test_the_verification_sees_an_error_of_a_metre(paper_plan):
    from planner.verify import verify

    h = paper_plan.horizons[40]
    bad = dataclasses.replace(h, states=h.states.copy())
    bad.states[5, 0, 1, 2] += 1.0  # U3 one metre east at one sample
    plan = dataclasses.replace(paper_plan, horizons=(*paper_plan.horizons[:40], bad,
                                                     *paper_plan.horizons[41:]))
    assert abs(verify(plan).max_error - 1.0) < 0.01


def test_the_compiled_calm_margins_equal_the_numpy_ones(paper_plan):
    """Bit for bit, singular samples included (a NaN or zero speed, an infinite rate)."""
    from planner import limits

    prob = paper_plan.problem
    table = limits.LimitTable.build(prob.phantom_limits, prob.uav_limits)
    h = paper_plan.horizons[30]
    for k, q, j, m, value in [(0, 0, 0, 0, None), (3, 3, 1, 2, np.nan), (4, 3, 1, 1, 0.0),
                              (4, 3, 0, 1, -5.0), (2, 4, 1, 3, np.inf)]:
        ys = h.states.copy()
        if value is not None:
            ys[k, q, j, m] = value
        with np.errstate(divide="ignore", invalid="ignore"):
            ref = limits.numpy_margins(ys, h.rates, table, (0.0, 0.0), 0.1, h.climbs)
        got = limits.margins(ys, h.rates, table, (0.0, 0.0), 0.1, h.climbs)
        np.testing.assert_array_equal(got, ref)


def test_a_team_s_references_at_once_equal_each_one_s(paper_plan):
    """Plan.uavs (one call for a whole team's measurements) gives each row bit for bit as
    Plan.uav, at times inside samples, on sample times, and clamped outside the plan."""
    rng = np.random.default_rng(7)
    times, _, _ = paper_plan.samples()
    ts = np.concatenate([rng.uniform(-2.0, float(times[-1]) + 2.0, 500), times[::37]])
    lanes = rng.integers(0, 4, len(ts))
    together = paper_plan.uavs(ts, lanes)
    one_by_one = np.array([paper_plan.uav(float(t), int(i)) for t, i in zip(ts, lanes,
                                                                           strict=True)])
    np.testing.assert_array_equal(together, one_by_one)
    assert paper_plan.uavs(np.empty(0), np.empty(0, dtype=int)).shape == (0, 9)


def test_a_flight_s_setpoints_due_together_are_each_one_s_reference():
    """The bridge asks the conductor for a slot's setpoints in one call (a large team's
    references from one interpolation): each equals the one-by-one reference bit for bit,
    in the run, past its end and in an air start's lead before t = 0."""
    from mission.flight.conductor import Flight, FlightOptions

    f = Flight(load("paper"), FlightOptions(), None)
    f.live.ahead(30.0)
    rng = np.random.default_rng(3)
    times = [*rng.uniform(-3.0, 45.0, 200).tolist(), 0.0, f.live.t_end]
    lanes = rng.integers(0, 4, len(times)).tolist()
    assert f.references(lanes, times) == [f.reference(i, t) for i, t in zip(lanes, times,
                                                                             strict=True)]
