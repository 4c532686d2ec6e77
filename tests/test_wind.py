"""Wind: the UAVs' limits bound their air-relative motion (planner), the command line's
--wind, and the mission's [wind]."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import planner
from mission.errors import MissionError
from mission.loader import load, parse, with_wind
from planner.limits import quantities
from tests.conftest import run_cli


def _ground_samples(wind, airspeed=90.0, air_turn=0.03, h=0.05, k=4200):
    """A UAV flying a steady circle through the air mass, as the ground sees it: its
    ground speed, course, turn rate and acceleration vary; its air motion does not."""
    t = h * np.arange(k)
    psi = 0.3 + air_turn * t
    gx, gy = airspeed * np.cos(psi) + wind[0], airspeed * np.sin(psi) + wind[1]
    ax, ay = -airspeed * air_turn * np.sin(psi), airspeed * air_turn * np.cos(psi)
    v = np.hypot(gx, gy)
    ys = np.zeros((k, 5, 2, 1))
    dys = np.zeros_like(ys)
    ys[:, 2, 1, 0] = np.arctan2(gy, gx)
    ys[:, 3, 1, 0] = v
    ys[:, 4, 1, 0] = (gx * ay - gy * ax) / v**2
    dys[:, 3, 1, 0] = (gx * ax + gy * ay) / v
    ys[:, 3, 0, 0] = 400.0  # the phantom: ground-relative, untouched
    return ys, dys, h


@pytest.mark.parametrize("wind", [(15.0, 0.0), (-7.0, 12.0), (0.0, -25.0)])
def test_a_steady_circle_in_the_air_mass_is_steady_air_relative(wind):
    ys, dys, h = _ground_samples(wind)
    speed, turn, force, torque, _ = quantities(ys, dys, wind, h)[:, :, 1, 0]
    assert np.ptp(ys[:, 3, 1, 0]) > 1.9 * math.hypot(*wind)  # it swings by twice the wind
    np.testing.assert_allclose(speed, 90.0, atol=1e-9)
    np.testing.assert_allclose(turn, 0.03, atol=1e-12)
    np.testing.assert_allclose(force, 0.0, atol=1e-9)
    np.testing.assert_allclose(torque[1:-1], 0.0, atol=1e-9)  # central differences inside
    q = quantities(ys, dys, wind, h)
    np.testing.assert_array_equal(q[:, :, 0], quantities(ys, dys)[:, :, 0])  # phantom


def test_calm_is_the_identity():
    ys, dys, h = _ground_samples((0.0, 0.0))
    q = quantities(ys, dys, (0.0, 0.0), h)
    np.testing.assert_array_equal(q[0], ys[:, 3])
    np.testing.assert_array_equal(q[3], dys[:, 4])


def test_a_crosswind_plan_keeps_every_uav_inside_its_airspeed_band():
    m = load("windy")
    result = planner.plan(m.problem())
    assert result.stop.kind == "reached"
    states = np.concatenate([h.states for h in result.horizons])
    th, v = states[:, 2, 1], states[:, 3, 1]
    air = np.hypot(v * np.cos(th) - m.wind[0], v * np.sin(th) - m.wind[1])
    for i, u in enumerate(m.uavs):
        assert u.limits.speed_min - 1e-6 <= air[:, i].min()
        assert air[:, i].max() <= u.limits.speed_max + 1e-6
    # and the same plan in calm would have put them elsewhere in the band
    calm = planner.plan(dataclasses.replace(m.problem(), wind=(0.0, 0.0)))
    assert calm.stop.kind == "reached"


def test_paper_in_25_m_s_from_the_west_names_the_uav_limit_time_and_value(tmp_path):
    out = tmp_path / "p.mcap"
    res = run_cli("plan", "paper", "--wind", "25,0", "--out", str(out))
    assert res.code == 2 and "Traceback" not in res.err
    line, = res.err.strip().splitlines()
    assert "U1 airspeed 75.54 m/s below its minimum 85 at t=0.00 s in wind (25, 0)" in line
    assert not out.exists()


def test_a_wind_that_breaks_a_limit_in_flight_stops_the_plan_with_the_culprit():
    m = with_wind(load("paper"), (0.0, -20.0))
    result = planner.plan(m.problem())
    assert result.stop.kind == "infeasible"
    f = result.stop.failure
    assert (f.vehicle, f.limit, f.wind) == ("U3", "speed", (0.0, -20.0))
    assert f.value > 115.0 and 40.0 < f.t < 50.0
    assert "U3 airspeed 115.0" in result.stop.message and "above its maximum 115" in \
        result.stop.message


def test_wind_keys_are_checked():
    text = load("windy").source  # a scenario name; take the file text instead
    from mission import scenarios

    base = scenarios.text("windy")
    assert text == "<scenario windy>"
    with pytest.raises(MissionError, match=r"wind.eats.*unknown key"):
        parse(base.replace("north = 0.0", "north = 0.0\neats = 1"), "w.toml")
    with pytest.raises(MissionError, match=r"wind.east = 500.0: must be within"):
        parse(base.replace("east = 15.0 ", "east = 500.0 "), "w.toml")
    res = run_cli("check", "windy")
    assert res.code == 0 and "wind (15, 0) m/s" in res.out
    res = run_cli("check", "windy", "--wind", "nan,0")
    assert res.code == 2 and "--wind" in res.err


def test_the_simulator_starts_crabbed_in_the_mission_wind():
    from mission.vehicles import sim_config

    m = load("windy")
    cfg = sim_config(m)
    start = planner.plan(m.problem()).horizons[0].states[0]
    for i, v in enumerate(cfg.vehicles):
        ground = (v.speed * math.cos(v.heading) + m.wind[0],
                  v.speed * math.sin(v.heading) + m.wind[1])
        th, speed = start[2, 1, i], start[3, 1, i]
        np.testing.assert_allclose(ground, (speed * math.cos(th), speed * math.sin(th)),
                                   atol=1e-9)


@pytest.mark.integration
def test_windy_flies_in_a_crosswind_tracked_coherent_and_in_one_cell(tmp_path):
    """15 m/s from the north, flown against the simulator (which flies in that air): the
    targets of the windy scenario, the wind on /wind, the radars' view on /metrics."""
    from tests.flightkit import lockstep_flight, topics

    out = tmp_path / "windy.mcap"
    res, _ = lockstep_flight("--speedup", "10", "--wind=0,-15", "--out", str(out),
                             mission="windy", sim_args=("--speedup", "10", "--wind=0,-15"))
    assert res.returncode == 0, res.stdout + res.stderr
    tracking = [float(x.split("max tracking error ")[1].split(" m")[0])
                for x in res.stdout.splitlines() if "max tracking error" in x]
    assert len(tracking) == 4 and max(tracking) <= 10.0
    spread = float(res.stdout.split("max 3-D coherence spread ")[1].split(" m")[0])
    assert spread <= 25.0
    assert "one resolution cell for every radar: yes, throughout" in res.stdout
    t = topics(out)
    winds = [m for _, m in t["/wind"]]
    assert winds and all(w["mission"] == [0.0, -15.0] for w in winds)
    for w in winds[3:]:  # the autopilots' own estimates (WIND), taken into the plan
        assert set(w["source"].values()) == {"autopilot"}
        assert math.hypot(w["planned"][0] - 0.0, w["planned"][1] + 15.0) < 0.5
    view = [m for _, m in t["/metrics"] if "radars" in m]
    assert len(view) > 100
    assert max(abs(r["elevation_error"]) for m in view for r in m["radars"].values()) <= 1.0
    assert all(all(m["in_cell"].values()) for m in view)


