"""Checks the CLI makes before it opens anything: one line, exit 2, no file left."""

from __future__ import annotations

from mavlink_bridge.link import parse_url
from tests.conftest import run_cli


def test_udp_is_mavproxys_spelling_of_udpin():
    assert parse_url("udp:127.0.0.1:14550") == ("udpin", "127.0.0.1", 14550)


def test_bad_connect_options_leave_no_log_behind(tmp_path):
    out = tmp_path / "f.mcap"
    for connect, said in (("U9=udp:127.0.0.1:5", "no UAV 'U9'"),
                          ("U1=udp:127.0.0.1:abc", "port 'abc' is not a number"),
                          ("U1=serial:/dev/x", "expected udpin:HOST:PORT")):
        res = run_cli("fly", "paper", "--connect", connect, "--out", str(out))
        assert res.code == 2, res.err
        lines = res.err.strip().splitlines()
        assert len(lines) == 1 and said in lines[0], lines
        assert not out.exists()


def test_a_misspelt_uav_key_is_named_as_unknown(tmp_path):
    from mission import scenarios

    path = tmp_path / "m.toml"
    path.write_text(scenarios.text("paper").replace("speed_ratio = 0.25     # v_i/v",
                                                    "speed_ration = 0.25  # v_i/v", 1))
    res = run_cli("check", str(path))
    assert res.code == 2
    assert "uavs[0].speed_ration: unknown key" in res.err


def test_speed_without_mavlink_is_refused(tmp_path):
    res = run_cli("replay", str(tmp_path / "none.mcap"), "--rrd", str(tmp_path / "x.rrd"),
                  "--speed", "3")
    assert res.code == 2 and "--speed paces a --mavlink replay only" in res.err


def test_version():
    res = run_cli("--version")
    assert res.code == 0 and res.out.startswith("phantom ")


def test_a_missing_or_empty_signing_key_file_is_one_line(tmp_path):
    empty = tmp_path / "empty"
    empty.write_text("\n")
    for path, why in ((tmp_path / "nokey", "No such file"), (empty, "expected one line")):
        out = tmp_path / "f.mcap"
        res = run_cli("fly", "paper", "--signing-key-file", str(path), "--out", str(out))
        assert res.code == 2 and why in res.err and len(res.err.strip().splitlines()) == 1, res
        assert not out.exists()


def test_a_mission_name_too_long_or_with_a_newline_is_one_line():
    for name in ("a" * 300, "a\nb"):
        res = run_cli("check", name)
        assert res.code == 2 and "Traceback" not in res.err, res
        assert len(res.err.strip().splitlines()) == 1, res.err


def test_a_radar_on_the_phantom_and_an_overlong_id_are_mission_errors(tmp_path):
    from mission import scenarios

    text = scenarios.text("paper")
    cases = {"radar on the phantom": (text.replace('id = "R1"\nx = 0.0\ny = 0.0',
                                                   'id = "R1"\nx = 30000.0\ny = 25000.0'),
                                      "phantom's start"),
             "id with a space": (text.replace('id = "U1"', 'id = "U 1"'), "letters, digits"),
             "dt too small": (text.replace("dt = 1.0", "dt = 1e-9"), "in [0.01, 60] s")}
    for label, (mutated, why) in cases.items():
        path = tmp_path / "m.toml"
        path.write_text(mutated)
        res = run_cli("check", str(path))
        assert res.code == 2 and why in res.err, (label, res)
        assert len(res.err.strip().splitlines()) == 1, res.err


def test_bad_rerun_targets_leave_no_log_behind(tmp_path):
    out = tmp_path / "f.mcap"
    for target, said in (("foo.txt", "expected spawn, serve"),
                         (str(tmp_path / "nodir" / "x.rrd"), "no folder")):
        res = run_cli("fly", "paper", "--rerun", target, "--out", str(out))
        assert res.code == 2 and said in res.err, res
        assert len(res.err.strip().splitlines()) == 1
        assert not out.exists()


