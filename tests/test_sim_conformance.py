"""The built-in autopilot against the real ones: every command answered as ArduPlane 4.7
SITL and PX4 1.16 SIH answer it (measured there), every MAV_CMD answered once in every
state, and each flavour streaming what its autopilot streams."""

from __future__ import annotations

import itertools
import math
import time

import pytest
from pymavlink import mavutil

from tests.flightkit import Sim, port_base
from tests.gcskit import command, connect, last_heard

# The waits are a ground station's, in wall time, a second or more each (see test_gcs).
pytestmark = pytest.mark.integration
M = mavutil.mavlink


ACC, TEMP, DENIED, UNSUP, FAILED = (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED,
                                    M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED,
                                    M.MAV_RESULT_FAILED)
NAN = math.nan
# (command, params 1-7, ArduPlane's answer, PX4's), on the ground, disarmed, in this order:
# as measured on ArduPlane 4.7.0-dev SITL and PX4 1.16.0-dev SIH (fixed wing); None: not
# measured there
GROUND_ANSWERS = [
    (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, NAN, NAN, NAN, NAN), FAILED, ACC),
    (M.MAV_CMD_NAV_LAND, (0, 0, 0, NAN, NAN, NAN, NAN), UNSUP, ACC),
    (M.MAV_CMD_DO_ORBIT, (100, NAN, 0, NAN, NAN, NAN, NAN), UNSUP, ACC),
    (M.MAV_CMD_NAV_LOITER_UNLIM, (0,) * 7, ACC, UNSUP),
    (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0,) * 7, ACC, ACC),
    (M.MAV_CMD_MISSION_START, (0,) * 7, ACC, DENIED),  # no mission
    (M.MAV_CMD_DO_SET_MODE, (1, 99, 99, 0, 0, 0, 0), FAILED, ACC),
    (M.MAV_CMD_DO_SET_MODE, (1, 4, 99, 0, 0, 0, 0), None, TEMP),  # PX4: AUTO, sub-mode 99
    (M.MAV_CMD_DO_CHANGE_SPEED, (0, 20, -1, 0, 0, 0, 0), FAILED, ACC),
    (M.MAV_CMD_GUIDED_CHANGE_SPEED, (0, 20, 0, 0, 0, 0, 0), FAILED, UNSUP),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ALTITUDE, 2e5, 0, 0, 0, 0, 0),
     DENIED, ACC),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_WIND_COV, 2e5, 0, 0, 0, 0, 0),
     DENIED, ACC),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_WIND, 2e5, 0, 0, 0, 0, 0), ACC,
     FAILED),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (9000, 2e5, 0, 0, 0, 0, 0), DENIED, FAILED),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_HIGHRES_IMU, 2e5, 0, 0, 0, 0, 0),
     ACC, ACC),
    (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_ALTITUDE,) + (0,) * 6, FAILED, ACC),
    (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_WIND,) + (0,) * 6, ACC, DENIED),
    (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_WIND_COV,) + (0,) * 6, FAILED, DENIED),
    (M.MAV_CMD_REQUEST_MESSAGE, (9000,) + (0,) * 6, FAILED, DENIED),
    (M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,) + (0,) * 6, ACC, ACC),
    (M.MAV_CMD_PREFLIGHT_CALIBRATION, (0,) * 7, UNSUP, ACC),
    (M.MAV_CMD_DO_FLIGHTTERMINATION, (0,) * 7, FAILED, DENIED),
    (M.MAV_CMD_DO_PAUSE_CONTINUE, (0,) * 7, UNSUP, UNSUP),
    (M.MAV_CMD_DO_MOTOR_TEST, (1, 0, 5, 1, 0, 0, 0), FAILED, UNSUP),
    (M.MAV_CMD_DO_SET_SERVO, (10, 1500, 0, 0, 0, 0, 0), ACC, UNSUP),
    (M.MAV_CMD_DO_SET_HOME, (1, 0, 0, 0, 0, 0, 0), ACC, ACC),
    (M.MAV_CMD_GET_HOME_POSITION, (0,) * 7, ACC, ACC),
    (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,) + (0,) * 6, ACC, ACC),
    (31999, (0,) * 7, UNSUP, UNSUP),
]


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_commands_are_answered_as_the_real_autopilots_answer(flavour):
    """Each answer as ArduPlane SITL or PX4 SIH gave it, on the ground disarmed; and a
    disarm in flight: ArduPlane FAILED, PX4 TEMPORARILY_REJECTED (`Disarming denied: not
    landed`), both obeying a forced one."""
    column = 2 if flavour == "ardupilot" else 3
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--flavour", flavour,
             mission="plane"):
        conn = connect(base)
        rows = [row for row in GROUND_ANSWERS if row[column] is not None]
        got = [(row[0], row[1][:2], command(conn, row[0], *row[1])) for row in rows]
        conn.close()
    want = [(row[0], row[1][:2], row[column]) for row in rows]
    assert got == want
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--flavour", flavour):
        conn = connect(base)  # paper: an air start, in the air
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACC
        refused = command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert refused == (FAILED if flavour == "ardupilot" else TEMP)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ACC
        conn.close()


