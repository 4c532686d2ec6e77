"""The safety envelope's cost in flight: what ``phantom fly`` pays each tick (10 Hz) to
watch a team's separation and its margins to the fence and the altitude band.

    python bench/safety_bench.py [--vehicles N,N,...]

For each team size, the paper mission's envelope (separation_min, the band, a 4-edge
fence) and N vehicles on a grid over the fence (jittered) at one altitude, airborne, in the run: one
:meth:`mission.flight.safety.SafetyWatch.watch` call, as a tick makes it. Prints
``case=safety vehicles=<n> us_per_tick=<u> pct_of_core_at_10hz=<p>``: CPU microseconds a
call, the best of five runs, and what that is at ten ticks a second.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mission.flight.safety import SafetyWatch
from mission.loader import load


def per_call(watch: SafetyWatch, ids: list[str], pos: np.ndarray, agl: np.ndarray,
             calls: int) -> float:
    best = float("inf")
    for _ in range(5):
        t0 = time.process_time()
        for k in range(calls):
            watch.watch(float(k), "run", ids, pos, agl)
        best = min(best, (time.process_time() - t0) / calls)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", default="4,64,256,1024")
    args = ap.parse_args()
    env = load("paper").safety
    rng = np.random.default_rng(7)
    for n in (int(v) for v in args.vehicles.split(",")):
        side = int(np.ceil(np.sqrt(n)))  # a grid, jittered: never closer than 50 m
        gx, gy = np.meshgrid(np.linspace(0.0, 27000.0, side), np.linspace(-1000.0, 21000.0, side))
        pos = np.column_stack([gx.ravel()[:n], gy.ravel()[:n], np.full(n, 1000.0)])
        pos[:, :2] += rng.uniform(-20.0, 20.0, (n, 2))
        ids = [f"U{i + 1}" for i in range(n)]
        agl = np.full(n, 1000.0)
        watch = SafetyWatch(env)
        us = 1e6 * per_call(watch, ids, pos, agl, max(3, 4000 // n))
        assert watch.breach is None, watch.breach
        print(f"case=safety vehicles={n} us_per_tick={us:.1f} "
              f"pct_of_core_at_10hz={us * 10 / 1e4:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
