"""Flights against real ArduPlane SITL, from the ground: take-off, join-up, run, loiter.

They run when ``PHANTOM_ARDUPLANE`` names an ArduPlane SITL binary (``.ci/run`` sets it to
``../shared/sitl/arduplane`` when that exists) and are skipped otherwise. Each test has
its own UDP port base and SITL instance numbers.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.flightkit import ROOT, topics

BINARY = os.environ.get("PHANTOM_ARDUPLANE")
pytestmark = [
    pytest.mark.integration,
    pytest.mark.realtime,  # SITL keeps its own clock
    pytest.mark.skipif(not BINARY or not Path(BINARY).is_file(),
                       reason="no ArduPlane SITL binary: set PHANTOM_ARDUPLANE to run these"),
]
SPEEDUP = "5"  # SITL's own clock, and the flight's


def _demo(mission: str, out: Path, port_base: int, instance_base: int, *extra: str
          ) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mission.cli", "demo", mission, "--arduplane", str(BINARY),
         "--speedup", SPEEDUP, "--port-base", str(port_base), "--instance-base",
         str(instance_base), "--quiet", "--track-tolerance", "20", "--out", str(out), *extra],
        capture_output=True, text=True, cwd=ROOT, timeout=600)


def _figures(stdout: str, ids: tuple[str, ...]) -> tuple[float, float, float]:
    spread = float(stdout.split("gate timing spread ")[1].split(" s")[0])
    worst = max(float(stdout.split(f"{v}: max tracking error ")[1].split(" m")[0])
                for v in ids)
    coherence = float(stdout.split("max coherence spread ")[1].split(" m")[0])
    return spread, worst, coherence


def test_two_arduplanes_from_the_ground(tmp_path):
    out = tmp_path / "f.mcap"
    res = _demo(str(ROOT / "tests" / "missions" / "plane2.toml"), out, 48540, 40)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr
    spread, worst, coherence = _figures(res.stdout, ("U1", "U2"))
    assert spread <= 0.5 and worst <= 10.0 and coherence <= 25.0, res.stdout
    log = topics(out)
    # a real ArduPlane: its own heartbeat, its own words, and it took off in TAKEOFF (13)
    texts = [m["text"] for _, m in log["/mavlink/U1/in/STATUSTEXT"]]
    assert any(t.startswith("Takeoff to") for t in texts), texts
    assert any(m["custom_mode"] == 13 for _, m in log["/mavlink/U1/in/HEARTBEAT"])


def test_four_arduplanes_from_the_ground_in_wind(tmp_path):
    out = tmp_path / "f.mcap"
    res = _demo("plane", out, 49540, 50, "--sitl-wind", "5,270")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr
    spread, worst, coherence = _figures(res.stdout, ("U1", "U2", "U3", "U4"))
    assert spread <= 0.5 and worst <= 20.0 and coherence <= 25.0, res.stdout
