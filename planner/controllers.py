"""Controllers of the paper (eqs. 8-9 and the team-goal law) and the closed loop.

Every subsystem computes the phantom's controls from its *own* phantom copy with the same
intrinsic law, which is what makes the copies agree (consensus on ``w`` and ``tau``).
The UAV law makes the multiplier vanish, so ``v' = f`` in every subsystem (consensus on
``v``) and ``v_i / v`` stays constant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.dynamics import V, W, X, Y, assemble, geometry, multiplier, speed_rates
from planner.model import Gains, Limits


@dataclass(frozen=True)
class LoopParams:
    """Parameters of the closed loop over M lanes.

    ``radar`` (2, M); ``alpha`` (M,): scale of the team-goal controls' departure from the
    feasibility controls (1 = team goal, 0 = feasibility); ``waypoint`` (2,) m.
    """

    radar: np.ndarray
    alpha: np.ndarray
    waypoint: np.ndarray
    gains: Gains
    phantom: Limits
    heading_threshold: float


def phantom_law(state: np.ndarray, c: np.ndarray, s: np.ndarray, p: LoopParams
                ) -> tuple[np.ndarray, ...]:
    """The phantom law before its saturations (M,) each: the heading error ``beta - th``,
    the speed loop's force, the team goal's and the feasibility law's torques; and the
    applied force ``f`` and torque ``tau``. The saturations and the heading threshold are
    where the closed loop switches (:mod:`planner.verify` stops at each)."""
    g, lim = p.gains, p.phantom
    x, y, v, w = state[X, 0], state[Y, 0], state[V, 0], state[W, 0]
    ex = p.waypoint[0] - x
    ey = p.waypoint[1] - y
    d2 = ex * ex + ey * ey
    n = ey * c - ex * s  # d sin(beta - th)
    m = ex * c + ey * s  # d cos(beta - th)
    err = np.arctan2(n, m)  # wrap(beta - th) without a branch
    beta_dot = v * n / d2
    v_d = np.where(np.abs(err) > p.heading_threshold, lim.speed_min, lim.speed_max)
    f_raw = g.k_v * (v_d - v)
    f = p.alpha * np.clip(f_raw, -lim.decel_max, lim.force_max)
    w_d = g.k_beta * err + beta_dot
    # beta'' along the flow, with v' = f (consensus): d/dt (v n / d^2).
    beta_ddot = (f * n + v * m * (2.0 * beta_dot - w)) / d2
    w_d_dot = g.k_beta * (beta_dot - w) + beta_ddot
    goal_raw = g.k_w * (w_d - w) + w_d_dot
    feas_raw = -g.k_w * w
    tau_goal = np.clip(goal_raw, -lim.torque_max, lim.torque_max)
    tau_feas = np.clip(feas_raw, -lim.torque_max, lim.torque_max)
    return err, f_raw, goal_raw, feas_raw, f, tau_feas + p.alpha * (tau_goal - tau_feas)


def phantom_controls(state: np.ndarray, c: np.ndarray, s: np.ndarray, p: LoopParams
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Phantom force ``f`` and torque ``tau`` (M,), blended by ``p.alpha``.

    Feasibility (eq. 9): ``tau = sat(-K_w w)``, ``f = 0``. Team goal: turn towards the
    waypoint with ``w_d = K_beta (beta - th) + beta'`` and fly ``v_max`` when aligned,
    ``v_min`` otherwise. ``c, s`` are cos/sin of the phantom heading.
    """
    _, _, _, _, f, tau = phantom_law(state, c, s, p)
    return f, tau


def closed_loop(t: float, state: np.ndarray, p: LoopParams) -> np.ndarray:
    """Closed-loop derivative (5, 2, M): phantom law, then the UAV law of eq. 8."""
    geo = geometry(state, p.radar)
    f, tau = phantom_controls(state, geo.c[0], geo.s[0], p)
    # f_i = (h/h_i) f on the constraint; v_i/v is the same ratio without the h_i = 0
    # singularity (both flying radially), so force = (f, (v_i/v) f).
    force = state[V] * (f / state[V, 0])
    lam = multiplier(state, geo, force)
    vdot = speed_rates(geo, force, lam)
    v, vi = state[V]
    w, wi = state[W]
    h, hi = geo.hp
    g, gi = geo.gp
    sd, cd = geo.sd, geo.cd
    # w_i^d makes the coupling term of v' vanish (lam = 0); its derivative along the flow.
    vvi = v * vi
    num = 2.0 * vvi * sd + v * w * g
    den = vi * gi
    wi_d = num / den
    g_dot = vi * cd - w * h
    gi_dot = v * cd - wi * hi
    num_dot = (2.0 * (vdot[0] * vi + v * vdot[1]) * sd + 2.0 * vvi * cd * (w - wi)
               + (vdot[0] * w + v * tau) * g + v * w * g_dot)
    den_dot = vdot[1] * gi + vi * gi_dot
    wi_d_dot = (num_dot - wi_d * den_dot) / den
    out = assemble(state, geo, vdot, tau)
    out[W, 1] = p.gains.k_wi * (wi_d - wi) + wi_d_dot
    return out


def uav_turn_rate_target(state: np.ndarray, radar: np.ndarray) -> np.ndarray:
    """``w_i^d`` (M,), the UAV turn rate that keeps the multiplier at zero."""
    geo = geometry(state, radar)
    v, vi = state[V]
    return (2.0 * v * vi * geo.sd + v * state[W, 0] * geo.gp[0]) / (vi * geo.gp[1])



