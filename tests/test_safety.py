"""The safety envelope: its geometry against brute force and closed forms, the mission keys
(each range-checked, one line naming the key), and the planned check in `phantom check`
and `plan`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mission.errors import MissionError
from mission.loader import parse
from mission.scenarios import text as scenario_text
from planner.safety import (
    KD_TEAM,
    Envelope,
    closest_pair,
    edge_names,
    least_margin,
    margins,
    nearest_pair,
)
from tests.conftest import run_cli

SQUARE = ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 7), st.integers(1, 30))
def test_the_closest_pair_is_the_brute_force_one(seed, n, s):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1000, 1000, (s, n, 3))
    t = np.arange(s) * 0.5
    got = closest_pair(t, pos)
    best = min((float(np.linalg.norm(pos[k, a] - pos[k, b])), (a, b), float(t[k]))
               for k in range(s) for a in range(n) for b in range(a + 1, n))
    assert got is not None
    assert got.distance == pytest.approx(best[0], abs=1e-9)
    assert got.pair == best[1] and got.t == best[2]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 3 * KD_TEAM), st.booleans())
def test_the_nearest_two_vehicles_are_the_brute_force_pair_small_team_or_large(seed, n,
                                                                              twin):
    """A flight's separation watch, below KD_TEAM by every pair, from it by a k-d tree:
    the same pair and distance either way, two vehicles at one point included."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-5000, 5000, (n, 3))
    if twin:
        pos[n - 1] = pos[0]
    a, b, dist = nearest_pair(pos)
    best = min(float(np.linalg.norm(pos[i] - pos[j])) for i in range(n)
               for j in range(i + 1, n))
    assert a < b
    assert dist == pytest.approx(best, abs=1e-9)
    assert float(np.linalg.norm(pos[a] - pos[b])) == dist


def test_fence_margins_are_signed_distances_to_the_nearest_edge():
    env = Envelope(inclusion=SQUARE, circles=((50.0, 50.0, 10.0),), alt_min=0.0,
                   alt_max=1000.0)
    pts = np.array([[50.0, 15.0, 500.0],   # inside: 25 m from the circle, 15 from edge 1
                    [50.0, -5.0, 500.0],   # outside the square by 5
                    [52.0, 50.0, 500.0],   # inside the circle by 8
                    [90.0, 90.0, 995.0]])  # 5 m under alt_max
    m, what = margins(env, pts)
    np.testing.assert_allclose(m, [15.0, -5.0, -8.0, 5.0])
    names = edge_names(env)
    assert [names[k] for k in what] == ["fence edge 1", "fence edge 1", "circle 1", "alt_max"]
    t = np.array([0.0, 1.0])
    worst = least_margin(env, t, pts.reshape(2, 2, 3))
    assert worst is not None
    assert (worst.margin, worst.index, worst.t, worst.edge) == (-8.0, 0, 1.0, "circle 1")


def test_the_inclusion_test_matches_the_exact_square():
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-50, 150, (500, 2)), np.zeros(500)]
    m, _ = margins(Envelope(inclusion=SQUARE), pts)
    inside = (pts[:, 0] > 0) & (pts[:, 0] < 100) & (pts[:, 1] > 0) & (pts[:, 1] < 100)
    assert np.array_equal(m > 0, inside)
    d_in = np.minimum.reduce([pts[:, 0], 100 - pts[:, 0], pts[:, 1], 100 - pts[:, 1]])
    np.testing.assert_allclose(m[inside], d_in[inside], atol=1e-9)


def bare(name: str) -> str:
    """A built-in scenario without its own [safety] sections (the test gives its own)."""
    return scenario_text(name).split("\n[safety]")[0]


def mission(extra: str) -> str:
    return bare("paper") + "\n" + extra


