"""Fly the built-in `windy` scenario with 15 m/s of wind from each of 8 directions against
the built-in simulator, and print each flight's figures: exit status, worst tracking error,
the echoes' 3-D coherence spread, the worst elevation error and the resolution-cell verdict.

    python bench/windy_bench.py [--speedup 10] [--port-base 52600] [--speed 15]

Targets (issue 11): every flight exit 0, tracking <= 10 m, 3-D spread <= 25 m.
"""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys
import tempfile
from pathlib import Path


def fly(wind: tuple[float, float], speedup: float, port_base: int, out: Path) -> dict:
    cmd = [sys.executable, "-m", "mission.cli", "demo", "windy",
           f"--wind={wind[0]:.3f},{wind[1]:.3f}", "--speedup", str(speedup), "--port-base",
           str(port_base), "--out", str(out), "--quiet"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    text = res.stdout + res.stderr
    tracking = [float(v) for v in re.findall(r"max tracking error ([0-9.]+) m", text)]
    spread = re.search(r"max 3-D coherence spread ([0-9.]+) m", text)
    angles = re.findall(r"R\d ([0-9.]+)/([0-9.]+)", text)
    cell = re.search(r"one resolution cell for every radar: (.*)", text)
    return {"code": res.returncode, "tracking": max(tracking, default=math.nan),
            "spread": float(spread.group(1)) if spread else math.nan,
            "elevation": max((float(e) for _, e in angles), default=math.nan),
            "cell": cell.group(1) if cell else "-", "tail": text.strip().splitlines()[-3:]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--port-base", type=int, default=52600)
    p.add_argument("--speed", type=float, default=15.0, help="wind speed, m/s")
    args = p.parse_args()
    ok = True
    print(f"windy, {args.speed:g} m/s of wind, built-in simulator at {args.speedup:g}x")
    print(f"{'from':>5} {'wind E,N':>13} {'exit':>4} {'track m':>8} {'3-D m':>7} "
          f"{'elev mrad':>9}  one cell")
    with tempfile.TemporaryDirectory() as tmp:
        for k, frm in enumerate(range(0, 360, 45)):
            away = math.radians(frm) + math.pi
            wind = (args.speed * math.sin(away), args.speed * math.cos(away))
            r = fly(wind, args.speedup, args.port_base + 100 * k, Path(tmp) / f"w{frm}.mcap")
            good = r["code"] == 0 and r["tracking"] <= 10.0 and r["spread"] <= 25.0
            ok &= good
            print(f"{frm:>4}° {wind[0]:6.1f},{wind[1]:6.1f} {r['code']:>4} "
                  f"{r['tracking']:8.2f} {r['spread']:7.2f} {r['elevation']:9.2f}  "
                  f"{r['cell']}" + ("" if good else "  <- " + " / ".join(r["tail"])))
    print("targets met" if ok else "TARGETS NOT MET")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
