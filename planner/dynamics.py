"""Constrained dynamics of the radar-UAV subsystems (the paper's Sec. II), vectorised.

State layout, shape ``(5, 2, M)``: quantity ``[x, y, theta, v, w]`` (m, m, rad, m/s,
rad/s) by vehicle ``[phantom copy, UAV]`` by lane (one lane is one subsystem under one
candidate control). Pairing the phantom with its UAV on axis 1 lets one numpy call serve
both (``h`` and ``h_i`` are the same expression with the roles swapped).

Controls ``u``, shape ``(2, 2, M)``: ``u[0] = (f, f_i)`` forces (m/s^2),
``u[1] = (tau, tau_i)`` torques (rad/s^2), unit mass and inertia.

The line-of-sight constraint ``C = (x-xb)(yi-yb) - (y-yb)(xi-xb) = 0`` is enforced by one
Lagrange multiplier acting on the two speeds, so ``C`` and ``dC/dt = vi*hi - v*h`` stay at
integration-error level under *any* controls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

X, Y, TH, V, W = range(5)
PHANTOM, UAV = 0, 1
# (+1, -1) over the vehicle axis: turns pair expressions into the paper's signed terms.
SIGN = np.array([[1.0], [-1.0]])


@dataclass(frozen=True)
class Geometry:
    """Intermediate quantities of one state, each ``(2, M)`` pair or ``(M,)``.

    ``hp = (h, h_i)``, ``gp = (g, g_i)``, ``hdp = (h', h_i')``; ``sd, cd`` are
    ``sin, cos(theta - theta_i)``; ``c, s`` are cos/sin of both headings.
    """

    c: np.ndarray
    s: np.ndarray
    hp: np.ndarray
    gp: np.ndarray
    sd: np.ndarray
    cd: np.ndarray
    hdp: np.ndarray


def geometry(state: np.ndarray, radar: np.ndarray) -> Geometry:
    """Geometry of ``state`` (5, 2, M) relative to ``radar`` (2, M) = (xb, yb)."""
    rx = state[X] - radar[0]
    ry = state[Y] - radar[1]
    c = np.cos(state[TH])
    s = np.sin(state[TH])
    # h uses the UAV's position with the phantom's heading, h_i the converse: reverse axis 0.
    rxr, ryr = rx[::-1], ry[::-1]
    hp = rxr * s - ryr * c
    gp = rxr * c + ryr * s
    sd = s[0] * c[1] - c[0] * s[1]
    cd = c[0] * c[1] + s[0] * s[1]
    # h' = v_i sin(th - th_i) + w g ;  h_i' = -v sin(th - th_i) + w_i g_i
    hdp = state[V][::-1] * (SIGN * sd) + state[W] * gp
    return Geometry(c, s, hp, gp, sd, cd, hdp)


def multiplier(state: np.ndarray, geo: Geometry, force: np.ndarray) -> np.ndarray:
    """Lagrange multiplier ``lam`` (M,) for forces ``force = (f, f_i)`` (2, M)."""
    num = SIGN * (force * geo.hp + state[V] * geo.hdp)
    hp = geo.hp
    return (num[0] + num[1]) / (hp[0] * hp[0] + hp[1] * hp[1])


def speed_rates(geo: Geometry, force: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``(v', v_i') = (f - h lam, f_i + h_i lam)``, shape (2, M)."""
    return force - SIGN * geo.hp * lam


def assemble(state: np.ndarray, geo: Geometry, vdot: np.ndarray, torque: np.ndarray,
             out: np.ndarray | None = None) -> np.ndarray:
    """State derivative (5, 2, M) from the speed rates and torques."""
    if out is None:
        out = np.empty_like(state)
    np.multiply(state[V], geo.c, out=out[X])
    np.multiply(state[V], geo.s, out=out[Y])
    out[TH] = state[W]
    out[V] = vdot
    out[W] = torque
    return out


def rhs(t: float, state: np.ndarray, u: np.ndarray, radar: np.ndarray) -> np.ndarray:
    """Constrained dynamics ``dstate/dt`` under given controls.

    ``state`` (5, 2, M), ``u`` (2, 2, M) as in the module docstring, ``radar`` (2, M).
    Time-invariant; ``t`` is accepted for the common ``rhs(t, x, u, params)`` signature.
    """
    geo = geometry(state, radar)
    lam = multiplier(state, geo, u[0])
    return assemble(state, geo, speed_rates(geo, u[0], lam), u[1])


def los_residual(state: np.ndarray, radar: np.ndarray) -> np.ndarray:
    """Distance (m) of each UAV from its radar-phantom line of sight, shape (..., M)."""
    px, py = state[..., X, PHANTOM, :] - radar[0], state[..., Y, PHANTOM, :] - radar[1]
    ux, uy = state[..., X, UAV, :] - radar[0], state[..., Y, UAV, :] - radar[1]
    return np.abs(px * uy - py * ux) / np.hypot(px, py)


def velocity_residual(state: np.ndarray, radar: np.ndarray) -> np.ndarray:
    """``v_i h_i - v h`` (m^2/s), the velocity-level constraint, shape (..., M)."""
    px, py = state[..., X, PHANTOM, :] - radar[0], state[..., Y, PHANTOM, :] - radar[1]
    ux, uy = state[..., X, UAV, :] - radar[0], state[..., Y, UAV, :] - radar[1]
    th, thi = state[..., TH, PHANTOM, :], state[..., TH, UAV, :]
    h = ux * np.sin(th) - uy * np.cos(th)
    hi = px * np.sin(thi) - py * np.cos(thi)
    return state[..., V, UAV, :] * hi - state[..., V, PHANTOM, :] * h
