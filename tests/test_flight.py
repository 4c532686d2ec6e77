"""Flights over real loopback UDP, simulators in their own processes.

Flights that test what the bridge does fly in lockstep (the simulator steps only when the
bridge has answered): the same flight on any machine, however loaded. Flights that test
real time itself (the loss of a vehicle, a lossy and late link, a simulator at another
speed-up) run at speed-ups the machine holds with a margin, each stated where it runs.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading
import time

import pytest

from tests.flightkit import (
    ROOT,
    SHORT,
    LossyLink,
    Sim,
    fly,
    lockstep_flight,
    port_base,
    run_time,
    summary_value,
    topics,
)

pytestmark = pytest.mark.integration
SPEEDUP = "10"
UAVS = ("U1", "U2", "U3", "U4")


def _compared(path) -> dict:
    """What two runs of one flight must share bit for bit: every state, setpoint, metric
    and planned sample, as logged."""
    log = topics(path)
    return {k: log[k] for k in log if k.startswith(("/vehicle/", "/metrics", "/plan/"))}


def test_paper_flight_tracks_and_stays_coherent(tmp_path):
    out = tmp_path / "flight.mcap"
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(out))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "limits respected" in res.stdout and "acknowledged" in res.stdout
    kept = float(res.stdout.split("setpoint rate kept ")[1].split(" %")[0])
    assert kept >= 95.0, res.stdout
    log = topics(out)
    assert log["/flight"][0][1]["lockstep"] is True
    metrics = [m for _, m in log["/metrics"]]
    assert len(metrics) > 500
    worst = max(max(m["tracking_error"].values()) for m in metrics)
    spread = max(m["coherence_spread"] for m in metrics if m["coherence_spread"] is not None)
    assert worst <= 5.0, worst
    assert spread <= 25.0, spread
    for uid in UAVS:
        states = [m for _, m in log[f"/vehicle/{uid}/state"]]
        sps = [m for _, m in log[f"/vehicle/{uid}/setpoint"]]
        assert set(states[0]) == {"t", "x", "y", "alt", "heading", "speed"}
        assert set(sps[0]) == {"t", "x", "y", "alt", "vx", "vy", "heading"}
        # every t on the plan's clock: 0 to the waypoint time, 10 Hz, in order
        assert -0.5 < states[0]["t"] < 1.0 and 87.0 < states[-1]["t"] < 89.5
        assert all(b["t"] >= a["t"] for a, b in itertools.pairwise(states))
        assert abs(len(sps) - 881) < 30
    plan_t = [m["t"] for _, m in log["/plan/uav/U1"]]
    assert plan_t[0] == 0.0 and plan_t[-1] >= 88.0
    assert any("armed" in m["message"] or "connected" in m["message"] for _, m in log["/log"])


def test_a_lockstep_flight_is_the_same_beside_a_cpu_hog(tmp_path):
    """Lockstep: one flight, then the same again with a core kept busy by another process
    (and the other tests running): every state, setpoint, metric and planned sample is
    the same, bit for bit, and so is the summary."""
    out, again = tmp_path / "flight.mcap", tmp_path / "again.mcap"
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(out), mission=SHORT)
    assert res.returncode == 0, res.stdout + res.stderr
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        res2, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(again), mission=SHORT)
    finally:
        hog.kill()
        hog.wait(5)
    assert res2.returncode == 0, res2.stdout + res2.stderr
    summary = [line for line in res.stdout.splitlines() if not line.startswith("wrote")]
    assert summary == [line for line in res2.stdout.splitlines()
                       if not line.startswith("wrote")]
    first, second = _compared(out), _compared(again)
    assert first.keys() == second.keys()
    for topic in first:
        assert first[topic] == second[topic], topic


@pytest.mark.parametrize("profile", ["px4", "ardupilot"])
def test_the_other_profiles_fly_the_paper_mission(profile, tmp_path):
    flavour = "px4" if profile == "px4" else "ardupilot"
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--profile", profile,
                             # the ardupilot profile's outer loop is tuned for ArduPlane-sized
                             # vehicles (22 m/s); the paper's 100 m/s UAVs track within 10-20 m
                             "--track-tolerance", "15" if profile == "px4" else "25",
                             "--out", str(tmp_path / "f.mcap"),
                             sim_args=("--speedup", SPEEDUP, "--flavour", flavour))
    assert res.returncode == 0, res.stdout + res.stderr
    log = topics(tmp_path / "f.mcap")
    sent = {t.rsplit("/", 1)[1] for t in log if t.startswith("/mavlink/U1/out/")}
    if profile == "px4":
        assert "SET_POSITION_TARGET_GLOBAL_INT" in sent
        modes = [m["custom_mode"] for _, m in log["/mavlink/U1/in/HEARTBEAT"]]
        assert (6 << 16) in modes  # OFFBOARD
    else:
        assert {"COMMAND_INT", "COMMAND_LONG"} <= sent  # reposition, change speed
        assert "SET_POSITION_TARGET_GLOBAL_INT" not in sent


def test_a_vehicle_that_never_answers_is_one_clear_error(tmp_path):
    base = port_base()
    res = fly("--port-base", str(base), "--heartbeat-timeout", "1", "--out",
              str(tmp_path / "x.mcap"))
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in res.stderr
    assert "U1" in err[0] and f"udpin:127.0.0.1:{base}" in err[0] and "no heartbeat" in err[0]


@pytest.mark.realtime
def test_a_vehicle_killed_mid_flight_is_declared_lost(tmp_path):
    """Real time (the loss of a vehicle is silence in wall time), at 10x: the loss window
    is 0.3 s of wall time there, and the kill waits for the run's 15th second. Headroom,
    measured on a 2-core CI machine (paper at 10x, `phantom sim` and `fly` side by side):
    fly 58 % of a core (startup included), sim 46 %, so about 2x; realtime tests run
    alone."""
    out = tmp_path / "lost.mcap"
    base = str(port_base())
    with Sim("--speedup", SPEEDUP, "--port-base", base, "--vehicles", "U2") as lone, \
            Sim("--speedup", SPEEDUP, "--port-base", base, "--vehicles", "U1,U3,U4") as rest:
        result: dict = {}

        def run() -> None:
            result["res"] = fly("--speedup", SPEEDUP, "--port-base", base, "--out", str(out))
            result["end"] = time.monotonic()

        th = threading.Thread(target=run)
        th.start()
        deadline = time.monotonic() + 60
        while th.is_alive() and time.monotonic() < deadline and run_time(out) < 15:
            time.sleep(0.2)  # the flight is under way
        lone.kill()
        killed = time.monotonic()
        th.join(60)
        rest.stop()
    res = result["res"]
    assert res.returncode == 2, res.stdout + res.stderr
    assert "vehicle U2 lost" in res.stderr and "Traceback" not in res.stderr
    assert result["end"] - killed < 3.0 + 1.5  # lost within 3 s, then a clean shutdown
    assert "lost at t=" in res.stdout  # the report
    log = topics(out)  # the log is complete: a proper MCAP with a summary
    assert any(m["name"] == "U2" and "lost" in m["message"] for _, m in log["/log"])
    assert log["/vehicle/U1/state"][-1][1]["t"] > 15.0


def test_mavutil_sees_sets_mode_arms_and_is_obeyed_only_from_the_gcs():
    from pymavlink import mavutil

    base = port_base()
    # --gcs-sysid restricts the simulator to one ground station (SYSID_ENFORCE); by
    # default it obeys any (tests/test_gcs.py)
    with Sim("--port-base", str(base), "--vehicles", "U1", "--gcs-sysid", "255"):
        stranger = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=42)
        hb = stranger.wait_heartbeat(timeout=5)
        assert hb.type == mavutil.mavlink.MAV_TYPE_FIXED_WING and stranger.flightmode
        stranger.arducopter_arm()
        assert stranger.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.5) is None
        stranger.close()

        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=255)
        gcs.wait_heartbeat(timeout=5)
        gcs.set_mode("GUIDED")
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack.command == 176 and ack.result == 0
        gcs.arducopter_arm()
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack.command == 400 and ack.result == 0
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and not (gcs.motors_armed()
                                                   and gcs.flightmode == "GUIDED"):
            gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        assert gcs.motors_armed() and gcs.flightmode == "GUIDED"
        # message intervals: GLOBAL_POSITION_INT from 4 Hz to 20 Hz
        gcs.mav.command_long_send(1, 1, 511, 0, 33, 50000, 0, 0, 0, 0, 0)
        assert gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3).result == 0
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 1.0:
            if gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5):
                n += 1
        assert 15 <= n <= 25
        gcs.mav.command_long_send(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)  # HOME_POSITION
        assert gcs.recv_match(type="HOME_POSITION", blocking=True, timeout=3) is not None
        gcs.mav.command_long_send(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                             condition="COMMAND_ACK.command == 31000")
        assert ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
        gcs.close()


def test_vehicle_loiters_when_setpoints_stop():
    from pymavlink import mavutil

    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--speedup", SPEEDUP):
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=255)
        gcs.wait_heartbeat(timeout=5)
        gcs.set_mode("GUIDED")
        gcs.arducopter_arm()
        pos = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.3:  # 3 s of setpoints, straight north-east
            gcs.mav.set_position_target_global_int_send(
                0, 1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_INT, 448, pos.lat, pos.lon,
                pos.alt / 1000, 70.7, 70.7, 0, 0, 0, 0, 0.785, 0)
            time.sleep(0.01)
        time.sleep(2.0)  # 20 s of silence: past the timeout, into the loiter
        rates = []
        t1 = time.monotonic()
        while time.monotonic() - t1 < 1.0:
            att = gcs.recv_match(type="ATTITUDE", blocking=True, timeout=1)
            rates.append(att.yawspeed)
        gcs.close()
    # circling counter-clockwise (NED yaw rate negative) at about v / (1.2 r_min)
    expected = -100.0 / (1.2 * 1500.0)
    assert abs(sum(rates) / len(rates) - expected) < 0.3 * abs(expected), rates


def test_fly_refuses_bad_options_before_touching_anything(tmp_path):
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"precious")
    res = fly("--out", str(existing))
    assert res.returncode == 2 and "never overwritten" in res.stderr
    assert existing.read_bytes() == b"precious"
    res = fly("--rate", "1", "--out", str(tmp_path / "new.mcap"))
    assert res.returncode == 2 and "2 Hz" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "new.mcap").exists()


def test_absurd_message_intervals_are_clamped_and_the_sim_still_stops():
    from pymavlink import mavutil

    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1") as sim:
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=255)
        gcs.wait_heartbeat(timeout=5)
        gcs.mav.command_long_send(1, 1, 511, 0, 33, 1e-45, 0, 0, 0, 0, 0)
        assert gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3).result == 0
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 1.0:
            if gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5):
                n += 1
        assert 50 <= n <= 110  # clamped to 100 Hz, not an endless loop
        gcs.mav.command_long_send(1, 1, 511, 0, 33, float("inf"), 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack.result == mavutil.mavlink.MAV_RESULT_DENIED
        gcs.close()
        t0 = time.monotonic()
        sim.stop()  # SIGTERM is answered at once
        assert sim.proc.returncode == 0 and time.monotonic() - t0 < 2.0


@pytest.mark.realtime
def test_twenty_percent_loss_and_a_jittery_100_ms_delay_at_5x_still_track(tmp_path):
    """20 % of datagrams lost each way, the rest 100 +/- 50 ms late (reordered), at 5x:
    0.5 +/- 0.25 s of mission time each way. Handshake commands are retried; liveness is
    any message; the link's delay (TIMESYNC) dates telemetry and leads setpoints. Real
    time (the delay is wall time), with the machine to itself: at 5x the flight and the
    simulator take about a third of a core each here. The short mission's run (18 s, a
    turn in it); bench/lossy_bench.py flies paper so over many seeds, beside a busy core
    too."""
    out = tmp_path / "f.mcap"
    sim_base = bridge_base = port_base()
    while abs(bridge_base - sim_base) < 100:  # two blocks apart
        bridge_base = port_base()
    with Sim("--speedup", "5", "--port-base", str(sim_base), mission=SHORT) as sim, \
            LossyLink(4, sim_base, bridge_base, loss=0.2, delay=0.1, jitter=0.05,
                      seed=7) as link:
        res = fly("--speedup", "5", "--port-base", str(bridge_base), "--track-tolerance",
                  "15", "--out", str(out), mission=SHORT, timeout=240)
        sim.stop()
    assert res.returncode == 0, res.stdout + res.stderr
    assert link.dropped > 0.15 * (link.dropped + link.delivered)
    for vid in UAVS:
        err = summary_value(res.stdout, vid)
        assert err <= 15.0, (vid, err)


def test_misconfigurations_are_diagnosed_in_one_line(tmp_path):
    """What a user gets wrong first, each said in the one error line: nothing running,
    the wrong profile for the autopilot, a simulator that already flew, another speed-up,
    one side in lockstep and not the other."""
    def one_line(res, said: str) -> None:
        assert res.returncode == 2, res.stdout + res.stderr
        err = res.stderr.strip().splitlines()
        assert len(err) == 1 and said in err[0] and "Traceback" not in res.stderr, err

    one_line(fly("--port-base", str(port_base()), "--heartbeat-timeout", "1", "--out",
                 str(tmp_path / "a.mcap")), "is a vehicle sending to it?")
    base = str(port_base())
    with Sim("--speedup", SPEEDUP, "--port-base", base, mission=SHORT, lockstep=True):
        one_line(fly("--speedup", SPEEDUP, "--port-base", base, "--profile", "px4",
                     "--out", str(tmp_path / "b.mcap"), mission=SHORT, lockstep=True),
                 "try --profile ardupilot")
        one_line(fly("--speedup", SPEEDUP, "--port-base", base, "--out",
                     str(tmp_path / "b2.mcap"), mission=SHORT), "fly with --lockstep too")
        assert fly("--speedup", SPEEDUP, "--port-base", base, "--out",
                   str(tmp_path / "c.mcap"), mission=SHORT, lockstep=True).returncode == 0
        one_line(fly("--speedup", SPEEDUP, "--port-base", base, "--out",
                     str(tmp_path / "d.mcap"), mission=SHORT, lockstep=True),
                 "from its start state")
    # real time: a simulator at 1x, a flight at 10x (in lockstep the speed-ups cannot
    # disagree: both sides keep the simulator's clock)
    base = str(port_base())
    with Sim("--speedup", "1", "--port-base", base):
        one_line(fly("--speedup", SPEEDUP, "--port-base", base, "--out",
                     str(tmp_path / "e.mcap")), "another --speedup")
        one_line(fly("--speedup", SPEEDUP, "--port-base", base, "--heartbeat-timeout", "2",
                     "--out", str(tmp_path / "f.mcap"), lockstep=True),
                 "start it with phantom sim --lockstep")


SIH2 = str(ROOT / "tests" / "missions" / "sih2.toml")


def test_px4_from_the_ground_follows_lines_at_trim_and_quiets_the_streams(tmp_path):
    """The px4 profile against the simulator's PX4 flavour (lockstep), from the ground on
    a PX4-sized mission: lines followed at trim airspeed, the along-track loop through
    FW_AIRSPD_TRIM (PARAM_SET, echoed), the gates and the run within the targets, and
    every stream the flight does not read turned off before the run."""
    out = tmp_path / "f.mcap"
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(out), mission=SIH2,
                             vehicles=2, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    spread = float(res.stdout.split("gate timing spread ")[1].split(" s")[0])
    assert spread <= 0.5
    for vid in ("U1", "U2"):
        assert float(res.stdout.split(f"gate: {vid} off by ")[1].split(" m")[0]) <= 10.0
        assert summary_value(res.stdout, vid) <= 10.0
    assert "NOT MEASURED" not in res.stdout
    log = topics(out)
    sets = [m for _, m in log["/mavlink/U1/out/PARAM_SET"] if m["param_id"] == "FW_AIRSPD_TRIM"]
    echoes = [m for _, m in log["/mavlink/U1/in/PARAM_VALUE"]
              if m["param_id"] == "FW_AIRSPD_TRIM"]
    assert len(sets) > 20 and len(echoes) >= len(sets) - 2
    targets = [m for _, m in log["/mavlink/U1/out/SET_POSITION_TARGET_GLOBAL_INT"]]
    assert all(m["type_mask"] == 1024 | 2048 for m in targets)  # a line: no yaw
    assert any(abs(m["afx"]) + abs(m["afy"]) > 0.01 for m in targets)  # with its turns
    # PX4's own streams (its extra ones, streamed unasked) stop before the run starts
    for name in ("ODOMETRY", "HIGHRES_IMU", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
        assert log[f"/mavlink/U1/in/{name}"], name
        assert all(t == 0 for t, _ in log[f"/mavlink/U1/in/{name}"]), name


@pytest.mark.realtime
def test_a_sitl_that_runs_slow_is_followed_and_measured_throughout(tmp_path):
    """A PX4 SITL that cannot keep its speed-up (here: the simulator at 4.5x, the flight
    asked for 5x; PX4 SIH under load ran at 0.87-0.985 of its own): the mission clock
    follows the vehicles', positions are dated on their clocks (no 'NOT MEASURED'), and
    they track. Real time at 5x: the 2-vehicle simulator takes under a fifth of a core."""
    out = tmp_path / "f.mcap"
    base = str(port_base(2))
    with Sim("--speedup", "4.5", "--port-base", base, "--flavour", "px4", mission=SIH2):
        res = fly("--speedup", "5", "--port-base", base, "--out", str(out), mission=SIH2,
                  timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "NOT MEASURED" not in res.stdout
    for vid in ("U1", "U2"):
        assert summary_value(res.stdout, vid) <= 10.0
    start = next(m for _, m in topics(out)["/flight"])
    assert start["speedup"] == 5.0


def test_the_limit_check_in_arrays_is_the_check_position_by_position():
    """A flight holds every position it hears to its vehicle's speed band and turn-rate
    bound in arrays, at the next settle: the same breaks, in the same words and order,
    as ``Limits.turn_bound`` in floats position by position (a bound of each kind, NaN
    turn rates for positions without one, the cap of ``MAX_BREAKS``)."""
    import dataclasses
    import math

    import numpy as np

    from mission.flight.metrics import MAX_BREAKS, SPEED_TOLERANCE, Metrics
    from mission.loader import load

    m = load("paper")
    kinds = ({"min_turn_radius": None, "bank_max": 0.5}, {"turn_rate_max": 0.2},
             {"bank_max": 0.7, "turn_rate_max": 0.3}, {})
    uavs = tuple(dataclasses.replace(u, limits=dataclasses.replace(u.limits, **kinds[i % 4]))
                 for i, u in enumerate(m.uavs))
    m = dataclasses.replace(m, uavs=uavs)
    metrics = Metrics(m, None)  # type: ignore[arg-type]
    rng = np.random.default_rng(3)
    rows, want = [], {u.id: [] for u in uavs}
    for k in range(400):
        i = int(rng.integers(len(uavs)))
        lim = uavs[i].limits
        t = 0.1 * k
        speed = float(rng.uniform(lim.speed_min * 0.9, lim.speed_max * 1.1))
        rate = math.nan if k % 7 == 0 else float(rng.normal(0.0, 0.6 * lim.turn_bound(speed)))
        rows.append((i, t, 0.0, 0.0, speed, rate, 1))
        tol = SPEED_TOLERANCE
        breaks = want[uavs[i].id]
        for broken, text in (
                (not lim.speed_min * (1 - tol) <= speed <= lim.speed_max * (1 + tol),
                 f"speed {speed:.1f} m/s"),
                (not math.isnan(rate) and abs(rate) > float(lim.turn_bound(speed)) * (1 + tol)
                 + 1e-3, f"turn rate {rate:.4f} rad/s")):
            if broken and len(breaks) < MAX_BREAKS:
                breaks.append(f"{text} at t={t:.1f} s")
    arr = np.array(rows)
    metrics._check_limits(arr[:, 0].astype(np.intp), arr)
    got = {u: r.limit_breaks for u, r in metrics.reports.items()}
    assert got == want
    assert all(0 < len(b) <= MAX_BREAKS for b in want.values())
    assert any("turn rate" in x for b in want.values() for x in b)


def test_a_vehicles_longest_unmeasured_stretch_is_the_same_in_batches_as_one_at_a_time():
    """The gaps between measured positions, per vehicle, taken a batch at a time (as
    ``settle`` does, in arrays) and out of order across vehicles, equal the stretch a
    position at a time gives, the run's last stretch included."""
    import numpy as np

    from mission.flight.metrics import Metrics
    from mission.loader import load

    m = load("paper")
    metrics = Metrics(m, None)  # type: ignore[arg-type]
    n = len(m.uavs)
    rng = np.random.default_rng(5)
    last, want = [0.0] * n, [0.0] * n
    t_heard = np.sort(rng.uniform(0.0, 60.0, 600))
    lanes = rng.integers(n, size=600)
    lanes[lanes == 2] = rng.choice([0, 1, 3], size=int((lanes == 2).sum()))  # 2 is silent
    lanes[100:140] = 3  # a run of one vehicle's, within and across batches
    t_heard[300:] += np.where(lanes[300:] == 1, 9.0, 0.0)  # vehicle 1 late, the team's
    # positions out of time order
    for i, t in zip(lanes.tolist(), t_heard.tolist(), strict=True):
        want[i] = max(want[i], t - last[i])
        last[i] = t
    for lo in range(0, 600, 37):  # uneven batches, as ticks take them
        metrics._gaps(lanes[lo:lo + 37].astype(np.intp), t_heard[lo:lo + 37])
    got = [metrics.reports[u.id].max_gap for u in m.uavs]
    assert got == pytest.approx(want)
    assert want[2] == 0.0 and want[1] > 9.0

    class _S:
        def __init__(self, index: int, ident: str, t: float | None) -> None:
            self.index, self.id = index, ident
            self.state = None if t is None else type("St", (), {"t": t})()

    metrics.settle = lambda: None  # type: ignore[method-assign]
    sessions = [_S(i, u.id, None if i == 2 else 70.0) for i, u in enumerate(m.uavs)]
    metrics.finish(sessions, 65.0)  # type: ignore[arg-type]
    for i, u in enumerate(m.uavs):
        end = 0.0 if i == 2 else 65.0
        assert metrics.reports[u.id].max_gap == pytest.approx(max(want[i], end - last[i]))
        assert metrics.reports[u.id].last_measured == (None if i == 2 else last[i])


