"""The distributed team flown for real: ``phantom team`` starts the simulator and one
``phantom agent`` process per UAV (each its own vehicle link, log and vote on the signed
team network), ``phantom log merge`` makes their logs one flight log, and every reader
takes it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from logs.reader import LogReader
from tests.conftest import run_cli


@pytest.mark.realtime
def test_a_team_of_agent_processes_flies_and_its_merged_log_reads_as_a_flight(tmp_path):
    """At 2x (the agents vote in wall time: each horizon is decided 0.4 wall s before it
    starts, on loopback a few ms after its ballots are cast)."""
    out = tmp_path / "team"
    res = run_cli("team", "tests/missions/short.toml", "--speedup", "2", "--out-dir",
                  str(out), timeout=240)
    assert res.code == 0, res.out + res.err
    lines = [ln for ln in res.out.splitlines() if ln.startswith("U")]
    assert len(lines) == 4 and all("(exit 0)" in ln and "reached the last waypoint" in ln
                                   for ln in lines), res.out
    plan = tmp_path / "central.mcap"
    assert run_cli("plan", "tests/missions/short.toml", "--out", str(plan)).code == 0
    central = LogReader(plan)
    for vid in ("U1", "U2", "U3", "U4"):
        log = LogReader(out / f"{vid}.mcap")
        decisions = [m for _, _, m in log.messages(["/team/decision"])]
        assert decisions and [d["horizon"] for d in decisions] == list(range(len(decisions)))
        assert all(d["voters"] == [0, 1, 2, 3] for d in decisions)
        if not any(d["late"] for d in decisions):  # (a machine that stalled 0.4 s repairs)
            # every reference the agent flew is the central planner's, byte for byte
            mine = [(t, d) for _, t, d, _ in log.raw([f"/plan/uav/{vid}"])]
            assert mine == [(t, d) for _, t, d, _ in central.raw([f"/plan/uav/{vid}"])]
    merged = tmp_path / "merged.mcap"
    res = run_cli("log", "merge", str(out), "--out", str(merged))
    assert res.code == 0, res.out + res.err
    assert "merged 4 agents (U1, U2, U3, U4)" in res.out
    log = LogReader(merged)
    mission = next(m for _, _, m in log.messages(["/mission"]))
    assert [u["id"] for u in mission["uavs"]] == ["U1", "U2", "U3", "U4"]
    spreads = [m["coherence_spread"] for _, _, m in log.messages(["/metrics"])
               if m["coherence_spread"] is not None]
    assert spreads and max(spreads) < 30.0  # the central flight's is about 10 m
    levels = {vid: [m["level"] for _, _, m in log.messages([f"/team/{vid}/decision"])]
              for vid in ("U1", "U2", "U3", "U4")}
    assert len({json.dumps(v) for v in levels.values()}) == 1  # one controller, every one
    info = run_cli("log", "info", str(merged))
    assert info.code == 0 and "vehicles: U1, U2, U3, U4" in info.out, info.out
    report = run_cli("report", str(merged), "--out", str(tmp_path / "report"))
    assert report.code == 0, report.out + report.err
    index = (tmp_path / "report" / "index.html").read_text()  # the team's own summary
    assert "Flight: tracked, limits respected (phantom team exit status 0)" in index
    assert all(f"{vid}: max tracking error" in index for vid in ("U1", "U2", "U3", "U4"))
    names = {m["name"] for _, _, m in log.messages(["/log"])}
    assert {"flight", "flight U1", "flight U4"} <= names  # each agent's lines its own
    rrd = run_cli("replay", str(merged), "--rrd", str(tmp_path / "team.rrd"))
    assert rrd.code == 0 and (tmp_path / "team.rrd").stat().st_size > 0


@pytest.mark.realtime
def test_a_killed_agent_restarted_rejoins_its_team_and_its_vehicle_is_tracked_again(tmp_path):
    """``phantom team paper --kill-agent U4@20 --respawn`` at 2x: U4's agent is killed,
    the others declare it lost and go on without it (``team.on_agent_lost`` =
    "continue"), and its restarted process catches up on the team's levels, votes again
    within two horizons of its first ask and flies its vehicle back onto its reference.
    The merged log reads both of U4's logs as one vehicle."""
    out = tmp_path / "team"
    res = run_cli("team", "paper", "--speedup", "2", "--kill-agent", "U4@20", "--respawn",
                  "--out-dir", str(out), timeout=400)
    assert res.code == 0, res.out + res.err
    assert "started again (--respawn)" in res.out
    killed = float(res.out.split("U4's agent killed at t=")[1].split(" s")[0])
    again = next(ln for ln in res.out.splitlines() if ln.startswith("U4 again"))
    assert "(exit 0)" in again and "reached the last waypoint" in again, res.out
    assert "rejoin: caught up" in again and "tracked again from" in again, res.out
    log = LogReader(out / "U4.1.mcap")
    steps = {m["step"]: m for _, _, m in log.messages(["/team/rejoin"])}
    assert set(steps) == {"asked", "caught up", "voted"}
    dt = 1.0
    for vid in ("U1", "U2", "U3"):
        peer = LogReader(out / f"{vid}.mcap")
        member = [m for _, _, m in peer.messages(["/team/member"]) if m["lane"] == 3]
        assert [m["change"] for m in member] == ["lost", "joined"], member
        lost, back = member
        assert lost["t"] - killed <= 3.0 + 0.1  # declared lost within 3 s of its death
        assert back["horizon"] == steps["voted"]["horizon"]
        assert back["t"] - steps["asked"]["t"] <= 2 * dt + 0.5, (steps, back)
        decisions = [m for _, _, m in peer.messages(["/team/decision"])]
        assert all(3 in d["voters"] for d in decisions if d["horizon"] >= back["horizon"])
        repairs = [m["horizon"] for _, _, m in peer.messages(["/team/repair"])]
        assert back["horizon"] not in repairs  # its first ballot counted as cast
        if not repairs and not any(d["late"] for d in decisions if d["horizon"] != lost[
                "horizon"] - 1):  # (a machine that stalled 0.4 s decides late, repairs)
            assert [d["level"] for d in decisions] == [m["level"] for _, _, m in LogReader(
                out / "U1.mcap").messages(["/team/decision"])]
    merged = tmp_path / "merged.mcap"
    res = run_cli("log", "merge", str(out), "--out", str(merged))
    assert res.code == 0 and "merged 4 agents (U1, U2, U3, U4)" in res.out, res.out + res.err
    info = run_cli("log", "info", str(merged))
    assert info.code == 0 and "vehicles: U1, U2, U3, U4" in info.out, info.out


