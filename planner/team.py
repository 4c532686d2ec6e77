"""The paper's distributed team, the planner's part: one agent per UAV.

"Each of the N UAVs designs the phantom trajectory in addition to its own": an agent
integrates its own subsystem (its radar, its UAV and its own copy of the phantom) and
knows of the others only their votes. Once a horizon every agent casts a
:class:`Ballot`: whether its subsystem keeps every limit under each candidate control of
the ladder. The team's choice for a horizon is a pure function of the ballots cast for it
(:func:`decide`), so every agent holding the same ballots applies the same controller and
the copies stay in agreement.

**The lead.** One thing besides the votes must be common: when the phantom goes on to the
next waypoint. The central planner switches when its first lane's copy reaches the goal
circle. The copies differ in their last bits (1e-4 m over the paper's flight), so an agent
that judged by its own copy could switch a horizon apart from the rest near the circle's
edge. Every agent therefore also integrates the team's first subsystem (lane 0, the
*lead*: every agent has the mission) and switches on its copy, exactly as the central
planner does. An agent's lanes are ``(0, own)``, ``(0,)`` for the lead's own agent. The
kernel integrates each lane alone, so an agent's lanes are, bit for bit, the central
planner's same lanes. The lead's copy is the team's phantom: its :func:`state_digest`
goes with every ballot, so a divergence (an agent that applied another level) shows as a
digest unlike the rest.

**Missing ballots.** An agent decides a horizon with the ballots it has by a deadline; a
voter whose ballot it lacks counts as refusing every level but the feasibility controls.
Among the voters of horizon ``k`` are the lanes heard from in the ``LOST_HORIZONS``
horizons before it; a lane silent longer is lost, and the team goes on without it (its
radar is no longer served). Every input of :func:`decide` is in the ballots, so an agent
that learns of a ballot late (relayed by another agent) and finds the decision changes
rewinds to that horizon and flies the team's levels again (:meth:`AgentPlanner.repair`).

Pure: how ballots travel, deadlines and relays are the caller's.
"""

from __future__ import annotations

import hashlib
from collections import deque
from dataclasses import dataclass

import numpy as np

from planner import vote
from planner.engine import Horizon, Planner, Stop
from planner.model import Problem

LOST_HORIZONS = 1  # a lane not heard from on this many horizons before one is not its voter
# (an agent votes two horizons ahead: one killed is left out about 2.8 horizons later)
HISTORY = 16  # horizons an agent can rewind (its snapshots and the ballots it keeps)


@dataclass(frozen=True)
class Ballot:
    """Agent ``lane``'s vote on horizon ``horizon`` (numbered from 0): ``feasible`` (L,),
    whether its subsystem keeps every limit under each ladder level, best first;
    ``digest``: :func:`state_digest` of the team's phantom (the lead's copy) at the
    horizon's start, as the voter has it."""

    horizon: int
    lane: int
    feasible: tuple[bool, ...]
    digest: str


def state_digest(state: np.ndarray, zp: float, waypoint: int, t: float) -> str:
    """A short hash of a phantom copy: its state (5,), altitude, waypoint and time, bit
    for bit."""
    h = hashlib.blake2b(digest_size=8)
    h.update(np.ascontiguousarray(state, dtype=np.float64).tobytes())
    h.update(np.array([zp, t], dtype=np.float64).tobytes())
    h.update(int(waypoint).to_bytes(4, "little"))
    return h.hexdigest()


class Ledger:
    """The ballots an agent holds, by horizon, and the decisions they make."""

    def __init__(self, n: int, kind: str, levels: int) -> None:
        self.n, self.kind, self.levels = n, kind, levels
        self.ballots: dict[int, dict[int, Ballot]] = {}

    def add(self, b: Ballot) -> bool:
        """Keep ``b``; whether it was new (a copy relayed again is not)."""
        if not 0 <= b.lane < self.n or len(b.feasible) != self.levels:
            raise ValueError(f"a ballot of lane {b.lane} with {len(b.feasible)} levels in a "
                             f"team of {self.n} voting over {self.levels}")
        got = self.ballots.setdefault(b.horizon, {})
        if b.lane in got:
            return False
        got[b.lane] = b
        for k in [k for k in self.ballots if k < b.horizon - HISTORY - LOST_HORIZONS]:
            del self.ballots[k]
        return True

    def voters(self, k: int) -> list[int]:
        """The lanes whose votes count on horizon ``k``: those heard from on it or on one
        of the ``LOST_HORIZONS`` before it (every lane on the first horizons)."""
        if k < LOST_HORIZONS:
            return list(range(self.n))
        heard: set[int] = set()
        for j in range(k - LOST_HORIZONS, k + 1):
            heard.update(self.ballots.get(j, {}))
        return sorted(heard)

    def feasible(self, k: int) -> tuple[list[int], np.ndarray]:
        """Horizon ``k``'s voters and their (L, V) feasibility: a missing ballot refuses
        every level but the last (the feasibility controls)."""
        lanes = self.voters(k)
        got = self.ballots.get(k, {})
        ok = np.zeros((self.levels, len(lanes)), bool)
        for j, lane in enumerate(lanes):
            if lane in got:
                ok[:, j] = got[lane].feasible
            else:
                ok[-1, j] = True
        return lanes, ok

    def decide(self, k: int) -> int | None:
        """The ladder level the team applies on horizon ``k`` (None: none is feasible)."""
        lanes, ok = self.feasible(k)
        return vote.decide(self.kind, ok) if lanes else None

    def refusers(self, k: int) -> list[int]:
        """The voters of horizon ``k`` whose ballots refuse even the last level."""
        lanes, ok = self.feasible(k)
        return [lane for j, lane in enumerate(lanes) if not ok[-1, j]]


