"""MAVLink telemetry logs (.tlog): per packet, an 8-byte big-endian Unix time in
microseconds and the packet's bytes, as MAVProxy, MAVExplorer and QGroundControl write."""

from __future__ import annotations

import base64
import struct
from pathlib import Path

from logs.errors import LogError
from logs.reader import LogReader

_STAMP = struct.Struct(">Q")


def raw_frames(log: LogReader, direction: str | None = None) -> list[tuple[int, bytes]]:
    """Every recorded datagram ``(log time ns, bytes)`` in time order, of one direction
    (``"in"``: from the vehicles) or both."""
    frames = []
    for topic, t_ns, blob, kind in log.raw():
        if topic.startswith("/mavlink/") and topic.endswith("/raw"):
            try:
                data = kind.decode(blob)
                keep = direction is None or data["direction"] == direction
                frame = data["data"]
                if keep and isinstance(frame, str):  # a JSON log (before 0.2): base64
                    frame = base64.b64decode(frame, validate=True)
            except (ValueError, KeyError, TypeError):  # bad UTF-8, JSON, protobuf, base64
                raise LogError(log.path, f"a damaged message on {topic} at "
                               f"{t_ns * 1e-9:.3f} s (corrupt MCAP)") from None
            if keep:
                frames.append((t_ns, frame))
    if not frames:
        raise LogError(log.path, "holds no raw MAVLink (/mavlink/<id>/raw): not a flight log")
    frames.sort(key=lambda f: f[0])
    return frames


def export(log: LogReader, out: str | Path, start_unix: float) -> int:
    """Write every recorded datagram, both directions, in time order; returns the count.

    Times are ``start_unix`` plus mission time: a replay of the flight at its own pace.
    """
    frames = raw_frames(log)
    try:
        with open(out, "wb") as f:
            for t_ns, packet in frames:
                f.write(_STAMP.pack(int(start_unix * 1e6) + t_ns // 1000))
                f.write(packet)
    except OSError as exc:
        raise LogError(str(out), f"cannot write: {exc.strerror or exc}") from None
    return len(frames)
