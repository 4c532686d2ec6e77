"""What a SIGKILL of ``phantom fly`` loses of its flight log, by team size.

    python bench/log_kill_bench.py [--vehicles 16 64 256] [--after S] [--port-base P]

For each size: a generated mission, ``phantom sim`` and ``phantom fly`` at 1x over
loopback, SIGKILL of the flight ``--after`` seconds into the run; prints
``case=kill<n> vehicles=<n> lost_s=<worst> mean_lost_s=<mean> log_mb=<size>``, where
lost is the wall time between the kill and each vehicle's last recorded state.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from logs.reader import LogReader  # noqa: E402
from mission.synthetic import mission_text  # noqa: E402


def case(n: int, after: float, base: int) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        mission, out = Path(tmp) / f"m{n}.toml", Path(tmp) / f"k{n}.mcap"
        mission.write_text(mission_text(n, seed=1))
        sim = subprocess.Popen([sys.executable, "-m", "mission.cli", "sim", str(mission),
                                "--port-base", str(base)], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
        try:
            for line in sim.stdout:
                if line.startswith("sim: running"):
                    break
            fly = subprocess.Popen([sys.executable, "-m", "mission.cli", "fly", str(mission),
                                    "--quiet", "--port-base", str(base), "--out", str(out)],
                                   cwd=ROOT, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)
            deadline = time.monotonic() + 120
            started = None
            while time.monotonic() < deadline:
                time.sleep(0.2)
                if started is None and out.exists():
                    try:
                        next(LogReader(out).messages(["/flight"]))
                        started = time.monotonic()
                    except (StopIteration, Exception):
                        pass
                if started is not None and time.monotonic() - started >= after:
                    break
            fly.send_signal(signal.SIGKILL)
            killed = time.time()
            fly.wait(10)
        finally:
            sim.send_signal(signal.SIGTERM)
            sim.wait(20)
        log = LogReader(out)
        start = next(m for _, _, m in log.messages(["/flight"]))
        t_kill = (killed - start["start_unix"]) * start["speedup"]
        last: dict[str, float] = {}
        for topic, _, m in log.messages([f"/vehicle/U{i + 1}/state" for i in range(n)]):
            last[topic] = max(last.get(topic, -1e9), m["t"])
        lost = [t_kill - last.get(f"/vehicle/U{i + 1}/state", 0.0) for i in range(n)]
        return (f"case=kill{n} vehicles={n} lost_s={max(lost):.2f} "
                f"mean_lost_s={sum(lost) / n:.2f} log_mb={out.stat().st_size / 1e6:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="*", default=[16, 64, 256])
    ap.add_argument("--after", type=float, default=10.0)
    ap.add_argument("--port-base", type=int, default=51540)
    args = ap.parse_args()
    for n in args.vehicles:
        print(case(n, args.after, args.port_base), flush=True)


if __name__ == "__main__":
    main()
