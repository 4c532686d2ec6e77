"""Go/no-go before the gates: the mission re-planned with its vote in the wind the
vehicles measured, and what each ``launch.no_go`` choice then does (lockstep flights
against the built-in simulator, whose wind the mission does not know)."""

from __future__ import annotations

import itertools
import math

import pytest

from logs.reader import LogReader
from mission import joinplan
from mission.errors import MissionError
from mission.flight import gonogo
from mission.loader import load, parse
from mission.scenarios import text as scenario_text
from mission.vehicles import gates
from planner import Planner, joinup

TAILWIND = "10,0"  # from the west: plane's start states are below 14 m/s airspeed in it
CROSSWIND = "0,8"


def _planner(m, wind: tuple[float, float]) -> Planner:
    p = Planner(m.problem())
    n = len(m.uavs)
    p.set_wind([wind[0]] * n, [wind[1]] * n)
    return p


def test_a_tailwind_that_breaks_the_start_is_a_no_go_naming_the_limit_and_the_wind():
    m = load("plane")
    check = gonogo.Check(_planner(m, (10.0, 0.0)), -30.0, True)
    assert check.advance(1) is not None  # the first horizon already breaks
    d = check.decision
    assert not d.go and d.failure is not None
    assert (d.failure.vehicle, d.failure.limit) == ("U1", "speed")
    assert d.line == ("no-go: infeasible in the measured wind (10.0, 0.0) m/s with the binary "
                      "vote: U1 airspeed 12.3 m/s below its minimum 14 at t=0.00 s")
    rec = d.record()
    assert rec["decision"] == "no-go" and rec["wind"] == [10.0, 0.0]
    assert rec["failure"]["limit"] == "speed" and rec["failure"]["bound"] == 14.0


def test_a_crosswind_is_a_go_with_the_least_margin_in_its_unit():
    m = load("plane")
    check = gonogo.Check(_planner(m, (0.0, 8.0)), -30.0, True)
    steps = 0
    while check.advance() is None:
        steps += 1
    d = check.decision
    assert d.go and d.failure is None and steps >= 10  # spread over the ticks
    vid, limit, value, unit = d.margin
    assert vid in {u.id for u in m.uavs} and value > 0.0
    assert d.line.startswith("go: feasible in the measured wind (0.0, 8.0) m/s, least margin ")
    assert d.line.endswith(f"{vid} {limit} {value:.3g} {unit}")
    # the check plans a copy: the live planner it was given has not moved
    live = _planner(m, (0.0, 8.0))
    gonogo.Check(live, 0.0, True).finish()
    assert live.t == 0.0 and live.stop is None


def test_the_check_plans_what_planning_alone_plans():
    """The check's horizons are the planner's own: the same stop, at the same time."""
    m = load("plane")
    d = gonogo.Check(_planner(m, (0.0, 5.0)), 0.0, True)
    d.finish()
    alone = _planner(m, (0.0, 5.0))
    alone.run()
    assert d.p.stop == alone.stop and d.p.t == alone.t


def test_wind_estimates_settle_over_ten_seconds_within_half_a_metre_per_second():
    s = gonogo.WindSettle()
    for k in range(10):
        s.add(float(k), {"U1": (5.0 + 0.01 * k, 0.0), "U2": (5.0, 0.1)})
    assert s.settled(["U1", "U2"], 9.0)
    assert not s.settled(["U1", "U2", "U3"], 9.0)  # U3 has no estimate
    s.add(10.0, {"U1": (6.0, 0.0), "U2": (5.0, 0.1)})  # a gust: U1 moved 1 m/s
    assert not s.settled(["U1", "U2"], 10.0)
    fresh = gonogo.WindSettle()
    for k in range(5):
        fresh.add(float(k), {"U1": (5.0, 0.0)})
    assert not fresh.settled(["U1"], 4.0)  # five seconds are not ten


