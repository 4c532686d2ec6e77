"""Compiled closed-loop integrator: the planner's hot path.

The same equations as :func:`planner.controllers.closed_loop` (the readable numpy
reference, which the tests hold this kernel to), written per lane in scalar form and
compiled with numba. A horizon of a 4-UAV team is a few thousand floating-point
operations; numpy's per-call overhead (about 1 us per ufunc on small arrays, some 110 calls
per evaluation) made it 250 us per evaluation, the kernel takes well under 1 us.

Parameters are per lane, so that lanes of one call may belong to different missions (a
sweep plans a batch of missions as the lanes of one call): ``pars`` (M, P) float64, a row
``[k_w, k_beta, k_v, k_wi, v_min, v_max, f_max, decel_max, tau_max, heading_threshold]``
per lane; the waypoint each lane's phantom copy flies to, (2, M).
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numba
import numpy as np


def user_cache_dir() -> Path:
    """The platform's per-user cache folder for this project's compiled kernels.

    Compiled code is never written beside the sources: in an installed package that folder
    is ``site-packages/planner/__pycache__``, which outlives an uninstall and, left as a bare
    directory, shadows an editable install of the same package.
    """
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "phantom-track" / "numba"


# Read by numba when each cached function is first compiled or loaded; NUMBA_CACHE_DIR,
# when a user sets it, wins.
if not numba.config.CACHE_DIR:  # type: ignore[attr-defined]
    numba.config.CACHE_DIR = str(user_cache_dir())  # type: ignore[attr-defined]

PARAMS = ("k_w", "k_beta", "k_v", "k_wi", "v_min", "v_max", "f_max", "decel_max",
          "tau_max", "heading_threshold")


@numba.njit(cache=True, inline="always", error_model="numpy")
def _clip(a: float, lo: float, hi: float) -> float:
    return lo if a < lo else (hi if a > hi else a)


AUTO, FAR, NEAR = 0, 1, 2  # the phantom's speed target: by its heading error, or held


SMALL_TURN = 0.02  # rad: a heading step this small is turned by its Taylor series


@numba.njit(cache=True, inline="always", error_model="numpy")
def _turned(th, c, sn, d):
    """(cos, sin) of ``th + d`` from those of ``th``: a rotation by the series of ``d``
    (to its d^7 term: exact in double precision below :data:`SMALL_TURN`), else direct."""
    if abs(d) > SMALL_TURN:
        return math.cos(th + d), math.sin(th + d)
    d2 = d * d
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
    sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    return c * cd - sn * sd, sn * cd + c * sd


@numba.njit(cache=True, inline="always", error_model="numpy")
def _near_angle(err0, m0, n0, m, n):
    """``atan2(n, m)`` given ``err0 = atan2(n0, m0)`` of a nearby direction: ``err0`` plus
    the small angle between the two (the arctangent series of its tangent, to its t^9 term:
    exact in double precision below :data:`SMALL_TURN`), wrapped to (-pi, pi]; direct when
    not near."""
    cross, dot = m0 * n - n0 * m, m0 * m + n0 * n
    if not (dot > 0.0 and abs(cross) < SMALL_TURN * dot):
        return math.atan2(n, m)
    t = cross / dot
    t2 = t * t
    err = err0 + t * (1.0 - t2 * (1.0 / 3.0 - t2 * (0.2 - t2 * (1.0 / 7.0 - t2 * (1.0 / 9.0)))))
    if err > math.pi:
        err -= 2.0 * math.pi
    elif err <= -math.pi:
        err += 2.0 * math.pi
    return err


@numba.njit(cache=True, error_model="numpy")
def _deriv_cs(s, c, sn, ci, si, m0, n0, err0, xb, yb, alpha, wx, wy, par, out, mode=AUTO):
    """Closed-loop derivative of one lane into ``out``; ``s`` = (x, y, th, v, w, xi, yi,
    thi, vi, wi), ``c, sn, ci, si`` the cosines and sines of its headings and ``(m0, n0,
    err0)`` the goal direction (:func:`_goal`) of the state itself or a nearby one (see
    :func:`_near_angle`). ``mode`` holds the phantom's speed target on one side of its
    heading threshold (a step split at the switch integrates each side with its own law)."""
    x, y, v, w = s[0], s[1], s[3], s[4]
    xi, yi, vi, wi = s[5], s[6], s[8], s[9]
    k_w, k_beta, k_v, k_wi = par[0], par[1], par[2], par[3]
    rx, ry = xi - xb, yi - yb
    px, py = x - xb, y - yb
    h, g = rx * sn - ry * c, rx * c + ry * sn
    hi, gi = px * si - py * ci, px * ci + py * si
    sd, cd = sn * ci - c * si, c * ci + sn * si
    h_dot, hi_dot = vi * sd + w * g, -v * sd + wi * gi
    # phantom: team goal blended with feasibility by alpha
    ex, ey = wx - x, wy - y
    d2 = ex * ex + ey * ey
    n, m = ey * c - ex * sn, ex * c + ey * sn
    err = _near_angle(err0, m0, n0, m, n)
    beta_dot = v * n / d2
    far = abs(err) > par[9] if mode == AUTO else mode == FAR
    v_d = par[4] if far else par[5]
    f = alpha * _clip(k_v * (v_d - v), -par[7], par[6])
    w_d = k_beta * err + beta_dot
    beta_ddot = (f * n + v * m * (2.0 * beta_dot - w)) / d2
    w_d_dot = k_beta * (beta_dot - w) + beta_ddot
    tau_goal = _clip(k_w * (w_d - w) + w_d_dot, -par[8], par[8])
    tau_feas = _clip(-k_w * w, -par[8], par[8])
    tau = tau_feas + alpha * (tau_goal - tau_feas)
    # UAV: f_i = (v_i/v) f, multiplier, then eq. 8
    fi = (vi / v) * f
    lam = (f * h - fi * hi + v * h_dot - vi * hi_dot) / (h * h + hi * hi)
    v_dot, vi_dot = f - h * lam, fi + hi * lam
    vvi = v * vi
    den = vi * gi
    wi_d = (2.0 * vvi * sd + v * w * g) / den
    g_dot = vi * cd - w * h
    gi_dot = v * cd - wi * hi
    num_dot = (2.0 * (v_dot * vi + v * vi_dot) * sd + 2.0 * vvi * cd * (w - wi)
               + (v_dot * w + v * tau) * g + v * w * g_dot)
    den_dot = vi_dot * gi + vi * gi_dot
    wi_d_dot = (num_dot - wi_d * den_dot) / den
    out[0] = v * c
    out[1] = v * sn
    out[2] = w
    out[3] = v_dot
    out[4] = tau
    out[5] = vi * ci
    out[6] = vi * si
    out[7] = wi
    out[8] = vi_dot
    out[9] = k_wi * (wi_d - wi) + wi_d_dot


@numba.njit(cache=True, inline="always", error_model="numpy")
def _goal(s, c, sn, wx, wy):
    """The goal direction of the lane's phantom copy (its heading's cosine and sine ``c,
    sn``): the waypoint's along and cross components in the phantom's frame, and its
    bearing from the heading."""
    ex, ey = wx - s[0], wy - s[1]
    m, n = ex * c + ey * sn, ey * c - ex * sn
    return m, n, math.atan2(n, m)


@numba.njit(cache=True, error_model="numpy")
def _heading_gap(s, wx, wy, threshold):
    """|beta - theta| - threshold of the lane's phantom copy: its zero is the switch of
    the speed target (from speed_max to speed_min), a jump in the phantom's force."""
    return abs(_goal(s, math.cos(s[2]), math.sin(s[2]), wx, wy)[2]) - threshold


