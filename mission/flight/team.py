"""An agent's vote, run against the mission clock: cast ballots ahead, decide by a
deadline, relay what is heard, repair what a late ballot changes.

The agent plans ``AHEAD`` horizons ahead of the clock. It casts its ballot on horizon ``k``
as soon as ``k - 1`` is decided, and decides ``k`` once every voter's ballot is in or at
the deadline ``t_k - MARGIN`` (mission s, ``t_k`` the horizon's start), whichever comes
first; at the deadline a missing ballot refuses the goal (:mod:`planner.team`). Every
datagram also says which ballots on its horizon the sender holds (``seen``): the agent
resends its own ballot every ``RESEND`` to each agent whose last word lacks it, and sends
on any ballot it holds that another's word lacks (a relay), until the horizon is over.
The budget: a round (a ballot out, the others' in) takes one network delay, and the
agent keeps up while a delay plus its jitter stays under a horizon less
the margin (``budget``); then no deadline is reached with a ballot missing and every
agent flies the same levels as a central planner. Past it, an agent decides without some
ballot; when that ballot arrives (relayed) and changes the decision, the agent rewinds
and flies the team's levels again, and the horizons it replaced are events of the log.

No sockets here: ``link`` is a :class:`mavlink_bridge.team.TeamLink` or anything with
its ``send``, ``poll`` and ``pump``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from planner.engine import Horizon
from planner.team import AgentPlanner, Ballot

AHEAD = 2  # horizons planned ahead of the clock
MARGIN = 0.2  # mission s before a horizon's start at which it is decided, whatever is in
RESEND = 0.1  # mission s between an agent's sendings of its ballot to one that lacks it


@dataclass(frozen=True)
class Decision:
    """Horizon ``horizon`` decided at mission ``t``: ladder ``level`` (None: none
    feasible), the ``voters`` counted and those of them ``missing`` (their ballots not
    in: refusing the goal), ``late`` when the deadline came first."""

    horizon: int
    t: float
    level: int | None
    voters: tuple[int, ...]
    missing: tuple[int, ...]
    late: bool


@dataclass(frozen=True)
class Repair:
    """At mission ``t`` a late ballot changed the decision on ``horizon``: the agent
    flew ``flown`` horizons again from there."""

    horizon: int
    t: float
    flown: int


@dataclass
class VoteLog:
    """What an agent's vote did, for its log: every ballot heard (with its latency),
    every decision, every repair."""

    heard: list[tuple[float, Any]] = field(default_factory=list)  # (mission t, Heard)
    decisions: list[Decision] = field(default_factory=list)
    repairs: list[Repair] = field(default_factory=list)
    divergent: list[tuple[float, int, int]] = field(default_factory=list)  # (t, k, lane)


class TeamVoter:
    """Agent ``agent``'s vote over ``link``; :meth:`step` at every tick of the mission
    clock returns the horizons planned since (re-flown ones too: each replaces the one of
    its number)."""

    def __init__(self, agent: AgentPlanner, link: Any) -> None:
        self.agent = agent
        self.link = link
        self.dt = agent.team.settings.dt
        self.log = VoteLog()
        self._cast: Ballot | None = None  # the agent's ballot on the horizon undecided
        self._own: dict[int, Ballot] = {}  # its ballots on horizons not yet over
        self._resend: dict[int, float] = {}  # horizon -> when its ballot goes again
        self._word: dict[int, dict[int, frozenset[int]]] = {}  # horizon -> peer -> seen
        self._sent: dict[tuple[int, int, int], float] = {}  # (k, peer, lane) -> when
        self.peers = [k for k in range(agent.team.n) if k != agent.lane]

    @property
    def budget(self) -> float:
        """The network delay (plus jitter), mission s, under which nothing changes."""
        return self.dt - MARGIN

    def _seen(self, k: int) -> frozenset[int]:
        return frozenset(self.agent.ledger.ballots.get(k, {}))

    def _hear(self, t: float) -> None:
        ledger = self.agent.ledger
        for heard in self.link.poll():
            b = heard.ballot
            k = b.horizon
            if heard.via >= 0:
                self._word.setdefault(k, {})[heard.via] = heard.seen
            if b.lane == self.agent.lane:
                continue  # our own, sent back
            try:
                new = ledger.add(b)
            except ValueError:
                continue  # another team's (counted by the link's owner)
            if new:
                self.log.heard.append((t, heard))
                mine = ledger.ballots.get(k, {}).get(self.agent.lane)
                if mine is not None and mine.digest != b.digest:
                    self.log.divergent.append((t, k, b.lane))
            if heard.via >= 0:
                self._fill(t, k, heard.via)

    def _fill(self, t: float, k: int, peer: int) -> None:
        """Send ``peer`` the ballots on horizon ``k`` it has not said it holds (at most
        once a ``RESEND`` each)."""
        held = self.agent.ledger.ballots.get(k, {})
        lacks = [lane for lane in held
                 if lane != peer and lane not in self._word.get(k, {}).get(peer, ())]
        seen = self._seen(k)
        for lane in lacks:
            key = (k, peer, lane)
            if t < self._sent.get(key, -float("inf")) + RESEND:
                continue
            self._sent[key] = t
            self.link.send(held[lane], None, seen, [peer])

    def _resend_own(self, t: float) -> None:
        """Each ballot of a horizon not over, to the agents whose word lacks it."""
        me = self.agent.lane
        for k, b in list(self._own.items()):
            if t >= (k + 1) * self.dt:  # the horizon is over: nothing more to repair
                del self._own[k]
                self._resend.pop(k, None)
                self._word.pop(k, None)
                continue
            if t < self._resend.get(k, -float("inf")):
                continue
            self._resend[k] = t + RESEND
            word = self._word.get(k, {})
            to = [p for p in self.peers if me not in word.get(p, ())]
            if to:
                self.link.send(b, None, self._seen(k), to)
        for key in [key for key, at in self._sent.items() if at < t - 4 * self.dt]:
            del self._sent[key]

    def step(self, t: float) -> list[Horizon]:
        """Hear, relay, repair, cast and decide, as far as mission time ``t`` allows."""
        agent, out = self.agent, []
        self._hear(t)
        again = agent.repair()  # a late ballot may have changed a decision
        if again:
            self.log.repairs.append(Repair(agent.horizon - len(again), t, len(again)))
            out.extend(again)
            if self._cast is not None:  # the horizon voted on, from the repaired state
                agent.replan()
        while agent.stop is None:
            k = agent.horizon
            if self._cast is None:
                if k * self.dt > t + AHEAD * self.dt:
                    break  # far enough ahead
                self._cast = b = agent.ballot()
                self._own[k] = b
                self._resend[k] = t + RESEND
                self.link.send(b, None, self._seen(k))
                self._hear(t)
            voters = agent.ledger.voters(k)
            got = agent.ledger.ballots.get(k, {})
            missing = tuple(v for v in voters if v not in got)
            late = t >= k * self.dt - MARGIN
            if missing and not late:
                break  # waiting: the ballots have until the deadline
            h = agent.apply()
            self.log.decisions.append(Decision(k, t, agent.flown[k], tuple(voters), missing,
                                               bool(missing)))
            self._cast = None
            out.append(h)
        self._resend_own(t)
        self.link.pump()
        return out