def test_the_logs_decoded_messages_get_their_own_budget_and_wait_out_a_handshake():
    """A tick's decoded messages (commands, answers) are written for their own budget
    after the states, however long those took (a large team's states took all of it, and
    its commands were dropped); outside streaming they may wait ``IDLE_MAX_AGE``, while
    streaming one older than ``TRAFFIC_MAX_AGE`` is dropped, counted. The queue's ages are
    set by hand: nothing here depends on the machine's speed."""
    import time
    import types

    from mavlink_bridge.clock import Clock
    from mission.flight.feed import IDLE_MAX_AGE, TRAFFIC_MAX_AGE, LogFeed
    from planner.geodesy import Geodetic

    written: list[str] = []

    class SlowWriter:  # its states take longer than any budget
        setpoint_record = raw = None

        def state_record(self, vid, *_):
            time.sleep(0.02)
            return vid

        def write(self, records):
            written.extend(f"state {r}" for r in records)

        def fix(self, *_):
            pass

        def mavlink(self, vid, t, direction, msg):
            written.append(msg)

    feed = LogFeed(None, SlowWriter(), Clock(), Geodetic(0.0, 0.0, 0.0),  # type: ignore
                   lockstep=False)
    state = types.SimpleNamespace(t=-1.0, x=0.0, y=0.0, alt=0.0, heading=0.0, speed=0.0)
    now = time.monotonic()
    ages = [0.0, 2 * TRAFFIC_MAX_AGE, 0.5 * IDLE_MAX_AGE] * 100  # more than a check's 64
    for k, age in enumerate(ages):
        feed._traffic.append((now - age, "U1", 0.0, "in", f"answer {k}"))
    feed.state("U1", state)  # type: ignore[arg-type]
    feed.drain(0.005, IDLE_MAX_AGE)  # the handshake's: everything waits
    assert written == ["state U1", *(f"answer {k}" for k in range(len(ages)))]
    assert feed.dropped == 0
    written.clear()
    for k, age in enumerate((2 * TRAFFIC_MAX_AGE, 0.0)):
        feed._traffic.append((time.monotonic() - age, "U1", 0.0, "in", f"late {k}"))
    feed.state("U1", state)  # type: ignore[arg-type]
    feed.drain(0.005)  # streaming: the late one is dropped, the rest written
    assert written == ["state U1", "late 1"] and feed.dropped == 1
