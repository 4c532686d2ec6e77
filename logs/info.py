"""``phantom log info``: what a log holds, in a few lines."""

from __future__ import annotations

import itertools
import re

from logs.reader import LogReader

GAP_S = 1.0  # a vehicle's state stream silent for longer than this is a gap
_STATE = re.compile(r"^/vehicle/([^/]+)/state$")


def describe(log: LogReader) -> list[str]:
    s = log.summary()
    span = ((s.end_ns or 0) - (s.start_ns or 0)) * 1e-9
    lines = [f"{log.path}: " + ("complete MCAP" if s.complete else
                                "unfinished MCAP (recovered every complete chunk)"),
             f"duration: {span:.2f} s (mission time {(s.start_ns or 0) * 1e-9:.2f} to "
             f"{(s.end_ns or 0) * 1e-9:.2f} s), {s.messages} messages, {len(s.topics)} topics"]
    vehicles = sorted(m.group(1) for t in s.topics if (m := _STATE.match(t)))
    planned = sorted(t.rsplit("/", 1)[1] for t in s.topics if t.startswith("/plan/uav/"))
    if vehicles:
        lines.append("vehicles: " + ", ".join(vehicles))
    elif planned:
        lines.append("vehicles: none flown (a plan for " + ", ".join(planned) + ")")
    if vehicles:
        times: dict[str, list[float]] = {v: [] for v in vehicles}
        for topic, _, msg in log.messages([f"/vehicle/{v}/state" for v in vehicles]):
            times[topic.split("/")[2]].append(msg["t"])
        gaps = []
        for v, ts in times.items():
            ts.sort()
            steps = [(b - a, a) for a, b in itertools.pairwise(ts)] or [(0.0, 0.0)]
            worst = max(steps)
            n = sum(1 for d, _ in steps if d > GAP_S)
            gaps.append(f"{v} {n} over {GAP_S:g} s, largest {worst[0]:.2f} s "
                        f"at t={worst[1]:.1f}")
        lines.append("gaps in vehicle state: " + "; ".join(gaps))
    lines.append("topics:")
    width = max(len(t) for t in s.topics) if s.topics else 0
    for topic in sorted(s.topics):
        schema, n = s.topics[topic]
        lines.append(f"  {topic:<{width}}  {n:>7}  {schema}")
    return lines
