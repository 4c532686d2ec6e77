"""The pieces that fly PX4, without sockets: the link clock on a drifting SITL clock, the
mission clock following it, the along-track trim, the point abreast of the vehicle, and
the PX4 SITL launcher's files."""

from __future__ import annotations

import fcntl
import math
from pathlib import Path

import pytest

from mavlink_bridge.clock import Clock
from mavlink_bridge.linkclock import OFFSET_WINDOW, LinkClock, WindowMin
from mavlink_bridge.setpoints import Setpoint
from mavlink_bridge.steering import TRIM_KI, TRIM_OFFSET, SpeedTrim


def test_window_min_is_the_least_of_the_window():
    w = WindowMin(5.0)
    values = [(t * 0.5, math.sin(t) + 0.01 * t) for t in range(100)]
    for k, (t, v) in enumerate(values):
        got = w.add(t, v)
        window = [x for s, x in values[:k + 1] if s >= t - 5.0]
        assert got == min(window)
    w.shift(10.0, 1.0)
    assert w.value == min(x for s, x in values if s >= values[-1][0] - 5.0) + 1.0


def test_positions_of_a_drifting_clock_are_dated_on_it():
    """A SITL whose clock runs at 0.9 of the mission's (PX4 SIH under load ran at
    0.87-0.985 of its speed-up), 20 ms down the link: after 300 s every position is still
    dated within a few hundredths of a second of when it held (the least offset of all
    time would date it 30 s early)."""
    clock = LinkClock()
    clock.drifting()  # a SITL's: the bridge says so for a profile that keeps its own clock
    wall = [0.0]
    clock.wall = lambda: wall[0]
    worst = 0.0
    for k in range(3000):  # 10 Hz for 300 s
        t_held = k * 0.1
        boot = 100.0 + 0.9 * t_held  # the vehicle's clock
        wall[0] = t_held + 0.02
        dated = clock.dated(boot, t_held + 0.02)
        if t_held > OFFSET_WINDOW:
            worst = max(worst, abs(dated - t_held))
    assert worst < 0.6  # the window's drift (5 s x 0.1) plus the delay
    rate = clock.rate()
    assert rate is not None and abs(rate - 0.9) < 1e-9


def test_the_mission_clock_goes_on_where_it_was_at_a_new_rate():
    c = Clock(2.0)
    wall = [0.0]
    c.wall = lambda: wall[0]  # type: ignore[method-assign]
    c.start(0.0)
    wall[0] = 10.0
    assert c.now() == pytest.approx(20.0)
    c.set_rate(1.8)
    assert c.now() == pytest.approx(20.0)
    wall[0] = 20.0
    assert c.now() == pytest.approx(38.0)
    assert c.wall_until(47.0) == pytest.approx(5.0)


def test_the_trim_makes_up_a_steady_shortfall_and_no_transient():
    """PX4's TECS flies short of its trim near full throttle: a steady 0.5 m/s shortfall
    is integrated into the trim; a large one (an acceleration still being made, a climb)
    is not, and the offset stays within its bounds."""
    trim = SpeedTrim()
    for k in range(600):  # 60 s at 10 Hz, flying 0.5 short of the ask
        got = trim.trim(12.0, 11.5, k * 0.1)
    assert got == pytest.approx(12.0 + min(TRIM_KI * 0.5 * 59.9, TRIM_OFFSET[1]))
    fresh = SpeedTrim()
    for k in range(600):  # 5 m/s short: a transient, never integrated
        got = fresh.trim(12.0, 7.0, k * 0.1)
    assert got == 12.0
    fresh.trim(12.0, None, 61.0)  # no airspeed yet: nothing integrated
    assert fresh.offset == 0.0


def _line(t: float) -> Setpoint:
    """A reference on a circle of 200 m at 10 m/s, counter-clockwise."""
    w = 0.05
    th = w * t
    return Setpoint(t, 200 * math.sin(th), 200 * (1 - math.cos(th)), 100.0,
                    10 * math.cos(th), 10 * math.sin(th), th, w)


def test_the_line_sent_to_a_path_follower_is_the_path_where_the_vehicle_is():
    """A vehicle 150 m behind its reference on a circle: PX4 is sent the circle's point
    (and tangent) abreast of it, not the tangent 15 s ahead, which would cut the circle."""
    from mavlink_bridge.profiles import PX4
    from mavlink_bridge.session import VehicleState
    from mavlink_bridge.steering import abreast

    behind = _line(-5.0)  # 15 s behind the reference's time, on its circle
    state = VehicleState(10.0, behind.x, behind.y, 100.0, behind.heading, 10.0, behind.vx,
                         behind.vy)
    sp = _line(10.0)
    line = abreast(PX4, lambda i, t: _line(t), 0, state, sp)
    assert line is not None and line.t == sp.t
    assert math.hypot(line.x - state.x, line.y - state.y) < 1.0
    assert abs(line.heading - behind.heading) < 0.01
    assert abreast(PX4, lambda i, t: _line(t), 0, None, sp) is None  # no position yet


