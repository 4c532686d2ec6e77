"""MAVLink 2 framing at struct speed, for the frames a flight is made of.

pymavlink parses byte by byte through a state machine and packs through generic code:
9 us a message parsed, 4 us packed, which a team of hundreds pays tens of thousands of
times a second on each side of every link. Here the common case is done in one pass:

- ``parse(data)``: every frame of a datagram, when each is an unsigned MAVLink 2 frame of a
  message of plain fields (no arrays, no text) whose checksum holds; the messages are
  pymavlink's own objects, equal to what its parser makes (header, payload, checksum).
  Anything else (MAVLink 1, signing, an unknown id, a bad checksum, a cut-off frame, bytes
  between frames) gives None: the caller hands the datagram to pymavlink, which decides.
- ``pack(msg, seq, sysid, compid)``: an unsigned frame of such a message, byte for byte
  pymavlink's (payload truncation included); None for the others.

A test holds both to pymavlink over every message of the dialect.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any, TypeAlias

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

Message: TypeAlias = mavlink.MAVLink_message
_MAGIC = mavlink.PROTOCOL_MARKER_V2
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")
_Header = mavlink.MAVLink_header


class _Kind:
    """One message type's fast path."""

    __slots__ = ("cls", "extra", "fields", "name", "order", "size", "unpack", "unpack_from",
                 "wire")

    def __init__(self, cls: Any) -> None:  # a pymavlink message class
        self.cls = cls
        self.name: str = cls.msgname
        self.extra = bytes([cls.crc_extra])
        self.size = cls.unpacker.size
        self.unpack = cls.unpacker.unpack
        self.unpack_from = cls.unpacker.unpack_from
        order = list(cls.orders)
        # the wire tuple reordered to the constructor's (declared) order; None: as is
        self.order = None if order == list(range(len(order))) else order
        # the declared fields reordered to the wire's; None: as they are
        declared = list(cls.fieldnames)
        wire = [declared.index(name) for name in cls.ordered_fieldnames]
        self.wire = None if wire == list(range(len(wire))) else wire
        names = cls.ordered_fieldnames
        get = operator.attrgetter(*names)
        self.fields: Callable[[Message], tuple] = get if len(names) > 1 else \
            (lambda m: (get(m),))


def _plain(cls: Any) -> bool:
    return bool(cls.ordered_fieldnames) and all(n == 1 for n in cls.lengths) \
        and all(a == 0 for a in cls.array_lengths) and "char" not in cls.fieldtypes


KINDS: dict[int, _Kind] = {i: _Kind(c) for i, c in mavlink.mavlink_map.items() if _plain(c)}
_BY_CLASS: dict[Any, _Kind] = {k.cls: k for k in KINDS.values()}


def _frames(data: bytes, ids: frozenset[int] | dict[int, _Kind], sysid: int | None = None
            ) -> list[tuple[_Kind, int, int, tuple, tuple]] | None:
    """Each frame of ``data`` as (its kind, start, end, header fields, field values in the
    declared order), when every one is a plain, unsigned MAVLink 2 frame of a message in
    ``ids`` (from system ``sysid``, if given) whose checksum holds; else None."""
    out = []
    i, n = 0, len(data)
    kinds = KINDS
    while i < n:
        if n - i < 12 or data[i] != _MAGIC or data[i + 2]:
            return None  # not MAVLink 2, cut off, or flagged (signed, or unknown flags)
        plen = data[i + 1]
        end = i + 12 + plen
        if end > n:
            return None
        head = _HEADER.unpack_from(data, i)
        msg_id = head[7] | head[8] << 16
        if msg_id not in ids or (sysid is not None and head[5] != sysid):
            return None
        k = kinds[msg_id]
        if mcrf4xx(k.extra, mcrf4xx(data[i + 1:end - 2], 0xFFFF)) \
                != data[end - 2] | data[end - 1] << 8:
            return None
        size = k.size
        t = k.unpack_from(data, i + 10) if plen == size else \
            k.unpack((data[i + 10:end - 2] + bytes(size))[:size])
        order = k.order
        out.append((k, i, end, head, t if order is None else tuple([t[j] for j in order])))
        i = end
    return out


def parse(data: bytes) -> list[Message] | None:
    """Every message of ``data``, a whole datagram of plain, unsigned MAVLink 2 frames;
    None when any part of it is not that (see the module docstring)."""
    frames = _frames(data, KINDS)
    if frames is None:
        return None
    out: list[Message] = []
    for k, i, end, (_, plen, incompat, compat, seq, sysid, compid, _, _), values in frames:
        m: Any = k.cls(*values)
        m._msgbuf = bytearray(data[i:end])
        m._payload = bytearray(data[i + 10:end - 2])
        m._crc = data[end - 2] | data[end - 1] << 8
        m._header = _Header(k.cls.id, incompat, compat, plen, seq, sysid, compid)
        out.append(m)
    return out


