"""Flight recorder and review: round trips, crash recovery, Rerun files, tlog export,
figures, replay to a ground station, and clear errors on foreign or corrupt files."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from logs.flight import datagrams
from logs.reader import LogReader
from tests.conftest import run_cli
from tests.flightkit import ROOT, SHORT, Sim, lockstep_flight, port_base

pytestmark = pytest.mark.integration  # every test here runs the tool in its own process
SPEEDUP = "20"


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("flight") / "flight.mcap"
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(out),
                             sim_args=("--speedup", SPEEDUP))
    assert res.returncode == 0, res.stdout + res.stderr
    return out


def test_flight_log_holds_everything(flight_log):
    topics = LogReader(flight_log).topic_names()
    for uid in ("U1", "U4"):
        assert {f"/vehicle/{uid}/state", f"/vehicle/{uid}/setpoint", f"/vehicle/{uid}/fix",
                f"/mavlink/{uid}/raw", f"/mavlink/{uid}/in/GLOBAL_POSITION_INT",
                f"/mavlink/{uid}/in/HEARTBEAT", f"/mavlink/{uid}/in/COMMAND_ACK",
                f"/mavlink/{uid}/out/SET_POSITION_TARGET_GLOBAL_INT",
                f"/mavlink/{uid}/out/COMMAND_LONG"} <= set(topics)
    assert {"/mission", "/flight", "/plan/phantom", "/plan/horizon", "/plan/stop", "/metrics",
            "/log", "/phantom/fix", "/scene", "/tf"} <= set(topics)
    log = LogReader(flight_log)
    fix = next(m for _, _, m in log.messages(["/vehicle/U1/fix"]))
    assert set(fix) >= {"timestamp", "latitude", "longitude", "altitude"}
    assert set(fix["timestamp"]) == {"seconds", "nanos"} and 47 < fix["latitude"] < 48
    scene = next(m for _, _, m in log.messages(["/scene"]))
    ids = {e["id"] for e in scene["entities"]}
    assert ids == {"radars", "lines_of_sight", "phantom", "uavs"}
    events = [m["message"] for _, _, m in log.messages(["/log"])]
    assert any("connected" in e for e in events) and any("accepted" in e for e in events)
    assert any("mode" in e for e in events) and any(e == "armed" for e in events)


def test_every_message_decodes_without_the_project(flight_log):
    """Self-describing: the mcap and protobuf libraries alone (no code of this project)
    decode every message from the schemas in the file, with the fields and values the
    project's own reader gives."""
    import json

    from mcap.decoder import DecoderFactory
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as Protobuf

    class Json(DecoderFactory):
        def decoder_for(self, encoding, schema):
            return json.loads if encoding == "json" else None

    encodings, states = {}, []
    with open(flight_log, "rb") as f:
        for schema, channel, _, decoded in make_reader(
                f, decoder_factories=[Protobuf(), Json()]).iter_decoded_messages():
            encodings[schema.name] = (channel.message_encoding, schema.encoding)
            if channel.topic == "/vehicle/U2/state":
                states.append((decoded.t, decoded.x, decoded.alt, decoded.speed))
    for name in ("phantom.VehicleState", "phantom.Setpoint", "phantom.PlanSample",
                 "phantom.MavlinkRaw", "mavlink.GLOBAL_POSITION_INT", "foxglove.LocationFix",
                 "foxglove.SceneUpdate", "foxglove.Log"):
        assert encodings[name] == ("protobuf", "protobuf"), name
    assert encodings["phantom.Metrics"] == ("json", "jsonschema")
    ours = [(m["t"], m["x"], m["alt"], m["speed"])
            for _, _, m in LogReader(flight_log).messages(["/vehicle/U2/state"])]
    assert states == ours and len(ours) > 100


def test_info_describes_the_flight(flight_log):
    res = run_cli("log", "info", str(flight_log))
    assert res.code == 0, res.err
    assert "complete MCAP" in res.out and "vehicles: U1, U2, U3, U4" in res.out
    assert "gaps in vehicle state" in res.out and "/metrics" in res.out