@numba.njit(cache=True, error_model="numpy")
def _rk4(y, c, sn, ci, si, m0, n0, e0, h, xb, yb, a, wx, wy, par, mode, out, k1, k2, k3,
         k4, tmp):
    """One classical RK4 step of ``h`` from ``y`` into ``out``, the speed target held by
    ``mode``; ``k1`` must hold the derivative at ``y`` under that mode already, ``c, sn,
    ci, si`` the cosines and sines of ``y``'s headings and ``m0, n0, e0`` its goal direction
    (as :func:`_deriv_cs` returns it). The stages' headings are turned from those
    (:func:`_turned`) and their goal bearings found near ``y``'s (:func:`_near_angle`): no
    cosine, sine or arctangent is taken in a step's stages."""
    half, sixth = 0.5 * h, h / 6.0
    th, thi = y[2], y[7]
    for j in range(10):
        tmp[j] = y[j] + half * k1[j]
    c2, s2 = _turned(th, c, sn, half * k1[2])
    ci2, si2 = _turned(thi, ci, si, half * k1[7])
    _deriv_cs(tmp, c2, s2, ci2, si2, m0, n0, e0, xb, yb, a, wx, wy, par, k2, mode)
    for j in range(10):
        tmp[j] = y[j] + half * k2[j]
    c2, s2 = _turned(th, c, sn, half * k2[2])
    ci2, si2 = _turned(thi, ci, si, half * k2[7])
    _deriv_cs(tmp, c2, s2, ci2, si2, m0, n0, e0, xb, yb, a, wx, wy, par, k3, mode)
    for j in range(10):
        tmp[j] = y[j] + h * k3[j]
    c2, s2 = _turned(th, c, sn, h * k3[2])
    ci2, si2 = _turned(thi, ci, si, h * k3[7])
    _deriv_cs(tmp, c2, s2, ci2, si2, m0, n0, e0, xb, yb, a, wx, wy, par, k4, mode)
    for j in range(10):
        out[j] = y[j] + sixth * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])


