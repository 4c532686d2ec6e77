"""``phantom sweep``: designs, variants validated and planned, Parquet rows that resume, and
the same result on a real Dask cluster (scheduler and worker processes on loopback) as on
a local one."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mission import sweep
from planner.limits import TOLERANCE
from tests.conftest import run_cli

pytestmark = pytest.mark.integration


def test_specs_and_designs():
    v = sweep.variation("phantom.heading=0:0.3:0.1")
    assert v.path == ("phantom", "heading") and len(v.values) == 3
    assert sweep.variation("uavs[1].los_fraction=0.2,0.25").path == ("uavs", 1, "los_fraction")
    assert sweep.key_path("phantom.waypoints[0].x") == ("phantom", "waypoints", 0, "x")
    u = sweep.variation("wind.east=uniform(-10,10)")
    n = sweep.variation("wind.north=normal(0,5)")
    cases = sweep.design([v, u, n], samples=16, seed=3)
    assert len(cases) == 3 * 16
    assert cases == sweep.design([v, u, n], samples=16, seed=3)  # seeded, reproducible
    east = sorted(c["wind.east"] for c in cases[:16])
    # a Latin hypercube: one draw in each sixteenth of the range
    assert all(-10 + 20 * k / 16 <= e < -10 + 20 * (k + 1) / 16 for k, e in enumerate(east))
    for bad in ("phantom.heading", "x=uniform(3,1)", "a..b=1", "y=0:1:0"):
        with pytest.raises(sweep.SweepError):
            sweep.variation(bad)


def _rows(out: Path) -> list[dict]:
    """The rows, NaN as None (NaN is no value, and is not equal to itself)."""
    return [{k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items()}
            for r in sweep.read(out).to_pylist()]


def test_a_sweep_plans_every_case_and_an_invalid_one_is_a_row(tmp_path):
    out = tmp_path / "s"
    res = run_cli("sweep", "paper", "--vary", "phantom.heading=0:0.3:0.1",
                  "--vary", "uavs[0].los_fraction=1.5,0.3", "--workers", "1",
                  "--out", str(out))
    assert res.code == 0, res.err
    rows = _rows(out)  # the first case is invalid: the others keep every column
    assert [r["case"] for r in rows] == list(range(6))
    bad = [r for r in rows if r["vary:uavs[0].los_fraction"] == 1.5]
    assert len(bad) == 3 and all(r["outcome"] == "invalid" and "los_fraction" in r["reason"]
                                 for r in bad)
    good = [r for r in rows if r["outcome"] != "invalid"]
    assert all(r["outcome"] == "reached" and r["margin"] >= -TOLERANCE for r in good)
    for r in good:  # every limit's least margin, per vehicle; the tightest is their least
        for who in ("phantom", "U1", "U2", "U3", "U4"):
            per = {lim: r[f"margin:{who}:{lim}"] for lim in
                   ("speed", "turn_rate", "force", "torque", "climb_rate")}
            assert r[f"margin:{who}"] == min(per.values())
            assert per[r[f"limit:{who}"]] == r[f"margin:{who}"]
    assert all(r["margin:phantom:turn_rate"] is not None for r in good)
    # the least separation planned: paper's is U1 and U4's 5 km at the start
    assert all(4000.0 < r["separation"] < 5100.0 for r in good), [r["separation"] for r in good]
    assert all(r["separation"] is None for r in bad)
    assert "feasible (reached the last waypoint): 3 of 6" in res.out
    index = (out / "index.html").read_text()
    assert "6 cases, feasible 50.0 %" in index and "map_0.png" in index
    assert (out / "map_0.png").stat().st_size > 5000
    assert "map_1.png" in index  # the least separation over the same pair of keys
    # resumed: nothing left to do, nothing duplicated
    again = run_cli("sweep", "paper", "--vary", "phantom.heading=0:0.3:0.1",
                    "--vary", "uavs[0].los_fraction=1.5,0.3", "--workers", "1",
                    "--out", str(out), "--resume")
    assert again.code == 0 and "6 cases (6 done before)" in again.out
    assert len(_rows(out)) == 6
    refused = run_cli("sweep", "paper", "--vary", "phantom.heading=0:0.3:0.1",
                      "--out", str(out))
    assert refused.code == 2 and "--resume" in refused.err


def test_fly_flies_each_plan_against_the_vehicle_model(tmp_path):
    """--fly: every feasible case flown in-process (the mission's wind, reported-position
    noise) tracks its plan to within a few metres and holds a coherent track."""
    out = tmp_path / "f"
    res = run_cli("sweep", "paper", "--vary", "phantom.heading=0,0.3",
                  "--vary", "wind.east=-800,-8,0,8", "--fly", "--noise", "0.5", "--workers",
                  "1", "--out", str(out))
    assert res.code == 0, res.err
    rows = _rows(out)
    assert rows[0]["outcome"] == "invalid" and rows[0]["tracking"] is None  # no wind of 800
    rows = [r for r in rows if r["vary:wind.east"] != -800]
    assert len(rows) == 6 and all(r["outcome"] == "reached" for r in rows)
    for r in rows:
        per_uav = [r[f"tracking:U{i}"] for i in range(1, 5)]
        assert r["tracking"] == max(per_uav) and 0.3 < r["tracking"] < 4.0, r
        # 0.5 m of noise at a UAV a tenth of the way out is 5 m at the phantom's range
        assert 0.0 < r["coherence"] < 25.0, r
    assert "flown 6: max tracking error median" in res.out
    assert (out / "flown.png").stat().st_size > 5000
    assert run_cli("sweep", "paper", "--vary", "phantom.heading=0", "--noise", "1",
                   "--out", str(tmp_path / "n")).code == 2  # --noise without --fly


def _free_port() -> int:
    from mavlink_bridge.link import free_tcp_port

    return free_tcp_port("127.0.0.1", 56540)


def test_a_dask_cluster_gives_the_local_result(tmp_path):
    port = _free_port()
    dask = Path(sys.executable).parent / "dask"
    scheduler = subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port",
                                  str(port), "--no-dashboard"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([str(dask), "worker", f"tcp://127.0.0.1:{port}", "--nworkers",
                               "1", "--nthreads", "1", "--no-dashboard", "--host",
                               "127.0.0.1"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        args = ["sweep", "paper", "--vary", "phantom.heading=-0.2:0.2:0.1",
                "--vary", "wind.east=uniform(-10,10)", "--samples", "3", "--seed", "7"]
        # a loaded machine starts dask slowly: a generous margin, not a speed (each try
        # below waits up to 10 s to connect)
        deadline = time.monotonic() + 120
        while True:  # the worker joins the scheduler
            remote = run_cli(*args, "--scheduler", f"tcp://127.0.0.1:{port}",
                             "--out", str(tmp_path / "remote"))
            if remote.code == 0 or time.monotonic() > deadline:
                break
            time.sleep(1)
        assert remote.code == 0, remote.err
        local = run_cli(*args, "--workers", "1", "--out", str(tmp_path / "local"))
        assert local.code == 0, local.err
        a, b = _rows(tmp_path / "remote"), _rows(tmp_path / "local")
        assert len(a) == 12 and a == b
    finally:
        for p in (worker, scheduler):
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def test_design_widens_the_tightest_uav_margin_and_the_result_plans(tmp_path):
    """paper's tightest UAV margin is U4's climb (0.041): the search widens it, and the
    written file (the scenario's text with only those values changed) plans to the goal."""
    import planner
    from mission.loader import load

    out = tmp_path / "better.toml"
    res = run_cli("design", "paper", "--evals", "200", "--out", str(out))
    assert res.code == 0, res.err
    before = float(res.out.split("before: smallest UAV margin ")[1].split(",")[0])
    after = float(res.out.split("after:  smallest UAV margin ")[1].split(",")[0])
    assert after > before + 0.1
    better = load(out)
    result = planner.plan(better.problem())
    assert result.stop.kind == "reached"
    tight = min(m for who, (_, m) in result.tightest().items() if who != "phantom")
    assert abs(tight - after) < 1e-3  # as printed, to 3 decimals
    from mission import simflight

    flown = simflight.fly([better], [result])[0]  # and it flies
    assert max(flown.tracking.values()) < 3.0 and flown.coherence < 8.0
    assert out.read_text().count("\n") == run_cli("scenario", "show", "paper").out.count("\n")
