"""The whole flight loop's cost: ``phantom sim`` and ``phantom fly`` (with its log), as a
user runs them, each in its own process.

    python bench/flight_bench.py [--mission paper|N] [--speedup S] [--warmup S]
                                 [--port-base P] [--rate HZ] [--max-time S]

``--mission N`` flies a generated mission of N vehicles (:mod:`mission.synthetic`), planned
over ``--max-time`` mission seconds (300 unless given). Prints
``case=flight mission=<m> vehicles=<n> speedup=<s> rate_hz=<r> fly_cpu_pct=<f>
sim_cpu_pct=<c> rate_kept_pct=<k> log_messages=<m> log_dropped=<d> wall_s=<w>``: each
process's CPU time over wall time from ``--warmup`` wall seconds after the start (imports,
compilation and the set-up are not the loop) to its last second, the share of the
setpoint rate the flight kept, and the link-traffic records its log dropped (the flight's
own summary lines).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK  # utime + stime


def phantom(*args: str, output: int = subprocess.PIPE) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mission.cli", *args], cwd=ROOT,
                            stdout=output, stderr=subprocess.STDOUT, text=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="paper")
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=20.0, help="wall seconds not measured")
    ap.add_argument("--port-base", type=int, default=33540)
    ap.add_argument("--max-time", type=float, default=300.0,
                    help="a generated mission's planned span, mission s")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        mission = args.mission
        if mission.isdigit():
            from mission.synthetic import mission_text
            path = Path(tmp) / f"synthetic{mission}.toml"
            path.write_text(mission_text(int(mission), max_time=args.max_time))
            mission = str(path)
        common = ("--speedup", f"{args.speedup:g}", "--port-base", str(args.port_base))
        # the simulator's output is not read: a pipe left full would stop a large team's
        sim = phantom("sim", mission, *common, output=subprocess.DEVNULL)
        time.sleep(1.0)
        out = Path(tmp) / "flight.mcap"
        start = time.monotonic()
        fly = phantom("fly", mission, *common, "--quiet", "--rate", f"{args.rate:g}",
                      "--out", str(out))
        marks: dict[int, tuple[float, float]] = {}  # pid -> (wall, cpu) at the warm-up
        last: dict[int, tuple[float, float]] = {}
        while fly.poll() is None:
            now = time.monotonic()
            for p in (fly, sim):
                cpu = cpu_seconds(p.pid)
                if cpu is None:
                    continue
                if now - start >= args.warmup and p.pid not in marks:
                    marks[p.pid] = (now, cpu)
                last[p.pid] = (now, cpu)
            time.sleep(0.5)
        wall = time.monotonic() - start
        text = fly.stdout.read() if fly.stdout else ""
        sim.terminate()
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()

        def pct(p: subprocess.Popen) -> float:
            if p.pid not in marks or last[p.pid][0] - marks[p.pid][0] < 5.0:
                return float("nan")  # the flight ended within the warm-up
            (w0, c0), (w1, c1) = marks[p.pid], last[p.pid]
            return 100.0 * (c1 - c0) / (w1 - w0)

        kept = re.search(r"setpoint rate kept (\d+) %", text)
        dropped = re.search(r"log: (\d+) link-traffic records dropped", text)
        team = re.search(r"^  (\d+) vehicles: max tracking error", text, re.M)
        vehicles = [str(k) for k in range(int(team.group(1)))] if team else \
            re.findall(r"^  (U\d+): ", text, re.M)  # a large team's summary: one line
        count = "?"
        if out.exists():
            from logs.reader import LogReader
            count = str(LogReader(out).summary().messages)
        if fly.returncode != 0 or kept is None:
            print(text[-2000:], file=sys.stderr)
        print(f"case=flight mission={args.mission} vehicles={len(set(vehicles)) or '?'} "
              f"speedup={args.speedup:g} rate_hz={args.rate:g} fly_cpu_pct={pct(fly):.1f} "
              f"sim_cpu_pct={pct(sim):.1f} "
              f"rate_kept_pct={kept.group(1) if kept else '?'} log_messages={count} "
              f"log_dropped={dropped.group(1) if dropped else 0} "
              f"wall_s={wall:.0f} exit={fly.returncode}", flush=True)
        return 0 if fly.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
