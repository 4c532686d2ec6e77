"""An agent's vote, run against the mission clock: cast ballots ahead, decide by a
deadline, relay what is heard, repair what a late ballot changes.

The agent plans ``AHEAD`` horizons ahead of the clock. It casts its ballot on horizon ``k``
as soon as ``k - 1`` is decided, and decides ``k`` once every voter's ballot is in or at
the deadline ``t_k - MARGIN`` (mission s, ``t_k`` the horizon's start; the first
horizon's ``START_EARLY`` before that), whichever comes first; at the deadline a missing
ballot refuses the goal (:mod:`planner.team`). Every datagram also says which ballots on
its horizon the sender holds (``seen``): the agent resends its own ballot every
``RESEND`` to each agent whose last word lacks it, and sends on any ballot it holds that
another's word lacks (a relay), until the horizon is over.
The budget: a round (a ballot out, the others' in) takes one network delay, and the
agent keeps up while a delay plus its jitter stays under a horizon less the margin; then
no deadline is reached with a ballot missing and every
agent flies the same levels as a central planner. Past it, an agent decides without some
ballot; when that ballot arrives (relayed) and changes the decision, the agent rewinds
and flies the team's levels again, and the horizons it replaced are events of the log.

**A restarted agent** (:meth:`TeamVoter.rejoin`) listens, asks the team for the levels
it flew (every ``RESEND``, from the first horizon it lacks), flies them from the start
(:meth:`planner.team.AgentPlanner.catch_up`: its copies where the team's are, bit for
bit) until it has every horizon its answerers had decided, and then votes again. The
horizons the team has already voted on without it (every other voter's ballot in) it
follows, the ledger's decision, so that its first ballot is on a horizon still open and
counts without a repair: the team counts it again from that ballot.

No sockets here: ``link`` is a :class:`mavlink_bridge.team.TeamLink` or anything with
its ``send``, ``poll`` and ``pump``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from logs.topics import PlanWriter
from mission.flight.live import WINDOW, ends
from mission.model import Mission
from planner.engine import Horizon, Stop
from planner.plan import Plan
from planner.team import LOST_HORIZONS, AgentPlanner, Ballot

if TYPE_CHECKING:
    from mavlink_bridge.team import Levels

AHEAD = 2  # horizons planned ahead of the clock
MARGIN = 0.2  # mission s before a horizon's start at which it is decided, whatever is in
RESEND = 0.1  # mission s between an agent's sendings of its ballot to one that lacks it
CATCH_UP_STEP = 200  # horizons a rejoining agent flies again per step, at the most
ANSWER_MAX = 1000  # levels an answer to one ask holds, at the most
START_EARLY = 1.0  # mission s earlier the first horizon is decided: the vehicles are sent
# its references from a link delay and a margin before t = 0 (an air start's lead)


def deadline(k: int, dt: float) -> float:
    """When horizon ``k`` is decided whatever is in, mission s."""
    return k * dt - MARGIN - (START_EARLY if k == 0 else 0.0)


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
    # (t, k, lane, "lost" or "joined"): a lane left out of the voters, or back among them
    membership: list[tuple[float, int, int, str]] = field(default_factory=list)
    # a restarted agent's way back: (t, horizon, what): "asked" (its first ask), "caught
    # up" (every horizon its answerers had decided flown again), "voted" (its first ballot)
    rejoin: list[tuple[float, int, str]] = field(default_factory=list)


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
        self._voters = set(range(agent.team.n))  # the last decision's
        self._late = False  # a ballot came for a horizon already decided: look for repairs
        self.joining = False  # a restarted agent, catching up on the team's levels
        self._follow = False  # rejoined, not yet cast: the horizons voted on, followed
        self._levels: dict[int, int | None] = {}  # horizon -> the team's level (answers)
        self._frontier = 0  # the most horizons an answerer had decided
        self._ask_at = -float("inf")
        self._answered: dict[int, float] = {}  # peer -> when its last ask was answered
        self.epoch_us = 0  # the Unix time of mission t = 0 (us; 0: not yet), the caller's
        self.team_epoch_us = 0  # a rejoining agent's: the team's, from its answers
        self.answers = 0  # answers it had (one with no epoch: the team is before its run)
        self.wait_epoch = False  # a rejoining agent catches up only once its clock is set
        # a ground start's agreement: kind -> lane -> value (PHASE_UP, PHASE_DEPART), the
        # agent's own resent every RESEND until its run
        self.phases: dict[int, dict[int, Any]] = {}
        self.heard_at: dict[int, float] = {}  # peer -> mission t of its last datagram
        self._own_phases: dict[int, Any] = {}
        self._phase_at = -float("inf")

    def rejoin(self, wait_epoch: bool = False) -> None:
        """This agent was restarted while its team flies: it catches up before it votes
        (with ``wait_epoch``, once the caller has set its clock to the team's epoch from
        the answers, :attr:`team_epoch_us`, and cleared :attr:`wait_epoch`)."""
        self.joining = True
        self.wait_epoch = wait_epoch

    def announce(self, kind: int, value: Any, t: float) -> None:
        """A ground start's word to the team (sent again every ``RESEND`` until the
        run): kind 3, here; kind 1, up; kind 2, its departure
        (:class:`mavlink_bridge.team.Phase`)."""
        self._own_phases[kind] = value
        self.phases.setdefault(kind, {})[self.agent.lane] = value
        self._phase_at = -float("inf")
        self._send_phases(t)

    def _send_phases(self, t: float) -> None:
        if not self._own_phases or t >= 0.0:
            return
        if self._phase_at - 2 * RESEND <= t < self._phase_at:
            return  # (a clock set back, a hold's, sends at once)
        self._phase_at = t + RESEND
        for kind, value in self._own_phases.items():
            self.link.send_phase(kind, value)

    def _seen(self, k: int) -> frozenset[int]:
        return frozenset(self.agent.ledger.ballots.get(k, {}))

    def _hear(self, t: float) -> None:
        ledger = self.agent.ledger
        for heard in self.link.poll():
            if heard.via >= 0:
                self.heard_at[heard.via] = t
            if hasattr(heard, "kind"):  # a ground start's word
                if heard.lane != self.agent.lane and 0 <= heard.lane < self.agent.team.n:
                    self.phases.setdefault(heard.kind, {})[heard.lane] = heard.value
                continue
            if not hasattr(heard, "ballot"):
                self._levels_heard(t, heard)
                continue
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
                self._late = self._late or k < self.agent.horizon
                self.log.heard.append((t, heard))
                mine = ledger.ballots.get(k, {}).get(self.agent.lane)
                if mine is not None and mine.digest != b.digest:
                    self.log.divergent.append((t, k, b.lane))
            if heard.via >= 0:
                self._fill(t, k, heard.via)

    def _levels_heard(self, t: float, m: Levels) -> None:
        """An ask answered (with the levels this agent flew from the one asked for, at
        most once a ``RESEND`` to each asker), or an answer kept while joining."""
        if m.levels is None:
            if m.via < 0 or t < self._answered.get(m.via, -float("inf")) + RESEND:
                return
            self._answered[m.via] = t
            flown = self.agent.flown
            start = min(m.start, len(flown))  # (beyond: nothing, and where the team is)
            self.link.send_levels(start, len(flown), flown[start:start + ANSWER_MAX], m.via,
                                  self.epoch_us)
            last = len(flown) - 1  # and the ballots it was decided on: the next's voters
            for b in self.agent.ledger.ballots.get(last, {}).values():
                self.link.send(b, None, self._seen(last), [m.via])
            return
        if self.joining:
            for i, level in enumerate(m.levels):
                self._levels.setdefault(m.start + i, level)
            self._frontier = max(self._frontier, m.decided)
            self.answers += 1
            self.team_epoch_us = self.team_epoch_us or m.epoch_us

    def _join(self, t: float) -> list[Horizon]:
        """A restarted agent's step: ask, fly what the answers give, vote once caught up."""
        agent = self.agent
        out: list[Horizon] = []
        while agent.horizon in self._levels and agent.stop is None \
                and len(out) < CATCH_UP_STEP:
            out.extend(agent.catch_up([self._levels.pop(agent.horizon)]))
        if ((self._frontier and agent.horizon >= self._frontier) or agent.stop is not None) \
                and not self.wait_epoch:
            self.joining = False
            self._follow = True
            self._levels.clear()
            agent.trusted_from = agent.horizon  # (the ledger lacks the ballots before)
            self._voters = set(agent.ledger.voters(agent.horizon)) | {agent.lane}
            self.log.rejoin.append((t, agent.horizon, "caught up"))
        elif t >= self._ask_at and len(out) < CATCH_UP_STEP:
            if self._ask_at == -float("inf"):
                self.log.rejoin.append((t, agent.horizon, "asked"))
            self._ask_at = t + RESEND
            self.link.ask_levels(agent.horizon)
        return out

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

    def listen(self, t: float) -> None:
        """Hear and relay only (the agent not yet voting)."""
        self._hear(t)
        self._send_phases(t)
        self.link.pump()

    def step(self, t: float) -> list[Horizon]:
        """Hear, relay, repair, cast and decide, as far as mission time ``t`` allows."""
        agent, out = self.agent, []
        self._hear(t)
        if self.joining:
            out = self._join(t)
            if self.joining:
                self.link.pump()
                return out
        again = agent.repair() if self._late else []  # it may have changed a decision
        self._late = False
        if again:
            self.log.repairs.append(Repair(agent.horizon - len(again), t, len(again)))
            out.extend(again)
            if self._cast is not None:  # the horizon voted on, from the repaired state
                agent.replan()
        while agent.stop is None:
            k = agent.horizon
            if self._cast is None:
                # far enough ahead; a rejoining agent one horizon further: it casts on a
                # horizon once the one before is decided, a horizon before the team does
                if k * self.dt > t + (AHEAD + self._follow) * self.dt:
                    break
                if self._follow:  # rejoined: cast on a horizon the team has not yet
                    # (its ballot there a margin before the others cast theirs), else follow
                    late = t >= deadline(k, self.dt)
                    if self._voted_without(k) or late:
                        agent.replan()
                        out.append(self._decide(t, k, self._missing(k) if late else ()))
                        continue
                    if not agent.ledger.ballots.get(k - 1) \
                            or t > (k - AHEAD) * self.dt - MARGIN:
                        break  # its voters not known yet (those heard on the one before),
                        # or too late to be one: the team's ballots on it are coming
                    self._follow = False
                    self.log.rejoin.append((t, k, "voted"))
                self._cast = b = agent.ballot()
                self._own[k] = b
                self._resend[k] = t + RESEND
                self.link.send(b, None, self._seen(k))
                self._hear(t)
            missing = self._missing(k)
            late = t >= deadline(k, self.dt)
            if missing and not late:
                break  # waiting: the ballots have until the deadline
            out.append(self._decide(t, k, missing))
            self._cast = None
        self._resend_own(t)
        self._send_phases(t)
        self.link.pump()
        return out

    def _missing(self, k: int) -> tuple[int, ...]:
        """The voters of horizon ``k`` whose ballots are not in."""
        got = self.agent.ledger.ballots.get(k, {})
        return tuple(v for v in self.agent.ledger.voters(k) if v not in got)

    def _voted_without(self, k: int) -> bool:
        """Whether every voter of horizon ``k`` but this agent has cast its ballot (the
        team has decided it)."""
        got = self.agent.ledger.ballots.get(k, {})
        others = [v for v in self.agent.ledger.voters(k) if v != self.agent.lane]
        return bool(others) and all(v in got for v in others)

    def _decide(self, t: float, k: int, missing: tuple[int, ...]) -> Horizon:
        """Horizon ``k`` flown at the ledger's level; the decision and any change of the
        voters logged."""
        agent = self.agent
        voters = agent.ledger.voters(k)
        h = agent.apply()
        self.log.decisions.append(Decision(k, t, agent.flown[k], tuple(voters), missing,
                                           bool(missing)))
        now = set(voters)
        for lane in sorted(self._voters - now):
            if lane != agent.lane:  # (a rejoining agent, following, is not yet a voter)
                self.log.membership.append((t, k, lane, "lost"))
        for lane in sorted(now - self._voters):
            self.log.membership.append((t, k, lane, "joined"))
        self._voters = now | ({agent.lane} if self._follow else set())
        return h


