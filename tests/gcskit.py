"""A ground station's side of a conversation with a simulated vehicle, in pymavlink: what
MAVProxy or MAVSDK would send, and the waits for its answers (each a second or more, in
wall time)."""

from __future__ import annotations

import time

from pymavlink import mavutil

M = mavutil.mavlink


def command(gcs, cmd: int, *params: float) -> int:
    """COMMAND_LONG ``cmd`` to system 1, and its COMMAND_ACK's result."""
    gcs.mav.command_long_send(1, 1, cmd, 0, *(list(params) + [0.0] * 7)[:7])
    ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                         condition=f"COMMAND_ACK.command == {cmd}")
    assert ack is not None, f"no COMMAND_ACK for {cmd}"
    return ack.result


def connect(base: int) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=245)
    conn.wait_heartbeat(timeout=5)
    return conn


def until(conn, what: str, condition, timeout: float):
    """The first ``what`` message for which ``condition(msg)`` holds, within ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=what, blocking=True, timeout=0.5)
        if m is not None and condition(m):
            return m
    return None


def last_heard(conn, what: str, wait: float):
    """The last ``what`` message heard in the next ``wait`` seconds (not one queued from
    before)."""
    last, deadline = None, time.monotonic() + wait
    while time.monotonic() < deadline:
        m = conn.recv_match(type=what, blocking=True, timeout=0.1)
        last = m or last
    return last


def upload(conn, items: list[tuple[int, int, float, float, float, float]]) -> None:
    """Upload (command, frame, param1, lat, lon, alt) items the way MAVProxy's wp load does."""
    conn.mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
    for _ in items:
        req = conn.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=3)
        command, frame, p1, lat, lon, alt = items[req.seq]
        conn.mav.mission_item_int_send(1, 1, req.seq, frame, command, 0, 1, p1, 0, 0, 0,
                                       round(lat * 1e7), round(lon * 1e7), alt,
                                       M.MAV_MISSION_TYPE_MISSION)
    ack = conn.recv_match(type="MISSION_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
