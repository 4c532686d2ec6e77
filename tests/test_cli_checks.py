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