def test_a_tailwind_shifts_the_join_ups_band_so_it_cannot_plan_an_early_gate():
    """A vehicle at its minimum airspeed in a tailwind is ``speed_min + w`` fast over the
    ground: the transit never plans slower than that (holding orbits take the slack)."""
    m = load("plane")
    g = gates(m)[0]
    lim = m.uavs[0].limits
    ux, uy = math.cos(g.heading), math.sin(g.heading)
    dep = joinplan.Departure(g.x - 1500 * ux, g.y - 1500 * uy, g.heading, 60.0)
    calm = joinplan.vehicle(m, 0, dep, g)
    tail = joinplan.vehicle(m, 0, dep, g, (7.0 * ux, 7.0 * uy))
    head = joinplan.vehicle(m, 0, dep, g, (-7.0 * ux, -7.0 * uy))
    assert calm.speed_min == pytest.approx(max(lim.speed_min, 0.9 * g.speed))
    assert tail.speed_min == pytest.approx(lim.speed_min + 7.0)
    assert tail.speed_min > calm.speed_min
    assert head.speed_max < calm.speed_max  # into the wind it cannot go as fast
    assert tail.radius > calm.radius  # turns at the fastest airspeed they take
    _, paths = joinup.schedule([tail], m.launch.run_in)
    assert paths[0].speed >= lim.speed_min + 7.0 - 1e-9


@pytest.mark.parametrize("extra, key, words", [
    ('no_go = "wait"', "launch.no_go", "one of"),
    ("hold_timeout = 1.0", "launch.hold_timeout", "in [10, 7200] s"),
])
def test_bad_no_go_keys_are_named(extra, key, words):
    text = scenario_text("plane").replace('end = "loiter"', f'end = "loiter"\n{extra}')
    with pytest.raises(MissionError) as err:
        parse(text, "m.toml")
    assert err.value.key == key and words in str(err.value)


def test_hold_needs_a_ground_start():
    text = scenario_text("paper") + '\n[launch]\nno_go = "hold"\n'
    with pytest.raises(MissionError) as err:
        parse(text, "m.toml")
    assert err.value.key == "launch.no_go" and "ground" in str(err.value)


def _fly(tmp_path, wind: str, launch: str = "", mission: str = "plane"):
    from tests.flightkit import lockstep_flight

    path = tmp_path / "m.toml"
    path.write_text(scenario_text(mission).replace('end = "loiter"', f'end = "loiter"\n{launch}'))
    out = tmp_path / "f.mcap"
    res, _ = lockstep_flight("--out", str(out), mission=str(path),
                             sim_args=("--wind", wind))
    return res, out


def _decisions(out) -> list[dict]:
    return [m for _, _, m in LogReader(out).messages(["/flight/go"])]


def _said(out) -> list[str]:
    """The flight's news as its log holds it (the console's, without --quiet)."""
    return [m["message"] for _, _, m in LogReader(out).messages(["/log"])
            if m.get("name") == "flight"]


def test_a_tailwind_aborts_before_the_gates(tmp_path):
    res, out = _fly(tmp_path, TAILWIND)
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert err == ['phantom: error: no-go: infeasible in the measured wind (10.0, 0.0) m/s '
                   'with the binary vote: U1 airspeed 12.3 m/s below its minimum 14 at '
                   't=0.00 s (launch.no_go = "abort")'], res.stderr
    said = _said(out)
    assert "recovery: U1, U2, U3, U4 in LOITER" in said
    assert not any(x.startswith("gate:") for x in said)  # decided before any gate
    (d,) = _decisions(out)
    assert d["decision"] == "no-go" and d["action"] == "abort" and d["t"] < 0.0
    assert d["wind"] == pytest.approx([10.0, 0.0], abs=0.05)
    assert not any(m for _, _, m in LogReader(out).messages(["/vehicle/U1/state"]))
    from tests.conftest import run_cli

    rep = run_cli("report", str(out), "--out", str(tmp_path / "rep"))
    assert rep.code == 0, rep.err
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "Flight: stopped before the gates: no-go: infeasible" in page
    assert "[abort]" in page


