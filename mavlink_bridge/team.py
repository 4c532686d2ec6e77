"""The team network: the planner agents' ballots, over MAVLink, apart from the vehicles'
links.

Each agent is its UAV's companion computer: system id its vehicle's
(:func:`mission.vehicles.sysid`), component ``MAV_COMP_ID_ONBOARD_COMPUTER`` (191), on a
UDP port of its own. A ballot (:class:`planner.team.Ballot`) goes to every other agent as
one ``TUNNEL`` message (id 385, the MAVLink message for data between components) with
the private payload type ``BALLOT_PAYLOAD`` (types from 32768 are for local use), signed
with the team's key when there is one (MAVLink 2 signing: forged, unsigned and replayed
frames are dropped and counted). The payload, little-endian (``BALLOT``):

====== ======== ===========================================================
offset type     field
====== ======== ===========================================================
0      uint8    version (1)
1      uint32   horizon: the number of the horizon voted on, from 0
5      uint16   lane: the voter's index in the team (a relayed ballot keeps it)
7      uint16   feasible: bit j set when ladder level j keeps every limit
9      uint8    levels: the ladder's length
10     uint64   sent_us: the voter's wall clock when it cast the ballot, microseconds
18     8 bytes  digest: the team phantom's hash at the horizon's start
26     uint64   seen: bit i set when the *sender* holds lane i's ballot on that horizon
====== ======== ===========================================================

A restarted agent asks the team for the levels it flew (``LEVELS_ASK``, payload type
40002: version u8, lane u16 of the asker, from u32: the first horizon wanted) and any
agent answers (``LEVELS``, 40003: version u8, lane u16 of the answerer, from u32,
decided u32: the horizons the answerer has decided, epoch u64: the Unix time of mission
t = 0 in microseconds, 0 when not yet known, count u8, then ``count`` levels, one byte
each, 255 for none feasible; up to ``LEVELS_MAX`` a datagram).

A team that starts from the ground agrees on its start: ``PHASE`` (40004: version u8,
lane u16, kind u8, value u64 = 1) says an agent is there (kind 3, from its start on: one
that falls silent before its run is lost) or its vehicle is up at its take-off altitude
(kind 1); ``DEPARTURE`` (40005: version u8, lane u16, at u64: Unix us, then float64 x,
y, course, alt, speed, wind east, wind north) where its roll-out line is at that time.
From the N departures every agent plans the same join-up (``fly``'s).

``seen`` is how the team finds what a loss took: an agent resends its own ballot to each
agent whose last ``seen`` lacks it, and sends any ballot it holds to an agent whose
``seen`` lacks that one (teams of up to 64 agents: a larger one's ``seen`` is empty, and
its agents resend to everyone). ``Impairment`` delays, jitters and drops
what an agent sends (``phantom team --team-delay``, ``--team-loss``): the team network's,
never the vehicles' links.
"""

from __future__ import annotations

import heapq
import random
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Address, Channel, Counters
from mavlink_bridge.errors import BridgeError
from mavlink_bridge.link import UdpTransport
from planner.team import Ballot

TEAM_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
BALLOT_PAYLOAD = 40_001  # TUNNEL payload_type of a phantom ballot (a local type: >= 32768)
BALLOT = struct.Struct("<BIHHBQ8sQ")
SEEN_MAX = 64  # lanes a seen set can name
VERSION = 1
LEVELS_ASK_PAYLOAD = 40_002  # a restarted agent's question: the levels from horizon n on
LEVELS_PAYLOAD = 40_003  # an answer: the levels the team flew, from horizon n
LEVELS_ASK = struct.Struct("<BHI")
LEVELS = struct.Struct("<BHIIQB")
PHASE_PAYLOAD = 40_004  # a ground start's agreement: up
PHASE = struct.Struct("<BHBQ")
DEPARTURE_PAYLOAD = 40_005  # ... and where each roll-out line is, when
DEPARTURE = struct.Struct("<BHQ7d")
PHASE_UP, PHASE_DEPART, PHASE_HERE = 1, 2, 3  # kinds of a ground start's word
LEVELS_MAX = 128 - LEVELS.size  # levels one answer carries
NO_LEVEL = 255  # a level byte: none was feasible (the team stopped)