def _everycommand() -> list[int]:
    return sorted(k for k, v in M.enums["MAV_CMD"].items() if v.name.startswith("MAV_CMD_")
                  and not v.name.endswith("_ENUM_END"))


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_every_command_is_answered_in_every_state(flavour):
    """Each MAV_CMD of the dialect (the ones the simulator acts on and the rest), as
    COMMAND_LONG and as COMMAND_INT, with zero, NaN (MAVSDK's "unused" for PX4) and
    infinite parameters: on the ground disarmed and armed, and in the air armed: exactly
    one COMMAND_ACK each, with a MAV_RESULT, and the vehicle still talking."""
    results = {M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_DENIED,
               M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_FAILED}
    commands = _everycommand()
    assert len(commands) > 150
    for mission, states in (("plane", ("disarmed", "armed")), ("paper", ("armed",))):
        base = port_base()
        with Sim("--port-base", str(base), "--vehicles", "U1", "--flavour", flavour,
                 "--speedup", "5", mission=mission):
            conn = connect(base)
            for state in states:
                if state == "armed":
                    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) in (0, 4)
                last_heard(conn, "HEARTBEAT", 0.3)
                for cmd, value, as_int in itertools.product(
                        commands, (0.0, NAN, math.inf), (False, True)):
                    if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and value == 0:
                        continue  # a disarm: the states' own
                    if as_int:
                        conn.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, cmd, 0, 0, value,
                                                  value, value, value, 0, 0, value)
                    else:
                        conn.mav.command_long_send(1, 1, cmd, 0, *[value] * 7)
                    ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
                    where = (mission, state, cmd, value, as_int)
                    assert ack is not None, where
                    assert ack.command == cmd and ack.result in results, (where, ack)
            assert last_heard(conn, "HEARTBEAT", 1.5) is not None
            conn.close()


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_each_flavour_streams_what_its_autopilot_streams(flavour):
    """Unasked, as ArduPlane SITL and PX4 SIH do: ArduPlane RAW_IMU and SCALED_PRESSURE
    (and WIND); PX4 ATTITUDE_QUATERNION, ALTITUDE, HIGHRES_IMU, ODOMETRY, SCALED_PRESSURE
    (and WIND_COV). PX4's ODOMETRY agrees with LOCAL_POSITION_NED, and its body-frame
    velocity is as fast as the NED one."""
    wanted = {"ardupilot": {"RAW_IMU", "SCALED_PRESSURE", "WIND"},
              "px4": {"ATTITUDE_QUATERNION", "ALTITUDE", "HIGHRES_IMU", "ODOMETRY",
                      "SCALED_PRESSURE", "WIND_COV", "DISTANCE_SENSOR"}}[flavour]
    absent = {"ardupilot": {"ALTITUDE", "ODOMETRY", "WIND_COV", "HIGHRES_IMU",
                            "DISTANCE_SENSOR"},
              "px4": {"WIND", "RAW_IMU"}}[flavour]
    base = port_base()
    with Sim("--port-base", str(base), "--vehicles", "U1", "--flavour", flavour,
             "--speedup", "5"):
        conn = connect(base)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        latest: dict = {}
        deadline = time.monotonic() + 1.5  # 7.5 s of flight
        while time.monotonic() < deadline:
            m = conn.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                latest[m.get_type()] = m
                if m.get_type() == "ODOMETRY":
                    latest["LOCAL_AT_ODOMETRY"] = latest.get("LOCAL_POSITION_NED")
        conn.close()
    assert wanted <= set(latest) and not absent & set(latest), sorted(latest)
    if flavour == "px4":
        odo, local = latest["ODOMETRY"], latest["LOCAL_AT_ODOMETRY"]
        assert math.dist((odo.x, odo.y, odo.z), (local.x, local.y, local.z)) < 60.0
        assert abs(math.hypot(odo.vx, odo.vy, odo.vz)
                   - math.hypot(local.vx, local.vy, local.vz)) < 1.0
        assert odo.vx > 0.9 * math.hypot(odo.vx, odo.vy, odo.vz)  # flying nose first
        rng = latest["DISTANCE_SENSOR"]  # paper flies 1,000 m up: beyond its 100 m
        assert rng.current_distance == rng.max_distance + 1
