"""Re-send recorded telemetry to a ground station at its original pace."""

from __future__ import annotations

import time
from collections.abc import Iterable

from mavlink_bridge.link import open_transport


def replay(frames: Iterable[tuple[float, bytes]], url: str, speed: float = 1.0,
           sleep=time.sleep) -> int:
    """Send each ``(t, datagram)`` (mission seconds, in order) to ``url`` when its time
    comes, ``speed`` times faster than recorded; returns the number sent."""
    link = open_transport(url)
    sent = 0
    try:
        start_wall, t0 = time.monotonic(), None
        for t, data in frames:
            if t0 is None:
                t0 = t
            wait = start_wall + (t - t0) / speed - time.monotonic()
            if wait > 0:
                sleep(wait)
            if link.send(data):
                sent += 1
    finally:
        link.close()
    return sent
