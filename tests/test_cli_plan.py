"""``phantom plan``: the MCAP it writes, read back with the mcap reader, and its summary."""

from __future__ import annotations

import numpy as np

from tests.conftest import run_cli
from tests.flightkit import topics as read

SAMPLE_FIELDS = {"t", "x", "y", "heading", "speed", "turn_rate", "force", "torque", "alt",
                 "climb_rate"}


def test_plan_writes_every_topic(tmp_path, paper_plan):
    out = tmp_path / "paper.mcap"
    res = run_cli("plan", "paper", "--out", str(out))
    assert res.code == 0, res.err
    assert "reached the last waypoint" in res.out and "line-of-sight deviation" in res.out
    assert "tightest limit margin" in res.out and str(out) in res.out
    topics = read(out)
    assert set(topics) >= {"/mission", "/plan/phantom", "/plan/horizon", "/plan/stop",
                           *(f"/plan/uav/U{i}" for i in range(1, 5))}
    assert len(topics["/mission"]) == 1 and topics["/mission"][0][1]["name"] == "paper"
    times, _, uavs = paper_plan.samples()
    ph = topics["/plan/phantom"]
    assert len(ph) == len(times) and set(ph[0][1]) == SAMPLE_FIELDS
    for log_time, msg in ph:
        assert log_time == round(msg["t"] * 1e9)  # log time is mission time in ns
        assert -np.pi < msg["heading"] <= np.pi
    u2 = [m for _, m in topics["/plan/uav/U2"]]
    assert u2[0]["radar"] == "R2" and set(u2[0]) == SAMPLE_FIELDS | {"radar"}
    np.testing.assert_allclose([m["x"] for m in u2], uavs[:, 1, 0])
    horizons = [m for _, m in topics["/plan/horizon"]]
    assert len(horizons) == len(paper_plan.decisions)
    h0 = horizons[0]
    assert h0["mode"] == "goal" and h0["votes"] == {f"U{i}": "goal" for i in range(1, 5)}
    assert set(h0["failures"]) == {"U1", "U2", "U3", "U4"} and h0["dt"] == 1.0
    assert topics["/plan/stop"][0][1]["kind"] == "reached"


def test_stalled_plan_exits_1_and_reports_failures(tmp_path):
    out = tmp_path / "stall.mcap"
    res = run_cli("plan", "tests/missions/stall.toml", "--out", str(out))
    assert res.code == 1 and "max time" in res.out
    horizons = [m for _, m in read(out)["/plan/horizon"]]
    assert all(h["mode"] == "feasible" for h in horizons)
    fail = horizons[0]["failures"]["U1"]
    assert fail["vehicle"] == "U1" and fail["limit"] == "torque" and fail["value"] > 0.04
    res = run_cli("plan", "tests/missions/stall.toml", "--vote", "graded", "--out", str(out))
    assert res.code == 0 and "partial" in res.out


def test_infeasible_mission_is_one_error_line_and_the_log_is_kept(tmp_path):
    text = (tmp_path / "weak.toml")
    src = run_cli("scenario", "show", "paper").out
    text.write_text(src.replace("speed_ratio = 0.25     # v_i/v, constant in flight\n",
                                "speed_ratio = 0.25\n[uavs.limits]\ntorque_max = 0.0001\n",
                                1))
    out = tmp_path / "weak.mcap"
    res = run_cli("plan", str(text), "--out", str(out))
    assert res.code == 2
    err = res.err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in res.err
    assert "no feasible choice" in err[0] and "U1" in err[0] and "torque" in err[0]
    assert read(out)["/plan/stop"][0][1]["kind"] == "infeasible"


def test_unwritable_output_is_one_line(tmp_path):
    res = run_cli("plan", "paper", "--out", str(tmp_path / "missing-dir" / "x" / "o.mcap"))
    assert res.code == 0  # parents are created
    res = run_cli("plan", "paper", "--out", str(tmp_path))
    assert res.code == 2 and "is a directory" in res.err and "Traceback" not in res.err


def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path):
    """``phantom plan paper | head -1``: once its reader is gone the command stops as a
    pipe's writer does (128 + SIGPIPE), with no traceback."""
    import os
    import signal
    import subprocess
    import sys

    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader gone before the first line
    try:
        p = subprocess.run([sys.executable, "-m", "mission.cli", "plan", "paper", "--out",
                            str(tmp_path / "p.mcap")], stdout=write_end,
                           stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert p.returncode == 128 + signal.SIGPIPE
    assert p.stderr == ""
    assert (tmp_path / "p.mcap").exists()  # what was written is kept
