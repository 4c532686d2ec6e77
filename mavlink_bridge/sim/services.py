"""The autopilot's MAVLink microservices that do not touch the flight: the mission
protocol, parameters, file transfer (answered, not served) and ArduPilot's data streams.
Each takes a request and returns the replies to send.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Message
from mavlink_bridge.wire import param_value, param_wire

# MAVLink FTP opcodes and error codes (the file-transfer microservice)
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS, FTP_LIST_DIRECTORY, FTP_OPEN_FILE_RO = 1, 2, 3, 4
FTP_ACK, FTP_NAK = 128, 129
FTP_UNKNOWN_COMMAND, FTP_FILE_NOT_FOUND = 7, 10
MIN_INTERVAL, MAX_INTERVAL = 0.01, 3600.0  # s of simulated time: telemetry 100 Hz at most
# ArduPilot's streams (REQUEST_DATA_STREAM ids), with the messages of each this simulator
# sends; MAV_DATA_STREAM_ALL (0) is all of them
DATA_STREAMS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (mavlink.MAVLINK_MSG_ID_RAW_IMU,
                                          mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT),
    mavlink.MAV_DATA_STREAM_POSITION: (
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, mavlink.MAVLINK_MSG_ID_WIND,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
}


def clamp_interval(seconds: float) -> float:
    """A stream interval within a sane range: a 1e-45 us interval is not an endless loop."""
    return min(max(seconds, MIN_INTERVAL), MAX_INTERVAL)


def data_stream(m: Message, intervals: dict[int, float]) -> list[int]:
    """ArduPilot's REQUEST_DATA_STREAM (MAVProxy and Mission Planner set their rates with
    it): a stream's messages at ``req_message_rate`` Hz, or stopped. Returns the ids whose
    interval changed."""
    ids = [i for k, v in DATA_STREAMS.items() if m.req_stream_id in (0, k) for i in v]
    for msg_id in ids:
        intervals[msg_id] = clamp_interval(1.0 / m.req_message_rate) \
            if m.start_stop and m.req_message_rate > 0 else math.inf
    return ids


def ftp(m: Message, src: int) -> Message:
    """MAVLink FTP, answered but not served: no file system here. Session resets are
    acknowledged, a file or folder asked for is not found, anything else unknown; so a
    ground station (MAVProxy's parameter download by FTP) falls back at once instead of
    timing out."""
    req = bytes(m.payload)
    seq, session, opcode = struct.unpack_from("<HBB", req)
    if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
        reply, data = FTP_ACK, b""
    else:
        reply = FTP_NAK
        data = bytes([FTP_FILE_NOT_FOUND if opcode in (FTP_LIST_DIRECTORY, FTP_OPEN_FILE_RO)
                      else FTP_UNKNOWN_COMMAND])
    payload = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply, len(data),
                          opcode, 0, 0, 0) + data
    return mavlink.MAVLink_file_transfer_protocol_message(
        0, src, m.get_srcComponent(), list(payload.ljust(251, b"\0")))


class Params:
    """The parameters, by name, in the order they were given (PARAM_VALUE's index)."""

    def __init__(self, values: dict[str, float], bytewise: bool = False,
                 integers: frozenset[str] = frozenset()) -> None:
        self.values = values
        self.changed = True  # the server applies what changes how it flies
        # integer parameters travel bytewise in the float (PX4) or as their value's float
        self.bytewise, self.integers = bytewise, integers

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __setitem__(self, name: str, value: float) -> None:
        self.values[name] = value

    def handle(self, m: Message, name: str) -> list[Message]:
        """PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by index or name), PARAM_SET: answered
        with PARAM_VALUE; an unknown name is not answered (as ArduPilot)."""
        names = list(self.values)
        if name == "PARAM_REQUEST_LIST":
            wanted = names
        else:
            pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            pid = pid.rstrip("\x00")
            if name == "PARAM_REQUEST_READ" and m.param_index >= 0:
                wanted = names[m.param_index:m.param_index + 1]
            elif pid in self.values:
                wanted = [pid]
                if name == "PARAM_SET":
                    self.values[pid] = param_value(m.param_value, m.param_type,
                                                   self.bytewise)
                    self.changed = True
            else:
                return []
        out = []
        for pid in wanted:
            wire, ptype = param_wire(self.values[pid], pid in self.integers, self.bytewise)
            out.append(mavlink.MAVLink_param_value_message(pid.encode(), wire, ptype,
                                                           len(names), names.index(pid)))
        return out


class Missions:
    """The mission protocol (missions, fences and rally points: MAV_MISSION_TYPE 0-2):
    list, download, upload, clear, set current. Items are kept for the run; AUTO flies the
    mission, fences and rally points are kept, not enforced."""

    def __init__(self) -> None:
        self.items: dict[int, list[Message]] = {0: [], 1: [], 2: []}
        self._upload: dict[int, tuple[int, list[Message]]] = {}  # type -> (count, so far)
        self.current = 0

    @property
    def mission(self) -> list[Message]:
        return self.items[0]

    def handle(self, m: Message, name: str, src: int) -> list[Message]:
        kind = getattr(m, "mission_type", 0)
        comp = m.get_srcComponent()
        if kind not in self.items:
            return [mavlink.MAVLink_mission_ack_message(
                src, comp, mavlink.MAV_MISSION_UNSUPPORTED, kind)]

        def ack(result: int = mavlink.MAV_MISSION_ACCEPTED) -> list[Message]:
            return [mavlink.MAVLink_mission_ack_message(src, comp, result, kind)]

        def request(seq: int) -> list[Message]:
            return [mavlink.MAVLink_mission_request_int_message(src, comp, seq, kind)]

        if name == "MISSION_REQUEST_LIST":
            return [mavlink.MAVLink_mission_count_message(
                src, comp, len(self.items[kind]), kind)]
        if name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.items[kind]
            if not 0 <= m.seq < len(items):
                return ack(mavlink.MAV_MISSION_INVALID_SEQUENCE)
            it = items[m.seq]
            return [mavlink.MAVLink_mission_item_int_message(
                src, comp, m.seq, it.frame, it.command, int(m.seq == self.current),
                it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                kind)]
        if name == "MISSION_COUNT":
            if m.count == 0:
                self.items[kind] = []
                return ack()
            self._upload[kind] = (m.count, [])
            return request(0)
        if name in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if kind not in self._upload:
                return []  # not uploading: a stray item
            count, got = self._upload[kind]
            if m.seq != len(got):  # out of order: ask again for the one wanted
                return request(len(got))
            if name == "MISSION_ITEM":  # float degrees: keep it as MISSION_ITEM_INT does
                m = mavlink.MAVLink_mission_item_int_message(
                    m.target_system, m.target_component, m.seq, m.frame, m.command, m.current,
                    m.autocontinue, m.param1, m.param2, m.param3, m.param4,
                    round(m.x * 1e7), round(m.y * 1e7), m.z, kind)
            got.append(m)
            if len(got) < count:
                return request(len(got))
            self.items[kind] = got
            del self._upload[kind]
            return ack()
        if name == "MISSION_CLEAR_ALL":
            self.items[kind] = []
            return ack()
        if name == "MISSION_SET_CURRENT":
            if 0 <= m.seq < max(len(self.items[0]), 1):
                self.current = m.seq
            return [mavlink.MAVLink_mission_current_message(self.current)]
        return []
