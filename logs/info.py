"""``phantom log info``: what a log holds, in a few lines (a large team's too: its vehicles
as ranges, its gaps and per-vehicle topics summed up)."""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable

from logs.reader import LogReader

GAP_S = 1.0  # a vehicle's state stream silent for longer than this is a gap
LIST_UP_TO = 16  # vehicles: a larger team's gaps and per-vehicle topics are summed up
SHOW_GAPS = 10  # vehicles with gaps named, at most, for a large team
_STATE = re.compile(r"^/vehicle/([^/]+)/state$")
_NUMBERED = re.compile(r"^(.*?)(\d+)$")


def natural(ident: str) -> tuple:
    """Sort key: ``U2`` before ``U10``."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", ident))


def ranges(ids: Iterable[str]) -> str:
    """``U1, U2, U3, U5`` as ``U1-U3, U5`` (ids that share a prefix and count up)."""
    out: list[str] = []
    run: list[tuple[str, int, str]] = []  # (prefix, number, id) counting up by one

    def close() -> None:
        if len(run) > 2:
            out.append(f"{run[0][2]}-{run[-1][2]}")
        else:
            out.extend(r[2] for r in run)
        run.clear()

    for ident in ids:
        m = _NUMBERED.match(ident)
        if m is None or m.group(2).startswith("0"):  # no number, or a padded one: as it is
            close()
            out.append(ident)
            continue
        prefix, number = m.group(1), int(m.group(2))
        if not (run and prefix == run[-1][0] and number == run[-1][1] + 1):
            close()
        run.append((prefix, number, ident))
    close()
    return ", ".join(out)


def listed(ids: list[str]) -> str:
    """``ids`` for a line of text: each one, or past ``LIST_UP_TO`` as :func:`ranges`."""
    return ", ".join(ids) if len(ids) <= LIST_UP_TO else ranges(ids)


def describe(log: LogReader) -> list[str]:
    s = log.summary()
    span = ((s.end_ns or 0) - (s.start_ns or 0)) * 1e-9
    lines = [f"{log.path}: " + ("complete MCAP" if s.complete else
                                "unfinished MCAP (recovered every complete chunk)"),
             f"duration: {span:.2f} s (mission time {(s.start_ns or 0) * 1e-9:.2f} to "
             f"{(s.end_ns or 0) * 1e-9:.2f} s), {s.messages} messages, {len(s.topics)} topics"]
    vehicles = sorted((m.group(1) for t in s.topics if (m := _STATE.match(t))), key=natural)
    planned = sorted((t.rsplit("/", 1)[1] for t in s.topics if t.startswith("/plan/uav/")),
                     key=natural)
    large = len(vehicles) > LIST_UP_TO
    if vehicles:
        lines.append("vehicles: " + (f"{len(vehicles)}, {ranges(vehicles)}" if large
                                     else ", ".join(vehicles)))
    elif planned:
        lines.append("vehicles: none flown (a plan for " + ", ".join(planned) + ")")
    if vehicles:
        lines.append(_gaps(log, vehicles, large))
    lines.append("topics:" + (" (each vehicle's summed up: <id> stands for every one)"
                              if large else ""))
    topics = _per_vehicle(s.topics, set(vehicles)) if large else {
        t: (schema, n, 1) for t, (schema, n) in s.topics.items()}
    width = max(len(t) for t in topics) if topics else 0
    for topic in sorted(topics):
        schema, n, k = topics[topic]
        lines.append(f"  {topic:<{width}}  {n:>7}  {schema}" + (f" ({k} topics)" if k > 1
                                                                  else ""))
    return lines


def _gaps(log: LogReader, vehicles: list[str], large: bool) -> str:
    """Each vehicle's silences in its state stream longer than ``GAP_S``, and its largest
    (a large team: how many vehicles had one, the worst few, the largest of all)."""
    times: dict[str, list[float]] = {v: [] for v in vehicles}
    for topic, _, msg in log.messages([f"/vehicle/{v}/state" for v in vehicles]):
        times[topic.split("/")[2]].append(msg["t"])
    found = []  # (vehicle, gaps over GAP_S, (largest step, at t))
    for v, ts in times.items():
        ts.sort()
        steps = [(b - a, a) for a, b in itertools.pairwise(ts)] or [(0.0, 0.0)]
        found.append((v, sum(1 for d, _ in steps if d > GAP_S), max(steps)))
    if not large:
        return "gaps in vehicle state: " + "; ".join(
            f"{v} {n} over {GAP_S:g} s, largest {w[0]:.2f} s at t={w[1]:.1f}"
            for v, n, w in found)
    with_gaps = sorted((f for f in found if f[1]), key=lambda f: -f[2][0])
    v, _, w = max(found, key=lambda f: f[2][0])
    named = ", ".join(f"{g[0]} {g[1]}" for g in with_gaps[:SHOW_GAPS])
    more = f", {len(with_gaps) - SHOW_GAPS} more" if len(with_gaps) > SHOW_GAPS else ""
    return (f"gaps in vehicle state: {len(with_gaps)} of {len(vehicles)} vehicles silent "
            f"over {GAP_S:g} s" + (f" ({named}{more})" if with_gaps else "")
            + f"; largest {w[0]:.2f} s ({v} at t={w[1]:.1f})")


def _per_vehicle(topics: dict[str, tuple[str, int]], vehicles: set[str]
                 ) -> dict[str, tuple[str, int, int]]:
    """Topics with a vehicle's id as a path segment summed up under ``<id>``: pattern ->
    (schema, messages, topics)."""
    out: dict[str, tuple[str, int, int]] = {}
    for topic, (schema, n) in topics.items():
        parts = topic.split("/")
        key = "/".join("<id>" if p in vehicles else p for p in parts)
        had = out.get(key)
        out[key] = (schema, n, 1) if had is None else (had[0], had[1] + n, had[2] + 1)
    return out
