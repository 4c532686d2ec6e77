"""``phantom design``: choose each UAV's ``los_fraction`` and ``speed_ratio`` (within what
the mission allows) to widen the smallest UAV limit margin over the planned track, or to
shorten the time to the goal with every limit kept, by a bounded derivative-free search
that treats a plan as a black box (scipy.optimize's Nelder-Mead, from a small simplex
around the mission's own values: the valid region, where a heading keeps every UAV on its
line of sight at t = 0, is narrow, and a search that samples the whole box lands outside
it); and write the improved mission as a copy of the file with those values changed.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

import numpy as np

import planner
from mission.errors import MissionError
from mission.loader import parse
from mission.model import Mission
from planner.errors import PlannerError

PENALTY = 10.0  # objective of a variant that is invalid or breaks a limit
FRACTION_BOUNDS = (0.05, 0.95)
SIMPLEX_FRACTION, SIMPLEX_RATIO = 0.02, 0.003  # the first steps from the mission's values


@dataclass(frozen=True)
class Outcome:
    los_fraction: tuple[float, ...]
    speed_ratio: tuple[float, ...]
    margin: float  # the smallest UAV margin over the plan
    t_goal: float  # s, or inf when the goal was not reached
    evaluations: int


def _score(m: Mission) -> tuple[float, float]:
    """(smallest UAV margin, time to goal) of a mission's plan."""
    result = planner.plan(m.problem())
    tight = result.tightest() if result.horizons else {}
    margin = min((v for who, (_, v) in tight.items() if who != "phantom"), default=-math.inf)
    stop = result.stop
    t_goal = stop.t if stop is not None and stop.kind == "reached" else math.inf
    return margin, t_goal


def _variant(m: Mission, x: np.ndarray) -> Mission:
    n = len(m.uavs)
    uavs = tuple(dataclasses.replace(u, los_fraction=float(x[i]), speed_ratio=float(x[n + i]))
                 for i, u in enumerate(m.uavs))
    return dataclasses.replace(m, uavs=uavs)


def bounds(m: Mission) -> list[tuple[float, float]]:
    """Each variable's range: fractions inside (0, 1); speed ratios that keep the phantom's
    speed band inside the UAV's."""
    ph = m.phantom.limits
    out = [FRACTION_BOUNDS] * len(m.uavs)
    for u in m.uavs:
        lo, hi = u.limits.speed_min / ph.speed_min, u.limits.speed_max / ph.speed_max
        out.append((lo, hi) if lo < hi else (u.speed_ratio, u.speed_ratio))
    return out


def design(m: Mission, objective: str = "margin", max_evals: int = 400) -> tuple[Outcome,
                                                                                Outcome]:
    """The mission as given, and the best variant found."""
    from scipy.optimize import minimize

    calls = [0]

    def score(x: np.ndarray) -> tuple[float, float]:
        calls[0] += 1
        try:
            return _score(_variant(m, x))
        except PlannerError:  # no heading keeps a UAV on its line of sight at t = 0
            return -PENALTY, math.inf

    def f(x: np.ndarray) -> float:
        margin, t_goal = score(x)
        if objective == "margin":
            return -margin if math.isfinite(t_goal) else PENALTY - margin
        return t_goal if margin >= 0.0 and math.isfinite(t_goal) else 1e6 - margin

    x0 = np.array([u.los_fraction for u in m.uavs] + [u.speed_ratio for u in m.uavs])
    before = score(x0)
    n = len(m.uavs)
    steps = np.array([SIMPLEX_FRACTION] * n + [SIMPLEX_RATIO] * n)
    simplex = np.vstack([x0] + [x0 + steps[k] * np.eye(2 * n)[k] for k in range(2 * n)])
    res = minimize(f, x0, method="Nelder-Mead", bounds=bounds(m),
                   options={"maxfev": max_evals, "initial_simplex": simplex,
                            "xatol": 1e-4, "fatol": 1e-5})
    x = res.x if f(res.x) <= f(x0) else x0
    after = score(x)

    def outcome(xs: np.ndarray, s: tuple[float, float]) -> Outcome:
        return Outcome(tuple(float(v) for v in xs[:n]), tuple(float(v) for v in xs[n:]),
                       s[0], s[1], calls[0])

    return outcome(x0, before), outcome(x, after)


def rewrite(text: str, file: str, outcome: Outcome) -> str:
    """The mission file's text with each ``[[uavs]]`` block's ``los_fraction`` and
    ``speed_ratio`` set to ``outcome``'s (comments and the rest kept)."""
    blocks = re.split(r"(?m)^(?=\[\[uavs\]\])", text)
    head, uav_blocks = blocks[0], blocks[1:]
    if len(uav_blocks) != len(outcome.los_fraction):
        raise MissionError(file, "uavs", "design rewrites [[uavs]] tables written as such")
    out = [head]
    for block, lam, k in zip(uav_blocks, outcome.los_fraction, outcome.speed_ratio,
                             strict=True):
        for key, value in (("los_fraction", lam), ("speed_ratio", k)):
            pattern = re.compile(rf"(?m)^({key}\s*=\s*)[-+0-9.eE]+")
            if not pattern.search(block):
                raise MissionError(file, f"uavs.{key}", "design needs it given in each UAV "
                                   "(not x/y or speed)")
            block = pattern.sub(lambda mo, v=value: f"{mo.group(1)}{v:.6f}", block, count=1)
        out.append(block)
    new = "".join(out)
    parse(new, file)  # what is written is a valid mission
    return new
