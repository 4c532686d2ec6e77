"""The built-in autopilot as ground stations see it: each conversation MAVProxy, MAVSDK or
QGroundControl holds with a vehicle, played with pymavlink over loopback UDP."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

from tests.flightkit import Sim, port_base
from tests.gcskit import command, connect, last_heard, until, upload

# A ground station's waits are in wall time, with a margin that holds on a shared machine:
# one simulated vehicle at 1x or 10x takes under a tenth of a core here, and every wait is
# a second or more.
pytestmark = pytest.mark.integration
M = mavutil.mavlink


@pytest.fixture(scope="module")
def gcs():
    """One simulated vehicle (U1 of the paper mission) and a ground station of sysid 245
    (MAVSDK's default), not the bridge's 255."""
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1"):
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=245)
        conn.wait_heartbeat(timeout=5)
        yield conn
        conn.close()


def test_any_ground_station_is_answered(gcs):
    assert command(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == 0
    home = gcs.recv_match(type="HOME_POSITION", blocking=True, timeout=3)
    assert home is not None


def test_autopilot_version_with_its_capabilities(gcs):
    assert command(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    v = gcs.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3)
    assert v is not None and v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert command(gcs, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0


def test_parameter_list_is_whole_with_index_and_count(gcs):
    gcs.mav.param_request_list_send(1, 1)
    seen, count, deadline = {}, None, time.monotonic() + 5
    while time.monotonic() < deadline and (count is None or len(seen) < count):
        p = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if p is not None:
            count = p.param_count
            seen[p.param_index] = p.param_id
    assert count and sorted(seen) == list(range(count)), (count, seen)
    assert "TKOFF_ALT" in seen.values() and "WP_LOITER_RAD" in seen.values()
    gcs.mav.param_set_send(1, 1, b"TKOFF_ALT", 50.0, M.MAV_PARAM_TYPE_REAL32)
    echo = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=3,
                          condition="PARAM_VALUE.param_id == 'TKOFF_ALT'")
    assert echo is not None and echo.param_value == 50.0


@pytest.mark.parametrize("kind", [M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                                  M.MAV_MISSION_TYPE_RALLY])
def test_mission_upload_download_and_clear(gcs, kind):
    items = [(47.40, 8.54), (47.41, 8.55)]
    gcs.mav.mission_count_send(1, 1, len(items), kind)
    for _ in items:
        req = gcs.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=3)
        assert req is not None and req.mission_type == kind
        lat, lon = items[req.seq]
        gcs.mav.mission_item_int_send(1, 1, req.seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                      M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                      round(lat * 1e7), round(lon * 1e7), 100.0, kind)
    ack = gcs.recv_match(type="MISSION_ACK", blocking=True, timeout=3)
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_list_send(1, 1, kind)
    count = gcs.recv_match(type="MISSION_COUNT", blocking=True, timeout=3)
    assert count is not None and count.count == len(items)
    gcs.mav.mission_request_int_send(1, 1, 1, kind)
    item = gcs.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=3)
    assert item is not None and item.x == round(items[1][0] * 1e7)
    gcs.mav.mission_clear_all_send(1, 1, kind)
    assert gcs.recv_match(type="MISSION_ACK", blocking=True, timeout=3).type == 0
    gcs.mav.mission_request_list_send(1, 1, kind)
    assert gcs.recv_match(type="MISSION_COUNT", blocking=True, timeout=3).count == 0


def test_telemetry_a_ground_station_waits_for(gcs):
    for name in ("GPS_RAW_INT", "EXTENDED_SYS_STATE", "SYS_STATUS", "GLOBAL_POSITION_INT"):
        assert gcs.recv_match(type=name, blocking=True, timeout=3) is not None, name
    st = gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=3)
    # every sensor present is healthy (no false "fence breach", health_all_ok)
    assert st.onboard_control_sensors_health & st.onboard_control_sensors_present \
        == st.onboard_control_sensors_present


def test_disarm_in_flight_needs_force_and_relative_altitude_is_above_home(gcs):
    gcs.set_mode("GUIDED")
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    pos = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
    # a relative-altitude target (MAVProxy's guided default) 50 m above where it is
    rel = pos.relative_alt / 1000 + 50.0
    for _ in range(5):
        gcs.mav.set_position_target_global_int_send(
            0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000, pos.lat + 100000,
            pos.lon, rel, 0, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(0.1)
    deadline, climbed = time.monotonic() + 15, None
    while time.monotonic() < deadline:
        p = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
        if p is not None and p.relative_alt / 1000 > pos.relative_alt / 1000 + 10:
            climbed = p
            break
    assert climbed is not None and climbed.vz < 0  # climbing, NED vz up is negative
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_FAILED
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == 0


def test_altitudes_agree_and_a_relative_reposition_is_above_home(gcs):
    """MAVProxy's `guided LAT LON ALT` is DO_REPOSITION in COMMAND_INT, frame 3 (above
    home): flown at home + ALT, not at ALT above sea level; VFR_HUD's altitude is the GPS's."""
    pos = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
    hud = gcs.recv_match(type="VFR_HUD", blocking=True, timeout=3)
    assert abs(hud.alt - pos.alt / 1000) < 1.0, (hud.alt, pos.alt / 1000)
    assert command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15) == 0
    command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    target = pos.relative_alt / 1000 + 20.0
    gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_DO_REPOSITION,
                             0, 0, -1, 1, 0, 0, pos.lat + 50000, pos.lon, target)
    ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                         condition=f"COMMAND_ACK.command == {M.MAV_CMD_DO_REPOSITION}")
    assert ack.result == 0
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        p = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
        if p is not None and p.relative_alt / 1000 > target - 1.0:
            break
    assert p.relative_alt / 1000 > target - 1.0 and p.vz <= 0  # up to it, not diving


def test_ftp_is_answered_not_served(gcs):
    """MAVProxy asks for its parameters by FTP first: a NAK (file not found) lets it fall
    back at once to the parameter protocol, instead of timing out."""
    import struct

    name = b"@PARAM/param.pck"
    req = struct.pack("<HBBBBBBI", 7, 0, 4, len(name), 0, 0, 0, 0) + name  # OpenFileRO
    gcs.mav.file_transfer_protocol_send(0, 1, 1, list(req.ljust(251, b"\0")))
    reply = gcs.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=3)
    assert reply is not None
    seq, _, opcode, _, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, opcode, req_opcode) == (8, 129, 4) and bytes(reply.payload)[12] == 10


def test_airspeed_is_equivalent_airspeed_as_arduplane_reports_it(gcs):
    """VFR_HUD's airspeed is EAS (ArduPlane's): at the paper's 1,800 m above a 488 m origin
    it reads the true airspeed over eas2tas (about 1.13); in calm the true airspeed is the
    ground speed."""
    from planner.guidance import eas2tas

    for _ in range(3):
        hud = gcs.recv_match(type="VFR_HUD", blocking=True, timeout=3)
        ratio = float(eas2tas(hud.alt))
        assert 1.1 < ratio < 1.2
        assert abs(hud.airspeed * ratio - hud.groundspeed) < 0.05 * hud.groundspeed


def test_isa_density_ratio():
    from planner.guidance import eas2tas

    # ISA: sigma = 0.9075 at 1 km, 0.6012 at 5 km, 1 at sea level
    for h, sigma in ((0.0, 1.0), (1000.0, 0.90748), (5000.0, 0.60117)):
        assert abs(float(eas2tas(h)) - sigma ** -0.5) < 5e-4


def test_auto_flies_the_uploaded_mission_and_reports_each_item_reached():
    """ArduPlane: item 0 is home; AUTO flies a DO_CHANGE_SPEED, a waypoint 1.5 km ahead
    (MISSION_ITEM_REACHED 2, MISSION_CURRENT on), then circles in LOITER_UNLIM."""
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--speedup", "10"):
        conn = connect(base)
        pos = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
        lat, lon = pos.lat * 1e-7, pos.lon * 1e-7
        rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        upload(conn, [(M.MAV_CMD_NAV_WAYPOINT, 0, 0, lat, lon, 0),  # home
                       (M.MAV_CMD_DO_CHANGE_SPEED, rel, 0, 0, 0, 0),
                       (M.MAV_CMD_NAV_WAYPOINT, rel, 0, lat, lon + 0.02, pos.relative_alt / 1e3),
                       (M.MAV_CMD_NAV_LOITER_UNLIM, rel, 0, lat, lon + 0.02, 0)])
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        10) == 0  # AUTO
        reached = until(conn, "MISSION_ITEM_REACHED", lambda m: True, 20)
        assert reached is not None and reached.seq == 2
        assert until(conn, "MISSION_CURRENT", lambda m: m.seq == 3, 5) is not None
        hb = until(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, 3)
        assert hb.custom_mode == 10
        conn.close()


def test_a_bank_limit_parameter_bounds_the_turns():
    """ROLL_LIMIT_DEG 10: loitering, the vehicle banks no more than 10 degrees."""
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--speedup", "10"):
        conn = connect(base)
        conn.mav.param_set_send(1, 1, b"ROLL_LIMIT_DEG", 10.0, M.MAV_PARAM_TYPE_REAL32)
        assert until(conn, "PARAM_VALUE", lambda m: m.param_id == "ROLL_LIMIT_DEG", 3)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        pos = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
        conn.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                  -1, 1, 0, 0, pos.lat + 20000, pos.lon - 40000, pos.alt / 1e3)
        rolls = []
        deadline = time.monotonic() + 4
        while time.monotonic() < deadline:
            a = conn.recv_match(type="ATTITUDE", blocking=True, timeout=1)
            if a is not None:
                rolls.append(abs(math.degrees(a.roll)))
        assert rolls and max(rolls) <= 10.0 + 0.5 and max(rolls) > 9.0  # turning, at the limit
        conn.close()


def test_px4_names_its_parameters_and_takes_off_orbits_and_lands():
    """The px4 flavour from the ground (plane: 150 m lines of sight): PX4's parameter
    names; NAV_TAKEOFF, DO_ORBIT (clockwise for a positive radius), NAV_LAND to a touchdown
    and the disarm after it."""
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--speedup", "10", "--flavour",
             "px4", mission="plane"):
        conn = connect(base)
        conn.mav.param_request_list_send(1, 1)
        names = set()
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            p = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if p is not None:
                names.add(p.param_id)
        assert {"MIS_TAKEOFF_ALT", "NAV_LOITER_RAD", "FW_AIRSPD_TRIM", "FW_R_LIM",
                "MAV_SYS_ID"} <= names and "TKOFF_ALT" not in names
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        nan = math.nan
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == 0
        assert until(conn, "STATUSTEXT", lambda m: "Takeoff complete" in m.text, 20)
        assert command(conn, M.MAV_CMD_DO_ORBIT, 200.0, nan, 0, nan, nan, nan, nan) == 0
        rates = [a.yawspeed for a in (conn.recv_match(type="ATTITUDE", blocking=True,
                                                      timeout=1) for _ in range(20)) if a]
        assert rates and sum(r > 0 for r in rates) > 0.8 * len(rates)  # clockwise
        assert command(conn, M.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan) == 0
        hb = until(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == 1, 3)
        assert hb.custom_mode == (4 << 16) | (6 << 24)  # AUTO.LAND
        assert until(conn, "STATUSTEXT", lambda m: "Landing detected" in m.text, 20)
        landed = until(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and not (
            m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), 5)
        assert landed is not None  # disarmed after the landing
        state = until(conn, "EXTENDED_SYS_STATE", lambda m: True, 3)
        assert state.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        conn.close()


def test_arduplane_modes_without_a_pilot_fly_straight():
    """FBWA (5) and CRUISE (7) are accepted and fly wings level; a mode it has not got is
    refused, with ArduPilot's text."""
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--speedup", "10"):
        conn = connect(base)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        pos = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
        conn.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                  -1, 1, 0, 0, pos.lat + 20000, pos.lon - 40000, pos.alt / 1e3)
        time.sleep(0.5)
        for mode in (5, 7):
            assert command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            mode) == 0
            a = last_heard(conn, "ATTITUDE", 0.6)  # 6 s of flight: the turn's rate decays
            assert abs(a.yawspeed) < 0.01 and abs(a.roll) < 0.05
        assert command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        99) == M.MAV_RESULT_FAILED
        assert until(conn, "STATUSTEXT", lambda m: "No such mode 99" in m.text, 3)
        conn.close()


