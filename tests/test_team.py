"""The distributed team's planners (:mod:`planner.team`): agents that exchange only their
ballots plan, bit for bit, what the central planner plans; when ballots are late or lost
they agree again once the ballots are in; a silent agent is voted without, a restarted one
flies back to the team's state."""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest

from mission.loader import load
from planner.engine import Horizon, Planner
from planner.model import Problem
from planner.team import LOST_HORIZONS, AgentPlanner, Ballot, Ledger, state_digest

STALL = "tests/missions/stall.toml"


def _graded(m):
    return dataclasses.replace(m, settings=dataclasses.replace(m.settings, vote="graded"))


def _same_lanes(agent: AgentPlanner, h: Horizon, c: Horizon, ids: tuple[str, ...]) -> None:
    """Horizon ``h`` of ``agent`` is the central ``c`` on each of the agent's lanes."""
    assert (h.t, h.alpha, h.waypoint) == (c.t, c.alpha, c.waypoint)
    for j, lane in enumerate(agent.lanes):
        for field in ("states", "rates", "alts", "climbs", "margins"):
            assert np.array_equal(getattr(h, field)[..., j], getattr(c, field)[..., lane]), \
                (field, h.t, lane)
        assert h.votes[ids[lane]] == c.votes[ids[lane]]


def _fly(problem: Problem, deliver=lambda k, src, dst: True, late: bool = True,
         quiet=lambda k, lane: False) -> tuple[list[AgentPlanner], list[list[Horizon]], int]:
    """Every agent of ``problem`` planning horizon after horizon: each casts its ballot
    (unless ``quiet``), gets the others' that ``deliver`` lets through before it decides,
    then (with ``late``) every ballot and repairs. Each agent's horizons as it stands at
    the end, and how many repairs were made."""
    agents = [AgentPlanner(problem, i) for i in range(problem.n)]
    flown: list[list[Horizon]] = [[] for _ in agents]
    repairs = 0
    while all(a.stop is None for a in agents):
        k = agents[0].horizon
        cast = [a.ballot() for a in agents]
        sent = [b for b in cast if not quiet(k, b.lane)]
        for a in agents:
            for b in sent:
                if b.lane != a.lane and deliver(k, b.lane, a.lane):
                    a.ledger.add(b)
        for a in agents:
            flown[a.lane].append(a.apply())
        if late:
            for a in agents:
                for b in sent:
                    a.ledger.add(b)
                again = a.repair()
                if again:
                    repairs += 1
                    del flown[a.lane][-len(again):]
                    flown[a.lane].extend(again)
    return agents, flown, repairs


@pytest.mark.parametrize("mission", ["paper", "stall", "stall-graded"])
def test_agents_voting_over_a_perfect_network_plan_the_central_plan_bit_for_bit(mission):
    m = load(STALL) if mission.startswith("stall") else load(mission)
    problem = (_graded(m) if mission.endswith("graded") else m).problem()
    central = Planner(problem).run()
    agents, flown, repairs = _fly(problem)
    assert repairs == 0
    modes = {h.mode for h in central}
    assert modes == {"paper": {"goal"}, "stall": {"feasible"}}.get(mission, modes)
    if mission == "stall-graded":
        assert any(isinstance(x, float) for x in modes)  # a partial level was flown
    for a in agents:
        assert len(flown[a.lane]) == len(central)
        for h, c in zip(flown[a.lane], central, strict=True):
            _same_lanes(a, h, c, problem.uav_ids)
        assert a.stop == central[-1].stop
        assert a.digest() == agents[0].digest()


def test_an_infeasible_team_stops_in_every_agent_at_once_naming_the_culprit():
    m = load("paper")
    weak = dataclasses.replace(m.uavs[0].limits, torque_max=1e-4)  # it needs 3e-4
    m = dataclasses.replace(m, uavs=(dataclasses.replace(m.uavs[0], limits=weak), *m.uavs[1:]))
    agents, flown, _ = _fly(m.problem())
    for a in agents:
        assert len(flown[a.lane]) == 1 and a.stop is not None
        assert a.stop.kind == "infeasible" and a.stop.t == 0.0
        assert "U1" in a.stop.message and "torque" in a.stop.message


def test_ballots_lost_before_the_decision_are_repaired_from_late_copies_bit_for_bit():
    """A fifth of the ballots miss the decision: those agents fly the feasibility
    controls (a missing ballot refuses the goal), see the divergence once the ballot comes,
    and fly the team's levels again: in the end each is the central plan."""
    problem = load("paper").problem()
    central = Planner(problem).run()
    rng = random.Random(7)
    agents, flown, repairs = _fly(problem, deliver=lambda k, s, d: rng.random() >= 0.2)
    assert repairs > 10
    for a in agents:
        for h, c in zip(flown[a.lane], central, strict=True):
            _same_lanes(a, h, c, problem.uav_ids)
        assert a.diverged() == []
    # without the late copies the agents disagree, and their digests show it
    rng = random.Random(7)
    agents, _, _ = _fly(problem, deliver=lambda k, s, d: rng.random() >= 0.2, late=False)
    assert len({a.digest() for a in agents}) > 1


def test_a_silent_agent_is_voted_without_after_lost_horizons_and_a_restarted_one_catches_up():
    problem = load("paper").problem()
    silent = range(60, 76)  # U4's agent: no ballot on these horizons
    agents, flown, _ = _fly(problem, quiet=lambda k, lane: lane == 3 and k in silent)
    lead = agents[0]
    levels = lead.flown
    # waiting for it: the goal is refused while U4 still counts, then the team goes on
    assert set(levels[:60]) == {0}
    assert levels[60:60 + LOST_HORIZONS] == [1] * LOST_HORIZONS
    assert set(levels[60 + LOST_HORIZONS:]) == {0}
    assert 3 not in lead.ledger.voters(70) and 3 in lead.ledger.voters(76)
    for a in agents[:3]:
        assert a.flown == levels and a.digest() == lead.digest()
    # a restarted agent flies the team's levels from the start: it is where the team is,
    # its own lane as a central planner's flying those levels
    fresh = AgentPlanner(problem, 3)
    fresh.catch_up(levels[:70])
    central = Planner(problem)
    for level in levels[:70]:
        central.ballot()
        central.apply(level)
    assert np.array_equal(fresh.planner.state[..., 1], central.state[..., 3])
    assert fresh.digest() == state_digest(central.state[:, 0, 0], float(central.zp[0]),
                                          central.waypoint, central.t)
    assert fresh.planner.t == flown[1][70].t


def test_a_ballot_for_another_team_is_refused():
    ledger = Ledger(4, "binary", 2)
    assert ledger.add(Ballot(0, 1, (True, True), "00"))
    assert not ledger.add(Ballot(0, 1, (True, True), "00"))  # a relayed copy
    with pytest.raises(ValueError, match="lane 7"):
        ledger.add(Ballot(0, 7, (True, True), "00"))
    with pytest.raises(ValueError, match="3 levels"):
        ledger.add(Ballot(0, 2, (True, True, False), "00"))
