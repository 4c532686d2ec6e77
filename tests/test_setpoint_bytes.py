"""Exact bytes of every profile's setpoints, against frames built here independently
(struct + the X.25 CRC): frame, type_mask, degE7, ENU -> NED, heading -> yaw."""

from __future__ import annotations

import math
import struct

import pymap3d
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

from mavlink_bridge.channel import Channel
from mavlink_bridge.link import memory_pair
from mavlink_bridge.setpoints import Encoder, Setpoint, Steer
from planner.geodesy import Geodetic

ORIGIN = (47.397742, 8.545594, 488.0)
SP = Setpoint(t=12.3, x=30000.0, y=25000.0, alt=1200.0, vx=96.0, vy=28.0,
              heading=math.atan2(28.0, 96.0), turn_rate=0.01)
AHEAD = Setpoint(t=15.3, x=30288.0, y=25084.0, alt=1200.0, vx=96.0, vy=28.0,
                 heading=math.atan2(28.0, 96.0), turn_rate=0.01)
GCS = (255, 190)


def frame(seq: int, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """A MAVLink 2 frame: trailing zero bytes of the payload are cut (at least one kept)."""
    body = payload.rstrip(b"\0") or payload[:1]
    header = struct.pack("<BBBBBBBHB", 0xFD, len(body), 0, 0, seq, *GCS, msg_id & 0xFFFF,
                         msg_id >> 16)
    crc = x25crc(header[1:] + body)
    crc.accumulate(bytes([crc_extra]))
    return header + body + struct.pack("<H", crc.crc)


def degE7(e: float, n: float, u: float) -> tuple[int, int, float]:
    lat, lon, alt = pymap3d.enu2geodetic(e, n, u, *ORIGIN)
    return round(float(lat) * 1e7), round(float(lon) * 1e7), float(alt)


def packed(profile: str, steer: Steer | None = None) -> list[bytes]:
    """What goes on the wire, through a channel on an in-memory pipe."""
    ours, theirs = memory_pair()
    ch = Channel(ours, *GCS)
    for m in Encoder(profile, Geodetic(*ORIGIN), target=3).encode(SP, 4567, steer):
        ch.send(m)
    return theirs.recv()


def target_global(mask: int, accel: tuple[float, float] = (0.0, 0.0)) -> bytes:
    lat, lon, alt = degE7(SP.x, SP.y, SP.alt)
    yaw = math.pi / 2 - SP.heading  # NED yaw, clockwise from north
    payload = struct.pack("<IiifffffffffHBBB", 4567, lat, lon, alt,
                          28.0, 96.0, 0.0,  # vx north, vy east, vz down
                          *accel, 0.0, yaw, -0.01, mask, 3, 1,
                          mavlink.MAV_FRAME_GLOBAL_INT)
    return frame(0, 86, 5, payload)


def test_generic_is_position_velocity_yaw_in_global_int():
    mask = 64 | 128 | 256  # ignore acceleration only
    assert packed("generic") == [target_global(mask)]


def test_px4_is_a_line_to_follow_with_its_curvature():
    """Position, velocity and the turn's normal acceleration (w x v: 0.01 rad/s to the
    left at 96 m/s east, 28 m/s north is 0.28 m/s^2 west, 0.96 north), no yaw; with a
    steer, the airspeed as FW_AIRSPD_TRIM (PARAM_SET, EAS to a tenth)."""
    mask = 1024 | 2048
    assert packed("px4") == [target_global(mask, (0.96, -0.28))]
    param = struct.pack("<fBB16sB", 13.4, 3, 1, b"FW_AIRSPD_TRIM", 9)
    assert packed("px4", Steer(0.0, 13.44, 600.0)) == [
        target_global(mask, (0.96, -0.28)), frame(1, 23, 168, param)]


def _command_int(command: int, p1: float, p2: float, p3: float, z: float) -> bytes:
    return struct.pack("<ffffiifHBBBBB", p1, p2, p3, 0.0, 0, 0, z, command, 3, 1,
                       mavlink.MAV_FRAME_GLOBAL, 0, 0)


def test_ardupilot_steers_by_course_airspeed_and_altitude():
    steer = Steer(compass_deg=75.5, airspeed=21.3, alt_amsl=612.0, accel_limit=9.8)
    course = _command_int(43002, 0.0, 75.5, 9.8, 0.0)  # course over ground (type 0)
    speed = _command_int(43000, 0.0, 21.3, 0.0, 0.0)  # airspeed (type 0), fastest
    alt = _command_int(43001, 0.0, 0.0, 0.0, 612.0)  # AMSL, fastest climb
    assert packed("ardupilot", steer) == [frame(0, 75, 158, course), frame(1, 75, 158, speed),
                                          frame(2, 75, 158, alt)]
    assert packed("ardupilot") == []  # no telemetry yet: nothing to steer by


def test_ardupilot_speed_and_altitude_are_sent_only_when_they_change():
    enc = Encoder("ardupilot", Geodetic(*ORIGIN), target=3)
    steer = Steer(75.5, 21.3, 612.0)
    assert len(enc.encode(SP, 0, steer)) == 3
    assert len(enc.encode(SP, 100, steer)) == 1  # the course only
    assert len(enc.encode(SP, 200, Steer(80.0, 22.0, 612.2))) == 2  # new airspeed
    later = SP._replace(t=SP.t + 6.0)
    assert len(enc.encode(later, 6000, Steer(80.0, 22.0, 612.2))) == 2  # altitude refreshed


def test_encoded_position_decodes_back():
    mav = mavlink.MAVLink(None, 1, 1)
    (msg,) = mav.parse_buffer(packed("generic")[0])
    e, n, u = Geodetic(*ORIGIN).to_enu(msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt)
    assert (e, n, u) == pytest.approx((SP.x, SP.y, SP.alt), abs=0.02)


def test_the_profiles_the_cli_and_the_mission_file_offer_are_the_bridge_s():
    from mavlink_bridge import profiles
    from mission.cli import _parser

    fly = _parser()._subparsers._group_actions[0].choices["fly"]
    offered = next(a.choices for a in fly._actions if "--profile" in a.option_strings)
    assert tuple(offered) == profiles.NAMES
    assert profiles.get("px4").hint(3) and profiles.get("ardupilot").hint(12)
    assert profiles.get("generic").hint(3) is None and profiles.get("px4").hint(12) is None