@numba.njit(cache=True, error_model="numpy")
def integrate(state0, radar, alpha, waypoint, pars, h, steps, ys, dys):
    """RK4 over ``steps`` steps of ``h`` for every lane, writing samples in place.

    A step across the phantom's heading threshold (where its speed target, hence its
    force, jumps) is split at the switch, located by bisection to ~1e-12 s: each part is
    integrated with its own side's law, so no RK4 step straddles the discontinuity (which
    would cost an error of order ``h`` in the speed).

    ``state0`` (5, 2, M); ``radar`` (2, M); ``alpha`` (M,); ``waypoint`` (2, M); ``pars``
    (M, P); ``ys``, ``dys`` (steps + 1, 5, 2, M): states and derivatives at every step.
    """
    lanes = state0.shape[2]
    y = np.empty(10)
    y1 = np.empty(10)
    ya = np.empty(10)
    tmp = np.empty(10)
    k1 = np.empty(10)
    k2 = np.empty(10)
    k3 = np.empty(10)
    k4 = np.empty(10)
    for lane in range(lanes):
        xb, yb, a = radar[0, lane], radar[1, lane], alpha[lane]
        wx, wy, par = waypoint[0, lane], waypoint[1, lane], pars[lane]
        thr = par[9]
        for q in range(5):
            y[q] = state0[q, 0, lane]
            y[q + 5] = state0[q, 1, lane]
        c, sn, ci, si = math.cos(y[2]), math.sin(y[2]), math.cos(y[7]), math.sin(y[7])
        m0, n0, e0 = _goal(y, c, sn, wx, wy)
        for k in range(steps + 1):
            _deriv_cs(y, c, sn, ci, si, m0, n0, e0, xb, yb, a, wx, wy, par, k1)
            for q in range(5):
                ys[k, q, 0, lane] = y[q]
                ys[k, q, 1, lane] = y[q + 5]
                dys[k, q, 0, lane] = k1[q]
                dys[k, q, 1, lane] = k1[q + 5]
            if k == steps:
                break
            g0 = abs(e0) - thr  # the heading gap at y
            side = FAR if g0 > 0.0 else NEAR
            _rk4(y, c, sn, ci, si, m0, n0, e0, h, xb, yb, a, wx, wy, par, side, y1, k1, k2,
                 k3, k4, tmp)
            # the next step's headings' cosines and sines and goal direction, taken once
            c1, s1, ci1, si1 = (math.cos(y1[2]), math.sin(y1[2]), math.cos(y1[7]),
                                math.sin(y1[7]))
            m1, n1, e1 = _goal(y1, c1, s1, wx, wy)
            if (abs(e1) - thr > 0.0) != (g0 > 0.0) and a != 0.0:
                lo, hi = 0.0, h  # the switch lies in (lo, hi]: bisect on the step length
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    _rk4(y, c, sn, ci, si, m0, n0, e0, mid, xb, yb, a, wx, wy, par, side, ya,
                         k1, k2, k3, k4, tmp)
                    if (_heading_gap(ya, wx, wy, thr) > 0.0) == (g0 > 0.0):
                        lo = mid
                    else:
                        hi = mid
                _rk4(y, c, sn, ci, si, m0, n0, e0, hi, xb, yb, a, wx, wy, par, side, ya, k1,
                     k2, k3, k4, tmp)
                other = NEAR if side == FAR else FAR
                ca, sa, cia, sia = (math.cos(ya[2]), math.sin(ya[2]), math.cos(ya[7]),
                                    math.sin(ya[7]))
                ma, na, ea = _goal(ya, ca, sa, wx, wy)
                _deriv_cs(ya, ca, sa, cia, sia, ma, na, ea, xb, yb, a, wx, wy, par, k1, other)
                _rk4(ya, ca, sa, cia, sia, ma, na, ea, h - hi, xb, yb, a, wx, wy, par, other,
                     y1, k1, k2, k3, k4, tmp)
                c1, s1, ci1, si1 = (math.cos(y1[2]), math.sin(y1[2]), math.cos(y1[7]),
                                    math.sin(y1[7]))
                m1, n1, e1 = _goal(y1, c1, s1, wx, wy)
            c, sn, ci, si = c1, s1, ci1, si1
            m0, n0, e0 = m1, n1, e1
            for j in range(10):
                y[j] = y1[j]


