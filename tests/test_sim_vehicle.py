"""The simulated vehicle: a pure step that respects its limits and tracks a reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import planner
from mavlink_bridge.sim import vehicle as V
from mission.loader import load, with_wind
from mission.vehicles import sim_config


def fleet(n: int = 4):
    cfg = sim_config(load("paper"))
    vs = cfg.vehicles[:n]
    arr = lambda k: np.array([getattr(v, k) for v in vs], float)  # noqa: E731
    state = V.FleetState(arr("x"), arr("y"), arr("heading"), arr("speed"),
                           arr("turn_rate"), arr("alt"))
    lim = V.VehicleLimits(arr("v_min"), arr("v_max"), arr("w_max"), arr("r_min"),
                          arr("f_max"), arr("decel"), arr("tau_max"))
    return state, lim


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_limits_hold_under_any_command(seed):
    rng = np.random.default_rng(seed)
    s, lim = fleet()
    cmd = V.FleetCommand.idle(4, s.alt)
    dt = 0.02
    for k in range(500):
        if k % 50 == 0:  # a new random command every second
            cmd.mode[:] = rng.choice([V.TRACK, V.GOTO, V.LOITER, V.STRAIGHT], 4)
            cmd.px[:], cmd.py[:] = s.x + rng.normal(0, 3000, 4), s.y + rng.normal(0, 3000, 4)
            cmd.vx[:], cmd.vy[:] = rng.normal(0, 150, 4), rng.normal(0, 150, 4)
            cmd.w_ref[:], cmd.t_ref[:] = rng.normal(0, 0.2, 4), k * dt
            cmd.speed[:] = rng.uniform(0, 200, 4)
            cmd.cx[:], cmd.cy[:], cmd.radius[:] = s.x + 2000, s.y, 1800.0
        new = V.step(s, cmd, lim, k * dt, dt)
        f, tau = (new.v - s.v) / dt, (new.w - s.w) / dt
        assert (new.v >= lim.v_min - 1e-9).all() and (new.v <= lim.v_max + 1e-9).all()
        assert (np.abs(new.w) <= lim.turn_bound(new.v) + 1e-9).all()
        assert (f <= lim.f_max + 1e-9).all() and (f >= -lim.decel - 1e-9).all()
        # the turn-rate bound moves with the speed: torque bounded except that clamp
        clamp = np.abs(new.w) >= lim.turn_bound(new.v) - 1e-12
        assert ((np.abs(tau) <= lim.tau_max + 1e-9) | clamp).all()
        s = new


def test_hold_does_not_move():
    s, lim = fleet()
    cmd = V.FleetCommand.idle(4, s.alt)
    new = V.step(s, cmd, lim, 0.0, 0.5)
    np.testing.assert_array_equal(new.x, s.x)
    np.testing.assert_array_equal(new.th, s.th)


@pytest.mark.parametrize("wind", [(0.0, 0.0), (7.07, -7.07), (-10.0, 0.0), (0.0, 12.0)])
def test_tracks_the_paper_plan_within_a_metre_or_two(wind):
    """In calm and in wind (10 m/s from the north-west tracked 31 m off before the tracker
    flew in the air mass): the ground track is the plan's."""
    m = with_wind(load("paper"), wind)
    plan = planner.plan(m.problem())
    assert plan.stop.kind == "reached"
    cfg = sim_config(m)
    s, lim = fleet()
    s.th[:] = [v.heading for v in cfg.vehicles]  # the air-relative start: crabbed
    s.v[:] = [v.speed for v in cfg.vehicles]
    s.w[:] = [v.turn_rate for v in cfg.vehicles]
    air = V.Wind(*wind)
    cmd = V.FleetCommand.idle(4, s.alt)
    cmd.mode[:] = V.TRACK
    dt, t, worst = 0.02, 0.0, 0.0
    for k in range(int(plan.t_end / dt) - 1):
        if k % 5 == 0:  # 10 Hz setpoints with position, velocity and turn-rate feed-forward
            u = plan.at(t).uavs
            cmd.px[:], cmd.py[:] = u[:, 0], u[:, 1]
            cmd.vx[:], cmd.vy[:] = u[:, 3] * np.cos(u[:, 2]), u[:, 3] * np.sin(u[:, 2])
            cmd.w_ref[:], cmd.t_ref[:] = u[:, 4], t
        s = V.step(s, cmd, lim, t, dt, air)
        t += dt
        ref = plan.at(t).uavs
        worst = max(worst, float(np.hypot(s.x - ref[:, 0], s.y - ref[:, 1]).max()))
    assert worst < 2.0