class Frame:
    """A high-rate stream's message unpacked but not made a pymavlink object (its fields
    ``values``, in the message's declared order): what a large team's telemetry costs
    most is objects. It answers the few questions a message is asked on its way in
    (type, source); :meth:`message` is the pymavlink object :func:`parse` makes."""

    __slots__ = ("compid", "data", "end", "id", "name", "start", "sysid", "values")

    def __init__(self, msg_id: int, name: str, sysid: int, compid: int, values: tuple,
                 data: bytes, start: int, end: int) -> None:
        self.id, self.name, self.sysid, self.compid = msg_id, name, sysid, compid
        self.values, self.data, self.start, self.end = values, data, start, end

    def get_type(self) -> str:
        return self.name

    def get_srcSystem(self) -> int:
        return self.sysid

    def get_srcComponent(self) -> int:
        return self.compid

    def message(self) -> Message:
        """The message as pymavlink's object (as :func:`parse` makes it)."""
        msgs = parse(self.data[self.start:self.end])
        assert msgs is not None and len(msgs) == 1
        return msgs[0]


def lane(data: bytes, ids: frozenset[int], sysid: int | None = None) -> list[Frame] | None:
    """Every frame of ``data`` as a :class:`Frame`, when each is a plain, unsigned MAVLink 2
    frame of a message in ``ids`` (from system ``sysid``, if given) whose checksum holds;
    else None (:func:`parse` and pymavlink decide)."""
    frames = _frames(data, ids, sysid)
    if frames is None:
        return None
    return [Frame(k.cls.id, k.name, head[5], head[6], values, data, i, end)
            for k, i, end, head, values in frames]


def _framed(k: _Kind, wire_values: tuple, seq: int, sysid: int, compid: int
            ) -> tuple[bytes, bytes, int]:
    """A frame of kind ``k`` (its fields in wire order), its payload and checksum."""
    payload = k.cls.unpacker.pack(*wire_values)
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    payload = payload[:plen]
    msg_id = k.cls.id
    head = _HEADER.pack(_MAGIC, plen, 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16)
    crc = mcrf4xx(k.extra, mcrf4xx(head[1:] + payload, 0xFFFF))
    return head + payload + _CRC.pack(crc), payload, crc


def pack(msg: Message, seq: int, sysid: int, compid: int) -> bytes | None:
    """``msg`` framed unsigned as pymavlink would (``msg``'s header, payload and checksum
    set as its ``pack`` sets them); None for a message that is not plain."""
    k = _BY_CLASS.get(type(msg))
    if k is None:
        return None
    m: Any = msg  # pymavlink's framing attributes are not declared
    data, payload, crc = _framed(k, k.fields(msg), seq, sysid, compid)
    m._payload, m._crc = payload, crc
    m._header = _Header(k.cls.id, 0, 0, len(payload), seq, sysid, compid)
    m._msgbuf = bytearray(data)
    return data


def message(msg_id: int, values: tuple) -> Message:
    """Message ``msg_id`` with fields ``values`` (declared order) as pymavlink's object."""
    return mavlink.mavlink_map[msg_id](*values)


def frame(msg_id: int, values: tuple, seq: int, sysid: int, compid: int) -> bytes:
    """The frame :func:`pack` makes of message ``msg_id`` with fields ``values`` (in the
    declared order, as its constructor takes them), with no message object between: a
    simulator's high-rate streams. ``msg_id`` must be plain (in ``KINDS``)."""
    k = KINDS[msg_id]
    wire_order = k.wire
    return _framed(k, values if wire_order is None else tuple([values[j] for j in wire_order]),
                   seq, sysid, compid)[0]


# parameters (PARAM_SET, PARAM_VALUE): a value travels in a float whatever its type
def param_wire(value: float, integer: bool, bytewise: bool) -> tuple[float, int]:
    """A parameter's value as PARAM_SET carries it, and its MAV_PARAM_TYPE: a float; an
    integer as INT32, its bytes in the float (bytewise) or its value as a float."""
    if not integer:
        return float(value), mavlink.MAV_PARAM_TYPE_REAL32
    if bytewise:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], mavlink.MAV_PARAM_TYPE_INT32
    return float(int(value)), mavlink.MAV_PARAM_TYPE_INT32


def param_value(wire: float, ptype: int, bytewise: bool) -> float:
    """The value a PARAM_VALUE carries (the inverse of :func:`param_wire`)."""
    if bytewise and ptype in INTEGER_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


INTEGER_TYPES = frozenset((mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT8,
                           mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT16,
                           mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32))
