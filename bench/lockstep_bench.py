"""``phantom demo`` in lockstep and in real time, alone and beside a busy process.

    python bench/lockstep_bench.py [MISSION] [--runs N]

prints, per run, ``case=<lockstep|realtime>[+hog] mission=<m> wall_s=<s> exit=<e>
rate_kept_pct=<r> worst_tracking_m=<w>``, and for lockstep whether every run's summary
(tracking, coherence, echoes, counts) was the same: ``case=lockstep_summaries same=<yes|no>``.
Real time at 10x is the baseline beside it (the demo as it flew before lockstep).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def demo(mission: str, out: Path, lockstep: bool) -> tuple[float, subprocess.CompletedProcess]:
    cmd = [sys.executable, "-m", "mission.cli", "demo", mission, "--quiet", "--out", str(out)]
    if lockstep:
        cmd.append("--lockstep")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    return time.perf_counter() - t0, res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?", default="paper")
    ap.add_argument("--runs", type=int, default=2, help="runs of each case (default 2)")
    args = ap.parse_args()
    summaries = set()
    with tempfile.TemporaryDirectory() as tmp:
        k = 0
        for hog_on in (False, True):
            for lockstep in (True, False):
                for _ in range(args.runs):
                    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) \
                        if hog_on else None
                    try:
                        k += 1
                        wall, res = demo(args.mission, Path(tmp) / f"f{k}.mcap", lockstep)
                    finally:
                        if hog is not None:
                            hog.kill()
                            hog.wait()
                    kept = re.search(r"setpoint rate kept (\d+) %", res.stdout)
                    errs = [float(v) for v in re.findall(r"max tracking error ([0-9.]+) m",
                                                         res.stdout)]
                    name = ("lockstep" if lockstep else "realtime") + ("+hog" if hog_on else "")
                    print(f"case={name} mission={args.mission} wall_s={wall:.2f} "
                          f"exit={res.returncode} rate_kept_pct={kept[1] if kept else '-'} "
                          f"worst_tracking_m={max(errs, default=float('nan')):.2f}",
                          flush=True)
                    if lockstep:
                        summaries.add("\n".join(line for line in res.stdout.splitlines()
                                                if not line.startswith("wrote")))
    print(f"case=lockstep_summaries same={'yes' if len(summaries) == 1 else 'no'}")
    return 0 if len(summaries) == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
