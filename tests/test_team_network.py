"""The team network (:mod:`mavlink_bridge.team`) and the agents' vote on it
(:mod:`mission.flight.team`): four agents on loopback UDP, each its own socket, signed
TUNNEL ballots, an impairment on what each sends. The mission clock is advanced by hand
and, after every step, the test waits until every datagram sent has been read (counted,
not timed): the same run on a slow machine as on a fast one."""

from __future__ import annotations

import dataclasses
import random
import selectors

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import signing_key
from mavlink_bridge.link import free_port_base
from mavlink_bridge.team import (
    BALLOT_PAYLOAD,
    LEVELS_MAX,
    Impairment,
    TeamLink,
    pack_ballot,
    pack_levels,
    unpack_ballot,
    unpack_levels,
)
from mission.flight.team import MARGIN, TeamVoter
from mission.loader import load
from mission.vehicles import sysid
from planner.engine import Planner
from planner.team import AgentPlanner, Ballot

KEY = signing_key("team secret")
STEP = 0.05  # mission s between the voters' steps


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _problem(max_time: float = 24.0):
    m = load("paper")
    return dataclasses.replace(m, settings=dataclasses.replace(m.settings,
                                                               max_time=max_time)).problem()


def _team(problem, delay=0.0, jitter=0.0, loss=0.0, key=KEY):
    n = problem.n
    base = free_port_base(list(range(n)), random.randrange(20000, 50000))
    addr = {i: ("127.0.0.1", base + i) for i in range(n)}
    clock = Clock()
    links = [TeamLink(i, sysid(i), addr[i], {j: a for j, a in addr.items() if j != i}, key,
                      Impairment(delay, jitter, loss, seed=100 + i, clock=clock))
             for i in range(n)]
    voters = [TeamVoter(AgentPlanner(problem, i), links[i]) for i in range(n)]
    return clock, links, voters


def _received(links) -> int:
    return sum(link.counters.received + link.counters.bad_signature for link in links)


def _settle(links, sel, retired=()) -> bool:
    """Wait until a datagram put on the wire and not yet read is readable (loopback UDP
    within one machine does not lose them); False when every one has been read (counted
    with the links of ``retired``: closed once all theirs had been)."""
    counted = [*links, *retired]
    if sum(link.sent for link in counted) <= _received(counted):
        return False
    if not sel.select(10.0):
        raise AssertionError("a datagram on loopback was not delivered in 10 s")
    return True


def _run(clock, links, voters, until: float, start: float = -3.0, retired=()):
    """Step every voter from mission ``start`` (before the run: the join-up's time) to
    ``until``; at each step, until every datagram sent has been read and answered."""
    flown = [dict() for _ in voters]
    sel = selectors.DefaultSelector()
    for link in links:
        sel.register(link.fileno(), selectors.EVENT_READ)
    clock.t = start
    try:
        while clock.t <= until:
            while True:
                for v, got in zip(voters, flown, strict=True):
                    for h in v.step(clock.t):
                        got[round(h.t / v.dt)] = h
                if not _settle(links, sel, retired):
                    break
            clock.t = round(clock.t + STEP, 9)
    finally:
        sel.close()
    return flown


def _lanes_equal(v, got, central, ids):
    for k, c in enumerate(central):
        h = got[k]
        assert h.alpha == c.alpha and h.waypoint == c.waypoint
        for j, lane in enumerate(v.agent.lanes):
            assert np.array_equal(h.states[..., j], c.states[..., lane]), (k, lane)


def test_a_ballot_is_a_signed_tunnel_message_and_back():
    b = Ballot(41, 3, (False, True), "0123456789abcdef")
    payload = pack_ballot(b, 1_700_000_000_000_000)
    assert unpack_ballot(payload) == (b, 1_700_000_000_000_000, frozenset())
    assert unpack_ballot(pack_ballot(b, 5, frozenset({0, 3, 63})))[2] == {0, 3, 63}
    with pytest.raises(ValueError, match="bytes"):
        unpack_ballot(payload[:10])
    with pytest.raises(ValueError, match="version 9"):
        unpack_ballot(b"\x09" + payload[1:])
    assert BALLOT_PAYLOAD >= 32768  # a local payload type, not a registered one
    levels = [0, 1, None, 0]
    assert unpack_levels(pack_levels(2, 40, 44, levels, 17)) == (2, 40, 44, tuple(levels), 17)
    with pytest.raises(ValueError, match="up to horizon 44 of 43"):
        unpack_levels(pack_levels(2, 40, 43, levels))
    with pytest.raises(ValueError, match="at most"):
        pack_levels(2, 0, 500, [0] * (LEVELS_MAX + 1))
    assert mavlink.MAVLINK_MSG_ID_TUNNEL == 385


