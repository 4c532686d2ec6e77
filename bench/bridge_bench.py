"""Bridge speed: setpoint streaming to N simulated vehicles over loopback UDP.

    python bench/bridge_bench.py [--seconds S] [--rate HZ]

The simulator runs in its own process (the other core); this process runs the bridge:
connect, configure, then stream setpoints at the rate for S wall seconds while reading all
telemetry. Prints one line per case:
``case=<name> vehicles=<N> rate_hz=<r> achieved_hz=<a> p99_jitter_ms=<j> cpu_pct=<c>``
where ``achieved_hz`` is setpoints per vehicle per second, ``p99_jitter_ms`` the 99th
percentile of send-time lateness against each vehicle's ideal schedule, and ``cpu_pct``
the bridge process's CPU time over wall time.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mavlink_bridge.bridge import GCS_COMPID, GCS_SYSID, Bridge
from mavlink_bridge.channel import Channel
from mavlink_bridge.clock import Clock
from mavlink_bridge.link import open_transport
from mavlink_bridge.session import VehicleSession
from mavlink_bridge.setpoints import Encoder, Setpoint
from mission.loader import parse
from mission.synthetic import mission_text
from mission.vehicles import sim_config, sysid, vehicle_url
from planner.geodesy import Geodetic

BASE = 31540  # the vehicles send to BASE + i, listen on BASE + 40 + i


def case(n: int, rate: float, seconds: float) -> str:
    text = mission_text(n)
    mission = parse(text, f"<synthetic {n}>")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.toml"
        path.write_text(text)
        sim = subprocess.Popen([sys.executable, "-m", "mission.cli", "sim", str(path),
                                "--port-base", str(BASE)], stdout=subprocess.PIPE, text=True)
        try:
            for line in sim.stdout:
                if line.startswith("sim: running"):
                    break
            return _run(mission, rate, seconds, n)
        finally:
            sim.terminate()
            sim.wait(10)


def _run(mission, rate: float, seconds: float, n: int) -> str:
    geo = Geodetic(mission.origin.lat, mission.origin.lon, mission.origin.alt)
    cfg = sim_config(mission)
    sessions = [VehicleSession(u.id, i, Channel(open_transport(vehicle_url(i, BASE)), GCS_SYSID,
                                                GCS_COMPID, peer_sysid=sysid(i)), sysid(i),
                               geo, Encoder("generic", geo, sysid(i)))
                for i, u in enumerate(mission.uavs)]
    clock = Clock(1.0)
    bridge = Bridge(sessions, clock, rate)
    start = [(v.x, v.y, v.heading, v.speed) for v in cfg.vehicles]

    def reference(i: int, t: float) -> Setpoint:
        x, y, th, v = start[i]
        c, s = math.cos(th), math.sin(th)
        return Setpoint(t, x + v * c * t, y + v * s * t, 1000.0, v * c, v * s, th)

    try:
        clock.start(-1e6)  # as the flight does: before t = 0 the clock paces the handshake
        bridge.wait_heartbeats(30.0)
        bridge.configure(reference)
        bridge.restart_clock(0.0)
        bridge.stream_stats.lateness.clear()
        cpu0, wall0 = time.process_time(), time.monotonic()
        bridge.stream(reference, lambda t: t >= seconds)
        cpu = time.process_time() - cpu0
        wall = time.monotonic() - wall0
    finally:
        bridge.close()
    late = np.array(bridge.stream_stats.lateness)
    achieved = bridge.stream_stats.sent / n / wall
    lost = sum(s.lost for s in sessions)
    return (f"case=stream{n} vehicles={n} rate_hz={rate:g} achieved_hz={achieved:.2f} "
            f"p99_jitter_ms={np.percentile(late, 99) * 1e3:.2f} cpu_pct={100 * cpu / wall:.1f}"
            f" lost={lost}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--vehicles", type=int, nargs="*", default=[4, 64, 256])
    args = ap.parse_args()
    for n in args.vehicles:
        print(case(n, args.rate, args.seconds), flush=True)


if __name__ == "__main__":
    main()