def test_tlog_export_reads_back_with_pymavlink(flight_log, tmp_path):
    from pymavlink import mavutil

    out = tmp_path / "f.tlog"
    res = run_cli("log", "export", str(flight_log), "--tlog", str(out))
    assert res.code == 0, res.err
    conn = mavutil.mavlink_connection(str(out))
    counts: dict[str, int] = {}
    stamps = []
    while (m := conn.recv_match()) is not None:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        stamps.append(m._timestamp)
    expected: dict[str, int] = {}
    for topic, n in LogReader(flight_log).summary().topics.items():
        parts = topic.split("/")
        if len(parts) == 5 and parts[1] == "mavlink":
            expected[parts[4]] = expected.get(parts[4], 0) + n[1]
    assert counts == expected
    assert stamps == sorted(stamps) and 80 < stamps[-1] - stamps[0] < 100  # mission pace


def test_rrd_passes_rerun_verify(flight_log, tmp_path):
    out = tmp_path / "f.rrd"
    res = run_cli("replay", str(flight_log), "--rrd", str(out))
    assert res.code == 0, res.err
    rerun = Path(sys.executable).parent / "rerun"
    proc = subprocess.run([str(rerun), "rrd", "verify", str(out)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "verified without error" in proc.stdout + proc.stderr
    # the safety envelope flown (paper carries a [safety] section), a series each
    shown = subprocess.run([str(rerun), "rrd", "print", str(out)], capture_output=True,
                           text=True, timeout=120).stdout
    for path in ("/metrics/safety/least_separation", "/metrics/safety/fence_margin"):
        assert f"- {path} -" in shown, path


def test_live_rerun_file_passes_verify(tmp_path):
    out = tmp_path / "live.rrd"
    res, _ = lockstep_flight("--speedup", "10", "--rerun", str(out), "--out",
                             str(tmp_path / "live.mcap"), mission=SHORT,
                             sim_args=("--speedup", "10"))
    assert res.returncode == 0, res.stdout + res.stderr
    rerun = Path(sys.executable).parent / "rerun"
    proc = subprocess.run([str(rerun), "rrd", "verify", str(out)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 50_000


def test_report_figures_have_their_panels(flight_log, tmp_path):
    from matplotlib.image import imread

    from logs.report import render

    figures = render(LogReader(flight_log), tmp_path)
    titles = [p for f in figures for p in f.panels]
    for expected in ("Fig. 4", "Fig. 5a", "Fig. 5b", "Per UAV: speed, planned (dashed) and "
                     "flown", "Per UAV: turn rate (flown", "Fig. 6a", "Fig. 6b", "Fig. 7a",
                     "Fig. 7b", "Tracking error", "Coherence spread", "As the radars see it",
                     "Elevation error"):
        assert any(t.startswith(expected) for t in titles), expected
    for f in figures:
        img = imread(f.path)
        assert img.shape[0] > 400 and img[..., :3].std() > 0.05  # not blank
    index = (tmp_path / "index.html").read_text()
    assert all(f.path.name in index for f in figures) and "max tracking error" in index
    # the verdict first: the flight's own summary, with the exit status it had
    assert index.index('class="verdict ok"') < index.index("<table>")
    assert "Flight: tracked, limits respected (phantom fly exit status 0)" in index
    assert "flight: reached the last waypoint" in index


@pytest.mark.realtime
def test_replay_resends_the_telemetry_at_pace(flight_log):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # a ground station's buffer: a step's datagrams of every vehicle arrive in one burst
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    port = sock.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "mission.cli", "replay", str(flight_log),
                             "--mavlink", f"udpout:127.0.0.1:{port}", "--speed", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT)
    got, t0 = 0, time.monotonic()
    try:
        while True:
            try:
                sock.recv(65535)
                got += 1
            except TimeoutError:
                if proc.poll() is not None:
                    break
    finally:
        sock.close()
    wall = time.monotonic() - t0
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    sent = int(out.split("sent ")[1].split()[0])
    assert got >= 0.99 * sent > 1000
    assert 88 / 30 * 0.8 < wall < 88 / 30 + 5  # the recorded pace, 30 times faster


@pytest.fixture(scope="module")
def plan_log(tmp_path_factory) -> Path:
    """``phantom plan paper``'s log (a log without a flight)."""
    path = tmp_path_factory.mktemp("plan") / "plan.mcap"
    res = run_cli("plan", "paper", "--out", str(path))
    assert res.code == 0, res.err
    return path


@pytest.mark.parametrize("command", [["log", "info"], ["log", "export"], ["replay"],
                                     ["report"]])
@pytest.mark.parametrize("kind", ["foreign", "corrupt", "plan-only"])
def test_readers_answer_bad_files_in_one_line(command, kind, tmp_path, plan_log):
    path = tmp_path / "bad.mcap"
    if kind == "foreign":
        path.write_text("name,value\na,1\n")
    elif kind == "corrupt":
        path.write_bytes(b"\x89MCAP0\r\n" + os.urandom(2000))
    else:
        path.write_bytes(plan_log.read_bytes())
    extra = {"log export": ["--tlog", str(tmp_path / "o.tlog")],
             "replay": ["--rrd", str(tmp_path / "o.rrd")],
             "report": ["--out", str(tmp_path / "rep")]}.get(" ".join(command), [])
    res = run_cli(*command, str(path), *extra)
    if kind == "plan-only" and command != ["log", "export"]:
        assert res.code == 0, res.err  # a plan log is a valid log for these
        return
    assert res.code == 2, (res.out, res.err)
    lines = res.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.err and str(path) in lines[0]


def test_plan_log_renders_without_flight_panels(tmp_path, plan_log):
    from logs.report import render

    figures = render(LogReader(plan_log), tmp_path / "rep")
    assert [f.path.name for f in figures] == [
        "fig4_tracks.png", "fig5_speed_turn_rate.png", "per_uav_speed_turn_rate.png",
        "fig6_torque_force.png", "fig7_ratios.png"]
    assert "flown" not in " ".join(p for f in figures for p in f.panels)


def test_every_reader_answers_a_damaged_chunk_in_one_line(flight_log, tmp_path):
    """A real flight log with 64 bytes scrambled in its middle: every reader either
    recovers (exit 0) or says what is wrong in one line (exit 2), never a traceback
    (bench/fuzz_logs.py scrambles it anywhere, many times)."""
    where = 0.5
    data = bytearray(flight_log.read_bytes())
    at = int(len(data) * where)
    data[at:at + 64] = bytes(b ^ 0x5A for b in data[at:at + 64])
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    commands = [["log", "info"], ["log", "export", "--tlog", str(tmp_path / "o.tlog")],
                ["replay", "--rrd", str(tmp_path / "o.rrd")],
                ["replay", "--mavlink", "udpout:127.0.0.1:9", "--speed", "1000"],
                ["report", "--out", str(tmp_path / "rep")]]
    for cmd in commands:
        res = run_cli(*_split(cmd, path))
        assert res.code in (0, 2), (cmd, res.code, res.err[-2000:])
        assert "Traceback" not in res.err, (cmd, res.err[-2000:])
        if res.code == 2:
            lines = res.err.strip().splitlines()
            assert len(lines) == 1 and str(path) in lines[0], (cmd, lines)


def _split(cmd: list[str], path: Path) -> list[str]:
    """``phantom <command> [<sub>] FILE <options>``."""
    head = cmd[:2] if cmd[0] == "log" else cmd[:1]
    return [*head, str(path), *cmd[len(head):]]


def test_spawn_without_a_display_is_one_line_and_leaves_no_log(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = tmp_path / "f.mcap"
    for cmd in (["fly", "paper", "--rerun", "spawn", "--out", str(out)],
                ["replay", str(tmp_path / "none.mcap"), "--spawn"]):
        res = subprocess.run([sys.executable, "-m", "mission.cli", *cmd], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, res
        err = res.stderr.strip().splitlines()
        assert len(err) == 1 and ("no display" in err[0] or "none.mcap" in err[0]), err
    assert not out.exists()


def _listen_address(port: int) -> str | None:
    """The address a local TCP port listens on, from /proc/net/tcp."""
    with open("/proc/net/tcp") as f:
        for row in f.read().splitlines()[1:]:
            cols = row.split()
            addr, hexport = cols[1].split(":")
            if int(hexport, 16) == port and cols[3] == "0A":  # LISTEN
                return socket.inet_ntoa(bytes.fromhex(addr)[::-1])
    return None


def test_served_viewer_is_on_loopback_prints_its_url_and_serves_on(tmp_path):
    import re
    import urllib.request

    base = str(port_base())
    with Sim("--speedup", SPEEDUP, "--port-base", base, mission=SHORT, lockstep=True):
        proc = subprocess.Popen(
            [sys.executable, "-m", "mission.cli", "fly", SHORT, "--quiet", "--speedup",
             SPEEDUP, "--port-base", base, "--lockstep", "--rerun", "serve", "--out",
             str(tmp_path / "f.mcap")], cwd=ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        try:
            lines = []
            for line in proc.stdout:
                lines.append(line)
                if line.startswith("rerun: serving the flight"):
                    break
            url = re.search(r"http://\S+", lines[-1])[0]
            web = int(url.split(":")[2].split("/")[0])
            grpc = int(re.search(r"127\.0\.0\.1%3A(\d+)", url)[1])
            assert url.startswith("http://127.0.0.1:")
            assert _listen_address(web) == "127.0.0.1" == _listen_address(grpc)
            time.sleep(1.0)
            assert proc.poll() is None  # the flight is over; the viewer is still served
            assert urllib.request.urlopen(url.split("?")[0], timeout=5).status == 200
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(15)
    assert _listen_address(web) is None  # stopped with the flight's process


def test_a_recovered_log_replays_as_many_messages_as_its_finished_self(flight_log, tmp_path):
    """The same flight, finished and with its summary and footer torn off (as a SIGKILL
    leaves it): `replay --rrd` reads the same messages from both and says so."""
    import struct

    from mcap.reader import FOOTER_SIZE

    data = flight_log.read_bytes()
    # the footer (opcode 1 byte, length 8, summary_start 8, ...) ends before 8 bytes of magic
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - FOOTER_SIZE + 9)[0]
    assert 0 < summary_start < len(data) - FOOTER_SIZE
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(data[:summary_start])
    assert not LogReader(torn).complete
    said = []
    for path in (flight_log, torn):
        res = run_cli("replay", str(path), "--rrd", str(tmp_path / f"{path.stem}.rrd"))
        assert res.code == 0, res.err
        said.append(int(res.out.split("replayed ")[1].split()[0]))
    assert said[0] == said[1] > 1000, said


def test_report_flown_turn_rate_follows_the_plan(flight_log):
    """The report's flown turn rate (differentiated telemetry heading) agrees with the
    planned one: a sign, unit or unwrap error would show as a gross disagreement."""
    from logs.report import _flown_turn_rate, _load

    d = _load(LogReader(flight_log))
    for uid, fl in d.flown.items():
        t, w = _flown_turn_rate(fl)
        plan = d.plan[uid]
        settled = t > 5.0  # after the join-up transient
        planned = np.interp(t[settled], plan[:, 0], plan[:, 5])
        assert np.sqrt(np.mean((w[settled] - planned) ** 2)) < 2e-3, uid


def test_a_calm_flight_keeps_every_echo_within_a_milliradian(flight_log):
    """3-D: the radars see their echoes within 1 mrad of the planned phantom in azimuth and
    elevation, and the flown altitudes follow the 3-D lines of sight."""
    log = LogReader(flight_log)
    view = [m for _, _, m in log.messages(["/metrics"]) if "radars" in m]
    assert len(view) > 100
    for m in view:
        for r in m["radars"].values():
            assert abs(r["azimuth_error"]) <= 1.0 and abs(r["elevation_error"]) <= 1.0
    states = [m for _, _, m in log.messages(["/vehicle/U4/state"])]
    plan = sorted((m["t"], m["alt"]) for _, _, m in log.messages(["/plan/uav/U4"]))
    pt, pz = np.array(plan).T
    err = [abs(s["alt"] - np.interp(s["t"], pt, pz)) for s in states if s["t"] > 2.0]
    assert np.ptp(pz) > 100.0 and max(err) < 5.0  # m: the climb of the line of sight, flown


def test_a_large_team_logs_its_streams_once(tmp_path):
    """20 vehicles (over 16): GLOBAL_POSITION_INT and the other high-rate streams are not
    decoded into /mavlink copies (the states and the raw frames hold them: the tlog export
    has every one), while commands and acknowledgements still are."""
    from mission.synthetic import mission_text

    mission = tmp_path / "m20.toml"
    mission.write_text(mission_text(20, seed=1))
    out = tmp_path / "f.mcap"
    res, _ = lockstep_flight("--out", str(out), mission=str(mission), vehicles=20,
                             timeout=300.0)
    assert res.returncode == 0, res.stdout + res.stderr
    log = LogReader(out)
    topics = set(log.topic_names() or ())
    assert "/vehicle/U20/state" in topics and "/mavlink/U20/raw" in topics, res.stderr
    assert "/mavlink/U1/in/COMMAND_ACK" in topics and "/mavlink/U1/out/COMMAND_LONG" in topics
    assert not [t for t in topics if t.startswith("/mavlink/") and t.rsplit("/", 1)[1] in {
        "GLOBAL_POSITION_INT", "ATTITUDE", "HEARTBEAT", "SET_POSITION_TARGET_GLOBAL_INT"}]
    tlog = tmp_path / "f.tlog"
    exp = run_cli("log", "export", str(out), "--tlog", str(tlog))
    assert exp.code == 0, exp.err
    from pymavlink import mavutil

    reader = mavutil.mavlink_connection(str(tlog))
    names = set()
    while (m := reader.recv_match()) is not None:
        names.add(m.get_type())
    assert {"GLOBAL_POSITION_INT", "HEARTBEAT", "SET_POSITION_TARGET_GLOBAL_INT"} <= names
    # a vehicle's telemetry of one loop comes in one datagram (the simulator keeps each
    # vehicle's streams on one grid, however they were asked for): through the run, every
    # datagram with a position holds the attitude too
    from pymavlink.dialects.v20 import ardupilotmega

    parser = ardupilotmega.MAVLink(None)
    held = [{m.get_type() for m in parser.parse_buffer(bytes(data)) or ()}
            for _, t, r in log.messages(["/mavlink/U17/raw"]) if r["direction"] == "in"
            for t_ns, data in datagrams(t, r) if t_ns > 1e9]
    positions = [names for names in held if "GLOBAL_POSITION_INT" in names]
    assert len(positions) > 100
    assert all("ATTITUDE" in names for names in positions)
    # log info sums a large team up: its vehicles as a range, in their numbers' order, its
    # per-vehicle topics under <id>, one line each
    info = run_cli("log", "info", str(out))
    assert info.code == 0, info.err
    text = info.out.splitlines()
    assert "vehicles: 20, U1-U20" in text
    assert any(line.startswith("gaps in vehicle state: 0 of 20 vehicles") for line in text)
    state = [line for line in text if "/vehicle/<id>/state" in line]
    assert len(state) == 1 and state[0].endswith("(20 topics)")
    assert not any("/vehicle/U" in line for line in text)
    assert len(text) < 40


def test_a_large_teams_lines_name_the_worst_not_every_one():
    """The console's lines for a team of hundreds: ids as ranges, the radars' worst echo
    errors once each (a 512-radar summary line was 17,000 characters)."""
    from logs.info import listed, ranges
    from mission.flight.report import RadarView

    ids = [f"U{i}" for i in range(1, 513)]
    assert listed(ids[:4]) == "U1, U2, U3, U4"  # a small team's, one by one
    assert listed(ids) == "U1-U512" and ranges(["U3", "U4", "U5", "U9", "X"]) == "U3-U5, U9, X"
    view = RadarView(spread=3.0, azimuth={f"R{i}": 0.1 * (i % 7) for i in range(1, 513)},
                     elevation={f"R{i}": 0.01 * i for i in range(1, 513)},
                     samples={"R1": 10, "R2": 10}, outside={"R1": 0, "R2": 3})
    lines = view.lines()
    assert "azimuth R6 0.60 mrad" in lines[1] and "elevation R512 5.12 mrad" in lines[1]
    assert "of 512 radars" in lines[1] and len(lines[1]) < 200
    assert lines[2] == "one resolution cell for every radar: NO: R2 3 of 10 measurements outside"
    small = RadarView(spread=1.0, azimuth={"R1": 0.5}, elevation={"R1": 0.25}).lines()
    assert small[1] == "worst echo angle errors, azimuth/elevation mrad: R1 0.50/0.25"


def test_a_large_teams_summary_is_a_line_and_its_exceptions():
    """Past 16 vehicles the flight summary gives the team one line and lists only the
    vehicles with a problem (a 512-vehicle summary was 512 lines)."""
    from mission.flight.report import MANY_VEHICLES, FlightReport, VehicleReport

    def report(n: int, bad: set[int]) -> list[str]:
        vehicles = {f"U{i}": VehicleReport(max_tracking_error=40.0 if i in bad else 0.01 * i)
                    for i in range(1, n + 1)}
        return FlightReport(completed=True, reason="done", t_end=10.0, vehicles=vehicles,
                            track_tolerance=25.0, max_coherence_spread=1.0, setpoints_sent=0,
                            commands_sent=0, commands_acked=0, malformed=0,
                            bad_signature=0).lines()

    small = report(MANY_VEHICLES, set())
    assert sum(line.startswith("  U") for line in small) == MANY_VEHICLES
    big = report(512, {7, 300})
    assert "  512 vehicles: max tracking error 40.00 m (U7); 2 with a problem (below)" in big
    assert [line.split(":")[0] for line in big if line.startswith("  U")] == ["  U7", "  U300"]
    calm = report(512, set())
    assert any(line.endswith("every one tracked and measured, limits respected")
               for line in calm) and not any(line.startswith("  U") for line in calm)