def pack_ballot(b: Ballot, sent_us: int, seen: frozenset[int] = frozenset()) -> bytes:
    """``b``'s TUNNEL payload (see the module docstring)."""
    bits = sum(1 << j for j, ok in enumerate(b.feasible) if ok)
    mask = sum(1 << i for i in seen if i < SEEN_MAX)
    return BALLOT.pack(VERSION, b.horizon, b.lane, bits, len(b.feasible), sent_us,
                       bytes.fromhex(b.digest), mask)


def unpack_ballot(payload: bytes) -> tuple[Ballot, int, frozenset[int]]:
    """A TUNNEL payload's ballot, its ``sent_us`` and the sender's ``seen`` set;
    ValueError names what is wrong."""
    if len(payload) < BALLOT.size:
        raise ValueError(f"a ballot of {len(payload)} bytes (at least {BALLOT.size})")
    version, horizon, lane, bits, levels, sent_us, digest, mask = BALLOT.unpack_from(payload)
    if version != VERSION:
        raise ValueError(f"ballot version {version} (this is {VERSION})")
    if not 1 <= levels <= 16:
        raise ValueError(f"a ballot over {levels} ladder levels")
    seen = frozenset(i for i in range(SEEN_MAX) if mask >> i & 1)
    return Ballot(horizon, lane, tuple(bool(bits >> j & 1) for j in range(levels)),
                  digest.hex()), sent_us, seen


def pack_levels(lane: int, start: int, decided: int, levels: list[int | None],
                epoch_us: int = 0) -> bytes:
    """An answer's payload: ``levels`` from horizon ``start`` (at most ``LEVELS_MAX``)."""
    if len(levels) > LEVELS_MAX:
        raise ValueError(f"{len(levels)} levels in one answer (at most {LEVELS_MAX})")
    return LEVELS.pack(VERSION, lane, start, decided, epoch_us, len(levels)) + bytes(
        NO_LEVEL if v is None else v for v in levels)


def unpack_levels(payload: bytes) -> tuple[int, int, int, tuple[int | None, ...], int]:
    """An answer's (lane, start, decided, levels, epoch_us); ValueError names what is
    wrong."""
    if len(payload) < LEVELS.size:
        raise ValueError(f"a levels answer of {len(payload)} bytes (at least {LEVELS.size})")
    version, lane, start, decided, epoch_us, count = LEVELS.unpack_from(payload)
    if version != VERSION:
        raise ValueError(f"levels version {version} (this is {VERSION})")
    body = payload[LEVELS.size:LEVELS.size + count]
    if count > LEVELS_MAX or len(body) != count:
        raise ValueError(f"a levels answer of {count} levels in {len(payload)} bytes")
    if start + count > decided:
        raise ValueError(f"levels up to horizon {start + count} of {decided} decided")
    return lane, start, decided, tuple(None if v == NO_LEVEL else v for v in body), epoch_us


@dataclass(frozen=True)
class Levels:
    """A levels message from agent ``via`` (-1: an address not among the peers), sent
    by lane ``lane``: an ask (``levels`` None: those from horizon ``start`` on are
    wanted) or an answer (``levels`` from horizon ``start``; its sender has decided
    ``decided`` horizons)."""

    via: int
    lane: int
    start: int
    decided: int = 0
    levels: tuple[int | None, ...] | None = None
    epoch_us: int = 0  # the answerer's Unix time of mission t = 0, us (0: unknown)


@dataclass(frozen=True)
class Phase:
    """A ground start's word from agent ``lane`` (``via``: the peer it came from):
    ``kind`` ``PHASE_UP`` (its vehicle is at its take-off altitude; ``value`` 1) or
    ``PHASE_DEPART`` (``value``: (at_us, x, y, course, alt, speed, wind_e, wind_n), its
    roll-out line at Unix ``at_us``)."""

    via: int
    lane: int
    kind: int
    value: Any


@dataclass(frozen=True)
class Heard:
    """A ballot as it came: from agent ``via`` (the voter itself, or a relay; -1: an
    address not among the peers), cast at ``sent_us`` (the voter's wall clock, us),
    ``latency`` wall s before it was read (the voter's clock against this one's);
    ``seen``: the lanes whose ballots on that horizon ``via`` holds."""

    ballot: Ballot
    via: int
    sent_us: int
    latency: float
    seen: frozenset[int]