def test_four_agents_over_loopback_plan_the_central_plan_and_decide_before_the_deadline():
    problem = _problem()
    central = Planner(problem).run()
    clock, links, voters = _team(problem)
    try:
        flown = _run(clock, links, voters, until=central[-1].t + 1.0)
    finally:
        for link in links:
            link.close()
    for v, got in zip(voters, flown, strict=True):
        assert len(got) == len(central)
        _lanes_equal(v, got, central, problem.uav_ids)
        assert not any(d.late for d in v.log.decisions)
        assert v.log.repairs == [] and v.log.divergent == []
        assert {h.via for _, h in v.log.heard} <= set(range(4)) - {v.agent.lane}


def test_a_quarter_second_late_and_a_fifth_lost_every_agent_flies_the_same_every_horizon():
    problem = _problem()
    central = Planner(problem).run()
    clock, links, voters = _team(problem, delay=0.25, jitter=0.05, loss=0.2)
    try:
        flown = _run(clock, links, voters, until=central[-1].t + 1.0)
    finally:
        for link in links:
            link.close()
    assert sum(link.impair.dropped for link in links) > 50  # the loss was there
    levels = [h.alpha for h in central]
    for v, got in zip(voters, flown, strict=True):
        assert [got[k].alpha for k in range(len(central))] == levels
        assert not any(d.late for d in v.log.decisions)  # relays made up every loss
        assert v.log.repairs == []
        _lanes_equal(v, got, central, problem.uav_ids)


def test_past_the_budget_a_divergence_is_seen_and_repaired_never_flown_silently():
    """A delay past a horizon less the margin: decisions are taken at the deadline with
    ballots missing (each one logged late); when those ballots come, the agents that
    decided otherwise fly the team's levels again. In the end every agent is the central
    plan."""
    problem = _problem()
    central = Planner(problem).run()
    dt = problem.settings.dt
    clock, links, voters = _team(problem, delay=dt - MARGIN + 0.3, jitter=0.2)
    try:
        flown = _run(clock, links, voters, until=central[-1].t + 4.0)
    finally:
        for link in links:
            link.close()
    assert any(d.late for v in voters for d in v.log.decisions)
    assert any(v.log.repairs for v in voters)
    for v, got in zip(voters, flown, strict=True):
        _lanes_equal(v, got, central, problem.uav_ids)


def test_a_forged_ballot_is_not_counted():
    problem = _problem(4.0)
    _, links, voters = _team(problem)
    intruder = TeamLink(9, 99, ("127.0.0.1", links[0].transport.local_address[1] + 50),
                        {0: links[0].transport.local_address}, key=signing_key("wrong"))
    try:
        intruder.send(Ballot(0, 2, (False, False), "00" * 8))
        sel = selectors.DefaultSelector()
        sel.register(links[0].fileno(), selectors.EVENT_READ)
        assert sel.select(10.0)
        sel.close()
        voters[0].step(-3.0)
        got = voters[0].agent.ledger.ballots.get(0, {})
        assert 2 not in got or got[2].feasible != (False, False)
        assert links[0].counters.bad_signature >= 1
    finally:
        intruder.close()
        for link in links:
            link.close()


def test_a_silent_agent_is_declared_lost_within_three_horizons_and_the_rest_agree():
    """U4's agent stops sending from mission t = 5 s (its process killed): every other
    agent logs it lost within LOST_HORIZONS horizons of its last ballot, and they fly the
    same levels, without its vote, to the end."""
    from planner.team import LOST_HORIZONS

    problem = _problem()
    dt = problem.settings.dt
    clock, links, voters = _team(problem)
    dead = links[3]
    real_send = dead.send
    dead.send = lambda *a, **k: None if clock.t >= 5.0 else real_send(*a, **k)
    try:
        _run(clock, links, voters, until=20.0)
    finally:
        for link in links:
            link.close()
    last = max(h for h, ballots in voters[0].agent.ledger.ballots.items() if 3 in ballots)
    for v in voters[:3]:
        lost = [(t, k) for t, k, lane, what in v.log.membership if lane == 3 and what == "lost"]
        assert len(lost) == 1
        t, k = lost[0]
        assert k == last + LOST_HORIZONS + 1 and t - last * dt <= (LOST_HORIZONS + 1) * dt
        assert all(3 not in d.voters for d in v.log.decisions if d.horizon >= k)
    assert voters[0].agent.flown == voters[1].agent.flown == voters[2].agent.flown


