"""Fixed-step classical Runge-Kutta with every step kept as a sample: the reference the
planner's kernel is checked against (tests only)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Rhs = Callable[[float, np.ndarray], np.ndarray]


def rk4(fun: Rhs, t0: float, y0: np.ndarray, h: float, steps: int
        ) -> tuple[np.ndarray, np.ndarray]:
    """Integrate ``y' = fun(t, y)`` over ``steps`` steps of ``h`` from ``(t0, y0)``.

    Returns ``(ys, dys)``, each of shape ``(steps + 1, *y0.shape)``: the state at every
    step and the derivative there (the first stage of the following step, so sampling the
    controls costs one extra evaluation, at the end).
    """
    ys = np.empty((steps + 1, *y0.shape))
    dys = np.empty_like(ys)
    ys[0] = y0
    half = 0.5 * h
    sixth = h / 6.0
    y = y0
    for k in range(steps):
        t = t0 + k * h
        k1 = fun(t, y)
        dys[k] = k1
        k2 = fun(t + half, y + half * k1)
        k3 = fun(t + half, y + half * k2)
        k4 = fun(t + h, y + h * k3)
        y = y + sixth * (k1 + 2.0 * (k2 + k3) + k4)
        ys[k + 1] = y
    dys[steps] = fun(t0 + steps * h, y)
    return ys, dys