@pytest.mark.parametrize("how", ["abort", "hold"])
def test_a_vehicle_that_cannot_make_its_gate_is_a_no_go_before_the_run(tmp_path, how):
    """The simulator diverts U2 in the join-up (it flies elsewhere whatever it is sent, as
    a PX4 once circled on its own): once U2 is further from its join-up reference than
    its speed band can make up by the gates, the flight says so in one line, before a run
    it could not be tracked on. ``abort``: recovery, exit 2. ``hold``: the team holds,
    is cleared and joins up again from where it is, once; U2, still diverted, misses
    again, and that aborts."""
    from tests.flightkit import lockstep_flight

    path = tmp_path / "m.toml"
    path.write_text(scenario_text("sih").replace('no_go = "hold"', f'no_go = "{how}"'))
    out = tmp_path / "f.mcap"
    res, _ = lockstep_flight("--out", str(out), mission=str(path), timeout=300.0,
                             sim_args=("--divert", "U2@50:0,0"))
    assert res.returncode == 2, res.stdout + res.stderr
    (err,) = res.stderr.strip().splitlines()
    assert err.startswith("phantom: error: no-go: U2 cannot make its gate, "), err
    assert "before the gates" in err and "(to the 25 m tracking tolerance)" in err, err
    tail = '; again after a hold (launch.no_go = "hold")' if how == "hold" else \
        ' (launch.no_go = "abort")'
    assert err.endswith(tail), err
    said = _said(out)
    assert "recovery: U1, U2, U3, U4 in LOITER" in said
    assert not any(m for _, _, m in LogReader(out).messages(["/vehicle/U2/state"]))
    ds = [(d["decision"], d["action"], d.get("check")) for d in _decisions(out)]
    missed = ("no-go", "abort", "join-up")
    if how == "abort":
        assert ds == [("go", "fly", None), missed], ds
    else:
        assert ds == [("go", "fly", None), ("no-go", "hold", "join-up"), ("go", "fly", None),
                      missed], ds
        assert any(x.startswith("hold: every vehicle loiters") for x in said)
        assert sum(x.startswith("join-up: the team crosses") for x in said) == 2, said
    assert all(d["t"] < 0.0 for d in _decisions(out))


def test_a_tailwind_holds_then_aborts_at_the_hold_timeout(tmp_path):
    res, out = _fly(tmp_path, TAILWIND, 'no_go = "hold"\nhold_timeout = 30.0')
    assert res.returncode == 2, res.stdout + res.stderr
    said = _said(out)
    assert "hold: every vehicle loiters where it is; checked again every 10 s for up to " \
        "30 s" in said
    rechecks = [x for x in said if x.startswith("hold: no-go:")]
    assert len(rechecks) >= 2, said
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("phantom: error: no-go: infeasible in the "
                                               "measured wind (10.0, 0.0) m/s")
    assert err[0].endswith("(held 30 s: launch.hold_timeout)"), err
    ds = _decisions(out)
    assert ds[0]["action"] == "hold" and all(d["decision"] == "no-go" for d in ds)


def test_a_tailwind_tries_the_graded_vote_then_aborts(tmp_path):
    res, out = _fly(tmp_path, TAILWIND, 'no_go = "graded"')
    assert res.returncode == 2, res.stdout + res.stderr
    assert 'no-go: the graded vote, which never stalls, flies instead (launch.no_go = ' \
        '"graded"): checked first' in _said(out)
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "with the graded vote" in err[0] \
        and err[0].endswith("(the graded vote too)"), err
    ds = _decisions(out)
    assert [(d["vote"], d["action"]) for d in ds] == [("binary", "graded"),
                                                      ("graded", "abort")]


def test_a_crosswind_is_a_go_in_the_log_and_the_summary(tmp_path):
    res, out = _fly(tmp_path, CROSSWIND)
    assert res.returncode == 0, res.stdout + res.stderr
    said = [x for x in _said(out) if x.startswith("go: ")]
    assert len(said) == 2, said  # when it was decided, and in the summary
    assert said[0] == said[1] and "measured wind (0.0, 8.0) m/s" in said[0], said
    assert "  " + said[0] in res.stdout.splitlines()  # the printed summary
    (d,) = _decisions(out)
    assert d["decision"] == "go" and d["action"] == "fly" and d["t"] < 0.0
    assert d["least_margin"]["value"] > 0.0 and d["least_margin"]["unit"]