@numba.njit(cache=True, error_model="numpy")
def altitudes(ys, radar, radar_alt, fixed, zp0, waypoint, z_waypoint, h, climb_max,
              goal_radius, alts, climbs):
    """The third dimension of a horizon, in place: :mod:`planner.vertical`'s phantom
    altitude profile and each UAV's altitude on its 3-D line of sight (the readable
    reference, which the tests hold this to). ``ys`` (K, 5, 2, M); per lane: ``waypoint``
    (2, M), ``z_waypoint``, ``climb_max``, ``goal_radius`` (M,); ``alts``, ``climbs``
    (K, 2, M)."""
    steps, lanes = ys.shape[0], ys.shape[3]
    for lane in range(lanes):
        bx, by, bz = radar[0, lane], radar[1, lane], radar_alt[lane]
        wx, wy, z_wp = waypoint[0, lane], waypoint[1, lane], z_waypoint[lane]
        climb, radius = climb_max[lane], goal_radius[lane]
        z = zp0[lane]
        for k in range(steps):
            x, y, th, v = ys[k, 0, 0, lane], ys[k, 1, 0, lane], ys[k, 2, 0, lane], ys[k, 3, 0, lane]
            dist = max(math.hypot(wx - x, wy - y), radius)
            rate = _clip((z_wp - z) * v / dist, -climb, climb)
            alts[k, 0, lane], climbs[k, 0, lane] = z, rate
            if math.isnan(fixed[lane]):
                px, py = x - bx, y - by
                ux, uy = ys[k, 0, 1, lane] - bx, ys[k, 1, 1, lane] - by
                thi, vi = ys[k, 2, 1, lane], ys[k, 3, 1, lane]
                big_r, r = math.hypot(px, py), math.hypot(ux, uy)
                big_r_dot = (px * math.cos(th) + py * math.sin(th)) * v / big_r
                r_dot = (ux * math.cos(thi) + uy * math.sin(thi)) * vi / r
                rho = r / big_r
                rho_dot = (r_dot - rho * big_r_dot) / big_r
                alts[k, 1, lane] = bz + rho * (z - bz)
                climbs[k, 1, lane] = rho_dot * (z - bz) + rho * rate
            else:
                alts[k, 1, lane], climbs[k, 1, lane] = fixed[lane], 0.0
            z += h * rate


_BIG = float(np.finfo(np.float64).max)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _least(a: float, b: float) -> float:
    """numpy.minimum: NaN if either is."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    return a if a < b else b


@numba.njit(cache=True, error_model="numpy")
def calm_margins(ys, dys, climbs, v_min, v_max, w_max, inv_radius, f_max, decel_max, tau_max,
                 climb_max, g_tan_bank, out):
    """:func:`planner.limits.margins` in calm air, in place: ``out`` (K, 5, 2, M) from
    ``ys``, ``dys`` (K, 5, 2, M), ``climbs`` (K, 2, M) and the limit table's rows (2, M);
    the same operations in the same order (the tests hold the two equal), fused."""
    steps, lanes = ys.shape[0], ys.shape[3]
    for k in range(steps):
        for j in range(2):
            for m in range(lanes):
                v, w = ys[k, 3, j, m], ys[k, 4, j, m]
                f, tau, climb = dys[k, 3, j, m], dys[k, 4, j, m], climbs[k, j, m]
                lo, hi = v_min[j, m], v_max[j, m]
                out[k, 0, j, m] = _least(v - lo, hi - v) / (0.5 * (hi - lo))
                by_radius = v * inv_radius[j, m] if inv_radius[j, m] > 0.0 else np.inf
                bound = _least(_least(w_max[j, m], by_radius), g_tan_bank[j, m] / v)
                out[k, 1, j, m] = 1.0 - abs(w) / bound
                out[k, 2, j, m] = 1.0 - -_least(-f / f_max[j, m], f / decel_max[j, m])
                out[k, 3, j, m] = 1.0 - abs(tau) / tau_max[j, m]
                out[k, 4, j, m] = 1.0 - abs(climb) / climb_max[j, m]
                for q in range(5):  # as numpy.nan_to_num(nan=-inf) leaves them
                    x = out[k, q, j, m]
                    if math.isnan(x):
                        out[k, q, j, m] = -np.inf
                    elif math.isinf(x):
                        out[k, q, j, m] = _BIG if x > 0 else -_BIG


def warm() -> None:
    """Load (or compile, on a new machine) the kernel, so a timed run times planning only."""
    one = np.zeros((2, 5, 2, 1))
    state = np.ones((5, 2, 1))
    wp = np.full((2, 1), 10.0)
    integrate(state, np.zeros((2, 1)), np.ones(1), wp, np.ones((1, len(PARAMS))),
              0.1, 1, one, one.copy())
    flat = np.zeros((2, 2, 1))
    altitudes(one, np.zeros((2, 1)), np.zeros(1), np.full(1, np.nan), np.zeros(1),
              wp, np.zeros(1), 0.1, np.full(1, np.inf), np.ones(1), flat, flat.copy())
    row = np.ones((2, 1))
    calm_margins(one, one, flat, row, row, row, row, row, row, row, row, row,
                 np.empty((2, 5, 2, 1)))
