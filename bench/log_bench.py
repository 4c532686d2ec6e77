"""Recorder and replay speed.

    python bench/log_bench.py [--hours H]

``case=record messages_per_s=<m>``: flight-log messages (vehicle states and raw
MAVLink datagrams, JSON) written through the recorder, chunked and compressed.
``case=replay_rrd_1h_4uav seconds=<s>``: a one-hour, four-vehicle flight log (plan,
states, setpoints, metrics at 10 Hz; raw and decoded MAVLink at flight rates), generated
first, then converted to a Rerun .rrd as ``phantom replay --rrd`` does.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import planner
from logs.flight import FlightWriter
from logs.reader import LogReader
from logs.recorder import Recorder
from logs.rerun_view import open_recording, replay_to_rerun
from logs.topics import write_plan
from mission.loader import load


def record_rate(path: Path, n: int = 200_000) -> float:
    raw = os.urandom(40)
    with Recorder(path) as rec:
        w = FlightWriter(rec)
        t0 = time.perf_counter()
        for k in range(n // 2):
            t = k * 0.01
            w.state("U1", t, 1000.0 + t, 2000.0, 1200.0, 0.5, 100.0)
            w.raw("U1", "in", [t], [raw])
        rate = n / (time.perf_counter() - t0)
    return rate


def hour_log(path: Path, hours: float) -> int:
    """A synthetic flight log of ``hours`` with the paper's four UAVs."""
    m = load("paper")
    far = dataclasses.replace(m.phantom, waypoints=((3e6, 25000.0),))
    m = dataclasses.replace(m, phantom=far, settings=dataclasses.replace(
        m.settings, max_time=hours * 3600.0))
    result = planner.plan(m.problem())
    times, _, uavs = result.samples()
    rng = np.random.default_rng(0)
    gpi = os.urandom(39)
    with Recorder(path) as rec:
        write_plan(rec, m.to_dict(), result)
        w = FlightWriter(rec)
        batch: dict[str, tuple[list[float], list[bytes]]] = {u.id: ([], []) for u in m.uavs}
        for k in range(0, len(times)):
            t = float(times[k])
            errs = {}
            for i, u in enumerate(m.uavs):
                x, y, th, v = (float(a) for a in uavs[k, i, :4])
                ex, ey = rng.normal(0, 1.0, 2)
                alt = float(uavs[k, i, 7])
                w.state(u.id, t, x + ex, y + ey, alt, th, v)
                w.setpoint(u.id, t, x, y, alt, v * np.cos(th), v * np.sin(th), th)
                if k % 5 == 0:  # the Map's copy, twice a second (as a flight writes it)
                    w.fix(u.id, t, 47.4 + y * 1e-5, 8.5 + x * 1e-5, 1700.0)
                stamps, data = batch[u.id]
                for _ in range(3):  # GLOBAL_POSITION_INT, ATTITUDE, setpoint: raw + decoded
                    stamps.append(t)
                    data.append(gpi)
                if k % 5 == 4:  # a flight's raw traffic: a message each half second
                    w.raw(u.id, "in", stamps, data)
                    stamps.clear()
                    data.clear()
                w.mavlink(u.id, t, "in", mavlink.MAVLink_global_position_int_message(
                    int(t * 1000), 474000000, 85000000, 1700000, 1200000, 0, 0, 0, 9000))
                errs[u.id] = float(np.hypot(ex, ey))
            w.metrics(t, errs, float(rng.uniform(1, 5)))
        count = rec.count
    return count


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print(f"case=record messages_per_s={record_rate(tmp / 'r.mcap'):.0f}", flush=True)
        n = hour_log(tmp / "h.mcap", args.hours)
        t0 = time.perf_counter()
        rec = open_recording(str(tmp / "h.rrd"))
        replay_to_rerun(LogReader(tmp / "h.mcap"), rec)
        rec.flush()
        rec.disconnect()
        secs = time.perf_counter() - t0
        size = (tmp / "h.mcap").stat().st_size / 1e6
        print(f"case=replay_rrd_{args.hours:g}h_4uav seconds={secs:.1f} messages={n} "
              f"mcap_mb={size:.0f}", flush=True)


if __name__ == "__main__":
    main()