@pytest.mark.parametrize("extra, key, words", [
    ("[safety]\nseparation_min = -1", "safety.separation_min", "in [0, 10000] m"),
    ("[safety]\nalt_min = 100\nalt_max = 50", "safety.alt_max", "must exceed alt_min"),
    ("[safety]\nsep = 3", "safety.sep", "unknown key"),
    ("[safety.fence]\npoints = [[0, 0], [1, 1]]", "safety.fence.points", "3 to 1000"),
    ("[safety.fence]\npoints = [[0, 0], [1, 1], [2, 2]]", "safety.fence.points",
     "encloses no area"),
    ("[safety.fence]\npoints = [[0, 0], [1, 0], [0, 'a']]", "safety.fence.points[2]",
     "pair of numbers"),
    ("[safety.fence]\nlatlon = [[0, 0], [91, 0], [0, 1]]", "safety.fence.latlon[1]",
     "[lat, lon] in degrees"),
    ("[safety.fence]\n[[safety.fence.exclude]]\nx = 0\ny = 0\nradius = 0",
     "safety.fence.exclude[0].radius", "in (0, 1000000] m"),
    ("[safety.fence]\n", "safety.fence.points", "missing"),
])
def test_bad_safety_keys_are_named(extra, key, words):
    with pytest.raises(MissionError) as err:
        parse(mission(extra), "m.toml")
    assert err.value.key == key and words in str(err.value)


def test_a_fence_in_lat_lon_is_the_same_fence_in_metres():
    m = parse(mission("[safety.fence]\nlatlon = [[47.39, 8.54], [47.41, 8.54], "
                      "[47.41, 8.56]]"), "m.toml")
    poly = np.array(m.safety.inclusion)
    assert poly.shape == (3, 2)
    # 0.02 degrees of latitude is 2.2 km
    assert math.isclose(poly[1, 1] - poly[0, 1], 2224.0, rel_tol=0.01)
    recorded = json.loads(json.dumps(m.to_dict()))["safety"]  # as /mission holds it
    assert recorded["inclusion"][0] == pytest.approx(list(poly[0]))


SAFE = """
[safety]
separation_min = {sep}
alt_min = 100.0
alt_max = 8000.0

[safety.fence]
points = [[-50000, -50000], [60000, -50000], [60000, 60000], [-50000, 60000]]
"""


