"""The team's vote over candidate controls (paper Fig. 3), as pure functions.

Candidates form a ladder of scales ``alpha`` of the team-goal controls' departure from the
feasibility controls, best first and ending with 0 (the feasibility controls). ``binary``
is the ladder ``(1, 0)`` with the paper's rule; ``graded`` lets each UAV report the largest
``alpha`` its subsystem can fly and applies the smallest report.
"""

from __future__ import annotations

import numpy as np


def binary(goal_ok: np.ndarray) -> bool:
    """The paper's rule: the team flies the team goal iff every UAV voted for it."""
    return bool(np.all(goal_ok))


def reports(feasible: np.ndarray) -> np.ndarray:
    """Each UAV's report: the index of the best (lowest-index) feasible ladder level,
    or -1 when no level is feasible for it. ``feasible`` is (L, N) boolean."""
    best = np.argmax(feasible, axis=0)
    return np.where(feasible.any(axis=0), best, -1)


def graded(feasible: np.ndarray) -> int | None:
    """The ladder level the team applies, or ``None`` when none is feasible for all.

    The smallest reported ``alpha`` is the largest level index among the reports. Should
    that level fail for a UAV that reported better (feasibility need not be monotone in
    ``alpha``), the team goes on down the ladder to the first level every UAV can fly.
    """
    rep = reports(feasible)
    if (rep < 0).any():
        return None
    for level in range(int(rep.max()), feasible.shape[0]):
        if feasible[level].all():
            return level
    return None


def decide(kind: str, feasible: np.ndarray) -> int | None:
    """The ladder level the team applies under rule ``kind`` (``"binary"`` or
    ``"graded"``), from ``feasible`` (L, N): whether each level keeps every limit of each
    UAV's subsystem; ``None`` when no level is feasible for all. Under ``binary`` the
    last row (the feasibility controls) is looked at only when some UAV cannot fly the
    goal: a central planner need not integrate it otherwise."""
    if kind == "binary":
        if binary(feasible[0]):
            return 0
        last = feasible.shape[0] - 1
        return last if bool(feasible[last].all()) else None
    return graded(feasible)
