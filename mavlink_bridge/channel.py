"""A MAVLink 2 channel over one transport: encoding, parsing, signing, counters.

Bytes exist only here: the rest of the bridge handles messages. Sequence numbers and
signing state live with the channel. Malformed input never raises: it is counted
(``malformed``, ``bad_signature``) and dropped, and valid traffic carries on.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import wire
from mavlink_bridge.link import Transport

# Signing timestamps count 10 us units from 2015-01-01 (MAVLink 2 signing spec).
_SIGNING_EPOCH = 1420070400

Message: TypeAlias = mavlink.MAVLink_message
Tap = Callable[[str, bytes], None]
Address = tuple[str, int]
DATAGRAM_MAX = 1400  # bytes of frames sent together in one datagram (under an MTU)
HANDSHAKE_S = 2.0  # wall s after the lock: another sender answering the same commands is
# a second vehicle on the system id (it got them too), not an impostor
_COMMANDS = (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT)
PROBE = mavlink.MAV_CMD_REQUEST_MESSAGE  # asked of a new sender before the flight ...
PROBE_MESSAGE = mavlink.MAVLINK_MSG_ID_HEARTBEAT  # ... for its heartbeat (the bridge never
# asks it otherwise): a vehicle answers it, a spoofer or a replay cannot


class _MAVLink(mavlink.MAVLink):
    """pymavlink's parser with the signature checked before its timestamp is believed.

    pymavlink stores a stream's timestamp before it verifies the signature, so one forged
    frame dated 2^48 - 2 would make every later genuine frame "old" and kill the link.
    Here a frame whose signature does not verify changes nothing; a verified frame must
    still be newer than the last one of its stream (a replay is rejected)."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        sign = self.signing
        assert sign.secret_key is not None
        h = hashlib.sha256(sign.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = sign.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # a replay, or out of order
        if last is None and timestamp + 6000 * 1000 < sign.timestamp:
            return False  # a new stream more than a minute behind this side's clock
        sign.stream_timestamps[stream] = timestamp
        sign.timestamp = max(sign.timestamp, timestamp)
        self.verified_at = timestamp
        return True

    def decode(self, msgbuf: bytearray) -> Message:
        """pymavlink's, with each message's verified signing timestamp kept on it
        (``signed_at``; None when unsigned or unverified)."""
        self.verified_at = None
        m = super().decode(msgbuf)
        m.signed_at = self.verified_at
        return m


def signing_key(secret: str) -> bytes:
    """A 32-byte key from 64 hex digits, or else the SHA-256 of a passphrase (as MAVProxy)."""
    try:
        key = bytes.fromhex(secret)
        if len(key) == 32:
            return key
    except ValueError:
        pass
    return hashlib.sha256(secret.encode()).digest()


@dataclass
class Counters:
    received: int = 0
    sent: int = 0
    malformed: int = 0
    unknown: int = 0  # whole frames of message ids outside the dialect
    unknown_ids: dict[int, int] = field(default_factory=dict)
    bad_signature: int = 0
    foreign: int = 0  # well-formed, but from a system this side does not talk to
    impostor: int = 0  # valid frames claiming the peer's system id from another address
    by_type: dict[str, int] = field(default_factory=dict)


class Channel:
    """``send(msg)`` and ``poll() -> [msg]`` over ``transport`` as ``sysid/compid``.

    With ``key`` set, outgoing messages are signed and incoming unsigned or wrongly
    signed ones are rejected and counted. ``tap(direction, data)`` sees every raw
    datagram, ``"out"`` or ``"in"`` (a recorder hooks in there).

    With ``peer_sysid``, the channel talks to one vehicle, and decides which sender it is
    (a datagram's source address is not authenticated): until the link is locked, every
    sender of valid frames from that system is a candidate, and is sent to; the first one
    to acknowledge a command sent to it (the handshake) is the vehicle, and the link locks
    to it (``source``; ``on_lock(address)``: what came before may have been anyone's).
    After that, frames from another address that claim the vehicle's system id are
    impostors: counted per address (``impostors``; ``on_impostor(address)`` once for
    each), and dropped. On a signed link only verified frames count at all, and an
    acknowledgement completes the handshake only if it is signed after the command it
    answers: a replay or an unsigned frame is never the vehicle, nor a second sender. One
    exception, while ``probing`` (before the flight): each new sender is asked for its
    heartbeat (REQUEST_MESSAGE, sent to it alone), and one that answers it, or that
    answers the handshake's commands within ``HANDSHAKE_S`` of the lock, is a vehicle: a
    second one on the same system id, kept in ``conflict``.
    """

    def __init__(self, transport: Transport, sysid: int, compid: int,
                 key: bytes | None = None, link_id: int = 0, tap: Tap | None = None,
                 peer_sysid: int | None = None) -> None:
        self.transport = transport
        self.peer_sysid = peer_sysid  # a listening link follows only this system
        self.mav = _MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.counters = Counters()
        self.tap = tap
        self._datagrams = not transport.url.startswith("tcp:")
        self._seqs: dict[int, int] = {}  # other components' sequence numbers (send_as)
        self.source: Address | None = None  # the vehicle's address, once locked
        self.impostors: dict[Address, int] = {}
        self.on_impostor: Callable[[Address], None] | None = None
        self.conflict: tuple[Address, Address] | None = None
        # commands sent before the lock -> the signing timestamp of their first sending
        self._asked: dict[int, int] = {}
        self.on_lock: Callable[[Address], None] | None = None
        self.probing = True  # new senders are asked whether they are vehicles
        self._probes: dict[Address, int] = {}  # address -> signing timestamp of its probe
        self._locked_wall = -float("inf")
        # message ids taken as :class:`wire.Frame` (unpacked, no pymavlink object) from the
        # locked vehicle on an unsigned datagram link; None: every message an object
        self.lane: frozenset[int] | None = None
        if key is not None:
            s = self.mav.signing
            s.secret_key, s.sign_outgoing, s.link_id = key, True, link_id
            s.timestamp = int((time.time() - _SIGNING_EPOCH) * 1e5)
            s.allow_unsigned_callback = None  # reject every unsigned message

    @property
    def url(self) -> str:
        return self.transport.url

    @property
    def locked(self) -> bool:
        """Whether the vehicle's sender is known: the handshake locked the link, or the
        link has no addresses to choose from (TCP), or no one vehicle to talk to."""
        return (self.source is not None or self.peer_sysid is None
                or not self.transport.addressed)

    def pack(self, msg: Message) -> bytes:
        """Frame ``msg`` with this channel's next sequence number (and signature: dated
        by the wall clock, as the signing spec asks of a system that knows the time, and
        never before a verified timestamp received)."""
        sign = self.mav.signing
        if sign.sign_outgoing:
            sign.timestamp = max(sign.timestamp, int((time.time() - _SIGNING_EPOCH) * 1e5))
        mav = self.mav
        data = None if sign.sign_outgoing else \
            wire.pack(msg, mav.seq, mav.srcSystem, mav.srcComponent)
        if data is None:
            data = msg.pack(mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def send(self, msg: Message) -> bytes:
        if self.source is None and msg.id in _COMMANDS:
            self._asked.setdefault(msg.command, self.mav.signing.timestamp)
        data = self.pack(msg)
        self.send_bytes(data)
        return data

    def frame(self, msg_id: int, values: tuple) -> bytes:
        """:meth:`pack` of message ``msg_id`` with fields ``values`` (declared order),
        unsigned with no message object between (:func:`wire.frame`)."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            return self.pack(wire.message(msg_id, values))
        data = wire.frame(msg_id, values, mav.seq, mav.srcSystem, mav.srcComponent)
        mav.seq = (mav.seq + 1) % 256
        return data

    def send_many(self, msgs: list[Message | tuple[int, tuple]]) -> None:
        """``msgs`` framed back to back, as few datagrams as fit ``DATAGRAM_MAX`` bytes:
        what an autopilot's UDP port does with the frames one loop queued (ArduPilot's
        writes them together); a message may be given as (id, fields) (:meth:`frame`).
        ``counters.sent`` counts the messages."""
        if len(msgs) == 1 and not isinstance(msgs[0], tuple):
            self.send(msgs[0])
            return
        chunk, count = bytearray(), 0
        for msg in msgs:
            if isinstance(msg, tuple):
                data = self.frame(*msg)
            else:
                if self.source is None and msg.id in _COMMANDS:
                    self._asked.setdefault(msg.command, self.mav.signing.timestamp)
                data = self.pack(msg)
            if chunk and len(chunk) + len(data) > DATAGRAM_MAX:
                self._send_chunk(bytes(chunk), count)
                chunk, count = bytearray(), 0
            chunk += data
            count += 1
        if chunk:
            self._send_chunk(bytes(chunk), count)

    def _send_chunk(self, data: bytes, count: int) -> None:
        if self.transport.send(data):
            self.counters.sent += count
        if self.tap is not None:
            self.tap("out", data)

    def send_as(self, msg: Message, compid: int, tap: bool = True) -> bytes:
        """Send ``msg`` from another component of this system (its own sequence numbers):
        lockstep's clock component speaks on the vehicle's link (untapped with ``tap``
        False: not the vehicle's traffic)."""
        mav = self.mav
        own = mav.srcComponent, mav.seq
        mav.srcComponent, mav.seq = compid, self._seqs.get(compid, 0)
        try:
            data = self.pack(msg)
        finally:
            self._seqs[compid] = mav.seq
            mav.srcComponent, mav.seq = own
        if self.transport.send(data):
            self.counters.sent += 1
        if tap and self.tap is not None:
            self.tap("out", data)
        return data

    def send_bytes(self, data: bytes) -> None:
        self._send_chunk(data, 1)

    def poll(self) -> list[Message]:
        """Every complete, valid message waiting on the transport."""
        out: list[Message] = []
        for _, msgs in self.receive(tap=True):
            out.extend(msgs)
        return out

    def receive(self, tap: bool = False) -> list[tuple[bytes, list[Message]]]:
        """Every datagram (or stream chunk) waiting, with the valid messages it held. The
        tap sees each one here only with ``tap``; else the caller hands it on (lockstep
        dates a datagram by the step that sent it, known once the link is read)."""
        out: list[tuple[bytes, list[Message]]] = []
        c = self.counters
        peer = self.peer_sysid
        fast = self._datagrams and self.mav.signing.secret_key is None
        lane = self.lane if fast else None
        for k, data in enumerate(self.transport.recv()):
            if tap and self.tap is not None:
                self.tap("in", data)
            if lane is not None and (self.source is not None or peer is None):
                frames = wire.lane(data, lane, peer)
                # the vehicle's own stream, from the locked sender: taken as it is
                if frames is not None and (peer is None
                                           or self.transport.sender(k) == self.source):
                    c.received += len(frames)
                    by_type = c.by_type
                    for f in frames:
                        by_type[f.name] = by_type.get(f.name, 0) + 1
                    out.append((data, frames))  # type: ignore[arg-type]
                    continue
            taken: list[Message] = []
            out.append((data, taken))
            # the common datagram at struct speed; pymavlink decides every other
            msgs = wire.parse(data) if fast else None
            if msgs is None:
                if self._datagrams:
                    self._reset_parser()  # a datagram is whole: no bytes carry over
                try:
                    msgs = self.mav.parse_buffer(data)
                except Exception:  # the parser's own bugs on hostile input: count, go on
                    self._reset_parser()
                    c.malformed += 1
                    continue
                if self._datagrams and self.mav.buf_len() > 0:
                    c.malformed += 1  # a datagram ending in a cut-off frame
            addr = self.transport.sender(k) if peer is not None else None
            for m in msgs or ():
                name = m.get_type()
                if name.startswith("UNKNOWN_"):
                    # an id outside the dialect (a newer common.xml's, PX4's EVENT): a
                    # whole frame, but its CRC cannot be checked (no CRC extra), so it is
                    # not taken; counted by id, apart from the malformed
                    c.unknown += 1
                    msg_id = int(name[len("UNKNOWN_"):])
                    c.unknown_ids[msg_id] = c.unknown_ids.get(msg_id, 0) + 1
                    continue
                if name == "BAD_DATA":
                    if "signature" in str(getattr(m, "reason", "")):
                        c.bad_signature += 1
                    else:
                        c.malformed += 1
                    continue
                if addr is not None and m.get_srcSystem() == peer \
                        and not self._from_vehicle(m, name, addr):
                    continue
                c.received += 1
                c.by_type[name] = c.by_type.get(name, 0) + 1
                taken.append(m)
        return out

    def _from_vehicle(self, m: Message, name: str, addr: Address) -> bool:
        """Whether a valid frame claiming the peer's system id, from ``addr``, is the
        vehicle's (see the class docstring); an impostor's is counted."""
        answers = name == "COMMAND_ACK" and m.command in self._asked \
            and self._after(m, self._asked[m.command])
        if self.source is None:
            self.transport.offer(addr)
            if answers:  # the handshake: it got a command, and answered
                self.source, self._locked_wall = addr, time.monotonic()
                self.transport.lock(addr)
                if self.on_lock is not None:
                    self.on_lock(addr)
            return True
        if addr == self.source:
            return True
        if answers and time.monotonic() - self._locked_wall < HANDSHAKE_S:
            self.conflict = (self.source, addr)
        elif name == "COMMAND_ACK" and m.command == PROBE and addr in self._probes \
                and self._after(m, self._probes[addr]):
            self.conflict = (self.source, addr)  # it answered: a vehicle
        elif self.probing and addr not in self._probes:
            self._probe(addr)
        n = self.impostors.get(addr, 0)
        self.impostors[addr] = n + 1
        self.counters.impostor += 1
        if n == 0 and self.on_impostor is not None:
            self.on_impostor(addr)
        return False

    def _after(self, answer: Message, asked: int) -> bool:
        """Whether ``answer`` can answer a question signed at ``asked``: always on an
        unsigned link; signed, it is not older than its question (a system raises its
        signing clock to every verified timestamp, so the vehicle's answer is dated after
        our question; a replayed one was signed before the question existed)."""
        return self.mav.signing.secret_key is None or (
            answer.signed_at is not None and answer.signed_at >= asked)

    def _probe(self, addr: Address) -> None:
        """Ask ``addr`` alone for its heartbeat, as the vehicle's ground station."""
        msg = mavlink.MAVLink_command_long_message(self.peer_sysid or 0, 1, PROBE, 0,
                                                   PROBE_MESSAGE, 0, 0, 0, 0, 0, 0)
        data = self.pack(msg)
        self._probes[addr] = self.mav.signing.timestamp - 1  # the probe's own (signed)
        if self.transport.send_to(data, addr):
            self.counters.sent += 1
        if self.tap is not None:
            self.tap("out", data)

    def _reset_parser(self) -> None:
        m = self.mav
        m.buf, m.buf_index, m.have_prefix_error = bytearray(), 0, False
        m.expected_length = mavlink.HEADER_LEN_V1 + 2

    def close(self) -> None:
        self.transport.close()
