"""Join-up geometry and the guidance law, by their invariants."""

from __future__ import annotations

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st

from planner import guidance, joinup
from planner.joinup import Pose

coord = st.floats(-3000, 3000)
angle = st.floats(-7, 7)
pose = st.builds(Pose, coord, coord, angle)


def _end(start: Pose, segments) -> Pose:
    p = start
    for seg in segments:
        p = joinup.advance(p, seg, seg.length)
    return p


@settings(max_examples=300)
@given(pose, pose, st.floats(30, 800))
@example(Pose(0.0, 0.0, 1e-5), Pose(0.0, 1e-5, 1e-5), 475.0)  # a CCC word at its boundary
@example(Pose(0.0, 1e-5, 0.0), Pose(1e-5, 1e-5, 0.0), 672.0)  # 10 um ahead: 2 - 2 cos 0
def test_a_dubins_path_ends_at_the_goal_pose_and_is_no_longer_than_a_detour(a, b, r):
    segs = joinup.dubins(a, b, r)
    end = _end(a, segs)
    assert math.hypot(end.x - b.x, end.y - b.y) < 1e-5  # m, over paths of kilometres
    assert abs(math.remainder(end.heading - b.heading, 2 * math.pi)) < 1e-7
    # never longer than turning to face the goal, flying there, and turning again (CSC
    # with at most a full circle each side)
    assert joinup.path_length(segs) <= math.hypot(b.x - a.x, b.y - a.y) + 4 * math.pi * r + 1e-6


def test_dubins_straight_ahead_is_a_straight_line():
    segs = joinup.dubins(Pose(0, 0, 0.3), Pose(1000 * math.cos(0.3), 1000 * math.sin(0.3),
                                               0.3), 100)
    assert len(segs) == 1 and segs[0].turn == 0 and abs(segs[0].length - 1000) < 1e-6


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(pose, pose), min_size=1, max_size=5))
def test_every_uav_reaches_its_gate_at_t0_at_a_speed_in_its_band(pairs):
    vehicles = [joinup.Vehicle(a, b, 150.0, 19.8, 24.2, 22.0, 22.0) for a, b in pairs]
    t, paths = joinup.schedule(vehicles, run_in=15.0)
    for v, p in zip(vehicles, paths, strict=True):
        assert p.t0 == -t
        assert 19.8 - 1e-9 <= p.speed <= 24.2 + 1e-9
        # the transit fills its span exactly, and the reference is continuous into the run-in
        assert abs(joinup.path_length(p.segments) - p.speed * (t - 15.0)) < 1e-6
        x, y, th, speed, _ = p.at(0.0)
        assert math.hypot(x - v.gate.x, y - v.gate.y) < 1e-6 and speed == v.gate_speed
        assert th == v.gate.heading
        before, after = p.at(-15.0 - 1e-6), p.at(-15.0)
        assert math.hypot(before[0] - after[0], before[1] - after[1]) < 1e-3
        sx, sy, *_ = p.at(-t)
        assert math.hypot(sx - v.start.x, sy - v.start.y) < 1e-6
        for seg in p.segments:  # never tighter than the planning radius
            assert seg.turn == 0 or seg.radius >= 150.0 - 1e-9


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(pose, pose), min_size=1, max_size=5))
def test_holding_orbits_turn_the_way_the_paths_first_real_turn_does(pairs):
    """No reversal from a holding orbit into its path: a word opening with a sliver of
    the other way (under 0.3 rad) is orbited the way its first real turn goes."""
    vehicles = [joinup.Vehicle(a, b, 150.0, 19.8, 24.2, 22.0, 22.0) for a, b in pairs]
    _, paths = joinup.schedule(vehicles, run_in=15.0, t_min=600.0)  # slack: orbits
    for p in paths:
        if not p.orbits:
            continue
        orbit, rest = p.segments[0], p.segments[1:]
        real = [s for s in rest if s.turn and s.length > joinup.REVERSAL_ARC * s.radius]
        if real:
            assert orbit.turn == real[0].turn


def test_on_the_reference_the_law_asks_for_the_reference():
    ref = (100.0, 50.0, 0.4, 22.0, 0.05)
    gains = guidance.TrackingGains(lead=0.0)
    cmd = guidance.track(ref, 100.0, 50.0, 0.4, 22.0, gains)
    assert abs(cmd.turn_rate - 0.05) < 1e-12 and abs(cmd.ground_speed - 22.0) < 1e-12


def test_the_law_turns_towards_a_reference_on_its_left_and_speeds_up_when_behind():
    gains = guidance.TrackingGains(lead=0.0)
    left = guidance.track((0.0, 20.0, 0.0, 22.0, 0.0), 0.0, 0.0, 0.0, 22.0, gains)
    assert left.turn_rate > 0
    behind = guidance.track((30.0, 0.0, 0.0, 22.0, 0.0), 0.0, 0.0, 0.0, 22.0, gains)
    assert behind.ground_speed > 22.0


def test_airspeed_makes_good_the_ground_speed_in_wind():
    # tailwind 5: 17 m/s of air for 22 over the ground; headwind: 27; crosswind: hypot
    assert abs(guidance.airspeed_for(22.0, 0.0, (5.0, 0.0)) - 17.0) < 1e-12
    assert abs(guidance.airspeed_for(22.0, 0.0, (-5.0, 0.0)) - 27.0) < 1e-12
    assert abs(guidance.airspeed_for(22.0, 0.0, (0.0, 5.0)) - math.hypot(22, 5)) < 1e-12
