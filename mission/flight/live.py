"""The live plan: the planner run one horizon ahead of the mission clock, and the recent
horizons the reference is interpolated from."""

from __future__ import annotations

from logs.topics import PlanWriter
from mission.model import Mission
from planner import Planner
from planner.engine import Horizon, Stop
from planner.plan import Plan

WINDOW = 4  # horizons kept for interpolation: the live reference never looks further back


class LivePlan:
    """The planner, run ahead of the clock, and the recent horizons for interpolation."""

    def __init__(self, mission: Mission, writer: PlanWriter | None) -> None:
        self.problem = mission.problem()
        self.planner = Planner(self.problem)
        self.writer = writer
        self.recent: list[Horizon] = []
        self.fresh: list[Horizon] = []  # planned since the last look (for live views)
        self.plan: Plan | None = None
        self.stop: Stop | None = None
        self.held = False  # planning waits (a ground start's, for its go/no-go)
        # t_end and span, as of the latest plan and stop (every position asks for them)
        self.t_end = 0.0
        self.span: tuple[float, float] | None = None

    def ahead(self, t: float) -> None:
        """Plan until the plan covers ``t`` plus one horizon (or planning stops)."""
        if self.held:
            return
        dt = self.problem.settings.dt
        while self.planner.stop is None and self.planner.t < t + dt + 1e-9:
            h = self.planner.step()
            if self.writer is not None:
                self.writer.horizon(h)
            if h.times.size:
                self.fresh.append(h)
                self.recent = [*self.recent[-(WINDOW - 1):], h]
                self.plan = Plan(self.problem, tuple(self.recent))
        self.stop = self.planner.stop
        self.t_end, self.span = ends(self.plan, self.stop)


def ends(plan: Plan | None, stop: Stop | None) -> tuple[float, tuple[float, float] | None]:
    """A live plan's end (where it reached its goal, or where it ends) and the times a
    position is held to it in (the run, within the span still held for interpolation)."""
    t_end = stop.t if stop is not None and stop.kind == "reached" else \
        plan.t_end if plan is not None else 0.0
    return t_end, None if plan is None else (max(0.0, plan.horizons[0].t), t_end)
