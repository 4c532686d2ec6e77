"""MAVLink telemetry logs (.tlog): per packet, an 8-byte big-endian Unix time in
microseconds and the packet's bytes, as MAVProxy, MAVExplorer and QGroundControl write."""

from __future__ import annotations

import base64
import struct
from pathlib import Path

from logs.errors import LogError
from logs.flight import datagrams
from logs.reader import LogReader

_STAMP = struct.Struct(">Q")


def raw_frames(log: LogReader, direction: str | None = None) -> list[tuple[int, bytes]]:
    """Every recorded datagram ``(log time ns, bytes)`` in time order, of one direction
    (``"in"``: from the vehicles) or both."""
    frames: list[tuple[int, bytes]] = []
    for topic, t_ns, blob, kind in log.raw():
        if topic.startswith("/mavlink/") and topic.endswith("/raw"):
            try:
                data = kind.decode(blob)
                if direction is not None and data["direction"] != direction:
                    continue
                for t, frame in datagrams(t_ns, data):
                    if isinstance(frame, str):  # a JSON log (before 0.2): base64
                        frame = base64.b64decode(frame, validate=True)
                    frames.append((t, frame))
            except (ValueError, KeyError, TypeError):  # bad UTF-8, JSON, protobuf, base64
                raise LogError(log.path, f"a damaged message on {topic} at "
                               f"{t_ns * 1e-9:.3f} s (corrupt MCAP)") from None
    if not frames:
        raise LogError(log.path, "holds no raw MAVLink (/mavlink/<id>/raw): not a flight log")
    frames.sort(key=lambda f: f[0])
    return frames


def frames_of(datagram: bytes) -> list[bytes]:
    """The MAVLink frames of one datagram, each whole (an autopilot may send several
    together; a tlog holds one a record). Bytes that start no frame are skipped; a frame
    cut off at the end is kept as it is (the reader decides)."""
    out, i, n = [], 0, len(datagram)
    while i < n:
        magic = datagram[i]
        if magic not in (0xFD, 0xFE) or i + 1 >= n:
            i += 1
            continue
        if magic == 0xFD:
            size = 12 + datagram[i + 1] + (13 if i + 2 < n and datagram[i + 2] & 1 else 0)
        else:
            size = 8 + datagram[i + 1]
        out.append(datagram[i:i + size])
        i += size
    return out


def export(log: LogReader, out: str | Path, start_unix: float) -> int:
    """Write every recorded frame, both directions, in time order; returns the count.

    Times are ``start_unix`` plus mission time: a replay of the flight at its own pace.
    """
    frames = raw_frames(log)
    try:
        with open(out, "wb") as f:
            count = 0
            for t_ns, datagram in frames:
                stamp = _STAMP.pack(int(start_unix * 1e6) + t_ns // 1000)
                for packet in frames_of(datagram):
                    f.write(stamp)
                    f.write(packet)
                    count += 1
    except OSError as exc:
        raise LogError(str(out), f"cannot write: {exc.strerror or exc}") from None
    return count
