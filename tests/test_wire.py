"""The fast framing (mavlink_bridge.wire) against pymavlink, over every message of the
dialect: the same bytes packed, the same messages parsed, and None (pymavlink decides)
for whatever is not a plain unsigned MAVLink 2 datagram."""

from __future__ import annotations

import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import wire

_INT = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-2**15, 2**15 - 1),
        "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
        "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}


def value(rng: random.Random, kind: str, length: int):
    def one():
        if kind in ("float", "double"):
            return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e6, 1e6)))[0] \
                if kind == "float" else rng.uniform(-1e9, 1e9)
        lo, hi = _INT[kind]
        # zeros often: they are what MAVLink 2 truncates off a payload's end
        return 0 if rng.random() < 0.3 else rng.randint(lo, hi)
    if kind == "char":
        return bytes(rng.choice(b"abcXYZ09") for _ in range(rng.randint(0, length or 1)))
    return [one() for _ in range(length)] if length else one()


def message(rng: random.Random, cls: type) -> mavlink.MAVLink_message:
    lengths = [cls.array_lengths[j] for j in cls.orders]  # wire order to declared
    args = [value(rng, t, n) for t, n in zip(cls.fieldtypes, lengths, strict=True)]
    return cls(*args)


def parsed(data: bytes) -> list:
    mav = mavlink.MAVLink(None, 255, 190)
    mav.robust_parsing = True
    return mav.parse_buffer(data) or []


def same(a: mavlink.MAVLink_message, b: mavlink.MAVLink_message) -> None:
    assert type(a) is type(b)
    assert a.to_dict() == b.to_dict()
    assert vars(a.get_header()) == vars(b.get_header())
    assert a.get_msgbuf() == b.get_msgbuf() and a.get_crc() == b.get_crc()
    assert a.get_srcSystem() == b.get_srcSystem() and a.get_seq() == b.get_seq()


CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)


@pytest.mark.parametrize("seed", range(3))
def test_every_message_packs_and_parses_as_pymavlink_does(seed):
    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, 7, 1)
    plain = 0
    for cls in CLASSES:
        msg = message(rng, cls)
        mav.seq = rng.randint(0, 255)
        ours = wire.pack(msg, mav.seq, 7, 1)
        theirs = msg.pack(mav)
        if cls.id not in wire.KINDS:
            assert ours is None, cls.msgname
            assert wire.parse(theirs) is None, cls.msgname
            continue
        plain += 1
        assert ours == theirs, cls.msgname
        # framed from its fields, with no object: the same bytes
        values = tuple(getattr(msg, name) for name in cls.fieldnames)
        assert wire.frame(cls.id, values, mav.seq, 7, 1) == theirs, cls.msgname
        got = wire.parse(theirs)
        assert got is not None and len(got) == 1, cls.msgname
        same(got[0], parsed(theirs)[0])
    assert plain > 150  # most of the dialect, and every message a flight streams
    for name in ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "SYS_STATUS",
                 "TIMESYNC", "COMMAND_LONG", "COMMAND_ACK", "SET_POSITION_TARGET_GLOBAL_INT",
                 "EXTENDED_SYS_STATE", "WIND"):
        assert getattr(mavlink, f"MAVLINK_MSG_ID_{name}") in wire.KINDS, name


def frames(n: int, seed: int = 0) -> list[bytes]:
    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, 3, 1)
    kinds = [c for c in CLASSES if c.id in wire.KINDS]
    return [message(rng, rng.choice(kinds)).pack(mav) for _ in range(n)]


def test_a_datagram_of_several_frames_gives_each():
    data = b"".join(frames(5))
    got = wire.parse(data)
    assert got is not None
    for a, b in zip(got, parsed(data), strict=True):
        same(a, b)


def test_whatever_is_not_plain_unsigned_mavlink2_goes_to_pymavlink():
    good = frames(1)[0]
    signed_mav = mavlink.MAVLink(None, 3, 1)
    signed_mav.signing.secret_key, signed_mav.signing.sign_outgoing = bytes(32), True
    v1 = mavlink.MAVLink(None, 3, 1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    hb = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 3, 3)
    cases = {
        "bad checksum": good[:-1] + bytes([good[-1] ^ 1]),
        "cut off": good[:-1],
        "trailing junk": good + b"\x00",
        "leading junk": b"\x55" + good,
        "signed": hb.pack(signed_mav),
        "MAVLink 1": hb.pack(v1, force_mavlink1=True),
        "unknown id": bytes([0xFD, 0, 0, 0, 0, 1, 1, 0x39, 0x30, 0, 0, 0]),
        "empty": b"",
    }
    for why, data in cases.items():
        assert wire.parse(data) is None or data == b"", why
    assert wire.parse(b"") == []


@settings(max_examples=300)
@given(st.integers(0, 2**32 - 1), st.integers(0, 40), st.integers(0, 255))
def test_a_corrupted_frame_is_never_taken(seed, at, flip):
    """One byte changed anywhere: either still pymavlink's message, or not taken."""
    data = bytearray(frames(1, seed)[0])
    at %= len(data)
    data[at] ^= flip or 1
    got = wire.parse(bytes(data))
    if got is not None:
        theirs = parsed(bytes(data))
        assert len(got) == len(theirs)
        for a, b in zip(got, theirs, strict=True):
            same(a, b)
