"""The channel: malformed and random input is counted and dropped, valid traffic carries
on; with a key, unsigned and wrongly signed messages are rejected and counted."""

from __future__ import annotations

import pytest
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


def test_frames_of_unknown_ids_are_not_trusted_nor_called_malformed():
    """A frame whose id is outside the dialect (PX4 sends EVENT, 410, and others of a
    newer common.xml) has no checkable CRC: it is not taken, and counted by its id apart
    from the malformed."""
    gcs, vehicle = pair()
    frame = bytes([0xFD, 9, 0, 0, 7, 1, 1, 0xEE, 0xEE, 0xEE]) + bytes(9) + b"\x12\x34"
    gcs.transport.send(frame)
    c = vehicle.counters
    assert vehicle.poll() == [] and c.malformed == 0
    assert c.unknown == 1 and c.unknown_ids == {0xEEEEEE: 1}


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


def _udp_link(key: bytes | None = None):
    """A bridge-side listening channel for system 1, and two senders aimed at it: the
    vehicle (system 1) and another process claiming system 1."""
    from mavlink_bridge.link import UdpTransport

    listen = UdpTransport("udpin:127.0.0.1:0")
    port = listen.local_address[1]
    ch = Channel(listen, 255, 190, key, peer_sysid=1)
    a = Channel(UdpTransport(f"udpout:127.0.0.1:{port}"), 1, 1, key)
    b = Channel(UdpTransport(f"udpout:127.0.0.1:{port}"), 1, 1, key)
    return ch, a, b


def _command() -> mavlink.MAVLink_command_long_message:
    return mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 1e5, 0, 0, 0, 0, 0)


def _ack() -> mavlink.MAVLink_command_ack_message:
    return mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                               mavlink.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)


def _drain(ch: Channel, n: int = 1) -> list:
    import time

    got: list = []
    for _ in range(200):
        got += ch.poll()
        if len(got) >= n:
            break
        time.sleep(0.005)
    return got


def test_the_first_sender_to_answer_the_handshake_is_the_vehicle_and_others_are_impostors():
    ch, vehicle, other = _udp_link()
    seen: list = []
    ch.on_impostor = seen.append
    other.send(heartbeat())
    vehicle.send(heartbeat())
    assert len(_drain(ch, 2)) == 2  # before the lock, both are candidates ...
    ch.send(_command())  # ... and both get the handshake's command
    assert [m.get_type() for m in _drain(vehicle)] == ["COMMAND_LONG"]
    assert [m.get_type() for m in _drain(other)] == ["COMMAND_LONG"]
    vehicle.send(_ack())
    assert [m.get_type() for m in _drain(ch)] == ["COMMAND_ACK"]
    assert ch.source == vehicle.transport.local_address
    import time

    time.sleep(0.01)
    ch.probing = False  # the flight is under way: nobody is asked any more
    for _ in range(3):
        other.send(heartbeat())
    vehicle.send(heartbeat())
    assert [m.get_type() for m in _drain(ch)] == ["HEARTBEAT"]  # the vehicle's only
    assert ch.impostors == {other.transport.local_address: 3} and ch.counters.impostor == 3
    assert seen == [other.transport.local_address]  # reported once per source
    assert ch.conflict is None
    ch.send(heartbeat())  # after the lock, only the vehicle is sent to
    assert _drain(vehicle) and not _drain(other, 1)
    for c in (ch, vehicle, other):
        c.close()


def test_two_senders_answering_the_handshake_are_two_vehicles():
    ch, a, b = _udp_link()
    a.send(heartbeat())
    b.send(heartbeat())
    _drain(ch, 2)
    ch.send(_command())
    a.send(_ack())
    b.send(_ack())
    _drain(ch, 1)
    _drain(ch, 1)
    assert ch.conflict == (a.transport.local_address, b.transport.local_address)
    for c in (ch, a, b):
        c.close()


