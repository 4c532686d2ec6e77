"""Receding-horizon phantom-track planner (Maithripala & Jayasuriya), pure computation.

The planner itself (:class:`Planner`, :class:`Plan`, :func:`plan`) is imported on first
use: its compiled kernel brings numba, which a process that only reads missions (the
simulator) need not load.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from planner.errors import PlannerError
from planner.model import Gains, Limits, PhantomStart, Problem, Settings

if TYPE_CHECKING:
    from planner.engine import Horizon, Planner, Stop
    from planner.plan import Plan

_LAZY = {"Horizon": "planner.engine", "Planner": "planner.engine", "Stop": "planner.engine",
         "Plan": "planner.plan"}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def plan(problem: Problem) -> Plan:
    """Plan ``problem`` to a stop condition."""
    from planner.engine import Planner
    from planner.plan import Plan

    return Plan.from_horizons(problem, Planner(problem).run())


__all__ = ["Gains", "Horizon", "Limits", "PhantomStart", "Plan", "Planner", "PlannerError",
           "Problem", "Settings", "Stop", "plan"]
