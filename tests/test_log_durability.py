"""The log that survives: a flight killed (SIGKILL, SIGTERM) mid-write leaves a log the
readers recover, a full disk ends a flight or a plan in one line and keeps what was
written, an impossible output path is refused before anything starts."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from logs.reader import LogReader
from tests.conftest import run_cli
from tests.flightkit import ROOT, Sim, port_base, run_time

pytestmark = pytest.mark.integration  # every test here runs the tool in its own process
SPEEDUP = "20"


def _until_run_time(out: Path, proc: subprocess.Popen, t: float) -> None:
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline and run_time(out) < t:
        time.sleep(0.2)


def _fly_at_10x(base: str, out, output: int) -> subprocess.Popen:
    """``phantom fly paper`` at 10x in the background, its output to ``output``."""
    return subprocess.Popen(
        [sys.executable, "-m", "mission.cli", "fly", "paper", "--quiet", "--speedup", "10",
         "--port-base", base, "--out", str(out)], cwd=ROOT, stdout=output, stderr=output,
        text=True)


@pytest.mark.realtime
def test_killed_flight_leaves_a_recoverable_log(tmp_path):
    """Real time (a crash loses what the wall clock had not flushed), at 10x: fly takes
    58 % of a core and sim 46 % there on a 2-core CI machine (about 2x headroom; realtime
    tests run alone), and the assertion allows a wall second."""
    out = tmp_path / "killed.mcap"
    base = str(port_base())
    with Sim("--speedup", "10", "--port-base", base):
        proc = _fly_at_10x(base, out, subprocess.DEVNULL)
        _until_run_time(out, proc, 20.0)
        proc.send_signal(signal.SIGKILL)
        killed = time.time()
        proc.wait(10)
    log = LogReader(out)
    assert not log.complete
    start = next(m for _, _, m in log.messages(["/flight"]))
    t_kill = (killed - start["start_unix"]) * start["speedup"]
    last = max(m["t"] for _, _, m in log.messages(["/vehicle/U1/state"]))
    assert last > t_kill - 1.0 * start["speedup"]  # at most about a wall second lost
    res = run_cli("log", "info", str(out))
    assert res.code == 0 and "unfinished MCAP" in res.out
    res = run_cli("replay", str(out), "--rrd", str(tmp_path / "k.rrd"))
    assert res.code == 0, res.err


@pytest.mark.realtime
def test_sigterm_closes_the_log(tmp_path):
    """Real time at 10x (about 2x headroom on a 2-core CI machine: fly 58 %, sim 46 % of a
    core); only the close is asserted, not the rate."""
    out = tmp_path / "term.mcap"
    base = str(port_base())
    with Sim("--speedup", "10", "--port-base", base):
        proc = _fly_at_10x(base, out, subprocess.PIPE)
        _until_run_time(out, proc, 10.0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 130 and "Traceback" not in err
    assert LogReader(out).complete


@pytest.mark.realtime
def test_sigkill_at_32_vehicles_loses_at_most_a_second_of_the_log(tmp_path):
    """The log's queue is bounded and drained every tick: at 32 vehicles, a SIGKILL
    loses about a flush interval, not the backlog of a writer that fell behind. Real time
    at 1x. 32, not 64: at 64 fly and sim each take 63-68 % of a core on a 2-core CI
    machine (1.5x headroom); at 32 about half that. bench/ holds the 256-vehicle figures."""
    from mission.synthetic import mission_text

    mission = tmp_path / "m32.toml"
    mission.write_text(mission_text(32, seed=1))
    out = tmp_path / "killed32.mcap"
    base = str(port_base(32))
    with Sim("--port-base", base, mission=str(mission), timeout=60.0):
        proc = subprocess.Popen(
            [sys.executable, "-m", "mission.cli", "fly", str(mission),
             "--port-base", base, "--out", str(out)], cwd=ROOT,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (out.exists() and out.stat().st_size
                                                   > 200_000):
            time.sleep(0.2)
        time.sleep(6.0)  # well into the run
        proc.send_signal(signal.SIGKILL)
        killed = time.time()
        status = proc.communicate(timeout=10)[0].splitlines()
    # not a terminal: a status line every 5 s, and a team this large summarised in it
    runs = [line for line in status if line.startswith("run t=")]
    assert runs and all("32 vehicles, " in r and len(r) < 200 for r in runs), status[-5:]
    assert "32 vehicles, 32 armed, 0 lost, worst U" in runs[-1], runs
    log = LogReader(out)
    start = next(m for _, _, m in log.messages(["/flight"]))
    t_kill = (killed - start["start_unix"]) * start["speedup"]
    for vid in ("U1", "U16", "U32"):
        last = max(m["t"] for _, _, m in log.messages([f"/vehicle/{vid}/state"]))
        assert last > t_kill - 1.0, (vid, t_kill - last)  # speed-up 1: a wall second


def _file_size_limit(limit: int):
    """A child's preexec: writes past ``limit`` bytes fail (EFBIG), like a full disk."""
    import resource

    def pre() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # an error, not a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def test_a_full_disk_during_a_flight_lands_reports_and_keeps_the_log(tmp_path):
    out = tmp_path / "full.mcap"
    base = str(port_base())
    with Sim("--speedup", "10", "--port-base", base, lockstep=True):
        res = subprocess.run(
            [sys.executable, "-m", "mission.cli", "fly", "paper", "--quiet", "--speedup",
             "10", "--port-base", base, "--lockstep", "--out", str(out)], cwd=ROOT,
            capture_output=True, text=True, timeout=120,
            preexec_fn=_file_size_limit(300_000))
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "write failed" in err[0] and "Traceback" not in res.stderr, err
    assert "log write failed" in res.stdout and "max tracking error" in res.stdout  # summary
    info = run_cli("log", "info", str(out))  # readable up to the failure
    assert info.code == 0 and "unfinished MCAP" in info.out, info
    modes = [m for _, _, m in LogReader(out).messages(["/mavlink/U1/out/COMMAND_LONG"])]
    assert modes  # the handshake is in the file


def test_a_full_disk_during_plan_leaves_no_partial_file(tmp_path):
    out = tmp_path / "p.mcap"
    res = subprocess.run([sys.executable, "-m", "mission.cli", "plan", "paper", "--out",
                          str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         preexec_fn=_file_size_limit(20_000))
    assert res.returncode == 2 and "write failed" in res.stderr, res
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert list(tmp_path.iterdir()) == []


def test_an_output_under_a_file_is_one_line(tmp_path):
    parent = tmp_path / "afile"
    parent.write_text("x")
    for cmd in (["plan", "paper"], ["fly", "paper", "--heartbeat-timeout", "1"]):
        res = run_cli(*cmd, "--out", str(parent / "x.mcap"))
        assert res.code == 2 and "cannot create its folder" in res.err, res
        assert len(res.err.strip().splitlines()) == 1
