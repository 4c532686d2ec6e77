"""Fly `paper` through a lossy link again and again: the set-up of
tests/test_flight.py's loss-and-jitter test (20 % of datagrams lost each way, the rest
100 +/- 50 ms late, so reordered, at 5x), one flight per seed of the impairment, and print
each flight's exit status and every UAV's worst tracking error (the test's tolerance:
15 m). A CPU-bound process beside it (``--hog``) stands in for a loaded CI machine.

    python bench/lossy_bench.py [--flights 10] [--seed 300] [--hog] [--port-base 37740]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.flightkit import LossyLink, Sim, fly  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=10)
    ap.add_argument("--seed", type=int, default=300)
    ap.add_argument("--hog", action="store_true", help="a busy process beside the flights")
    ap.add_argument("--port-base", type=int, default=37740)
    args = ap.parse_args()
    sim_base, bridge_base = args.port_base, args.port_base + 1000
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.hog else None
    worst = 0.0
    failed = 0
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(args.flights):
                out = Path(tmp) / f"f{k}.mcap"
                with Sim("--speedup", "5", "--port-base", str(sim_base)) as sim, \
                        LossyLink(4, sim_base, bridge_base, loss=0.2, delay=0.1, jitter=0.05,
                                  seed=args.seed + k):
                    res = fly("--speedup", "5", "--port-base", str(bridge_base),
                              "--track-tolerance", "15", "--out", str(out), timeout=240)
                    sim.stop()
                errs = [float(v) for v in re.findall(r"max tracking error ([0-9.]+) m",
                                                     res.stdout)]
                worst = max([worst, *errs])
                failed += res.returncode != 0
                print(f"case=lossy seed={args.seed + k} exit={res.returncode} tracking_m="
                      + ",".join(f"{e:.2f}" for e in errs), flush=True)
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    print(f"flights={args.flights} failed={failed} worst_tracking_m={worst:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
