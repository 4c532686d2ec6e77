"""The constrained dynamics hold the line of sight under any controls; the compiled
kernel computes the same closed loop as the numpy reference."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner import kernel
from planner.controllers import LoopParams, closed_loop
from planner.dynamics import los_residual, rhs, velocity_residual
from planner.errors import NoInitialHeading
from planner.initial import initial_state
from planner.model import Gains, Limits, PhantomStart, Problem
from tests.rk4 import rk4

PHANTOM = Limits(360, 440, 0.7, 0.04, min_turn_radius=5000)
UAV = Limits(85, 115, 0.7, 0.04, min_turn_radius=1500)


def problem(radars, lam, k, heading=0.0, speed=400.0, turn=0.0) -> Problem:
    n = len(lam)
    return Problem(tuple(f"U{i}" for i in range(n)), tuple(f"R{i}" for i in range(n)),
                   np.asarray(radars, float), np.asarray(lam, float), np.asarray(k, float),
                   PhantomStart(30000.0, 25000.0, heading, speed, turn), PHANTOM, (UAV,) * n,
                   np.array([[60000.0, 45000.0]]))


@st.composite
def scenario(draw):
    n = draw(st.integers(1, 4))
    radars = [(draw(st.floats(-15000, 15000)), draw(st.floats(-15000, 15000))) for _ in range(n)]
    k = [draw(st.floats(0.15, 0.4)) for _ in range(n)]
    lam = [ki * draw(st.floats(0.7, 1.05)) for ki in k]
    # across the radars' lines of sight (south-east or north-west), clear of radial flight
    heading = draw(st.one_of(st.floats(-1.3, -0.3), st.floats(2.0, 2.8)))
    # random bounded smooth controls: a few sinusoids per control channel
    amp = np.array(draw(st.lists(st.floats(-1, 1), min_size=16, max_size=16))).reshape(4, 4)
    freq = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=16, max_size=16))).reshape(4, 4)
    return problem(radars, lam, k, heading, turn=draw(st.floats(-0.02, 0.02))), amp, freq


@settings(max_examples=20, deadline=None)
@given(scenario())
def test_constraint_holds_under_arbitrary_controls(case):
    prob, amp, freq = case
    p = prob.phantom
    phi = np.arctan2(p.y - prob.radars[:, 1], p.x - prob.radars[:, 0])
    # away from the geometric singularity h = h_i = 0 (phantom flying radially), where
    # the constraint no longer acts on the speeds
    assume((np.abs(np.sin(p.heading - phi)) > 0.05).all())
    try:
        s0 = initial_state(prob)
    except NoInitialHeading:
        assume(False)
    radar = prob.radars.T
    # (f, f_i, tau, tau_i), as u's layout: within the vehicles' force and torque limits
    scale = np.array([0.5, 0.1, 0.003, 0.003])

    def fun(t, s):
        u = scale[:, None] * np.sin(freq * t + amp).sum(axis=1, keepdims=True) / 4
        u = np.broadcast_to(u, (4, prob.n)).reshape(2, 2, prob.n)
        return rhs(t, s, u, radar)

    ys, _ = rk4(fun, 0.0, s0, 0.05, 400)  # 20 s
    assert np.isfinite(ys).all()
    # the whole run stays clear of the singular set (checked on the phantom's bearing)
    bearing = np.arctan2(ys[:, 1, 0] - radar[1], ys[:, 0, 0] - radar[0])
    assume((np.abs(np.sin(ys[:, 2, 0] - bearing)) > 0.05).all())
    # below a millimetre at tens of km, whatever the controls
    assert los_residual(ys, radar).max() < 1e-3
    vref = ys[:, 3, 0, :] * np.hypot(ys[:, 0, 0, :] - radar[0], ys[:, 1, 0, :] - radar[1])
    assert (np.abs(velocity_residual(ys, radar)) / vref).max() < 1e-6


def test_constraint_error_is_integration_error():
    """Halving the step shrinks the drift about 16-fold (RK4): no structural drift."""
    prob = problem([[0, 0], [12000, -4000]], [0.3, 0.22], [0.25, 0.25], 0.2, turn=0.01)
    s0, radar = initial_state(prob), prob.radars.T

    def fun(t, s):
        u = np.array([[0.5 * np.sin(0.3 * t), 0.1 * np.cos(0.2 * t)],
                      [0.01 * np.cos(0.5 * t), -0.01 * np.sin(0.4 * t)]])
        return rhs(t, s, np.repeat(u[:, :, None], prob.n, axis=2), radar)

    drift = []
    for h in (0.4, 0.2):
        ys, _ = rk4(fun, 0.0, s0, h, round(40 / h))
        drift.append(los_residual(ys, radar).max())
    assert drift[1] < drift[0] / 8


def test_initial_state_is_on_the_manifold():
    prob = problem([[0, 0], [12000, -4000], [-6000, 6000]], [0.3, 0.22, 0.28], [0.25] * 3)
    s = initial_state(prob)
    radar = prob.radars.T
    assert los_residual(s, radar).max() < 1e-9
    assert np.abs(velocity_residual(s, radar)).max() < 1e-6
    np.testing.assert_allclose(s[3, 1] / s[3, 0], 0.25)


def test_kernel_matches_numpy_reference():
    prob = problem([[0, 0], [12000, -4000], [-6000, 6000], [6000, 9000]],
                   [0.3, 0.22, 0.28, 0.2], [0.25] * 4, turn=0.01)
    s0 = initial_state(prob)
    s0 = np.concatenate([s0, s0], axis=2)  # lanes: team goal, then a partial blend
    alpha = np.array([1.0] * 4 + [0.3] * 4)
    radar = np.concatenate([prob.radars.T] * 2, axis=1)
    gains = Gains(k_w=0.7, k_beta=0.05, k_v=0.1, k_wi=1.3)
    wp = np.array([60000.0, 45000.0])
    params = LoopParams(radar, alpha, wp, gains, PHANTOM, 0.3)
    ref_ys, ref_dys = rk4(lambda t, s: closed_loop(t, s, params), 0.0, s0, 0.1, 20)
    ys, dys = np.empty_like(ref_ys), np.empty_like(ref_dys)
    par = np.array([gains.k_w, gains.k_beta, gains.k_v, gains.k_wi, 360, 440, 0.7, 0.7,
                    0.04, 0.3])
    kernel.integrate(np.ascontiguousarray(s0), np.ascontiguousarray(radar), alpha,
                     np.repeat(wp[:, None], 8, axis=1), np.tile(par, (8, 1)), 0.1, 20, ys, dys)
    np.testing.assert_allclose(ys, ref_ys, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(dys, ref_dys, rtol=1e-9, atol=1e-12)