def test_a_replay_on_a_signed_link_is_never_a_sender():
    """Frames captured from the vehicle and sent again from elsewhere fail the timestamp
    check: rejected as signatures, never counted as a second sender."""
    key = signing_key("replay")
    ch, vehicle, replayer = _udp_link(key)
    captured = [vehicle.pack(heartbeat()) for _ in range(2)]
    vehicle.transport.send(captured[0])
    _drain(ch)
    ch.send(_command())
    vehicle.send(_ack())
    assert [m.get_type() for m in _drain(ch)] == ["COMMAND_ACK"]
    for data in captured:  # one sent already, one not: both older than the ACK
        replayer.transport.send(data)
    vehicle.send(heartbeat())
    assert [m.get_type() for m in _drain(ch)] == ["HEARTBEAT"]
    assert ch.counters.bad_signature == 2 and ch.impostors == {}
    for c in (ch, vehicle, replayer):
        c.close()


def test_a_sender_that_answers_the_probe_is_a_second_vehicle_a_silent_one_an_impostor():
    """A sender heard only after the lock, before the flight, is asked for its heartbeat
    (REQUEST_MESSAGE to it alone): a vehicle answers (a second vehicle on the id), a
    spoofer does not (an impostor); once the flight is under way nobody is asked."""
    ch, vehicle, late = _udp_link()
    vehicle.send(heartbeat())
    _drain(ch)
    ch.send(_command())
    _drain(vehicle)
    vehicle.send(_ack())
    _drain(ch)
    late.send(heartbeat())
    _drain(ch, 1)
    probe = _drain(late)
    assert [m.get_type() for m in probe] == ["COMMAND_LONG"]
    assert probe[0].command == mavlink.MAV_CMD_REQUEST_MESSAGE and probe[0].param1 == 0
    assert not _drain(vehicle, 1) and ch.conflict is None  # asked of it alone
    late.send(mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0,
                                                  255, 190))
    _drain(ch, 1)
    assert ch.conflict == (vehicle.transport.local_address, late.transport.local_address)
    ch2, vehicle2, spoofer = _udp_link()
    vehicle2.send(heartbeat())
    _drain(ch2)
    ch2.send(_command())
    vehicle2.send(_ack())
    _drain(ch2)
    ch2.probing = False  # streaming
    spoofer.send(heartbeat())
    _drain(ch2, 1)
    assert not _drain(spoofer, 1) and ch2.impostors and ch2.conflict is None
    for c in (ch, vehicle, late, ch2, vehicle2, spoofer):
        c.close()


