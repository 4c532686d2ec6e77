"""Initial conditions on the constraint manifold (the paper's Sec. II)."""

from __future__ import annotations

import numpy as np

from planner.controllers import uav_turn_rate_target
from planner.dynamics import TH, V, W, X, Y
from planner.errors import NoInitialHeading
from planner.model import Problem


def heading_root_argument(radars: np.ndarray, los_fraction: np.ndarray,
                          speed_ratio: np.ndarray, x: float, y: float, heading: float
                          ) -> np.ndarray:
    """``(lam_i/k_i) sin(th - phi_i)`` (N,): a heading root exists iff its modulus is < 1."""
    phi = np.arctan2(y - radars[:, 1], x - radars[:, 0])
    return los_fraction / speed_ratio * np.sin(heading - phi)


def initial_state(problem: Problem) -> np.ndarray:
    """State (5, 2, N) at t = 0: UAV i at ``B_i + lam_i (P - B_i)``, speed ``k_i v``,
    heading from ``k_i h_i = h`` (the root whose radial component has the phantom's sign)
    and turn rate ``w_i^d(0)``.

    Raises :class:`NoInitialHeading` naming the first UAV without a root.
    """
    p = problem.phantom
    radars, lam, k = problem.radars, problem.los_fraction, problem.speed_ratio
    arg = heading_root_argument(radars, lam, k, p.x, p.y, p.heading)
    bad = np.flatnonzero(~(np.abs(arg) < 1.0 - 1e-9))
    if bad.size:
        i = int(bad[0])
        raise NoInitialHeading(uav=problem.uav_ids[i], value=float(arg[i]))
    phi = np.arctan2(p.y - radars[:, 1], p.x - radars[:, 0])
    radial = np.where(np.cos(p.heading - phi) < 0.0, -1.0, 1.0)
    n = problem.n
    s = np.zeros((5, 2, n))
    s[X, 0], s[Y, 0], s[TH, 0], s[V, 0], s[W, 0] = p.x, p.y, p.heading, p.speed, p.turn_rate
    s[X, 1] = radars[:, 0] + lam * (p.x - radars[:, 0])
    s[Y, 1] = radars[:, 1] + lam * (p.y - radars[:, 1])
    s[TH, 1] = np.mod(phi + np.arctan2(arg, radial * np.sqrt(1.0 - arg * arg)), 2 * np.pi)
    s[V, 1] = k * p.speed
    s[W, 1] = uav_turn_rate_target(s, radars.T)
    return s