class Impairment:
    """What a congested or lossy network does to what is sent: each datagram is dropped
    with probability ``loss``, else delivered ``delay`` +/- ``jitter`` s later (uniform).
    In real time a thread of its own sends each one when it falls due (:meth:`start`);
    with a ``clock`` given (a test's, moved by hand) they wait for :meth:`due`."""

    def __init__(self, delay: float = 0.0, jitter: float = 0.0, loss: float = 0.0,
                 seed: int = 0, clock: Callable[[], float] | None = None) -> None:
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"loss {loss} is not a probability")
        if delay < 0.0 or jitter < 0.0:
            raise ValueError(f"delay {delay} s and jitter {jitter} s cannot be negative")
        self.delay, self.jitter, self.loss = delay, jitter, loss
        self.clock = clock or time.monotonic
        self.manual = clock is not None
        self.rng = random.Random(seed)
        self._queue: list[tuple[float, int, bytes, Address]] = []
        self._n = 0
        self.dropped = 0
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    def start(self, send: Callable[[bytes, Address], None]) -> None:
        """Real time: a daemon thread sends each datagram with ``send`` when it is due."""
        if self.manual or self._thread is not None:
            return

        def run() -> None:
            with self._cv:
                while not self._closed:
                    if not self._queue:
                        self._cv.wait()
                        continue
                    wait = self._queue[0][0] - self.clock()
                    if wait > 0.0:
                        self._cv.wait(wait)
                        continue
                    _, _, data, addr = heapq.heappop(self._queue)
                    send(data, addr)

        self._thread = threading.Thread(target=run, name="team-impairment", daemon=True)
        self._thread.start()

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()

    def put(self, data: bytes, addr: Address) -> None:
        if self.rng.random() < self.loss:
            self.dropped += 1
            return
        at = self.clock() + max(0.0, self.delay + self.rng.uniform(-self.jitter, self.jitter))
        with self._cv:
            self._n += 1
            heapq.heappush(self._queue, (at, self._n, data, addr))
            self._cv.notify()

    def due(self) -> list[tuple[bytes, Address]]:
        """What is to go out now, in the order it falls due (a hand-moved clock's)."""
        if not self.manual:
            return []
        now, out = self.clock(), []
        with self._cv:
            while self._queue and self._queue[0][0] <= now:
                _, _, data, addr = heapq.heappop(self._queue)
                out.append((data, addr))
        return out

    def next_due(self) -> float | None:
        return self._queue[0][0] if self._queue else None