def own_lane(h: Horizon, j: int, uav_id: str) -> Horizon:
    """Horizon ``h`` of an agent's planner cut to its lane ``j`` alone (the agent's own
    UAV, ``uav_id``): what its one-vehicle flight is referenced to and logs."""
    sl = slice(j, j + 1)
    return dataclasses.replace(
        h, votes={uav_id: h.votes.get(uav_id)}, failures={uav_id: h.failures.get(uav_id)},
        margins=h.margins[..., sl], states=h.states[..., sl], rates=h.rates[..., sl],
        alts=h.alts[..., sl], climbs=h.climbs[..., sl], copy_spread=0.0)


class TeamPlan:
    """:class:`mission.flight.live.LivePlan`'s part for one agent of ``team``: its
    horizons come from the team's vote (:class:`TeamVoter` over ``link``), cut to its own
    UAV (lane ``lane``); ``problem`` is that UAV's alone. Each horizon goes to ``writer``,
    the vote's events to ``events(kind, t, record)`` (the log's ``/team/...``)."""

    def __init__(self, team: Mission, lane: int, link: Any, writer: PlanWriter | None,
                 events: Callable[[str, float, dict], None] | None = None) -> None:
        team_problem = team.problem()
        self.agent = AgentPlanner(team_problem, lane)
        self.voter = TeamVoter(self.agent, link)
        self.uav_id = team.uavs[lane].id
        self.ids = tuple(u.id for u in team.uavs)
        self.problem = team_problem.lanes([lane])
        self.planner = self.agent.planner  # (a go/no-go plans a copy of it)
        self.writer = writer
        self.events = events
        self.recent: list[Horizon] = []
        self.fresh: list[Horizon] = []
        self.plan: Plan | None = None
        self.stop: Stop | None = None
        self.held = False
        self.t_end = 0.0
        self.span: tuple[float, float] | None = None
        self._flown: dict[int, Horizon] = {}  # horizon number -> this UAV's horizon
        self.counts = {"decisions": 0, "late": 0, "repairs": 0, "divergences": 0, "heard": 0}
        self.news: list[str] = []  # the last step's changes of the team (for the console)
        self.on_lost = team.team.on_agent_lost
        self.abort: str | None = None  # why the flight ends now (team.on_agent_lost)
        if events is not None:
            events("agent", 0.0, {"lane": lane, "uav": self.uav_id, "mission": team.to_dict()})

    def ahead(self, t: float) -> None:
        """The vote's step at mission ``t`` (it casts, hears and decides as far as the
        team lets it; it never waits)."""
        if self.held:  # (the go/no-go first) what came is read, nothing cast or decided
            self.voter.listen(t)
            return
        dt = self.problem.settings.dt
        changed = False
        for h in self.voter.step(t):
            mine = own_lane(h, self.agent.own, self.uav_id)
            if self.writer is not None:
                self.writer.horizon(mine)
            if mine.times.size:
                self._flown[round(mine.t / dt)] = mine
                self.fresh.append(mine)
                changed = True
        self._log_events()
        if changed:
            keys = sorted(self._flown)[-WINDOW:]
            for k in [k for k in self._flown if k < keys[0]]:
                del self._flown[k]
            self.recent = [self._flown[k] for k in keys]
            self.plan = Plan(self.problem, tuple(self.recent))
        self.stop = self.agent.stop
        self.t_end, self.span = ends(self.plan, self.stop)

    def _log_events(self) -> None:
        log = self.voter.log
        if self.events is not None:
            for t, heard in log.heard:
                b = heard.ballot
                self.events("ballot", t, {"horizon": b.horizon, "lane": b.lane,
                                          "via": heard.via, "latency": heard.latency,
                                          "feasible": list(b.feasible), "digest": b.digest})
            for d in log.decisions:
                self.events("decision", d.t, {"horizon": d.horizon, "level": d.level,
                                              "voters": list(d.voters),
                                              "missing": list(d.missing), "late": d.late})
            for r in log.repairs:
                self.events("repair", r.t, {"horizon": r.horizon, "flown": r.flown})
            for t, k, lane in log.divergent:
                self.events("divergence", t, {"horizon": k, "lane": lane})
            for t, k, lane, what in log.membership:
                self.events("member", t, {"horizon": k, "lane": lane, "change": what})
            for t, k, what in log.rejoin:
                self.events("rejoin", t, {"horizon": k, "step": what})
        self.counts["decisions"] += len(log.decisions)
        self.counts["late"] += sum(d.late for d in log.decisions)
        self.counts["repairs"] += len(log.repairs)
        self.counts["divergences"] += len(log.divergent)
        self.counts["heard"] += len(log.heard)
        log.heard.clear()
        log.decisions.clear()
        log.repairs.clear()
        log.divergent.clear()
        self.news = [f"team: {self.ids[lane]}'s agent " + (
            f"lost: no ballot from horizon {k - LOST_HORIZONS} on" if what == "lost"
            else f"back among the voters from horizon {k}")
            for _, k, lane, what in log.membership]
        self.news += [f"team: this agent {what}" + (
            " the team for the levels it flew" if what == "asked" else
            f" to horizon {k}" if what == "caught up" else f" again, on horizon {k}")
            for _, k, what in log.rejoin]
        log.rejoin.clear()
        lost = [lane for _, _, lane, what in log.membership if what == "lost"]
        if lost and self.on_lost == "abort" and self.abort is None:
            self.abort = (f"team: {self.ids[lost[0]]}'s agent lost, the team aborts "
                          '(team.on_agent_lost = "abort")')
        log.membership.clear()
