"""Mission files: every validation error class through the CLI (exit 2, one line, no
traceback, naming file, key and value), built-ins, and the scenario round trip."""

from __future__ import annotations

import pytest

from mission import scenarios
from mission.loader import load, parse
from tests.conftest import paper_text, run_cli


def edit(old: str, new: str, count: int = 1) -> str:
    text = paper_text()
    assert text.count(old) >= count, old
    return text.replace(old, new, count)


U1 = 'id = "U1"\nradar = "R1"\nlos_fraction = 0.30    # r/R at t = 0\nspeed_ratio = 0.25'

CASES = {
    "unknown key": (edit("turn_rate = 0.0 ", "sped = 1.0\nturn_rate = 0.0 "),
                    "phantom.sped", "unknown key"),
    "missing key": (edit("speed = 400.0          # m/s\n", ""), "phantom.speed", "missing"),
    "wrong type": (edit("speed = 400.0 ", 'speed = "fast" '), "phantom.speed = 'fast'",
                   "must be a number"),
    "out of range": (edit("los_fraction = 0.30", "los_fraction = 1.3"),
                     "uavs[0].los_fraction = 1.3", "must be in (0, 1)"),
    "phantom speed off its band": (edit("speed = 400.0 ", "speed = 500.0 "),
                                   "phantom.speed = 500.0", "speed band"),
    "negative limit": (edit("torque_max = 0.04      # rad", "torque_max = -0.04 # rad"),
                       "phantom.limits.torque_max = -0.04", "must be > 0"),
    "bad vote": (edit('vote = "binary"', 'vote = "majority"'), "planner.vote = 'majority'",
                 "must be one of binary, graded"),
    "too few samples": (edit("samples = 10 ", "samples = 4 "), "planner.samples = 4",
                        "must be in [10, 1000]"),
    "radar engaged by none": (edit("[phantom]\n", '[[radars]]\nid = "R5"\nx = 1.0\ny = 2.0\n\n'
                                   "[phantom]\n"), "radars[4].id = 'R5'", "engaged by no UAV"),
    "radar engaged by two": (edit('radar = "R4"', 'radar = "R1"'), "uavs[3].radar = 'R1'",
                             "already engaged by U1"),
    "unknown radar": (edit('radar = "R4"', 'radar = "R9"'), "uavs[3].radar = 'R9'",
                      "names no radar"),
    "duplicate uav id": (edit('id = "U2"', 'id = "U1"'), "uavs[1].id = 'U1'", "duplicate id"),
    "duplicate radar id": (edit('id = "R2"', 'id = "R1"'), "radars[1].id = 'R1'",
                           "duplicate id"),
    "uav off its line of sight": (
        edit(U1, 'id = "U1"\nradar = "R1"\nx = 9000.0\ny = 8000.0\nspeed_ratio = 0.25'),
        "uavs[0].x = 9000.0", "off the line of sight"),
    "no heading root": (edit("los_fraction = 0.30", "los_fraction = 0.45"),
                        "uavs[0].los_fraction = 0.45", "no heading keeps the UAV"),
    "speed ratio leaves the uav band": (edit("speed_ratio = 0.25", "speed_ratio = 0.3"),
                                        "uavs[0].speed_ratio = 0.3", "outside the UAV's"),
    "speed and ratio both": (edit("speed_ratio = 0.25", "speed_ratio = 0.25\nspeed = 100.0"),
                             "uavs[0].speed_ratio", "exactly one of"),
    "invalid toml": (edit("\n[origin]\n", "\n[origin\n"), "m.toml", "invalid TOML"),
    "bad link profile": (edit("[planner]\n", '[link]\nprofile = "mavros"\n\n[planner]\n'),
                         "link.profile = 'mavros'", "must be one of generic, px4, ardupilot"),
    "slow setpoint rate": (edit("[planner]\n", "[link]\nsetpoint_rate = 1.0\n\n[planner]\n"),
                           "link.setpoint_rate = 1.0", "must be >= 2 Hz"),
    "guidance gain out of range": (
        edit("[planner]\n", "[link.guidance]\nomega = 5.0\n\n[planner]\n"),
        "link.guidance.omega = 5.0", "must be in (0, 2] rad/s"),
    "unknown guidance key": (
        edit("[planner]\n", "[link.guidance]\nkp = 1.0\n\n[planner]\n"),
        "link.guidance.kp", "unknown key"),
    "not a table": (edit("[origin]\nlat = 47.397742\nlon = 8.545594\nalt = 488.0\n",
                         "origin = 3\n"), "origin = 3", "must be a table"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_validation_error_is_one_line_exit_2(case, tmp_path):
    text, key, reason = CASES[case]
    path = tmp_path / "m.toml"
    path.write_text(text)
    res = run_cli("check", str(path))
    assert res.code == 2, res
    lines = res.err.strip().splitlines()
    assert len(lines) == 1, res.err
    assert "Traceback" not in res.err and res.out == ""
    assert lines[0].startswith(f"phantom: error: {path}"), lines[0]
    assert key in lines[0] and reason in lines[0], lines[0]


def test_missing_file_is_one_line(tmp_path):
    res = run_cli("plan", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o.mcap"))
    assert res.code == 2 and len(res.err.strip().splitlines()) == 1
    assert "no such file or built-in scenario" in res.err
    assert not (tmp_path / "o.mcap").exists()


def test_check_accepts_the_builtins():
    for name in ("paper", "parallel"):
        res = run_cli("check", name)
        assert res.code == 0 and "ok" in res.out, res


def test_scenario_show_round_trips(tmp_path):
    res = run_cli("scenario", "show", "paper")
    assert res.code == 0
    path = tmp_path / "paper.toml"
    path.write_text(res.out)
    assert parse(res.out, str(path)).problem().n == load("paper").problem().n
    assert load(str(path)).to_dict() | {"source": ""} == load("paper").to_dict() | {"source": ""}


def test_scenarios_lists_both():
    res = run_cli("scenarios")
    assert res.code == 0
    assert {line.split()[0] for line in res.out.splitlines()} >= {"paper", "parallel"}
    assert set(scenarios.names()) >= {"paper", "parallel"}


def test_unknown_scenario_show():
    res = run_cli("scenario", "show", "nope")
    assert res.code == 2 and "no built-in scenario 'nope'" in res.err


def test_uav_by_position_on_the_line_is_accepted():
    # U1 at 30 % of the way from R1 (0, 0) to the phantom (30000, 25000)
    text = edit(U1, 'id = "U1"\nradar = "R1"\nx = 9000.0\ny = 7500.0\nspeed_ratio = 0.25')
    m = parse(text, "m.toml")
    assert m.uavs[0].los_fraction == pytest.approx(0.3)


def test_uav_limits_override_the_shared_ones():
    text = edit("speed_ratio = 0.25     # v_i/v, constant in flight\n",
                "speed_ratio = 0.25\n[uavs.limits]\ntorque_max = 0.05\n")
    m = parse(text, "m.toml")
    assert m.uavs[0].limits.torque_max == 0.05 and m.uavs[0].limits.speed_min == 85.0
    assert m.uavs[1].limits.torque_max == 0.04


def test_signing_key_is_never_written_out():
    m = parse(edit("[planner]\n", '[link]\nsigning_key = "s3cret"\n\n[planner]\n'), "m.toml")
    assert m.link.signing_key == "s3cret"
    assert m.to_dict()["link"]["signing_key"] == "<set>" and "s3cret" not in repr(m)


def test_guidance_settings_are_read_and_recorded():
    text = paper_text().replace("[planner]\n", "[link.guidance]\nomega = 0.3\nlead = 0.5\n"
                                "bank_max = 35.0\n\n[planner]\n")
    m = parse(text, "m.toml")
    g = m.link.guidance
    assert (g.gains.omega, g.gains.lead, g.bank_max) == (0.3, 0.5, 35.0)
    assert g.gains.zeta == 0.8  # the default for what the file does not say
    assert m.to_dict()["link"]["guidance"]["gains"]["omega"] == 0.3
