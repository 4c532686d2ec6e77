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


def test_frames_of_unknown_ids_are_not_trusted():
    """A frame whose id is outside the dialect has no checkable CRC: noise, not traffic."""
    gcs, vehicle = pair()
    frame = bytes([0xFD, 9, 0, 0, 7, 1, 1, 0xEE, 0xEE, 0xEE]) + bytes(9) + b"\x12\x34"
    gcs.transport.send(frame)
    assert vehicle.poll() == [] and vehicle.counters.malformed == 1


def test_a_listening_link_follows_only_its_vehicle():
    from mavlink_bridge.link import UdpTransport

    listen = UdpTransport("udpin:127.0.0.1:0")
    port = listen.local_address[1]
    ch = Channel(listen, 255, 190, peer_sysid=1)
    vehicle = Channel(UdpTransport(f"udpout:127.0.0.1:{port}"), 1, 1)
    stranger = Channel(UdpTransport(f"udpout:127.0.0.1:{port}"), 9, 1)
    vehicle.send(heartbeat())
    _wait(ch)
    peer = listen.peer
    stranger.send(heartbeat())
    _wait(ch)
    assert listen.peer == peer == vehicle.transport.local_address
    for c in (ch, vehicle, stranger):
        c.close()


def _wait(ch: Channel) -> None:
    import time

    for _ in range(100):
        if ch.poll():
            return
        time.sleep(0.01)


def test_tcp_transport_reassembles_the_stream():
    """ArduPilot SITL serves TCP: frames may arrive split or joined."""
    import socket
    import time

    from mavlink_bridge.link import TcpTransport

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    ch = Channel(TcpTransport(f"tcp:127.0.0.1:{port}"), 255, 190)
    conn, _ = server.accept()
    sender = Channel(memory_pair()[0], 1, 1)
    data = b"".join(sender.pack(heartbeat()) for _ in range(3))
    conn.sendall(data[:7])
    time.sleep(0.05)
    first = ch.poll()
    conn.sendall(data[7:])
    got = first
    for _ in range(50):
        got = got + ch.poll()
        if len(got) == 3:
            break
        time.sleep(0.01)
    assert first == [] and [m.get_type() for m in got] == ["HEARTBEAT"] * 3
    ch.send(heartbeat())
    assert len(conn.recv(1000)) == 21
    conn.close()
    server.close()
    ch.close()


def test_a_forged_future_timestamp_cannot_kill_a_signed_link():
    key = signing_key("correct horse battery staple")
    gcs, vehicle = pair(key, key)
    gcs.send(heartbeat())
    assert len(vehicle.poll()) == 1
    # the same link id and system, dated 2^48 - 2, with a signature made by a wrong key
    forger, _ = pair(signing_key("wrong"), None)
    forger.mav.signing.timestamp = 2**48 - 3
    forger.mav.signing.link_id = gcs.mav.signing.link_id
    gcs.transport.send(forger.pack(heartbeat()))
    assert vehicle.poll() == [] and vehicle.counters.bad_signature == 1
    for _ in range(3):  # genuine traffic carries on; this side's own clock did not move
        gcs.send(heartbeat())
    assert len(vehicle.poll()) == 3
    assert vehicle.mav.signing.timestamp < 2**47


def test_a_replayed_signed_frame_is_rejected():
    key = signing_key("correct horse battery staple")
    gcs, vehicle = pair(key, key)
    frame = gcs.pack(heartbeat())
    gcs.transport.send(frame)
    gcs.send(heartbeat())
    assert len(vehicle.poll()) == 2
    gcs.transport.send(frame)  # the first frame again: its timestamp is not newer
    assert vehicle.poll() == [] and vehicle.counters.bad_signature == 1