@pytest.mark.parametrize("wind", [None, V.Wind(10.0, 5.0)])
def test_loiter_settles_on_its_circle(wind):
    """On its circle over the ground, in wind too (it crabs, not drifts downwind)."""
    s, lim = fleet(1)
    cmd = V.FleetCommand.idle(1, s.alt)
    cmd.mode[:] = V.LOITER
    cmd.cx[:], cmd.cy[:], cmd.radius[:], cmd.turn[:] = s.x + 2500, s.y, 1800.0, 1.0
    dist = []
    for k in range(int(400 / 0.05)):
        s = V.step(s, cmd, lim, k * 0.05, 0.05, wind)
        dist.append(float(np.hypot(s.x - cmd.cx, s.y - cmd.cy)[0]))
    last_lap = np.array(dist[-int(120 / 0.05):])  # a lap is about 115 s
    assert np.abs(last_lap - 1800.0).max() < 30.0


@pytest.mark.parametrize("heading,turn_rate,speed", [(0.0, 0.0, 22.0), (1.5, 0.0, 22.0),
                                                     (-1.0, 0.2, 26.0), (3.0, -0.2, 30.0)])
def test_a_tight_orbit_settles_whatever_the_entry(heading, turn_rate, speed):
    """PX4's DO_ORBIT of 150 m for the plane mission's UAV (turn acceleration at most
    0.05 rad/s^2): from any heading, turning or not, it settles on the circle within two
    minutes and stays there (a proportional heading law, saturating, orbited it in a limit
    cycle 100-330 m from the centre, as MAVSDK's orbit showed)."""
    v = sim_config(load("plane")).vehicles[0]
    lim = V.VehicleLimits(*(np.array([getattr(v, n)]) for n in (
        "v_min", "v_max", "w_max", "r_min", "f_max", "decel", "tau_max", "g_tan_bank")))
    s = V.FleetState(*(np.array([a]) for a in (0.0, 0.0, heading, speed, turn_rate, 100.0)))
    cmd = V.FleetCommand.idle(1, s.alt)
    cmd.mode[:] = V.LOITER
    cmd.cx[:], cmd.cy[:], cmd.radius[:], cmd.turn[:] = 0.0, -150.0, 150.0, -1.0
    dist = []
    for k in range(int(180 / 0.02)):
        s = V.step(s, cmd, lim, k * 0.02, 0.02)
        dist.append(float(np.hypot(s.x - cmd.cx, s.y - cmd.cy)[0]))
    assert np.abs(np.array(dist[int(120 / 0.02):]) - 150.0).max() < 3.0


def test_wind_drifts_the_ground_track():
    s, lim = fleet(1)
    cmd = V.FleetCommand.idle(1, s.alt)
    cmd.mode[:] = V.STRAIGHT
    wind = V.Wind(east=5.0, north=-3.0)
    calm = s
    for k in range(500):  # 10 s
        s = V.step(s, cmd, lim, k * 0.02, 0.02, wind)
        calm = V.step(calm, cmd, lim, k * 0.02, 0.02)
    np.testing.assert_allclose([s.x[0] - calm.x[0], s.y[0] - calm.y[0]], [50.0, -30.0],
                               atol=1e-6)


def test_position_noise_has_its_sigma_and_its_seed():
    """The simulator's reported positions (GLOBAL_POSITION_INT, as sent) scatter about the
    true one with the --noise sigma each way, the same with the same seed, not with
    another; the state flown is untouched."""
    from mavlink_bridge.sim.server import Simulator
    from mavlink_bridge.wire import message
    from planner.geodesy import Geodetic
    from tests.flightkit import port_base

    m = load("paper")

    def reported(seed: int) -> np.ndarray:
        sim = Simulator(sim_config(m, base=port_base(), noise=2.0, seed=seed))
        ap = sim.autopilots[0]
        try:  # GLOBAL_POSITION_INT as it goes out, the state unmoved
            sent = [message(*sim._stream(ap, 33, 0.0)) for _ in range(400)]
        finally:
            for a in sim.autopilots:
                a.ch.close()
        geo = Geodetic(m.origin.lat, m.origin.lon, m.origin.alt)
        xy = [geo.to_enu(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3)[:2] for g in sent]
        return np.array(xy) - [sim.state.x[0], sim.state.y[0]]

    a, b, c = reported(7), reported(7), reported(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.abs(a.std(axis=0) - 2.0) < 0.3) and np.all(np.abs(a.mean(axis=0)) < 0.4)