def test_the_stream_lane_takes_telemetry_exactly_as_the_message_path_does():
    """The high-rate streams unpacked as frames (``Channel.lane``, ``VehicleSession.take``)
    leave a session as the pymavlink objects do: the same states, clock, counters and
    events, over ordinary telemetry and its odd cases (a datagram with other messages, a
    foreign system, another component, no heading, a bad checksum, an impostor, a reboot)."""
    import time

    from mavlink_bridge.link import UdpTransport
    from mavlink_bridge.session import LANE, VehicleSession
    from mavlink_bridge.setpoints import Encoder
    from mavlink_bridge.wire import pack
    from planner.geodesy import Geodetic

    geo = Geodetic(47.397742, 8.545594, 488.0)
    vehicle = UdpTransport("udpin:127.0.0.1:0")  # the vehicle's socket: sends to both
    impostor = UdpTransport("udpin:127.0.0.1:0")

    def side(lane: bool):
        listen = UdpTransport("udpin:127.0.0.1:0")
        ch = Channel(listen, 255, 190, peer_sysid=5)
        ch.source = vehicle.local_address
        listen.lock(ch.source)
        ch.lane = LANE if lane else None
        s = VehicleSession("U1", 0, ch, 5, geo, Encoder("generic", geo, 5))
        states, events, seen = [], [], []
        s.on_state = lambda _, st: states.append(st)
        s.on_event = lambda _, level, text: events.append((level, text))
        s.on_message = lambda _, d, m: seen.append((d, m.get_type(), m.to_dict()))
        return s, states, events, seen, listen.local_address

    def frame(msg, sysid=5, compid=1, seq=[0]):  # noqa: B006 - one counter
        seq[0] = (seq[0] + 1) % 256
        return pack(msg, seq[0], sysid, compid)

    def att(ms, yawspeed=-0.02):
        return mavlink.MAVLink_attitude_message(ms, 0.1, 0.0, 1.2, 0.0, 0.0, yawspeed)

    def gpi(ms, k, hdg=12000):
        return mavlink.MAVLink_global_position_int_message(
            ms, 473977420 + 37 * k, 85455940 - 11 * k, 6488000 + k, 6000000, 900 + k,
            -400, 5, hdg)

    vfr = mavlink.MAVLink_vfr_hud_message(20.5, 21.0, 90, 60, 500.0, 0.5)
    datagrams = []
    for k in range(40):
        ms = 100 * k
        d = frame(att(ms, -0.001 * k)) + frame(gpi(ms, k))
        if k % 5 == 0:
            d += frame(vfr)
        if k % 10 == 3:
            d += frame(heartbeat())  # another message: the object path, for the datagram
        datagrams.append((vehicle, d))
    bad = bytearray(frame(gpi(4000, 99)))
    bad[-1] ^= 0xFF
    datagrams += [(vehicle, frame(gpi(4100, 41), sysid=6)),  # a foreign system
                  (vehicle, frame(att(4100), compid=2) + frame(gpi(4100, 41, hdg=65535))),
                  (vehicle, bytes(bad)), (impostor, frame(gpi(4200, 42))),
                  (vehicle, frame(gpi(4300, 43))),
                  (vehicle, frame(gpi(1000, 44)))]  # time_boot_ms back 3 s: a reboot
    sides = [side(False), side(True)]
    for k, (sender, d) in enumerate(datagrams):
        for _s, *_, address in sides:
            sender.send_to(d, address)
        for s, *_ in sides:
            for _ in range(200):
                got = s.ch.receive(tap=True)
                if got:
                    break
                time.sleep(0.001)
            for _, msgs in got:
                for m in msgs:
                    take = s.take if type(m).__name__ == "Frame" else s.handle
                    take(m, 0.1 * k, 0.1 * k)
    (a, a_states, a_events, a_seen, _), (b, b_states, b_events, b_seen, _) = sides
    assert len(a_states) == 42 and a.fault is not None  # 40, compid 2, 4300; a reboot
    assert b_states == a_states and b_events == a_events and b_seen == a_seen
    assert vars(b.ch.counters) == vars(a.ch.counters)
    assert a.ch.counters.impostor == 1 and a.ch.counters.foreign == 1
    assert a.ch.counters.malformed == 1
    for name in ("yaw_rate", "airspeed", "rel_alt", "amsl", "heard_wall", "wind"):
        assert getattr(b, name) == getattr(a, name), name
    assert (b.clock.offset, b.clock.last_boot, b.clock.fault) == \
        (a.clock.offset, a.clock.last_boot, a.clock.fault)
    for t in (vehicle, impostor, a.ch.transport, b.ch.transport):
        t.close()


def _listening_bridge(n: int):
    """A bridge listening for ``n`` vehicles (systems 1..n) on loopback, and a channel
    playing each vehicle."""
    from mavlink_bridge.bridge import Bridge
    from mavlink_bridge.clock import Clock
    from mavlink_bridge.link import UdpTransport
    from mavlink_bridge.session import VehicleSession
    from mavlink_bridge.setpoints import Encoder
    from planner.geodesy import Geodetic

    geo = Geodetic(47.397742, 8.545594, 488.0)
    sessions = []
    for i in range(n):
        ch = Channel(UdpTransport("udpin:127.0.0.1:0"), 255, 190, peer_sysid=i + 1)
        sessions.append(VehicleSession(f"U{i + 1}", i, ch, i + 1, geo,
                                       Encoder("generic", geo, i + 1)))
    clock = Clock(1.0)
    clock.start(0.0)
    bridge = Bridge(sessions, clock)
    vehicles = [Channel(UdpTransport(f"udpout:127.0.0.1:{s.ch.transport.local_address[1]}"),
                        i + 1, 1) for i, s in enumerate(sessions)]
    return bridge, vehicles