def test_px4_instances_get_their_ports_id_and_take_off_altitude(tmp_path):
    """Each PX4 instance's hooks: its system id and take-off altitude, and one MAVLink
    link on the flight's ports; the bundle is only read (links to its binary)."""
    from mission import scenarios
    from mission.loader import parse
    from mission.px4 import Px4Options, Px4Sitl

    bundle = tmp_path / "bundle"
    (bundle / "bin").mkdir(parents=True)
    (bundle / "etc" / "init.d-posix").mkdir(parents=True)
    (bundle / "bin" / "px4").write_text("#!/bin/sh\n")
    (bundle / "bin" / "px4-alias.sh").write_text("#!/bin/sh\n")
    (bundle / "commands.txt").write_text("commander\nmavlink\n")
    m = parse(scenarios.text("sih"), "sih")
    sitl = Px4Sitl(m, Px4Options(bundle, 2.0, 30000, tmp_path / "run"))
    insts = sitl.instances()
    assert [i.vid for i in insts] == ["U1", "U2", "U3", "U4"]
    assert len({i.cmd[2] for i in insts}) == 4  # four instance numbers
    sitl.prepare(insts[2])
    bin_dir = insts[2].workdir / "bin"
    assert (bin_dir / "px4-commander").resolve() == (bundle / "bin" / "px4").resolve()
    params = (bin_dir / "px4-rc.params").read_text()
    assert "param set MAV_SYS_ID 3\n" in params and "param set MIS_TAKEOFF_ALT 70\n" in params
    link = (bin_dir / "px4-rc.mavlink").read_text()
    assert "mavlink start -x -u 30042 -r 4000000 -f -m onboard -o 30002\n" in link
    assert insts[2].env["PX4_SIM_SPEED_FACTOR"] == "2"
    assert abs(float(insts[2].env["PX4_HOME_LAT"]) - 47.39) < 0.1


def test_an_instance_number_a_running_px4_holds_is_not_taken():
    from mission.px4 import free_instances

    first = free_instances(1, 500)[0]
    with open(f"/tmp/px4_lock-{first}", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        assert first not in free_instances(3, first)
    Path(f"/tmp/px4_lock-{first}").unlink(missing_ok=True)


@pytest.mark.parametrize("rate, stall, fault", [
    (1.0, 0.0, False), (1.0, 2.4, False), (0.9, 2.4, False), (1.3, 2.4, False),
    (0.25, 0.0, True), (0.25, 2.4, True), (4.0, 0.0, True), (3.0, 2.4, True)])
def test_the_clock_rate_check_sees_another_speedup_and_not_a_link_read_late(rate, stall,
                                                                             fault):
    """The once-only rate check compares least offsets over two spans of receipts: a
    vehicle whose clock runs at another speed-up is a fault (its rate said), while a
    bridge that stopped reading for ``stall`` s, at the start and into the second span,
    then read the backlog at once (a 1,024-vehicle set-up: every link read about 2 s
    behind at the check's moment, where one sample each side read under 0.5x, a fault),
    is not."""
    from mavlink_bridge.linkclock import RATE_SETTLE, RATE_WINDOW

    clock = LinkClock()
    sent = [(0.1 * k, 5.0 + rate * 0.1 * k) for k in range(300)]  # (mission t, boot) 10 Hz
    end = RATE_WINDOW + 0.5  # reads wait, then catch up at once
    stalls = [(0.0, stall), (end - stall, end)]
    k, read = 0, 0.0
    while not clock.rate_checked and clock.fault is None and read < 30.0:
        read += 0.05  # the bridge reads every 50 ms, but in a stall
        if any(a <= read < b for a, b in stalls):
            continue
        while k < len(sent) and sent[k][0] + 0.02 <= read:  # 20 ms down the link
            clock.believe(sent[k][1], read)
            k += 1
    assert (clock.fault is not None) == fault, clock.fault
    if fault:
        said = float(clock.fault.split("clock runs at ")[1].split("x")[0])
        assert said == pytest.approx(rate, rel=0.1)
    else:
        assert clock.rate_checked
    assert read >= RATE_WINDOW + RATE_SETTLE