def test_the_cli_offers_every_flavour_and_each_flavour_names_every_mode_it_boots_in():
    """`phantom sim --flavour` lists the flavours without loading pymavlink; the list is
    the simulator's own, and each flavour's boot, take-off, return and auto modes are
    modes it accepts."""
    from mavlink_bridge.sim import flavours
    from mission.cli.flying import FLAVOURS

    assert tuple(flavours.FLAVOURS) == FLAVOURS
    for f in flavours.FLAVOURS.values():
        for mode in (f.boot_mode, f.takeoff_mode, f.rtl_mode, f.auto_mode, f.reposition_mode):
            assert f.mode_ok(mode), (f.name, mode)
        assert not f.guided(f.boot_mode)


def test_the_simulators_streams_keep_their_intervals_each_vehicles_together_as_asked():
    """Every stream goes at its interval on its vehicle's grid, a vehicle's due streams in
    one datagram; SET_MESSAGE_INTERVAL (through the simulator's own receive path) moves a
    stream to its new interval from then on, or turns it off, on that vehicle only; a
    REQUEST_MESSAGE is answered once, in the next datagram."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from mavlink_bridge.sim.server import Simulator
    from tests.flightkit import port_base

    m = load("paper")
    sim = Simulator(sim_config(m, base=port_base()))
    sent: dict[int, list[tuple[float, list[int]]]] = {i: [] for i in range(len(sim.autopilots))}
    inbox: dict[int, list] = {i: [] for i in range(len(sim.autopilots))}
    now = [0.0]

    class Clock:  # the simulator's clock, set by hand: nothing here is timed
        def now(self) -> float:
            return now[0]

    def ids(msg) -> int:
        return msg[0] if isinstance(msg, tuple) else msg.id

    try:
        sim.clock = Clock()  # type: ignore[assignment]
        for i, ap in enumerate(sim.autopilots):
            ap.ch.send_many = lambda msgs, i=i: sent[i].append(  # type: ignore[method-assign]
                (sim.t_state, [ids(x) for x in msgs]))
            ap.ch.send = lambda msg: None  # type: ignore[method-assign]  # the acks
            ap.ch.poll = lambda i=i: [inbox[i].pop()] if inbox[i] else []  # type: ignore

        def command(i: int, cmd: int, *params: float) -> None:
            p = list(params) + [0.0] * (7 - len(params))
            msg = mavlink.MAVLink_command_long_message(sim.autopilots[i].sysid, 1, cmd, 0, *p)
            msg._header.srcSystem, msg._header.srcComponent = 255, 190
            inbox[i].append(msg)
            sim.receive(i)

        def run(until: float) -> None:
            while now[0] < until - 1e-9:
                now[0] = round(now[0] + sim.config.tick, 9)
                sim.advance(now[0])
                sim.send_due()

        gpi, att = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE
        for i in sent:
            for msg_id in (gpi, att):
                command(i, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e5)
        t0 = now[0]
        run(t0 + 2.0)

        def times(i: int, msg_id: int, after: float) -> np.ndarray:
            return np.array([t for t, got in sent[i] if msg_id in got and t > after + 1e-9])

        for i in sent:  # 10 Hz each, together in one datagram, on a grid of 0.1 s
            g, a = times(i, gpi, t0 + 0.2), times(i, att, t0 + 0.2)
            np.testing.assert_allclose(np.diff(g), 0.1, atol=1e-9)
            np.testing.assert_array_equal(g, a)
        t1 = now[0]
        command(0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 5e5)  # 2 Hz, vehicle 0 only
        command(0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, -1)  # off
        command(1, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        run(t1 + 3.0)
        a0 = times(0, att, t1)
        np.testing.assert_allclose(np.diff(a0), 0.5, atol=1e-9)
        assert len(a0) >= 6
        assert times(0, gpi, t1).size == 0
        np.testing.assert_allclose(np.diff(times(1, gpi, t1)), 0.1, atol=1e-9)
        np.testing.assert_allclose(np.diff(times(1, att, t1)), 0.1, atol=1e-9)
        home = [t for t, got in sent[1] if mavlink.MAVLINK_MSG_ID_HOME_POSITION in got
                and t > t1 - 1e-9]
        assert len(home) == 1 and t1 < home[0] <= t1 + sim.config.tick + 1e-9
        t2 = now[0]  # and on again: at once, then on the vehicle's grid
        command(0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 1e5)
        run(t2 + 1.0)
        g0 = times(0, gpi, t2)
        assert g0[0] <= t2 + sim.config.tick + 1e-9 and len(g0) >= 10
        np.testing.assert_allclose(np.diff(g0[1:]), 0.1, atol=1e-9)
    finally:
        for a in sim.autopilots:
            a.ch.close()
