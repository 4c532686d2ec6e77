"""The bridge's cost of one telemetry datagram, in this process alone: what a large team's
flight pays most (``phantom fly`` reads ten of these a vehicle a second).

    python bench/intake_bench.py [--vehicles N] [--rounds R]

N vehicle sessions on loopback UDP, as ``fly`` makes them, with the flight's taps (a log
feed's raw tap, a state hook); a plain socket plays every vehicle, sending each a datagram
of GLOBAL_POSITION_INT and ATTITUDE (the built-in simulator's 10 Hz loop), then
the bridge reads them all (``Bridge.poll``). Prints
``case=intake vehicles=<n> datagrams=<d> us_per_datagram=<u>``: CPU microseconds a
datagram (read, checked, unpacked, dated, made a state), the best of five runs, beside
``case=recv`` (the sockets alone) for scale.
"""

from __future__ import annotations

import argparse
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge import wire
from mavlink_bridge.bridge import GCS_COMPID, GCS_SYSID, Bridge
from mavlink_bridge.channel import Channel
from mavlink_bridge.clock import Clock
from mavlink_bridge.link import open_transport
from mavlink_bridge.session import VehicleSession
from mavlink_bridge.setpoints import Encoder
from mission.vehicles import sysid
from planner.geodesy import Geodetic

BASE = 30540  # sessions listen on BASE + 40 + i (as vehicle_url's udpin)
GPI, ATT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE


def datagram(sysid: int, seq: int, boot_ms: int, geo: Geodetic, x: float) -> bytes:
    lat, lon, amsl = geo.to_int(x, 0.0, 500.0)
    gpi = (boot_ms, lat, lon, round(amsl * 1000), 500000, 0, 2000, 0, 9000)
    att = (boot_ms, 0.0, 0.0, 1.5707, 0.0, 0.0, 0.0)
    return wire.frame(GPI, gpi, seq, sysid, 1) + wire.frame(ATT, att, seq + 1, sysid, 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=20)
    args = ap.parse_args()
    n = args.vehicles
    geo = Geodetic(47.0, 8.0, 400.0)
    sessions = []
    for i in range(n):
        url = f"udpin:127.0.0.1:{BASE + 40 + i}"
        sessions.append(VehicleSession(f"U{i + 1}", i, Channel(
            open_transport(url), GCS_SYSID, GCS_COMPID, peer_sysid=sysid(i)), sysid(i), geo,
            Encoder("generic", geo, sysid(i))))
    clock = Clock(1.0)
    bridge = Bridge(sessions, clock, 10.0)
    traffic: list = []
    states = [0]
    for s in sessions:
        s.ch.tap = lambda d, data, q=traffic: q.append((time.monotonic(), d, data))
        s.on_state = lambda s, st: states.__setitem__(0, states[0] + 1)
        s.stream_taps = False
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
    out.bind(("127.0.0.1", 0))
    clock.start(0.0)
    # each vehicle's heartbeat first: the link locks onto its sender, as a flight's does
    hb = mavlink.MAVLink(None, 1, 1)
    for i in range(n):
        hb.srcSystem = sysid(i)
        out.sendto(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3).pack(hb), ("127.0.0.1", BASE + 40 + i))
    time.sleep(0.05)
    bridge.poll(0.0)
    me = out.getsockname()
    for s in sessions:  # locked, as the handshake's acknowledged command locks it
        s.ch.source = me
        s.ch.transport.lock(me)
    addrs = [("127.0.0.1", BASE + 40 + i) for i in range(n)]
    boot0 = time.monotonic()
    best = best_recv = float("inf")
    count = 0
    for run in range(6):
        cpu = 0.0
        cpu_recv = 0.0
        count = 0
        for r in range(args.rounds):
            # the vehicle's clock runs with the wall's (another rate would be a fault)
            boot = 1000 + round((time.monotonic() - boot0) * 1000)
            grams = [datagram(sysid(i), (2 * r) % 254, boot, geo, 20.0 * r) for i in range(n)]
            for g, a in zip(grams, addrs, strict=True):
                out.sendto(g, a)
            time.sleep(0.005)
            c0 = time.process_time()
            bridge.poll(0.0)
            cpu += time.process_time() - c0
            count += n
            traffic.clear()
            for g, a in zip(grams, addrs, strict=True):  # the sockets alone, for scale
                out.sendto(g, a)
            time.sleep(0.005)
            c0 = time.process_time()
            for s in sessions:
                s.ch.transport.recv()
            cpu_recv += time.process_time() - c0
        if run:  # the first locks every link: not the steady state
            best, best_recv = min(best, cpu / count), min(best_recv, cpu_recv / count)
    made = states[0]
    assert made == 6 * args.rounds * n, f"{made} states made of {6 * args.rounds * n} sent"
    print(f"case=intake vehicles={n} datagrams={count} us_per_datagram={best * 1e6:.1f}")
    print(f"case=recv vehicles={n} datagrams={count} us_per_datagram={best_recv * 1e6:.1f}")
    bridge.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
