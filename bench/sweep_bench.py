"""Sweep throughput: paper's phantom heading x waypoint, planned on a local Dask cluster
of 1 and of 2 worker processes; prints cases per second (each validated and planned),
the wall time of the sweep, and the scaling efficiency from 1 to 2 workers; first, the
planning alone in this process (planner.batch.plan_many on the validated missions, one
core), against planning each mission alone (planner.plan).

    python bench/sweep_bench.py [CASES]   (default 2,000; issue 12's target sweep is 10,000)
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission import sweep  # noqa: E402
from mission.loader import read_source  # noqa: E402


def _problems(text: str, file: str, cases: list) -> list:
    import tomllib

    base = tomllib.loads(text)
    return [sweep.variant(base, file, values).problem() for _, values in cases]


def _plan_timed(text: str, file: str, cases: list) -> tuple[float, float, int]:
    """In a worker process: validate ``cases``, then plan them together, timed (unix s)."""
    from planner import batch, kernel

    problems = _problems(text, file, cases)
    kernel.warm()
    batch.plan_many(problems[:4])
    t0 = time.time()
    batch.plan_many(problems)
    return t0, time.time(), len(problems)


def planning(text: str, file: str, cases: list) -> None:
    """Planning alone, validation excluded: one core, then two processes at once; and
    planning each mission alone (planner.plan) on one core."""
    from concurrent.futures import ProcessPoolExecutor

    import planner

    t0, t1, n = _plan_timed(text, file, cases)
    one = n / (t1 - t0)
    with ProcessPoolExecutor(2) as pool:
        runs = list(pool.map(_plan_timed, [text] * 2, [file] * 2,
                             [cases[0::2], cases[1::2]]))
    two = sum(r[2] for r in runs) / (max(r[1] for r in runs) - min(r[0] for r in runs))
    problems = _problems(text, file, cases[:100])
    t0 = time.perf_counter()
    for p in problems:
        planner.plan(p)
    alone = len(problems) / (time.perf_counter() - t0)
    print(f"case=paper_planning missions={n} batch_1_core_per_s={one:.0f} "
          f"batch_2_cores_per_s={two:.0f} alone_1_core_per_s={alone:.0f}")


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    side = max(int(math.sqrt(n)), 1)
    text, file = read_source("paper")
    variations = [sweep.variation(f"phantom.heading=0:0.5:{0.5 / side}"),
                  sweep.variation(f"phantom.waypoints[0].x=50000:70000:{20000 / side}")]
    cases = list(enumerate(sweep.design(variations, 1)))[:n]
    planning(text, file, cases[:1440])
    rates = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            rows = sweep.run(text, file, cases, Path(tmp), workers=workers)
            wall = time.perf_counter() - t0
        rates[workers] = rows / wall
        print(f"case=paper_heading_x_waypoint cases={rows} workers={workers} "
              f"wall_s={wall:.1f} cases_per_s={rows / wall:.0f} (cluster start included)")
    print(f"scaling_1_to_2={rates[2] / (2 * rates[1]):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