@pytest.mark.realtime
def test_a_team_that_aborts_on_a_lost_agent_sends_every_vehicle_to_recovery(tmp_path):
    """``team.on_agent_lost = "abort"``: once U4's agent is killed and declared lost,
    every other agent ends its flight, its vehicle in recovery, exit 2; and such a team
    cannot be asked to respawn its agents."""
    mission = tmp_path / "abort.toml"
    mission.write_text(Path("tests/missions/short.toml").read_text()
                       + '\n[team]\non_agent_lost = "abort"\n')
    res = run_cli("team", str(mission), "--speedup", "2", "--kill-agent", "U4@6",
                  "--out-dir", str(tmp_path / "team"), timeout=240)
    assert res.code == 2, res.out + res.err
    for vid in ("U1", "U2", "U3"):
        line = next(ln for ln in res.out.splitlines() if ln.startswith(vid))
        assert "(exit 2)" in line and "U4's agent lost, the team aborts" in line, res.out
        log = LogReader(tmp_path / "team" / f"{vid}.mcap")
        said = [m["message"] for _, _, m in log.messages(["/log"])]
        assert any(s.startswith("recovery: ") and "LOITER" in s for s in said), said
    assert "U4's agent killed at t=" in res.out
    res = run_cli("team", str(mission), "--respawn")
    assert res.code == 2 and "nothing rejoins" in res.err, res.err


