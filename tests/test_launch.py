"""Flights from the ground against the built-in simulator, over loopback UDP: preflight,
launch, join-up, run and recovery, and each way a launch can fail. In lockstep, but for
the loss of a vehicle (silence is wall time: at 10x) and the ground-station test."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from mission import scenarios
from tests.flightkit import ROOT, Sim, lockstep_flight, port_base, topics

pytestmark = pytest.mark.integration
SPEEDUP = "10"
# plane to a nearer waypoint: every phase from the ground in full, then an 18 s run
PLANE = str(ROOT / "tests" / "missions" / "plane-short.toml")
ARDUPLANE_LOITER = 12
PX4_HOLD = (4, 3)  # AUTO.LOITER


def _last_mode(log: dict, vid: str) -> tuple[int, int] | None:
    """The mode (param2, param3) the vehicle last accepted by DO_SET_MODE (176)."""
    sent = [m for _, m in log[f"/mavlink/{vid}/out/COMMAND_LONG"] if m["command"] == 176]
    acks = [m for _, m in log[f"/mavlink/{vid}/in/COMMAND_ACK"] if m["command"] == 176]
    return (int(sent[-1]["param2"]), int(sent[-1]["param3"])) \
        if acks and acks[-1]["result"] == 0 else None


def _events(log: dict) -> list[str]:
    return [m["message"] for _, m in log["/log"]]


@pytest.mark.parametrize("profile", ["ardupilot", "generic", "px4"])
def test_from_the_ground_through_every_phase(profile, tmp_path):
    out = tmp_path / "f.mcap"
    flavour = "px4" if profile == "px4" else "ardupilot"
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--profile", profile,
                             "--track-tolerance", "10", "--out", str(out), mission=PLANE,
                             sim_args=("--speedup", SPEEDUP, "--ready-after", "3",
                                       "--flavour", flavour))
    assert res.returncode == 0, res.stdout + res.stderr
    text = res.stdout
    assert "gate timing spread" in text
    spread = float(text.split("gate timing spread ")[1].split(" s")[0])
    assert spread <= 0.5
    for vid in ("U1", "U2", "U3", "U4"):
        err = float(text.split(f"{vid}: max tracking error ")[1].split(" m")[0])
        assert err <= 10.0, (vid, err)
    log = topics(out)
    events = _events(log)
    order = [next(i for i, e in enumerate(events) if e.startswith(p))
             for p in ("preflight:", "launch: arming", "launch: taking off", "join-up:",
                       "gate:", "recovery:")]
    assert order == sorted(order), events
    assert any("Takeoff to 60m" in e for e in events)  # the autopilot's own STATUSTEXT
    # every vehicle ends in LOITER, as the recovery phase asked
    loiter = PX4_HOLD if profile == "px4" else (ARDUPLANE_LOITER, 0)
    assert all(_last_mode(log, v) == loiter for v in ("U1", "U2", "U3", "U4"))
    if profile == "px4":  # took off on NAV_TAKEOFF (22), to 60 m above home (AMSL)
        first = log["/mavlink/U1/in/GLOBAL_POSITION_INT"][0][1]
        takeoff = [m for _, m in log["/mavlink/U1/out/COMMAND_LONG"] if m["command"] == 22]
        home_amsl = (first["alt"] - first["relative_alt"]) * 1e-3
        assert len(takeoff) == 1 and abs(takeoff[0]["param7"] - home_amsl - 60.0) < 0.5
    # the run's clock starts at the gates: states from 0 to the waypoint
    states = [m for _, m in log["/vehicle/U1/state"]]
    assert -0.5 < states[0]["t"] < 1.0 and states[-1]["t"] > 17.0
    # on the ground every vehicle stood at its home: the first positions are on the ground
    first = log["/mavlink/U1/in/GLOBAL_POSITION_INT"][0][1]
    assert abs(first["relative_alt"]) < 1000  # mm


def _mission_with(tmp_path, **launch: str) -> str:
    text = scenarios.text("plane")
    extra = "".join(f"{k} = {v}\n" for k, v in launch.items())
    text = text.replace("[launch]\n", "[launch]\n" + extra)
    path = tmp_path / "m.toml"
    path.write_text(text)
    return str(path)


def test_a_vehicle_never_ready_fails_with_its_reason(tmp_path):
    mission = _mission_with(tmp_path, ready_timeout="5.0")
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(tmp_path / "f.mcap"),
                             mission=mission,
                             sim_args=("--speedup", SPEEDUP, "--ready-after", "1000"))
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "not ready to arm (pre-arm checks) within 5 s" in err[0], err
    assert (tmp_path / "f.mcap").exists()


def test_arming_refused_is_retried_then_fails_with_the_autopilots_reason(tmp_path):
    mission = _mission_with(tmp_path, ready_timeout="20.0")
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(tmp_path / "f.mcap"),
                             mission=mission, sim_args=("--speedup", SPEEDUP, "--refuse-arm",
                                                        "Throttle too high"))
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "arming refused" in err[0], err
    assert "Arm: Throttle too high" in err[0]
    log = topics(tmp_path / "f.mcap")
    arms = [m for _, m in log["/mavlink/U1/out/COMMAND_LONG"] if m["command"] == 400]
    assert len(arms) >= 3  # retried (every 2 s of mission time, 0.5 s of wall time at least)
    assert len(arms) == 4  # in lockstep, exactly: at 0, 0.5, 1 and 1.5 s of (virtual) wall


def _interruptible() -> None:
    """Ctrl-C as a terminal sends it: a test run in the background (a shell's ``&``, a CI
    runner) ignores SIGINT, and a child would inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _fly_process(*args: str, mission: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mission.cli", "fly", mission, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=_interruptible)


def _wait_for_line(proc: subprocess.Popen, prefix: str, timeout: float = 90.0) -> list[str]:
    seen: list[str] = []
    deadline = time.monotonic() + timeout
    for line in proc.stdout:
        seen.append(line)
        if line.startswith(prefix):
            return seen
        if time.monotonic() > deadline:
            break
    raise AssertionError(f"no line {prefix!r} in: {''.join(seen)[-2000:]}")


@pytest.mark.realtime
def test_a_vehicle_lost_during_the_join_up_fails_and_the_others_loiter(tmp_path):
    base = str(port_base())
    out = tmp_path / "f.mcap"
    with Sim("--speedup", SPEEDUP, "--port-base", base, "--vehicles", "U2",
             mission="plane") as lone, \
            Sim("--speedup", SPEEDUP, "--port-base", base, "--vehicles", "U1,U3,U4",
                mission="plane"):
        proc = _fly_process("--speedup", SPEEDUP, "--port-base", base, "--out", str(out),
                            mission="plane")
        try:
            _wait_for_line(proc, "join-up: the team")
            lone.kill()
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 2, stdout + stderr
    assert "U2" in stderr and "lost" in stderr, stderr
    log = topics(out)
    assert any(e.startswith("recovery: U1, U3, U4 in LOITER") for e in _events(log)), \
        _events(log)
    assert all(_last_mode(log, v) == (ARDUPLANE_LOITER, 0) for v in ("U1", "U3", "U4"))


def test_an_abort_during_the_run_sends_every_vehicle_to_loiter(tmp_path):
    base = str(port_base())
    out = tmp_path / "f.mcap"
    # the whole plane mission: its run (84 s) outlasts the few wall seconds the signal may
    # take to be sent on a loaded machine, in lockstep too
    with Sim("--speedup", SPEEDUP, "--port-base", base, mission="plane", lockstep=True):
        proc = _fly_process("--speedup", SPEEDUP, "--port-base", base, "--out", str(out),
                            "--lockstep", mission="plane")
        try:
            _wait_for_line(proc, "gate:")  # the run starts: interrupted at once
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 130, stdout + stderr
    log = topics(out)
    assert any(e.startswith("recovery: U1, U2, U3, U4 in LOITER") for e in _events(log))
    assert all(_last_mode(log, v) == (ARDUPLANE_LOITER, 0) for v in ("U1", "U2", "U3", "U4"))


def test_the_px4_sim_disarms_when_idle_and_takes_off_on_nav_takeoff():
    from pymavlink import mavutil

    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--speedup", SPEEDUP, "--flavour",
             "px4", mission="plane"):
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=255)
        hb = gcs.wait_heartbeat(timeout=5)
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert (hb.custom_mode >> 16 & 0xFF, hb.custom_mode >> 24) == PX4_HOLD

        def command(cmd: int, *params: float) -> int:
            gcs.mav.command_long_send(1, 1, cmd, 0, *params)
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                                 condition=f"COMMAND_ACK.command == {cmd}")
            return ack.result

        nan = float("nan")
        # disarmed: accepted, AUTO.TAKEOFF, waiting for the arm (as PX4 SIH answers); then
        # back to Hold, where an arm without a take-off times out
        assert command(22, 0, 0, 0, nan, nan, nan, 600.0) == 0
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3,
                            condition="HEARTBEAT.get_srcSystem() == 1")
        assert (hb.custom_mode >> 16 & 0xFF, hb.custom_mode >> 24) == (4, 2)
        assert not gcs.motors_armed()
        assert command(176, 1, 4, 3, 0, 0, 0, 0) == 0
        assert command(400, 1, 0, 0, 0, 0, 0, 0) == 0
        text = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=3,
                              condition="'auto preflight' in STATUSTEXT.text")
        assert text is not None  # 10 s (1 s of wall time at 10x) armed on the ground
        gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
        assert not gcs.motors_armed()
        pos = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
        home = (pos.alt - pos.relative_alt) / 1000
        assert command(400, 1, 0, 0, 0, 0, 0, 0) == 0
        assert command(22, 0, 0, 0, nan, nan, nan, home + 40.0) == 0
        deadline = time.monotonic() + 10
        modes, rel = set(), 0.0
        while time.monotonic() < deadline and rel < 39.0:
            m = gcs.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"], blocking=True,
                               timeout=1)
            if m is not None and m.get_type() == "HEARTBEAT":
                modes.add((m.custom_mode >> 16 & 0xFF, m.custom_mode >> 24))
            elif m is not None:
                rel = m.relative_alt / 1000
        assert (4, 2) in modes and rel >= 39.0  # AUTO.TAKEOFF, climbed to 40 m
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if (m.custom_mode >> 16 & 0xFF, m.custom_mode >> 24) == PX4_HOLD:
                break
        assert (m.custom_mode >> 16 & 0xFF, m.custom_mode >> 24) == PX4_HOLD
        assert gcs.motors_armed()
        gcs.close()
