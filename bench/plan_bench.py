"""Planner speed: planned mission seconds per wall-clock second, one core.

    python bench/plan_bench.py [--repeat R]

Prints ``case=<name> n_uav=<N> realtime_factor=<x>`` per case: the built-in ``paper``
mission and generated missions with N = 16, 128, 1024 radar-UAV pairs. The compiled
kernel is warmed up first (its compilation is cached, not timed); each figure is the
best of R runs.
"""

from __future__ import annotations

import argparse
import time

import planner
from mission.loader import load, parse
from mission.synthetic import mission_text


def _rate(problem: planner.Problem, repeat: int) -> tuple[float, planner.Plan]:
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = planner.plan(problem)
        best = min(best, time.perf_counter() - t0)
    assert result is not None
    return result.t_end / best, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cases = [("paper", load("paper"))]
    for n in (16, 128, 1024):
        cases.append((f"synthetic{n}", parse(mission_text(n), f"<synthetic {n}>")))
    planner.plan(cases[0][1].problem())  # warm the compiled kernel
    for name, mission in cases:
        repeat = args.repeat if len(mission.uavs) < 1024 else 1
        rate, result = _rate(mission.problem(), repeat)
        print(f"case={name} n_uav={len(mission.uavs)} realtime_factor={rate:.0f} "
              f"planned_s={result.t_end:.1f} stop={result.stop.kind if result.stop else '-'} "
              f"los_dev_m={result.los_deviation():.2e}", flush=True)


if __name__ == "__main__":
    main()