def test_a_bank_limit_bounds_the_turn_rate_as_a_coordinated_turn():
    from mission import scenarios
    from planner.model import GRAVITY

    text = scenarios.text("windy").replace("min_turn_radius = 1500.0\nbank_max = 30.0",
                                           "bank_max = 30.0", 1)
    m = parse(text, "bank.toml")
    lim = m.uavs[0].limits
    assert lim.min_turn_radius is None and lim.bank_max == pytest.approx(math.radians(30))
    assert lim.turn_bound(100.0) == pytest.approx(GRAVITY * math.tan(math.radians(30)) / 100)
    assert planner.plan(m.problem()).stop.kind == "reached"
    steep = planner.plan(parse(text.replace("bank_max = 30.0", "bank_max = 5.0"),
                               "b.toml").problem())
    assert steep.stop.kind != "reached"  # the team goal breaks the bank limit: voted down
    fails = [f for h in steep.decisions for f in h.failures.values() if f is not None]
    assert fails and all(f.wind == m.wind for f in fails)
    first = next(f for f in fails if f.limit == "turn_rate")
    assert "air-relative turn rate" in first.describe()
    # the bound crossed is the bank's, g tan(5 deg) / airspeed, at an airspeed in the band
    airspeed = GRAVITY * math.tan(math.radians(5.0)) / first.bound
    assert 70.0 <= airspeed <= 130.0 and abs(first.value) > first.bound
    with pytest.raises(MissionError, match=r"bank_max = 95\.0: must be in"):
        parse(text.replace("bank_max = 30.0", "bank_max = 95.0"), "b.toml")


