"""An independent, high-accuracy integration of a plan's closed loop, to measure the
planner's fixed-step integrator against.

The plan's decisions are kept (each horizon's applied ``alpha`` and waypoint); the
trajectory is integrated again from the initial state, continuously across horizons,
with scipy's ``solve_ivp`` (DOP853, tight tolerances) on the readable closed loop
(:func:`planner.controllers.closed_loop`). The closed loop is only piecewise smooth: the
phantom's speed target switches at the heading threshold and its force and torque
saturate. Each switch is an event that ends the step there, and the integration restarts
on the other side, so no step straddles a discontinuity (what a fixed step cannot avoid).
The result is the largest distance between the two, over every sample of the plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from planner.controllers import LoopParams, closed_loop, phantom_law
from planner.dynamics import X, Y, geometry
from planner.initial import initial_state
from planner.plan import Plan

RTOL, ATOL = 1e-11, 1e-9


@dataclass(frozen=True)
class Verification:
    """``max_error`` m: the largest distance between the plan and the reference
    integration, for ``vehicle`` (``"phantom"`` or a UAV id) at time ``t``; ``switches``:
    the discontinuities the reference integration stopped at; ``evaluations`` of the
    closed loop."""

    max_error: float
    vehicle: str
    t: float
    switches: int
    evaluations: int

    def line(self) -> str:
        return (f"verify: largest difference to DOP853 (rtol {RTOL:g}, events at "
                f"{self.switches} switches) {self.max_error:.3g} m ({self.vehicle} at "
                f"t={self.t:.1f} s)")


def _switches(state: np.ndarray, p: LoopParams) -> np.ndarray:
    """Functions whose zeros are the closed loop's discontinuities (7, M): the heading
    threshold, and each saturation's edges (force, goal torque, feasibility torque)."""
    lim = p.phantom
    geo = geometry(state, p.radar)
    err, f_raw, goal_raw, feas_raw, _, _ = phantom_law(state, geo.c[0], geo.s[0], p)
    return np.stack([np.abs(err) - p.heading_threshold, f_raw - lim.force_max,
                     f_raw + lim.decel_max, goal_raw - lim.torque_max,
                     goal_raw + lim.torque_max, feas_raw - lim.torque_max,
                     feas_raw + lim.torque_max])


def verify(plan: Plan) -> Verification:
    """Integrate ``plan``'s closed loop again with DOP853 and compare."""
    prob = plan.problem
    s = prob.settings
    shape = (5, 2, prob.n)
    state = initial_state(prob)
    radar = prob.radars.T
    worst, who, when, switches, evaluations = -1.0, "phantom", 0.0, 0, 0
    for h in plan.horizons:
        p = LoopParams(radar, np.full(prob.n, h.alpha), prob.waypoints[h.waypoint], s.gains,
                       prob.phantom_limits, s.heading_threshold)

        def rhs(t: float, y: np.ndarray, p: LoopParams = p) -> np.ndarray:
            return closed_loop(t, y.reshape(shape), p).ravel()

        cache: dict = {}

        def switch_values(t: float, y: np.ndarray, p: LoopParams = p,
                          cache: dict = cache) -> np.ndarray:
            key = (t, y.tobytes())
            if cache.get("key") != key:
                cache["key"], cache["value"] = key, _switches(y.reshape(shape), p).ravel()
            return cache["value"]

        n_fun = 7 * prob.n
        events = []
        for k in range(n_fun):
            def event(t: float, y: np.ndarray, k: int = k) -> float:
                return float(switch_values(t, y)[k])
            event.terminal = True  # type: ignore[attr-defined]
            events.append(event)
        t, t_end, y = float(h.times[0]), float(h.times[-1]), state.ravel()
        pieces = []
        while t < t_end - 1e-12:
            sol = solve_ivp(rhs, (t, t_end), y, method="DOP853", rtol=RTOL, atol=ATOL,
                            dense_output=True, events=events)
            evaluations += sol.nfev
            pieces.append((t, sol.t[-1], sol.sol))
            if sol.status == 1:  # a switch: restart just past it
                switches += 1
                t_next = float(sol.t[-1])
                y = sol.y[:, -1]
                if t_next <= t + 1e-12:  # sitting on a switch: step over it
                    t_next = t + 1e-9
                    y = y + 1e-9 * rhs(t, y)
                t = t_next
            else:
                t, y = t_end, sol.y[:, -1]
        state = y.reshape(shape)
        for k, tk in enumerate(h.times):
            piece = next(sol for a, b, sol in pieces if a - 1e-12 <= tk <= b + 1e-12)
            ref = piece(tk).reshape(shape)
            d = np.hypot(ref[X] - h.states[k, X], ref[Y] - h.states[k, Y])  # (2, N)
            if d.max() > worst:
                vehicle, lane = np.unravel_index(np.argmax(d), d.shape)
                worst, when = float(d.max()), float(tk)
                who = "phantom" if vehicle == 0 else prob.uav_ids[lane]
    return Verification(worst, who, when, switches, evaluations)