class TeamLink:
    """Agent ``lane``'s end of the team network: listens on ``listen``, sends to
    ``peers`` (lane -> address), signs with ``key`` (None: unsigned), through
    ``impair`` when given."""

    def __init__(self, lane: int, sysid: int, listen: Address, peers: dict[int, Address],
                 key: bytes | None = None, impair: Impairment | None = None) -> None:
        self.lane = lane
        self.peers = dict(peers)
        self.impair = impair
        self.transport = UdpTransport(f"udpin:{listen[0]}:{listen[1]}")
        self.channel = Channel(self.transport, sysid, TEAM_COMPID, key=key)
        self._lane_of: dict[Address, int] = {a: k for k, a in self.peers.items()}
        self.malformed = 0  # TUNNEL frames of our payload type that held no valid ballot
        self.sent = 0
        if impair is not None:
            impair.start(self._send)

    @property
    def counters(self) -> Counters:
        return self.channel.counters

    def fileno(self) -> int:
        return self.transport.fileno()

    def send(self, b: Ballot, sent_us: int | None = None, seen: frozenset[int] = frozenset(),
             to: list[int] | None = None) -> None:
        """``b`` (the agent's own, or one relayed: it keeps its voter's lane and time) to
        the peers ``to`` (every one unless given), with the lanes whose ballots on that
        horizon this agent holds (``seen``)."""
        us = time.time_ns() // 1000 if sent_us is None else sent_us
        self._tunnel(BALLOT_PAYLOAD, pack_ballot(b, us, seen), to)

    def ask_levels(self, start: int, to: list[int] | None = None) -> None:
        """Ask the peers ``to`` (every one unless given) for the levels from ``start``."""
        self._tunnel(LEVELS_ASK_PAYLOAD, LEVELS_ASK.pack(VERSION, self.lane, start), to)

    def send_levels(self, start: int, decided: int, levels: list[int | None], to: int,
                    epoch_us: int = 0) -> None:
        """Answer peer ``to``: ``levels`` from horizon ``start`` of ``decided``, in as
        many datagrams as they take (one, empty, for none)."""
        for i in range(0, max(len(levels), 1), LEVELS_MAX):
            self._tunnel(LEVELS_PAYLOAD, pack_levels(self.lane, start + i, decided,
                                                     levels[i:i + LEVELS_MAX], epoch_us),
                         [to])

    def send_phase(self, kind: int, value: Any) -> None:
        """A ground start's word (:class:`Phase`) to every peer."""
        if kind == PHASE_DEPART:
            self._tunnel(DEPARTURE_PAYLOAD, DEPARTURE.pack(VERSION, self.lane, *value), None)
        else:
            self._tunnel(PHASE_PAYLOAD, PHASE.pack(VERSION, self.lane, kind, value), None)

    def _tunnel(self, kind: int, payload: bytes, to: list[int] | None) -> None:
        msg = mavlink.MAVLink_tunnel_message(0, 0, kind, len(payload),
                                             list(payload.ljust(128, b"\0")))
        data = self.channel.pack(msg)
        for addr in (self.peers.values() if to is None
                     else [self.peers[k] for k in to if k in self.peers]):
            if self.impair is not None:
                self.impair.put(data, addr)
            else:
                self._send(data, addr)

    def _send(self, data: bytes, addr: Address) -> None:
        try:
            if self.transport.send_to(data, addr):
                self.sent += 1
        except BridgeError:
            self.transport.dropped += 1  # an agent not (yet) there: UDP drops

    def pump(self) -> None:
        """Send what the impairment holds that is due."""
        if self.impair is not None:
            for data, addr in self.impair.due():
                self._send(data, addr)

    def poll(self) -> list[Heard | Levels | Phase]:
        """Every ballot, levels and phase message waiting."""
        self.pump()
        out: list[Heard | Levels | Phase] = []
        now_us = time.time_ns() // 1000
        for k, (_, msgs) in enumerate(self.channel.receive(tap=False)):
            for m in msgs:
                if m.get_type() != "TUNNEL" or m.payload_type not in (
                        BALLOT_PAYLOAD, LEVELS_ASK_PAYLOAD, LEVELS_PAYLOAD, PHASE_PAYLOAD,
                        DEPARTURE_PAYLOAD):
                    continue
                via = self._lane_of.get(self.transport.sender(k), -1)
                payload = bytes(m.payload[:m.payload_length])
                try:
                    if m.payload_type == BALLOT_PAYLOAD:
                        b, sent_us, seen = unpack_ballot(payload)
                        out.append(Heard(b, via, sent_us, (now_us - sent_us) / 1e6, seen))
                    elif m.payload_type == LEVELS_PAYLOAD:
                        lane, start, decided, levels, epoch = unpack_levels(payload)
                        out.append(Levels(via, lane, start, decided, levels, epoch))
                    elif m.payload_type == PHASE_PAYLOAD:
                        if len(payload) < PHASE.size:
                            raise ValueError("a phase message too short")
                        version, lane, kind, value = PHASE.unpack_from(payload)
                        if version != VERSION or kind not in (PHASE_UP, PHASE_HERE):
                            raise ValueError(f"a phase message of kind {kind}")
                        out.append(Phase(via, lane, kind, value))
                    elif m.payload_type == DEPARTURE_PAYLOAD:
                        if len(payload) < DEPARTURE.size:
                            raise ValueError("a departure too short")
                        version, lane, *rest = DEPARTURE.unpack_from(payload)
                        if version != VERSION:
                            raise ValueError(f"departure version {version}")
                        out.append(Phase(via, lane, PHASE_DEPART, tuple(rest)))
                    elif len(payload) >= LEVELS_ASK.size and \
                            LEVELS_ASK.unpack_from(payload)[0] == VERSION:
                        _, lane, start = LEVELS_ASK.unpack_from(payload)
                        out.append(Levels(via, lane, start))
                    else:
                        raise ValueError("a levels ask of another version or too short")
                except ValueError:
                    self.malformed += 1
        return out

    def close(self) -> None:
        if self.impair is not None:
            self.impair.close()
        self.transport.close()