def test_request_data_stream_sets_arduPilots_stream_rates(gcs):
    """MAVProxy and Mission Planner set rates with REQUEST_DATA_STREAM: POSITION at 20 Hz
    brings GLOBAL_POSITION_INT at 20 Hz; stopping EXTRA1 stops ATTITUDE."""
    gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_POSITION, 20, 1)
    gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0)
    last_heard(gcs, "HEARTBEAT", 0.5)  # the change takes effect; what was queued goes
    counts: dict[str, int] = {}
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        m = gcs.recv_match(blocking=True, timeout=0.1)
        if m is not None:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    assert 30 <= counts.get("GLOBAL_POSITION_INT", 0) <= 50, counts
    assert counts.get("ATTITUDE", 0) == 0, counts
    gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 4, 1)  # as before


def test_the_battery_drains_while_flying():
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--speedup", "10"):
        conn = connect(base)
        first = until(conn, "BATTERY_STATUS", lambda m: True, 3)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        pos = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
        conn.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                  -1, 1, 0, 0, pos.lat + 20000, pos.lon, pos.alt / 1e3)
        later = last_heard(conn, "BATTERY_STATUS", 4.0)  # some 40 s of flight at 10 A
        assert later.current_consumed > first.current_consumed + 80
        assert later.battery_remaining < first.battery_remaining
        assert later.voltages[0] < first.voltages[0] and later.current_battery == 1000
        status = last_heard(conn, "SYS_STATUS", 1.5)
        assert 0 <= later.battery_remaining - status.battery_remaining <= 1  # 15 s on
        conn.close()