def _layered(above: float, east: float, north: float) -> str:
    from mission import scenarios

    return scenarios.text("paper").replace(
        "[planner]", f"[wind]\n[[wind.layers]]\nabove = {above}\neast = {east}\n"
                     f"north = {north}\n\n[planner]", 1)


def test_wind_layers_apply_by_altitude():
    from planner.model import wind_at

    layers = np.array([[1000.0, 5.0, 0.0], [2000.0, 10.0, -3.0]])
    east, north = wind_at((1.0, 2.0), layers, np.array([0.0, 999.9, 1000.0, 1999.0, 2500.0]))
    np.testing.assert_array_equal(east, [1.0, 1.0, 5.0, 5.0, 10.0])
    np.testing.assert_array_equal(north, [2.0, 2.0, 0.0, 0.0, -3.0])
    assert wind_at((1.0, 2.0), None, 500.0) == (1.0, 2.0)
    with pytest.raises(MissionError, match=r"wind.layers\[1\].above = 900.0: must be above"):
        parse(_layered(1000.0, 0.0, 0.0).replace(
            "[planner]", "[[wind.layers]]\nabove = 900.0\n\n[planner]", 1), "l.toml")


def test_a_uav_flies_in_the_wind_of_its_own_layer(tmp_path):
    """20 m/s from the north above 1,500 m: U3 (1,590-1,680 m) is in it and breaks its
    airspeed band at t = 44 s, as in a uniform wind; above 1,700 m only U1 (descending from
    1,800 m) meets it, early, and the mission is flown."""
    low = planner.plan(parse(_layered(1500.0, 0.0, -20.0), "l.toml").problem())
    assert low.stop.kind == "infeasible" and low.stop.failure.vehicle == "U3"
    assert low.stop.failure.wind == (0.0, -20.0) and 43.0 < low.stop.failure.t < 45.0
    high = parse(_layered(1700.0, 0.0, -20.0), "l.toml")
    result = planner.plan(high.problem())
    assert result.stop.kind == "reached"
    # U1 starts in the layer (1,800 m): its first horizons checked in (0, -20), U2 in calm
    assert high.problem().wind_at(high.start_alt(0)) == (0.0, -20.0)
    assert high.problem().wind_at(high.start_alt(1)) == (0.0, 0.0)
    res = run_cli("plan", "paper", "--wind", "0,-20", "--out", str(tmp_path / "u.mcap"))
    assert res.code == 2 and "U3 airspeed" in res.err  # the same wind everywhere: as low


@pytest.mark.integration
def test_a_layered_wind_is_flown_and_estimated_per_vehicle(tmp_path):
    """windy with 15 m/s from the north above 1,500 m and from the west below: the
    simulator flies each vehicle in its layer's air and reports that wind; the bridge plans
    each lane in its own vehicle's estimate."""
    from mission import scenarios
    from tests.flightkit import lockstep_flight, topics

    path = tmp_path / "layered.toml"
    path.write_text(scenarios.text("windy").replace(
        "north = 0.0\n\n[planner]",
        "north = 0.0\n\n[[wind.layers]]\nabove = 1500.0\neast = 0.0\nnorth = -15.0\n\n"
        "[planner]", 1))
    out = tmp_path / "layered.mcap"
    res, _ = lockstep_flight("--speedup", "10", "--out", str(out), mission=str(path),
                             sim_args=("--speedup", "10"))
    assert res.returncode == 0, res.stdout + res.stderr
    winds = [m for _, m in topics(out)["/wind"]][3:]
    assert winds
    for w in winds:  # U1 and U3 fly above 1,500 m, U2 and U4 below
        for vid, expected in (("U1", (0.0, -15.0)), ("U2", (15.0, 0.0)),
                              ("U3", (0.0, -15.0)), ("U4", (15.0, 0.0))):
            e, n = w["vehicles"][vid]
            assert math.hypot(e - expected[0], n - expected[1]) < 0.5, (vid, w)