def test_progress_bar_on_a_terminal_only(tmp_path):
    import io

    from mission.cli import Progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, pipe = Tty(), io.StringIO()
    for out in (tty, pipe):
        bar = Progress("replaying f.mcap", out=out)
        bar(0.5)
        bar.done()
    assert "replaying f.mcap [" in tty.getvalue() and " 50%" in tty.getvalue()
    assert tty.getvalue().endswith("\r")  # cleared
    assert pipe.getvalue() == ""  # a pipe or a file gets no bar


def test_a_counted_progress_bar_shows_its_rate_and_time_left(monkeypatch):
    import io

    from mission.cli import common as cli

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    clock = iter([100.0, 110.0])  # made at t=100; a quarter done 10 s later
    monkeypatch.setattr(cli.time, "monotonic", lambda: next(clock))
    out = Tty()
    bar = cli.Progress("sweep 400 cases", out=out, total=400, unit="cases")
    bar(0.25)
    assert " 25%, 10 cases/s, 0:30 left" in out.getvalue()


def test_error_lines_stay_short_whatever_the_input(tmp_path):
    """About 300 characters at most, the file, key and value still readable: a TOML
    header 5,000 levels deep, a path of 600 characters, an id of 5,000."""
    from mission import scenarios

    deep = tmp_path / "deep.toml"
    deep.write_text(scenarios.text("paper") + "\n[uavs.limits." + ".".join(["a"] * 5000)
                    + "]\n")
    far = tmp_path.joinpath(*["d" * 100] * 6)
    far.mkdir(parents=True)
    (far / "m.toml").write_text("x = 1\n")
    for args, said in ((("check", str(deep)), "deep.toml"),
                       (("check", str(far / "m.toml")), "m.toml: origin: missing"),
                       (("sim", "paper", "--vehicles", "U" * 5000), "--vehicles: no UAV 'UUU"),
                       (("fly", "paper", "--connect", "U1=udp:127.0.0.1:" + "9" * 5000),
                        "port")):
        res = run_cli(*args)
        assert res.code == 2, (args[0], res.err[:300])
        lines = res.err.strip().splitlines()
        assert len(lines) == 1 and len(lines[0]) <= 300 and said in lines[0], lines


def test_options_take_negative_numbers(tmp_path):
    """`--wind -10,5` is the wind, as `--wind=-10,5` is; a negative speed-up is refused by
    the tool, in its words, not taken for an unknown option."""
    out = tmp_path / "w.mcap"
    res = run_cli("plan", "windy", "--wind", "-10,5", "--out", str(out))
    assert res.code == 0, res.err
    res = run_cli("sim", "paper", "--speedup", "-2")
    assert res.code == 2 and "--speedup -2: must be > 0" in res.err, res.err


def test_a_flight_that_lost_many_vehicles_says_which_and_the_likely_cause():
    """One line: the vehicles lost (the first first), and with the setpoint rate not kept,
    that the machine may not keep up with the team."""
    from types import SimpleNamespace

    from mission.cli.flying import _lost_line

    team = {f"U{k}": None for k in range(1, 1025)}
    slow = SimpleNamespace(vehicles=team, rate_kept=0.83, rate_hz=10.0)
    line = _lost_line(slow, ["U389", "U203", "U204", "U390", "U391"])
    assert line.startswith("vehicles lost: U203, U204, U389, U390, U391 (5 of 1024; U389 first)")
    many = _lost_line(slow, [f"U{k}" for k in (*range(482, 496), 448, *range(497, 513))])
    assert many.startswith("vehicles lost: U448, U482-U495, U497-U512 (31 of 1024; U482 first)")
    assert "kept 83 % of its 10 Hz setpoint rate" in line and "1024 vehicles" in line
    kept = SimpleNamespace(vehicles=team, rate_kept=1.0, rate_hz=10.0)
    assert _lost_line(kept, ["U2"]) == "vehicle U2 lost"