def test_what_a_ground_station_asks_for_comes_from_the_model(gcs):
    """MAVSDK's telemetry subscriptions that ArduPlane serves: attitude as a quaternion,
    IMU, wind, home, landed state, each by SET_MESSAGE_INTERVAL and by REQUEST_MESSAGE,
    and each agreeing with the rest of the telemetry: the quaternion is ATTITUDE's angles,
    the accelerometer feels the coordinated turn's load factor and no side force, the gyros
    turn at ATTITUDE's yaw rate, the pressure altitude is the position's."""
    names = {M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
             M.MAVLINK_MSG_ID_SCALED_IMU: "SCALED_IMU",
             M.MAVLINK_MSG_ID_HIGHRES_IMU: "HIGHRES_IMU", M.MAVLINK_MSG_ID_WIND: "WIND",
             M.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
             M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE"}
    last_heard(gcs, "HEARTBEAT", 0.5)  # what queued while other tests ran goes first
    for msg_id, name in names.items():
        assert command(gcs, M.MAV_CMD_REQUEST_MESSAGE, msg_id) == 0, name
        assert gcs.recv_match(type=name, blocking=True, timeout=3) is not None, name
        assert command(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e5) == 0, name
    latest = {name: last_heard(gcs, name, 1.0) for name in
              ("ATTITUDE_QUATERNION", "ATTITUDE", "HIGHRES_IMU", "SCALED_IMU",
               "GLOBAL_POSITION_INT")}
    q, att = latest["ATTITUDE_QUATERNION"], latest["ATTITUDE"]
    assert abs(q.q1 ** 2 + q.q2 ** 2 + q.q3 ** 2 + q.q4 ** 2 - 1.0) < 1e-6
    roll = math.atan2(2 * (q.q1 * q.q2 + q.q3 * q.q4), 1 - 2 * (q.q2 ** 2 + q.q3 ** 2))
    yaw = math.atan2(2 * (q.q1 * q.q4 + q.q2 * q.q3), 1 - 2 * (q.q3 ** 2 + q.q4 ** 2))
    assert abs(roll - att.roll) < 0.05 and abs(math.remainder(yaw - att.yaw, 2 * math.pi)) < 0.2
    imu = latest["HIGHRES_IMU"]
    load = math.hypot(imu.xacc, imu.yacc, imu.zacc) / 9.80665
    assert imu.yacc == 0.0 and imu.zacc < 0 and abs(load - 1 / math.cos(att.roll)) < 0.05
    assert abs(math.hypot(imu.xgyro, imu.ygyro, imu.zgyro) - abs(att.yawspeed)) < 0.01
    assert abs(latest["SCALED_IMU"].zacc - imu.zacc / 9.80665 * 1000) < 60  # mG, later
    amsl = latest["GLOBAL_POSITION_INT"].alt / 1000
    assert abs(imu.pressure_alt - amsl) < 5.0 and 500 < imu.abs_pressure < 1013.25
    for msg_id in names:  # back to the defaults
        assert command(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0) == 0
