"""The channel: malformed and random input is counted and dropped, valid traffic carries
on; with a key, unsigned and wrongly signed messages are rejected and counted."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Channel, signing_key
from mavlink_bridge.link import memory_pair


def heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 3, 3)


def pair(key_a: bytes | None = None, key_b: bytes | None = None) -> tuple[Channel, Channel]:
    a, b = memory_pair()
    return Channel(a, 255, 190, key_a), Channel(b, 1, 1, key_b)


@settings(max_examples=200)
@given(st.lists(st.binary(min_size=0, max_size=300), max_size=5))
def test_random_datagrams_never_raise_and_valid_traffic_carries_on(junk):
    gcs, vehicle = pair()
    for data in junk:
        gcs.transport.send(data)
        gcs.send(heartbeat())
    msgs = vehicle.poll()
    assert [m.get_type() for m in msgs].count("HEARTBEAT") >= len(junk)


def test_malformed_are_counted():
    gcs, vehicle = pair()
    good = gcs.pack(heartbeat())
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    for data in (b"\xfd\x09garbage", bad_crc, good[:5], good):
        gcs.transport.send(data)
    msgs = vehicle.poll()
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert vehicle.counters.malformed >= 2 and vehicle.counters.received == 1


def test_sequence_numbers_advance():
    gcs, vehicle = pair()
    for _ in range(3):
        gcs.send(heartbeat())
    assert [m.get_seq() for m in vehicle.poll()] == [0, 1, 2]


def test_signing_rejects_unsigned_and_wrongly_signed():
    key = signing_key("correct horse battery staple")
    gcs, vehicle = pair(None, key)
    gcs.send(heartbeat())  # unsigned
    assert vehicle.poll() == [] and vehicle.counters.bad_signature == 1
    wrong, vehicle2 = pair(signing_key("wrong"), key)
    wrong.send(heartbeat())
    assert vehicle2.poll() == [] and vehicle2.counters.bad_signature == 1
    right, vehicle3 = pair(key, key)
    right.send(heartbeat())
    assert [m.get_type() for m in vehicle3.poll()] == ["HEARTBEAT"]
    assert vehicle3.counters.bad_signature == 0


def test_signing_key_forms():
    assert signing_key("00" * 32) == bytes(32)
    assert len(signing_key("passphrase")) == 32
