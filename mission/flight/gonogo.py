"""Go/no-go before the gates: the mission re-planned, with its vote, in the wind the
vehicles measured.

A ground start checks once every airborne vehicle's wind estimate has settled in the
join-up (``SETTLE_S`` mission seconds within ``SETTLE_SPREAD``), and no later than
``CHECK_LEAD`` s before the run-in; an air start before its first setpoint, its vehicles
waiting at their start states. The check plans
the whole run from the start state (an air start: from where the live plan is) in each
vehicle's measured wind, a few horizons per tick so that the setpoints keep flowing
(a count, not a time budget: a lockstep flight decides the same way on any machine).
Feasible is *go*; a run that stops infeasible is *no-go*, and the mission's
``launch.no_go`` says what follows (the conductor's part): ``hold``, ``abort`` or
``graded``.

Pure planning on the conductor's planner copies: no link, no log (the conductor records
the decision).
"""

from __future__ import annotations

import copy
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from mission.model import Mission
from planner.engine import Horizon, Planner
from planner.limits import LIMITS, UNITS, LimitFailure
from planner.plan import Plan

SETTLE_S = 10.0  # mission s over which each vehicle's wind estimate must hold ...
SETTLE_SPREAD = 0.5  # ... within this many m/s (each component) to have settled
CHECK_LEAD = 5.0  # s: a ground start checks by this long before its run-in at the latest
HORIZONS_PER_TICK = 4  # the check's planning, spread over the ticks
TIGHT = 0.05  # a go whose least normalised UAV airspeed margin is below this is tight


@dataclass(frozen=True)
class Decision:
    """What the check found: ``go``; the team's mean wind it planned in (m/s); the vote
    it planned with; the tightest UAV limit (id, limit, margin in the limit's unit) of a
    go; the limit failure of a no-go; ``line``, the one line that says it."""

    go: bool
    wind: tuple[float, float]
    vote: str
    t: float  # mission time of the decision
    margin: tuple[str, str, float, str] | None
    failure: LimitFailure | None
    line: str
    estimated: bool = True  # planned in the vehicles' estimates (else the mission's wind)
    joinup: bool = False  # a no-go of the join-up's check: a vehicle cannot make its gate

    def record(self) -> dict:
        """The decision as ``/flight/go`` holds it."""
        out: dict = {"t": self.t, "decision": "go" if self.go else "no-go",
                     "wind": [round(self.wind[0], 3), round(self.wind[1], 3)],
                     "vote": self.vote, "text": self.line}
        if self.margin is not None:
            vid, lim, value, unit = self.margin
            out["least_margin"] = {"vehicle": vid, "limit": lim, "value": round(value, 4),
                                   "unit": unit}
        if self.failure is not None:
            f = self.failure
            out["failure"] = {"vehicle": f.vehicle, "limit": f.limit, "t": f.t,
                              "value": f.value, "bound": f.bound}
        if self.joinup:
            out["check"] = "join-up"
        return out


def physical_margin(planner: Planner, marg: np.ndarray) -> tuple[str, str, float, str]:
    """The tightest UAV limit over ``marg`` (5, 2, N), its margin in the limit's own unit
    (a speed's in m/s of its band's half, the others' of their bound)."""
    p = planner.problem
    uav = marg[:, 1, :]
    k, i = np.unravel_index(int(np.argmin(uav)), uav.shape)
    lim = p.uav_limits[i]
    value = float(uav[k, i])
    scale = {0: 0.5 * (lim.speed_max - lim.speed_min), 2: lim.force_max,
             3: lim.torque_max}.get(int(k))
    if scale is None and k == 1 and lim.turn_rate_max is not None:
        scale = lim.turn_rate_max
    if scale is None and k == 4 and lim.climb_rate_max is not None:
        scale = lim.climb_rate_max
    name = "airspeed" if k == 0 else LIMITS[k].replace("_", " ")
    if scale is None or not math.isfinite(scale):
        return p.uav_ids[i], name, value, "(normalised)"
    return p.uav_ids[i], name, value * scale, UNITS[k]


def _one(x: float) -> str:
    """``x`` to 0.1, without a ``-0.0``."""
    text = f"{x:.1f}"
    return "0.0" if text == "-0.0" else text