def test_a_late_bridge_still_reads_many_links_a_poll():
    """A poll that stops for a setpoint due (``until``) reads ``READ_AT_LEAST`` links first
    even when it is already late, the rest on the next poll, first: an overloaded bridge
    read one link a loop pass, and a large team's telemetry waited seconds in its sockets."""
    import time

    from mavlink_bridge.bridge import READ_AT_LEAST

    n = READ_AT_LEAST + 8
    bridge, vehicles = _listening_bridge(n)
    sessions, clock = bridge.sessions, bridge.clock
    try:
        for v in vehicles:
            v.send(heartbeat())
        time.sleep(0.2)  # every datagram in its socket
        bridge.poll(0.0, until=clock.now() - 1.0)  # late already
        heard = sum(s.heartbeat_t is not None for s in sessions)
        assert READ_AT_LEAST <= heard < n
        bridge.poll(0.0, until=clock.now() - 1.0)
        assert all(s.heartbeat_t is not None for s in sessions)  # the rest, first
    finally:
        bridge.close()
        for v in vehicles:
            v.close()


def test_an_overloaded_bridge_reads_every_link_it_left_within_unread_max():
    """Links a late poll left unread are all read, whatever is due, once the oldest has
    waited ``UNREAD_MAX``: an overloaded bridge's passes came too seldom to go round 1,024
    links at ``READ_AT_LEAST`` a pass, and vehicles were lost with their telemetry in
    their sockets. (The bridge's wall clock is set by hand: no timing.)"""
    import time

    from mavlink_bridge.bridge import READ_AT_LEAST, UNREAD_MAX

    n = 3 * READ_AT_LEAST + 8
    bridge, vehicles = _listening_bridge(n)
    sessions, clock = bridge.sessions, bridge.clock
    wall = [100.0]
    clock.wall = lambda: wall[0]  # type: ignore[method-assign]
    try:
        for v in vehicles:
            v.send(heartbeat())
        time.sleep(0.2)  # every datagram in its socket
        late = clock.now() - 1.0
        bridge.poll(0.0, until=late)
        assert sum(s.heartbeat_t is not None for s in sessions) == READ_AT_LEAST
        wall[0] += UNREAD_MAX / 2  # not yet overdue: READ_AT_LEAST more
        bridge.poll(0.0, until=late)
        assert sum(s.heartbeat_t is not None for s in sessions) == 2 * READ_AT_LEAST
        wall[0] += UNREAD_MAX  # the first ones left are overdue now: every one is read
        bridge.poll(0.0, until=late)
        assert all(s.heartbeat_t is not None for s in sessions)
    finally:
        bridge.close()
        for v in vehicles:
            v.close()


def test_a_poll_reads_each_link_to_its_end():
    """A poll reads every datagram waiting on each link it reads: a backlog is not left
    behind (one datagram a link a poll, tried, left a loaded bridge's telemetry seconds
    behind)."""
    import time

    bridge, vehicles = _listening_bridge(3)
    try:
        for k, v in enumerate(vehicles):
            for _ in range(1 + 4 * k):  # 1, 5 and 9 datagrams waiting
                v.send(heartbeat())
        time.sleep(0.2)
        bridge.poll(0.0)
        assert [s.ch.counters.by_type.get("HEARTBEAT", 0) for s in bridge.sessions] == \
            [1, 5, 9]
    finally:
        bridge.close()
        for v in vehicles:
            v.close()


def test_the_streaming_loop_gives_its_free_time_away_and_keeps_its_rate():
    """While streaming, the time free before the next wake goes to ``on_slack`` (the log's
    link traffic), never past the wake: a callback that spends all it is given costs no
    setpoint."""
    import time

    from mavlink_bridge.setpoints import Setpoint

    bridge, vehicles = _listening_bridge(2)
    given: list[float] = []

    def slack(spare: float) -> bool:
        given.append(spare)
        time.sleep(spare)  # all of it, and more is always left
        return True

    bridge.on_slack = slack
    try:
        t0 = bridge.clock.now()
        wall0 = time.monotonic()
        bridge.stream(lambda i, t: Setpoint(t, 0.0, 0.0, 100.0, 20.0, 0.0, 0.0),
                      until=lambda t: t >= t0 + 1.0)
        wall = time.monotonic() - wall0
        assert bridge.stream_stats.sent >= 2 * 10  # ten a second each, all sent
        assert given and sum(given) > 0.5 * wall  # two vehicles: the loop is mostly free
    finally:
        bridge.close()
        for v in vehicles:
            v.close()