@pytest.mark.parametrize(("delay", "loss"), [(0.0, 0.0), (0.25, 0.2)])
def test_a_restarted_agent_catches_up_on_the_teams_levels_and_votes_within_two_horizons(
        delay, loss):
    """U4's agent is silent from t = 5 s (killed), declared lost, and started again at
    t = 9 s with nothing but the mission: it asks the team for the levels it flew, flies
    them from the start, follows the horizons already voted on and casts its first ballot
    on one still open. The team counts it again within two horizons of its first ask,
    with no repair, and every agent ends where the others are, bit for bit; a quarter
    second late and a fifth lost, its ballot counts on a horizon at most two after the
    first the team had not decided when it asked."""
    problem = _problem()
    dt = problem.settings.dt
    clock, links, voters = _team(problem, delay, delay / 5, loss)
    dead = links[3]
    real_send = dead.send
    dead.send = lambda *a, **k: None if clock.t >= 5.0 else real_send(*a, **k)
    try:
        _run(clock, links, voters, until=9.0)
        address = dead.transport.local_address
        dead.close()
        fresh = TeamVoter(AgentPlanner(problem, 3), TeamLink(
            3, sysid(3), address, {j: link.transport.local_address
                                   for j, link in enumerate(links[:3])}, KEY,
            Impairment(delay, delay / 5, loss, seed=9, clock=clock)))
        fresh.rejoin()
        links[3], voters[3] = fresh.link, fresh
        _run(clock, links, voters, until=24.0, start=9.05, retired=[dead])
    finally:
        for link in links:
            link.close()
    asked = next(t for t, _, what in fresh.log.rejoin if what == "asked")
    # the first horizon the team had not decided when it asked
    open_then = min(d.horizon for d in voters[0].log.decisions if d.t > asked)
    caught_up = next(k for _, k, what in fresh.log.rejoin if what == "caught up")
    first = next(k for _, k, what in fresh.log.rejoin if what == "voted")
    assert caught_up >= 9 and first >= caught_up
    for v in voters[:3]:
        back = [(t, k) for t, k, lane, what in v.log.membership
                if lane == 3 and what == "joined"]
        assert len(back) == 1 and back[0][1] == first <= open_then + 2, (open_then, back)
        if not delay:  # counted again within two horizons of its first word
            assert back[0][0] - asked <= 2 * dt, (asked, back)
        assert all(3 in d.voters for d in v.log.decisions if d.horizon >= first)
        assert v.log.repairs == []
        assert not any(d.late for d in v.log.decisions if d.horizon >= first - 1)
    assert fresh.log.repairs == []
    assert len({tuple(v.agent.flown) for v in voters}) == 1
    assert len({v.agent.digest() for v in voters}) == 1
    # its own copy of the phantom where a central planner flying those levels has lane 3
    central = Planner(problem)
    for level in voters[0].agent.flown:
        central.ballot()
        central.apply(level)
    assert np.array_equal(fresh.agent.planner.state[..., 1], central.state[..., 3])


def test_a_ground_start_word_reaches_every_agent_and_is_sent_again_until_the_run():
    """Each agent's word (up; its departure, bit for bit) is in every other's table once
    sent, and goes again every RESEND while the mission clock is before the run: one
    lost on the way is made up."""
    from mavlink_bridge.team import PHASE_DEPART, PHASE_UP

    problem = _problem(4.0)
    clock, links, voters = _team(problem, loss=0.5)
    try:
        for v in voters:
            v.announce(PHASE_UP, 1, -100.0)
            v.announce(PHASE_DEPART, (1_000_000 * (v.agent.lane + 7), 1.5, -2.25, 0.1,
                                      60.0, 21.0, 0.0, 1e-9), -100.0)
        _run(clock, links, [_Listener(v) for v in voters], until=-95.0, start=-100.0)
    finally:
        for link in links:
            link.close()
    for v in voters:
        assert v.phases[PHASE_UP] == {0: 1, 1: 1, 2: 1, 3: 1}
        assert max(d[0] for d in v.phases[PHASE_DEPART].values()) == 10_000_000
        assert v.phases[PHASE_DEPART][2][1:] == (1.5, -2.25, 0.1, 60.0, 21.0, 0.0, 1e-9)
    assert sum(link.impair.dropped for link in links) > 0  # (some were lost, and resent)


class _Listener:
    """A voter held before its run (a ground start's): it listens, and sends its word."""

    def __init__(self, voter) -> None:
        self.voter, self.dt = voter, voter.dt

    def step(self, t):
        self.voter.listen(t)
        return []