class WindSettle:
    """Each vehicle's wind estimates of the last ``SETTLE_S`` mission seconds."""

    def __init__(self) -> None:
        self.seen: dict[str, deque[tuple[float, float, float]]] = {}

    def add(self, t: float, estimates: dict[str, tuple[float, float]]) -> None:
        for vid, (e, n) in estimates.items():
            q = self.seen.setdefault(vid, deque())
            q.append((t, e, n))
            while q and q[0][0] < t - SETTLE_S:
                q.popleft()

    def settled(self, ids: list[str], t: float) -> bool:
        """Every one of ``ids`` has ``SETTLE_S`` s of estimates within ``SETTLE_SPREAD``."""
        for vid in ids:
            q = self.seen.get(vid)
            if not q or t - q[0][0] < SETTLE_S - 1.0 - 1e-9:
                return False
            es, ns = [x[1] for x in q], [x[2] for x in q]
            if max(es) - min(es) > SETTLE_SPREAD or max(ns) - min(ns) > SETTLE_SPREAD:
                return False
        return True


class Check:
    """One go/no-go check in progress: a copy of ``planner`` (its state, its wind, its
    vote), planned to its stop :data:`HORIZONS_PER_TICK` horizons per :meth:`advance`."""

    def __init__(self, planner: Planner, t: float, estimated: bool,
                 mission: Mission | None = None) -> None:
        self.p = copy.deepcopy(planner)
        self.t, self.estimated = t, estimated
        self.m = mission  # its safety envelope is kept by the re-plan too
        self.horizons: list[Horizon] = []
        self.decision: Decision | None = None

    def advance(self, horizons: int = HORIZONS_PER_TICK) -> Decision | None:
        """Plan up to ``horizons`` more; the decision once planning has stopped."""
        p = self.p
        for _ in range(horizons):
            if p.stop is not None:
                break
            self.horizons.append(p.step())
        if p.stop is not None and self.decision is None:
            self.decision = self._decide()
        return self.decision

    def finish(self) -> Decision:
        while self.advance(1_000_000) is None:
            pass
        assert self.decision is not None
        return self.decision

    def _decide(self) -> Decision:
        p = self.p
        assert p.stop is not None
        e, n = p.wind
        wind = (float(np.mean(e)), float(np.mean(n)))
        vote = p.problem.settings.vote
        where = (f"in the measured wind ({_one(wind[0])}, {_one(wind[1])}) m/s"
                 if self.estimated else
                 f"in the mission's wind ({wind[0]:g}, {wind[1]:g}) m/s (no estimate yet)")
        if p.stop.kind == "infeasible":
            f = p.stop.failure
            what = f.describe().split(" in wind (")[0] if f is not None else p.stop.message
            return Decision(False, wind, vote, self.t, None, f,
                            f"no-go: infeasible {where} with the {vote} vote: {what}",
                            self.estimated)
        if p.stop.kind != "reached":
            return Decision(False, wind, vote, self.t, None, None,
                            f"no-go: {where} with the {vote} vote the run does not reach its "
                            f"last waypoint ({p.stop.message})", self.estimated)
        plan = Plan.from_horizons(p.problem, self.horizons)
        breach = self._breach(plan)
        if breach is not None:
            return Decision(False, wind, vote, self.t, None, None,
                            f"no-go: {where} with the {vote} vote the run breaks the safety "
                            f"envelope: {breach}", self.estimated)
        least = plan.least_margins() if plan.horizons else None
        margin = None if least is None else physical_margin(p, least)
        told = "" if margin is None else \
            f", least margin {margin[0]} {margin[1]} {margin[2]:.3g} {margin[3]}"
        if least is not None and float(least[0, 1, :].min()) < TIGHT:
            # (the airspeed: what a gust moves; force and torque sit on their bounds
            # whenever the controls saturate, by design)
            told += (f" (tight: an airspeed within {100 * TIGHT:.0f} % of its band's edge; "
                     "a gust may break it)")
        return Decision(True, wind, vote, self.t, margin, None,
                        f"go: feasible {where}{told}", self.estimated)

    def _breach(self, plan: Plan) -> str | None:
        """The re-plan (the run from where the check began) against the mission's safety
        envelope, or None."""
        if self.m is None or not self.m.safety.active or not plan.horizons:
            return None
        from mission.safety import planned

        return planned(self.m, plan, before=False).breach()