def test_a_long_statustext_is_said_once_its_chunks_are_joined():
    """A text longer than a STATUSTEXT's 50 characters comes in chunks under one nonzero
    id, the last one shorter (MAVLink 2; PX4 splits its own so): the session says it once,
    whole, without PX4's trailing tab; a one-chunk text (id 0) as it comes; a text whose
    last chunk was lost is dropped once enough others are pending."""
    from mavlink_bridge.link import UdpTransport
    from mavlink_bridge.session import TEXT_PENDING_MAX, VehicleSession
    from mavlink_bridge.setpoints import Encoder
    from planner.geodesy import Geodetic

    geo = Geodetic(47.397742, 8.545594, 488.0)
    listen = UdpTransport("udpin:127.0.0.1:0")
    ch = Channel(listen, 255, 190, peer_sysid=5)
    ch.source = ("127.0.0.1", 9)
    listen.lock(ch.source)
    s = VehicleSession("U1", 0, ch, 5, geo, Encoder("px4", geo, 5))
    said: list[tuple[str, str]] = []
    s.on_event = lambda _, level, text: said.append((level, text))
    mav = mavlink.MAVLink(None, 5, 1)

    def text(words: str, key: int, seq: int, severity=mavlink.MAV_SEVERITY_CRITICAL):
        m = mavlink.MAVLink_statustext_message(severity, words.encode(), key, seq)
        m.pack(mav)
        s.handle(m, 0.0, 0.0)

    whole = "Arming denied: Resolve system health failures first\t"
    text(whole[:50], 7, 0)
    assert said == []  # the rest to come
    text("Takeoff to 70m", 0, 0, mavlink.MAV_SEVERITY_INFO)  # another text between
    text(whole[50:], 7, 1)
    assert said == [("info", "autopilot says: Takeoff to 70m"),
                    ("warn", "autopilot says: Arming denied: Resolve system health failures "
                             "first")]
    assert s.last_text == "Arming denied: Resolve system health failures first"
    text("y" * 50, 99, 0)
    for key in range(100, 100 + TEXT_PENDING_MAX - 1):  # first chunks whose ends are lost
        text("x" * 50, key, 0)
        assert len(s._text_chunks) <= TEXT_PENDING_MAX
    text("end", 99, 1)
    assert said[-1] == ("warn", "autopilot says: " + "y" * 50 + "end")
    for key in range(200, 200 + 2 * TEXT_PENDING_MAX):
        text("x" * 50, key, 0)
    assert len(s._text_chunks) == TEXT_PENDING_MAX  # the oldest dropped
    ch.close()


def test_a_large_team_is_asked_for_its_streams_at_the_team_rate():
    """Each vehicle is asked for position and attitude at 10 Hz up to 512 vehicles; past
    that the team's messages of a stream stay at TELEMETRY_TEAM_RATE a mission second
    (1,024 vehicles: 5 Hz each), and the slower streams keep their own rates. The bridge's
    handshake asks every vehicle for what ``telemetry_hz`` says."""
    import types

    from mavlink_bridge import bridge as B

    assert B.telemetry_hz(4) == B.TELEMETRY_HZ
    assert B.telemetry_hz(512) == B.TELEMETRY_HZ
    pos, att = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE
    hud, status = mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_SYS_STATUS
    big = B.telemetry_hz(1024)
    assert big[pos] == big[att] == 5.0 and big[hud] == 2.0 and big[status] == 1.0
    for n in (513, 700, 1024, 4096):
        assert n * max(B.telemetry_hz(n).values()) <= B.TELEMETRY_TEAM_RATE + 1e-9

    asked: dict[int, float] = {}
    vehicle = types.SimpleNamespace(target=7)
    bridge = B.Bridge.__new__(B.Bridge)
    bridge.sessions = [vehicle] * 1024
    bridge.profile = types.SimpleNamespace(wind=None, quiet_streams=False)
    bridge.lockstep = object()  # lockstep: the streams are not quieted

    def command_all(make, what, **_):
        m = make(vehicle)
        assert m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and m.target_system == 7
        asked[int(m.param1)] = 1e6 / m.param2

    bridge.command_all = command_all  # type: ignore[method-assign]
    bridge.request_telemetry()
    assert asked == pytest.approx(big)