def test_gates_in_a_tailwind_are_met_on_time(tmp_path):
    """UAVs whose minimum airspeed is 18 m/s, with gates at 22 m/s, in a 3 m/s tailwind:
    the join-up cannot slow them below 21 m/s over the ground; it adds holding time
    instead, and the team crosses its gates together, on its marks."""
    from tests.flightkit import lockstep_flight

    path = tmp_path / "m.toml"
    path.write_text(scenario_text("plane").replace("speed_min = 14.0", "speed_min = 18.0"))
    res, _ = lockstep_flight("--out", str(tmp_path / "f.mcap"), mission=str(path),
                             sim_args=("--wind", "2,0"))
    assert res.returncode == 0, res.stdout + res.stderr
    gate = [x for x in res.stdout.splitlines() if x.startswith("  gate: ")]
    assert len(gate) == 4
    off = [float(x.split(" off by ")[1].split(" m")[0]) for x in gate]
    timing = [float(x.split("timing ")[1].split(" s")[0]) for x in gate]
    assert max(off) <= 10.0 and max(timing) - min(timing) <= 0.5, gate
    assert min(timing) > -0.5, gate  # none early


def test_a_hold_goes_once_the_wind_allows(tmp_path):
    """The tailwind drops to calm (the simulator's weather changes) while the team holds:
    a later check is a go, the team joins up again from where it loiters, and flies the
    run to its end."""
    from tests.flightkit import lockstep_flight

    path = tmp_path / "m.toml"
    path.write_text(scenario_text("plane").replace(
        'end = "loiter"', 'end = "loiter"\nno_go = "hold"\nhold_timeout = 300.0'))
    out = tmp_path / "f.mcap"
    res, _ = lockstep_flight("--out", str(out), mission=str(path), timeout=300.0,
                             sim_args=("--wind", TAILWIND, "--wind-shift", "120:0,0"))
    assert res.returncode == 0, res.stdout + res.stderr
    ds = _decisions(out)
    assert (ds[0]["decision"], ds[0]["action"]) == ("no-go", "hold")
    assert (ds[-1]["decision"], ds[-1]["action"]) == ("go", "fly")
    assert ds[-1]["wind"] == pytest.approx([0.0, 0.0], abs=0.05)
    assert all(d["t"] < 0.0 for d in ds)  # all before the gates, the hold's too
    # nothing of the hold is dated as the run: the run's wind samples start at its start
    winds = [m["t"] for _, _, m in LogReader(out).messages(["/wind"])]
    assert winds and all(b > a for a, b in itertools.pairwise(winds))
    said = _said(out)
    first = said.index(next(x for x in said if x.startswith("hold: every vehicle")))
    rejoin = [x for x in said[first:] if x.startswith("join-up: the team crosses")]
    assert len(rejoin) == 1, said  # joined up again after the hold
    gate = [x for x in res.stdout.splitlines() if x.startswith("  gate: ")]
    assert len(gate) == 4 and max(float(x.split(" off by ")[1].split(" m")[0])
                                  for x in gate) <= 10.0, gate


def test_an_air_start_decides_before_its_first_setpoint(tmp_path):
    """paper in the air, in a 15 m/s wind from the west its mission does not know: the
    run re-planned in it breaks U2's airspeed; the flight says so before it flies (no
    run that stops in its first seconds), exit 2."""
    res, out = _fly(tmp_path, "15,0", mission="paper")
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "phantom: error: no-go: infeasible in the measured wind (15.0, 0.0) m/s with the "
        "binary vote: U2 airspeed"), err
    (d,) = _decisions(out)
    assert d["decision"] == "no-go" and d["t"] < -1e5  # before the clock ran
    assert not [m for _, _, m in LogReader(out).messages(["/vehicle/U1/setpoint"])]


def test_an_air_start_in_a_crosswind_is_a_go_and_flies(tmp_path):
    res, out = _fly(tmp_path, "0,15", mission="paper")
    assert res.returncode == 0, res.stdout + res.stderr
    (d,) = _decisions(out)
    assert d["decision"] == "go" and d["wind"] == pytest.approx([0.0, 15.0], abs=0.05)