@dataclass(frozen=True)
class _Snapshot:
    horizon: int
    state: np.ndarray
    zp: np.ndarray
    t: float
    waypoint: int
    stop: Stop | None
    wind: tuple
    estimated: bool


class AgentPlanner:
    """The planner of agent ``lane`` of ``problem``'s team (see the module docstring):
    :meth:`ballot`, then :meth:`apply` with the team's choice, horizon after horizon;
    :meth:`repair` when the team's ballots say another choice was made."""

    def __init__(self, problem: Problem, lane: int) -> None:
        if not 0 <= lane < problem.n:
            raise ValueError(f"lane {lane} is not one of the team's 0..{problem.n - 1}")
        self.team = problem
        self.lane = lane
        self.lanes = [0] if lane == 0 else [0, lane]
        self.own = len(self.lanes) - 1  # the agent's own lane among its lanes
        self.planner = Planner(problem.lanes(self.lanes))
        self.ledger = Ledger(problem.n, problem.settings.vote, len(self.planner.ladder))
        self.horizon = 0  # the number of the next horizon
        self.flown: list[int | None] = []  # the level flown on each horizon, from 0
        self._snapshots: deque[_Snapshot] = deque(maxlen=HISTORY)
        self.trusted_from = 0  # the first horizon whose ballots this agent holds (a
        # restarted agent's catch-up flies the team's levels, not its ledger's, before it)
        self._ballot: np.ndarray | None = None

    @property
    def stop(self) -> Stop | None:
        return self.planner.stop

    def digest(self) -> str:
        """:func:`state_digest` of the team's phantom (the lead's copy) now."""
        p = self.planner
        return state_digest(p.state[:, 0, 0], float(p.zp[0]), p.waypoint, p.t)

    def ballot(self) -> Ballot:
        """The agent's vote on the next horizon (every ladder level integrated), kept in
        its ledger."""
        self.replan()
        assert self._ballot is not None
        b = Ballot(self.horizon, self.lane,
                   tuple(bool(x) for x in self._ballot[:, self.own]), self.digest())
        self.ledger.add(b)
        return b

    def apply(self, level: int | None = None) -> Horizon:
        """Fly the level the ledger's ballots pick (or ``level``, when given) over the
        horizon just voted on; the horizon as this agent planned it, its lanes
        ``self.lanes`` (its own last)."""
        if self._ballot is None:
            raise RuntimeError("apply before ballot")
        k = self.horizon
        if level is None:
            level = self.ledger.decide(k)
        mine = self._ballot.copy()
        got = self.ledger.ballots.get(k, {})
        for j, lane in enumerate(self.lanes):  # the votes recorded: the voters' own
            if lane in got:
                mine[:, j] = got[lane].feasible
        blame = "" if level is not None else \
            ", ".join(self.team.uav_ids[i] for i in self.ledger.refusers(k))
        self._ballot = None
        del self.flown[k:]
        self.flown.append(level)
        self.horizon += 1
        return self.planner.apply(level, mine, f"{blame}'s subsystem" if blame else "")

    def diverged(self) -> list[int]:
        """The recent horizons on which the level this agent flew is not the one its
        ledger's ballots pick now (a ballot that came after the agent decided)."""
        kept = {s.horizon for s in self._snapshots if s.horizon >= self.trusted_from}
        return [k for k, level in enumerate(self.flown)
                if k in kept and self.ledger.decide(k) != level]

    def repair(self) -> list[Horizon]:
        """Rewind to the first horizon :meth:`diverged` names and fly the team's levels
        from there to where the agent was; the horizons flown again (none: nothing
        diverged). The votes are those already in the ledger: a decision is a function
        of the ballots as they were cast."""
        bad = self.diverged()
        if not bad:
            return []
        return self.rewind(bad[0], self.horizon)

    def rewind(self, k: int, until: int) -> list[Horizon]:
        """Back to the start of horizon ``k`` (one of the last ``HISTORY``), then fly the
        ledger's levels up to horizon ``until``."""
        snap = next((s for s in self._snapshots if s.horizon == k), None)
        if snap is None:
            raise ValueError(f"horizon {k} is not one of the last {HISTORY} this agent "
                             "planned")
        while self._snapshots and self._snapshots[-1].horizon >= k:
            self._snapshots.pop()
        p = self.planner
        p.state, p.zp, p.t, p.waypoint = snap.state.copy(), snap.zp.copy(), snap.t, \
            snap.waypoint
        p.stop, p.wind, p.estimated = snap.stop, snap.wind, snap.estimated
        self.horizon = k
        self._ballot = None
        out = []
        while self.horizon < until and self.stop is None:
            self.replan()
            out.append(self.apply())
        return out

    def catch_up(self, levels: list[int | None]) -> list[Horizon]:
        """A restarted agent's way back into the team: fly horizons ``0 ..
        len(levels) - 1`` at the levels the team flew (another agent's :attr:`flown`),
        to the state the rest of the team has."""
        out = []
        for level in levels:
            if self.stop is not None:
                break
            self.replan()
            out.append(self.apply(level))
        return out

    def replan(self) -> None:
        """:meth:`ballot` without casting it: the next horizon evaluated again (its votes
        are in the ledger; after a repair, the agent's own ballot as it was cast)."""
        p = self.planner
        self._snapshots.append(_Snapshot(self.horizon, p.state.copy(), p.zp.copy(), p.t,
                                         p.waypoint, p.stop, p.wind, p.estimated))
        self._ballot = p.ballot()
