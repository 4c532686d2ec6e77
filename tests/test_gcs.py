"""The built-in autopilot as ground stations see it: each conversation MAVProxy, MAVSDK or
QGroundControl holds with a vehicle, played with pymavlink over loopback UDP."""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

from tests.flightkit import Sim

pytestmark = pytest.mark.integration
M = mavutil.mavlink


@pytest.fixture(scope="module")
def gcs():
    """One simulated vehicle (U1 of the paper mission) and a ground station of sysid 245
    (MAVSDK's default), not the bridge's 255."""
    base = 31740
    with Sim("--port-base", str(base), "--vehicles", "U1"):
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base}", source_system=245)
        conn.wait_heartbeat(timeout=5)
        yield conn
        conn.close()


def _command(gcs, cmd: int, *params: float) -> int:
    gcs.mav.command_long_send(1, 1, cmd, 0, *(list(params) + [0.0] * 7)[:7])
    ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                         condition=f"COMMAND_ACK.command == {cmd}")
    assert ack is not None, f"no COMMAND_ACK for {cmd}"
    return ack.result


def test_any_ground_station_is_answered(gcs):
    assert _command(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == 0
    home = gcs.recv_match(type="HOME_POSITION", blocking=True, timeout=3)
    assert home is not None


def test_autopilot_version_with_its_capabilities(gcs):
    assert _command(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    v = gcs.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3)
    assert v is not None and v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert _command(gcs, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0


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
    assert _command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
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
    assert _command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_FAILED
    assert _command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == 0


def test_altitudes_agree_and_a_relative_reposition_is_above_home(gcs):
    """MAVProxy's `guided LAT LON ALT` is DO_REPOSITION in COMMAND_INT, frame 3 (above
    home): flown at home + ALT, not at ALT above sea level; VFR_HUD's altitude is the GPS's."""
    pos = gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
    hud = gcs.recv_match(type="VFR_HUD", blocking=True, timeout=3)
    assert abs(hud.alt - pos.alt / 1000) < 1.0, (hud.alt, pos.alt / 1000)
    assert _command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15) == 0
    _command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    target = pos.relative_alt / 1000 + 20.0
    gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_DO_REPOSITION,
                             0, 0, -1, 0, 0, 0, pos.lat + 50000, pos.lon, target)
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
