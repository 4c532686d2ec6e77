"""A MAVLink 2 channel over one transport: encoding, parsing, signing, counters.

Bytes exist only here (STYLE 4). Sequence numbers and signing state live with the channel.
Malformed input never raises: it is counted (``malformed``, ``bad_signature``) and
dropped, and valid traffic carries on.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.link import Transport

# Signing timestamps count 10 us units from 2015-01-01 (MAVLink 2 signing spec).
_SIGNING_EPOCH = 1420070400

Message: TypeAlias = mavlink.MAVLink_message
Tap = Callable[[str, bytes], None]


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
        return True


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
    bad_signature: int = 0
    foreign: int = 0  # well-formed, but from a system this side does not talk to
    by_type: dict[str, int] = field(default_factory=dict)


class Channel:
    """``send(msg)`` and ``poll() -> [msg]`` over ``transport`` as ``sysid/compid``.

    With ``key`` set, outgoing messages are signed and incoming unsigned or wrongly
    signed ones are rejected and counted. ``tap(direction, data)`` sees every raw
    datagram, ``"out"`` or ``"in"`` (a recorder hooks in there). A listening transport
    answers the sender of the last valid message from ``peer_sysid`` (any, if None).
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
        if key is not None:
            s = self.mav.signing
            s.secret_key, s.sign_outgoing, s.link_id = key, True, link_id
            s.timestamp = int((time.time() - _SIGNING_EPOCH) * 1e5)
            s.allow_unsigned_callback = None  # reject every unsigned message

    @property
    def url(self) -> str:
        return self.transport.url

    def pack(self, msg: Message) -> bytes:
        """Frame ``msg`` with this channel's next sequence number (and signature)."""
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def send(self, msg: Message) -> bytes:
        data = self.pack(msg)
        self.send_bytes(data)
        return data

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
        if self.transport.send(data):
            self.counters.sent += 1
        if self.tap is not None:
            self.tap("out", data)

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
        for k, data in enumerate(self.transport.recv()):
            valid = False
            if tap and self.tap is not None:
                self.tap("in", data)
            taken: list[Message] = []
            out.append((data, taken))
            if self._datagrams:
                self._reset_parser()  # a datagram is whole: no bytes carry over
            try:
                msgs = self.mav.parse_buffer(data)
            except Exception:  # the parser's own bugs on hostile input: count, carry on
                self._reset_parser()
                c.malformed += 1
                continue
            if self._datagrams and self.mav.buf_len() > 0:
                c.malformed += 1  # a datagram ending in a cut-off frame
            for m in msgs or ():
                name = m.get_type()
                if name.startswith("UNKNOWN_"):
                    # an id outside the dialect: its CRC cannot be checked (no CRC extra),
                    # so it is as likely noise as a message
                    c.malformed += 1
                    continue
                if name == "BAD_DATA":
                    if "signature" in str(getattr(m, "reason", "")):
                        c.bad_signature += 1
                    else:
                        c.malformed += 1
                    continue
                c.received += 1
                c.by_type[name] = c.by_type.get(name, 0) + 1
                taken.append(m)
                valid = valid or self.peer_sysid is None or m.get_srcSystem() == self.peer_sysid
            if valid:
                self.transport.accept(k)
        return out

    def _reset_parser(self) -> None:
        m = self.mav
        m.buf, m.buf_index, m.have_prefix_error = bytearray(), 0, False
        m.expected_length = mavlink.HEADER_LEN_V1 + 2

    def close(self) -> None:
        self.transport.close()
