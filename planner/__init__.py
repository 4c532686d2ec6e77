"""Receding-horizon phantom-track planner (Maithripala & Jayasuriya), pure computation."""

from planner.engine import Horizon, Planner, Stop
from planner.errors import PlannerError
from planner.model import Gains, Limits, PhantomStart, Problem, Settings
from planner.plan import Plan


def plan(problem: Problem) -> Plan:
    """Plan ``problem`` to a stop condition."""
    return Plan.from_horizons(problem, Planner(problem).run())


__all__ = ["Gains", "Horizon", "Limits", "PhantomStart", "Plan", "Planner", "PlannerError",
           "Problem", "Settings", "Stop", "plan"]