@pytest.mark.realtime
def test_a_team_from_the_ground_agrees_on_one_join_up_and_crosses_its_gates_together(tmp_path):
    """``phantom team plane-short`` at 5x: every agent takes off its own vehicle; none
    rolls out before all are up; each tells the others where its roll-out line is, and
    from the four departures every agent plans the same join-up: the same duration, the
    same instant for mission t = 0, each vehicle at its gate on time."""
    out = tmp_path / "team"
    res = run_cli("team", "tests/missions/plane-short.toml", "--speedup", "5", "--out-dir",
                  str(out), timeout=300)
    assert res.code == 0, res.out + res.err
    starts, plans = [], set()
    for vid in ("U1", "U2", "U3", "U4"):
        line = next(ln for ln in res.out.splitlines() if ln.startswith(vid))
        assert "(exit 0)" in line and "reached the last waypoint" in line, res.out
        log = LogReader(out / f"{vid}.mcap")
        said = [m["message"] for _, _, m in log.messages(["/log"])]
        plans |= {s for s in said if s.startswith("join-up: the team crosses")}
        gate = next(s for s in said if s.startswith(f"gate: {vid} off by"))
        off = float(gate.split("off by ")[1].split(" m")[0])
        timing = float(gate.split("timing ")[1].split(" s")[0])
        assert off < 5.0 and abs(timing) < 0.5, gate
        starts += [m["start_unix"] for _, _, m in log.messages(["/flight"])]
    assert len(plans) == 1, plans  # one join-up, planned alike by every agent
    assert max(starts) - min(starts) < 0.05  # one mission clock: t = 0 at one instant


@pytest.mark.realtime
def test_an_agent_lost_before_a_ground_start_run_stops_the_teams_start(tmp_path):
    """U4's agent killed during the take-off: the others find it silent within 3 s
    (each agent's word goes every 0.1 s from its start) and end their flights in
    recovery, exit 2, instead of waiting for its word."""
    out = tmp_path / "team"
    res = run_cli("team", "tests/missions/plane-short.toml", "--speedup", "5",
                  "--kill-agent", "U4@8", "--out-dir", str(out), timeout=300)
    assert res.code == 2, res.out + res.err
    for vid in ("U1", "U2", "U3"):
        line = next(ln for ln in res.out.splitlines() if ln.startswith(vid))
        assert "(exit 2)" in line and "U4's agent fell silent while the team" in line, line
        said = [m["message"] for _, _, m in LogReader(out / f"{vid}.mcap").messages(["/log"])]
        assert any(s.startswith("recovery: ") for s in said), said


@pytest.mark.parametrize(("args", "words"), [
    (("agent", "paper", "--uav", "U9", "--start-at", "0"), "--uav 'U9'"),
    (("agent", "paper", "--uav", "U1", "--start-at", "soon"), "--start-at 'soon'"),
    (("agent", "paper", "--uav", "U1", "--start-at", "0", "--team-delay", "fast"),
     "--team-delay 'fast'"),
    (("agent", "paper", "--uav", "U1", "--start-at", "0", "--team-loss", "2"),
     "--team-loss 2"),
    (("agent", "paper", "--uav", "U1", "--start-at", "0", "--peer", "U7=h:1"), "--peer"),
    (("team", "sih"), 'launch.no_go = "hold"'),
    (("team", "paper", "--kill-agent", "U9@3"), "no UAV 'U9'"),
    (("team", "paper", "--kill-agent", "U1"), "ID@T"),
])
def test_a_bad_agent_or_team_option_is_one_line(args, words):
    res = run_cli(*args)
    assert res.code == 2, res.out + res.err
    err = res.err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "Traceback" not in res.err, res.err


def test_merging_a_log_that_no_agent_wrote_is_one_line(tmp_path):
    plan = tmp_path / "plan.mcap"
    assert run_cli("plan", "paper", "--out", str(plan)).code == 0
    out = tmp_path / "merged.mcap"
    res = run_cli("log", "merge", str(plan), "--out", str(out))
    assert res.code == 2
    err = res.err.strip().splitlines()
    assert len(err) == 1 and "no /team/agent record" in err[0], res.err
    assert not out.exists()