def test_check_reports_the_least_separation_and_margin(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(mission(SAFE.format(sep=50.0)))
    res = run_cli("check", str(path))
    assert res.code == 0, res.err
    line = next(x for x in res.out.splitlines() if x.startswith("separation:"))
    assert "least" in line and "(separation_min 50 m)" in line
    assert any(x.startswith("fence and altitude band: least margin") for x in res.out.splitlines())


def test_a_plan_closer_than_separation_min_is_refused_in_one_line(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(mission(SAFE.format(sep=9000.0)))
    for cmd in (("check", str(path)), ("plan", str(path), "--out", str(tmp_path / "p.mcap"))):
        res = run_cli(*cmd)
        assert res.code == 2, res.out
        lines = res.err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in res.err
        assert "apart (separation_min 9000 m) at t=" in lines[0] and "(run)" in lines[0]
    assert not (tmp_path / "p.mcap").exists()


def test_a_plan_out_of_the_fence_is_refused_naming_the_uav_and_the_edge(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(mission("[safety.fence]\npoints = [[-50000, -50000], [60000, -50000], "
                            "[60000, 9000], [-50000, 9000]]\n"))
    res = run_cli("check", str(path))
    assert res.code == 2
    assert "outside the fence" in res.err and "fence edge" in res.err and "at t=" in res.err


def flight(tmp_path, extra: str, *sim_args: str):
    from tests.flightkit import lockstep_flight

    path = tmp_path / "m.toml"
    path.write_text(mission(extra))
    out = tmp_path / "f.mcap"
    res, _ = lockstep_flight("--speedup", "10", "--out", str(out), mission=str(path),
                             sim_args=("--speedup", "10", *sim_args))
    return res, out


def test_two_vehicles_steered_together_stop_the_flight_in_one_line(tmp_path):
    """U4 diverted (by the simulator) onto U1's path: the planned least separation is
    5 km, flown it falls below 2 km; the flight stops, every vehicle in recovery."""
    from tests.flightkit import topics

    res, out = flight(tmp_path, SAFE.format(sep=2000.0), "--divert", "U4@5:12618,8730")
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in res.stderr
    assert err[0].startswith("phantom: error: safety: U1 and U4 ")
    assert "apart (separation_min 2000 m) at t=" in err[0]
    said = [m["message"] for _, m in topics(out)["/log"]]
    assert "recovery: U1, U2, U3, U4 in LOITER" in said
    assert "planned separation: least 5068.5 m, U1 and U4" in res.stdout
    flown = float(res.stdout.split("flown separation: least ")[1].split(" m")[0])
    assert 1900.0 < flown < 2000.0  # caught within a tick of the crossing (10 Hz, ~100 m/s)
    events = topics(out)["/safety"]
    breach = [m for _, m in events if m["event"] == "breach"]
    assert len(breach) == 1 and breach[0]["pair"] == ["U1", "U4"]
    samples = [m for _, m in events if m["event"] == "sample"]
    assert len(samples) >= 20  # once a mission second
    assert all(m["least_separation"] >= 2000.0 for m in samples)


def test_a_vehicle_flown_out_of_the_fence_stops_the_flight(tmp_path):
    """The fence's south edge 400 m under U2's start; U2 diverted south at t=3 s."""
    fence = ("[safety.fence]\npoints = [[-20000, 1980], [70000, 1980], [70000, 60000], "
             "[-20000, 60000]]\n")
    from tests.flightkit import topics

    res, out = flight(tmp_path, fence, "--divert", "U2@3:15960,-5000")
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in res.stderr
    assert err[0].startswith("phantom: error: safety: U2 ")
    assert "m outside the fence (fence edge 1) at t=" in err[0]
    out_by = float(err[0].split("safety: U2 ")[1].split(" m")[0])
    assert 0.0 < out_by < 20.0
    assert "planned fence and altitude band: least margin 400.0 m, U2 to fence edge 1" \
        in res.stdout
    # the autopilots had the fence: U2's own took its action (RTL), and kept it
    said = [(m["name"], m["message"]) for _, m in topics(out)["/log"]]
    assert ("flight", "safety: fence given to every autopilot (4 fence points), breach "
            "action FENCE_ACTION 1") in said
    assert ("U2", "autopilot says: Polygon fence breached") in said
    # ... and the conductor left U2 to it, the others to loiter
    assert ("flight", "recovery: U1, U3, U4 in LOITER") in said
    assert ("flight", "recovery: U2 in RTL, its autopilot's own fence action") in said


def test_a_batch_gives_the_least_separation_and_margin_of_planning_alone():
    """planner.batch (a sweep's planning) against mission.safety over the plan alone."""
    import planner
    from mission.safety import planned
    from planner import batch

    m = parse(mission(SAFE.format(sep=50.0)), "m.toml")
    alone = planned(m, planner.plan(m.problem()))
    (b,) = batch.plan_many([m.problem()], [m.safety])
    assert alone.closest is not None and alone.margin is not None
    assert b.separation == pytest.approx(alone.closest.distance, rel=1e-12)
    assert b.fence_margin == pytest.approx(alone.margin.margin, rel=1e-12)
    s = batch.summarise(planner.plan(m.problem()), m.safety)
    assert (s.separation, s.fence_margin) == pytest.approx((b.separation, b.fence_margin))


def test_a_join_up_closer_than_separation_min_is_refused_in_one_line():
    """Two join-up paths side by side 1.8 m apart to gates 1.8 m apart (the issue's own
    example), checked before they are flown: a layer parts them in the transit, not in
    the run-in, where both fly at their gates' altitude: refused there."""
    import dataclasses

    from mission import joinplan
    from planner import joinup

    m = parse(bare("plane") + "\n[safety]\nseparation_min = 30.0\n", "m.toml")
    m = dataclasses.replace(m, uavs=tuple(dataclasses.replace(u, alt=100.0) for u in m.uavs))
    ids = ["U1", "U2", "U3", "U4"]

    def vehicle(y: float) -> joinup.Vehicle:
        return joinup.Vehicle(joinup.Pose(0.0, y, 0.0), joinup.Pose(3000.0, y, 0.0), 200.0,
                              19.0, 25.0, 22.0, 22.0)

    t, paths = joinup.schedule([vehicle(-2000.0), vehicle(0.0), vehicle(1.8),
                                vehicle(2000.0)], 15.0)
    join = joinplan.layered(m, t, tuple(paths))
    assert join.breach(ids) == ("safety: U2 and U3 1.8 m apart (separation_min 30 m) at "
                                f"t={-m.launch.run_in:.1f} s (join-up)")
    wide = dataclasses.replace(m, safety=dataclasses.replace(m.safety, separation_min=1.0))
    join = joinplan.layered(wide, t, tuple(paths))
    assert join.breach(ids) is None
    assert join.line(ids) == f"separation: least 1.8 m, U2 and U3 at t={-t:.1f} s (join-up)"


def test_a_vehicle_taken_out_of_its_setpoint_mode_ends_the_flight(tmp_path):
    """Another ground station switches U3 to LOITER mid-run (DO_SET_MODE to the vehicle's
    own port): the conductor notices it left GUIDED, and ends the flight in one line
    rather than flying on with refused commands."""
    import socket
    import threading
    import time

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from tests.flightkit import Sim, fly, port_base, run_time

    base = port_base()
    out = tmp_path / "f.mcap"
    mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)
    loiter = mavlink.MAVLink_command_long_message(
        3, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        12, 0, 0, 0, 0, 0)  # ArduPlane's LOITER
    stop = threading.Event()

    def pilot() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            while not stop.is_set() and run_time(out) < 3.0:
                time.sleep(0.2)
            for _ in range(5):
                sock.sendto(loiter.pack(mav), ("127.0.0.1", base + 40 + 2))
                time.sleep(0.2)

    with Sim("--port-base", str(base), lockstep=True, wait=False) as sim:
        other = threading.Thread(target=pilot, daemon=True)
        other.start()
        res = fly("--port-base", str(base), "--out", str(out), lockstep=True)
        stop.set()
        sim.stop()
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert err == ["phantom: error: vehicle U3: left GUIDED for LOITER (its autopilot or "
                   "another pilot took over)"], res.stderr


def test_crossing_join_up_paths_are_layered_apart():
    """U2 and U3's join-up paths cross (mirror images, flown at one speed: they meet at
    the crossing). Checked before they are flown, U3 transits 1.5 separation_min higher,
    back at its gate's altitude before the run-in; nothing is refused."""
    import dataclasses

    from mission import joinplan
    from planner import joinup
    from planner.safety import closest_pair

    m = parse(bare("plane") + "\n[safety]\nseparation_min = 30.0\n", "m.toml")
    m = dataclasses.replace(m, uavs=tuple(dataclasses.replace(u, alt=100.0) for u in m.uavs))

    def vehicle(y0: float, y1: float) -> joinup.Vehicle:
        return joinup.Vehicle(joinup.Pose(0.0, y0, 0.0), joinup.Pose(3000.0, y1, 0.0), 200.0,
                              19.0, 25.0, 22.0, 22.0)

    t, paths = joinup.schedule([vehicle(-3000.0, -3000.0), vehicle(0.0, 1000.0),
                                vehicle(1000.0, 0.0), vehicle(4000.0, 4000.0)], 15.0)
    ts = np.arange(-t, 0.0, 0.5)
    flat = closest_pair(ts, joinplan.reference_positions(m, paths, (), ts))
    assert flat is not None and flat.distance < 10.0  # they meet at the crossing
    join = joinplan.layered(m, t, tuple(paths))
    assert join.layers == (0.0, 0.0, 45.0, 0.0)
    assert join.breach(["U1", "U2", "U3", "U4"]) is None
    assert join.closest is not None and join.closest.distance >= 30.0
    run_in = m.launch.run_in
    assert join.altitude(2, -t) == 145.0 and join.altitude(2, -run_in) == 100.0
    assert join.altitude(2, -run_in - 7.5) == pytest.approx(122.5)  # down at 3 m/s
    # the flown positions are the references: what was checked is what is streamed
    pos = join.positions(ts)
    assert np.allclose(pos[:, 2, 2], [join.altitude(2, float(x)) for x in ts])


def test_check_of_a_ground_start_covers_its_predicted_take_off_and_join_up():
    """`check plane`: the run's figures, then the take-off, roll-out and join-up predicted
    from the homes (the join-up planned as the flight plans it), and how they were
    predicted."""
    res = run_cli("check", "plane")
    assert res.code == 0, res.err
    lines = res.out.splitlines()
    assert lines[1].startswith("separation: least 1108.4 m, U1 and U4 at t=0.0 s (run)")
    before = [x for x in lines if "predicted)" in x]
    assert [x.split(":")[0] for x in before] == ["separation", "fence and altitude band"]
    assert lines[-1].startswith("take-off predicted: a straight climb on the runway heading")


def test_a_predicted_join_up_is_the_flights_own_planner_from_the_predicted_departures():
    """The prediction's join-up is :func:`joinplan.plan` from the homes' predicted
    departures: every path starts there, ends on its gate at t = 0, and the span's
    separation is the least over take-off, roll-out and join-up."""
    from mission import joinplan
    from mission.loader import load
    from mission.vehicles import gates, homes

    m = load("plane")
    p = joinplan.predicted(m)
    deps, climb = joinplan.departures(m)
    assert p.t_rollout - p.t_takeoff == pytest.approx(climb)
    for path, d, g, h in zip(p.join.paths, deps, gates(m), homes(m), strict=True):
        x, y = path.at(-p.join.t)[:2]
        assert math.hypot(x - d.x, y - d.y) < 1e-6
        gx, gy = path.at(0.0)[:2]
        assert math.hypot(gx - g.x, gy - g.y) < 1e-6
        # the departure is on the runway heading, the take-off climb and roll-out ahead
        ahead = (d.x - h.x) * math.cos(h.heading) + (d.y - h.y) * math.sin(h.heading)
        assert ahead == pytest.approx(g.speed * (climb + joinplan.ROLL_OUT))
    assert p.closest is not None and p.closest.distance >= m.safety.separation_min
    assert p.phase(p.t_takeoff) == "take-off" and p.phase(-p.join.t) == "join-up"


def test_homes_side_by_side_are_refused_at_check_in_their_take_off(tmp_path):
    """U1 and U2 stand 3 m apart facing the same way: their take-offs climb side by side.
    `check` refuses it in one line with the pair and the time, exit 2; `plan` writes no
    plan."""
    text = scenario_text("plane").replace(
        'id = "U2"', 'id = "U2"\nhome = { x = -1000.0, y = 3.0, alt = 0.0 }').replace(
        'id = "U1"', 'id = "U1"\nhome = { x = -1000.0, y = 0.0, alt = 0.0 }')
    path = tmp_path / "m.toml"
    path.write_text(text)
    from mission.loader import load

    m = load(str(path))
    assert m.uavs[0].home is not None and m.uavs[1].home is not None
    for cmd in (("check", str(path)), ("plan", str(path), "--out", str(tmp_path / "p.mcap"))):
        res = run_cli(*cmd)
        assert res.code == 2, res.out
        err = res.err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in res.err, res.err
        assert err[0].startswith(f"phantom: error: {path}: U1 and U2 ")
        assert "apart (separation_min 50 m) at t=-" in err[0]
        assert err[0].endswith("(take-off, predicted)"), err[0]
    assert not (tmp_path / "p.mcap").exists()
