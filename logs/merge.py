"""``phantom log merge``: a distributed team's agent logs (``phantom agent``) into one
flight log that every reader takes as a ``fly`` log.

Each agent logged its own vehicle, its own copy of the plan and its vote. The merged log
holds:

- ``/mission``: the team's mission (each agent's ``/team/agent`` record carries it; an
  agent's own ``/mission`` is its UAV alone);
- every vehicle's topics (``/vehicle/<id>/...``, ``/mavlink/<id>/...``, ``/plan/uav/<id>``)
  from its agent's log;
- the team's (``/plan/phantom``, ``/plan/horizon``, ``/plan/stop``, ``/phantom/fix``,
  ``/flight``, ``/flight/go``, ``/wind``) from the lead's log (the first UAV's agent, or
  the first agent there is);
- every agent's ``/log``, and its vote as ``/team/<id>/ballot``, ``decision``, ``repair``,
  ``divergence``, ``member`` (a lane lost or back) and ``agent`` (each ballot with its
  latency, each decision with the voters missing at its deadline);
- ``/metrics`` made again for the team at the lead's metrics times: each UAV's tracking
  error from its agent, and the coherence spread of every vehicle's latest state
  (dead-reckoned to the time) about the planned phantom (its samples, linearly
  interpolated), as ``fly`` takes it.

An agent's ``/safety``, ``/scene`` and ``/tf`` saw its one vehicle: they are not merged.

Each agent's own ``/log`` lines named ``flight`` (its phases and its summary) are named
``flight <id>`` in the merged log, and the merged log ends with the team's summary under
``flight``: the lead's result, each UAV's line from its agent's last summary, the team's
coherence spread and vote (what ``report`` and ``log info`` take as the flight's).

An agent restarted mid-flight (it rejoined its team) wrote a second log; its messages
are taken from its first ask for the team's levels on (before it, it flew again what its
first log already holds), after its first log's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from logs import foxglove
from logs.errors import LogError
from logs.flight import METRICS_SCHEMA
from logs.reader import LogReader
from logs.recorder import Recorder
from logs.topics import MISSION_SCHEMA
from planner import echo

LEAD_TOPICS = frozenset({"/plan/phantom", "/plan/horizon", "/plan/stop", "/phantom/fix",
                         "/flight", "/flight/go", "/wind"})
DROPPED = frozenset({"/mission", "/metrics", "/safety", "/scene", "/tf"})


@dataclass(frozen=True)
class Agent:
    path: Path
    lane: int
    uav: str
    mission: dict
    since: float = -math.inf  # a restarted agent's: mission s of its first ask


@dataclass(frozen=True)
class Merged:
    """What :func:`merge` wrote: ``agents`` (UAV ids, team order), ``messages``, the
    largest coherence spread, and the vote's figures over every agent."""

    agents: tuple[str, ...]
    messages: int
    max_spread: float | None
    decisions: int
    late: int
    repairs: int
    divergences: int
    latency_p50: float | None
    latency_max: float | None

    def lines(self) -> list[str]:
        spread = "-" if self.max_spread is None else f"{self.max_spread:.2f} m"
        lat = "-" if self.latency_p50 is None else \
            f"median {1e3 * self.latency_p50:.0f} ms, max {1e3 * (self.latency_max or 0):.0f} ms"
        return [f"merged {len(self.agents)} agents ({', '.join(self.agents)}): "
                f"{self.messages} messages",
                f"  max coherence spread {spread}",
                f"  team: {self.decisions} decisions, {self.late} at the deadline with a "
                f"ballot missing, {self.repairs} repairs, {self.divergences} divergences "
                f"seen; ballot latency {lat}"]


def _agent(path: Path) -> Agent:
    log = LogReader(path)
    agent, asked = None, []
    for topic, _, rec in log.messages(["/team/agent", "/team/rejoin"], ordered=False):
        if topic == "/team/agent":
            agent = agent or rec
        elif rec["step"] == "asked":
            asked.append(float(rec["t"]))
    if agent is None:
        raise LogError(str(path), "no /team/agent record: not a log of phantom agent")
    return Agent(path, int(agent["lane"]), str(agent["uav"]), agent["mission"],
                 min(asked, default=-math.inf))


def merge(paths: list[Path], out: Path) -> Merged:
    """The agent logs ``paths`` into ``out`` (see the module docstring)."""
    agents = sorted((_agent(p) for p in paths), key=lambda a: (a.lane, a.since))
    runs = [(a.lane, a.since) for a in agents]
    if len(set(runs)) != len(runs):
        dup = next(a for a in agents if runs.count((a.lane, a.since)) > 1)
        raise LogError(str(dup.path), f"a second log of agent {dup.uav} (lane {dup.lane})"
                       + (" rejoining at the same time" if dup.since > -math.inf else
                          ", not a restarted one"))
    lead = agents[0]
    team = lead.mission
    radar_xy = {r["id"]: (r["x"], r["y"]) for r in team["radars"]}
    radar_of = {u["id"]: u["radar"] for u in team["uavs"]}
    counts = {"decision": 0, "late": 0, "repair": 0, "divergence": 0}
    latencies: list[float] = []
    with Recorder(out) as rec:
        rec.write("/mission", "phantom.Mission", MISSION_SCHEMA, 0, team)
        # what the team's /metrics are made of, read on the same pass as the copy
        phantom: list[tuple[float, float, float]] = []
        tracking: list[list[tuple[float, dict]]] = []
        states: list[list[tuple[float, ...]]] = []
        first: dict[int, Agent] = {}  # each lane's first log
        summaries: dict[int, list[tuple[int, str]]] = {}  # lane -> its last (level, line)s
        level_name = {int(v.value): k for k, v in foxglove.LEVELS.items()}
        t_last = 0
        for a in agents:
            log = LogReader(a.path)
            own = (f"/vehicle/{a.uav}/", f"/mavlink/{a.uav}/", f"/plan/uav/{a.uav}")
            state_topic = f"/vehicle/{a.uav}/state"
            if a.lane not in first:  # (a restarted agent's log goes on its first's)
                first[a.lane] = a
                tracking.append([])
                states.append([])
            from_ns = round(a.since * 1e9) if a.since > 0.0 else -1
            is_lead = a.lane == lead.lane
            summary: list[tuple[int, str]] | None = None
            for topic, t_ns, data, kind in log.raw(ordered=False):
                if t_ns < from_ns:
                    continue
                t_last = max(t_last, t_ns)
                if topic == "/log":  # (all of it through one channel, re-encoded)
                    m = kind.decode(data)
                    text, name = str(m.get("message", "")), str(m.get("name", ""))
                    level = int(m.get("level", 2))
                    if name == "flight":  # the agent's own: named as its UAV's
                        name = f"flight {a.uav}"
                        if text.startswith("flight: "):
                            summary = []  # its summary begins (a later one replaces it)
                        if summary is not None:
                            summary.append((level, text))
                    foxglove.log(rec, t_ns, level_name.get(level, "info"), name, text)
                    continue
                if topic == "/metrics":
                    m = kind.decode(data)
                    tracking[-1].append((m["t"], m["tracking_error"]))
                elif topic == state_topic:
                    m = kind.decode(data)
                    states[-1].append((m["t"], m["x"], m["y"],
                                       m["speed"] * math.cos(m["heading"]),
                                       m["speed"] * math.sin(m["heading"])))
                elif topic == "/plan/phantom" and is_lead:
                    m = kind.decode(data)
                    phantom.append((m["t"], m["x"], m["y"]))
                if topic in DROPPED or (topic in LEAD_TOPICS and not is_lead):
                    continue
                if topic.startswith("/team/"):
                    what = topic[len("/team/"):]
                    if what in counts or what == "ballot":
                        m = kind.decode(data)
                        if what == "ballot":
                            latencies.append(float(m["latency"]))
                        else:
                            counts[what] += 1
                            counts["late"] += what == "decision" and bool(m.get("late"))
                    topic = f"/team/{a.uav}/{what}"
                elif not (topic in LEAD_TOPICS or topic == "/log"
                          or topic.startswith(own)):
                    continue
                rec.write_raw(topic, kind.name,
                              "jsonschema" if kind.encoding == "json" else kind.encoding,
                              kind.data, kind.encoding, t_ns, data)
            if summary:
                summaries[a.lane] = summary
        radars = np.array([radar_xy[radar_of[a.uav]] for a in first.values()], float)
        max_spread = _metrics(rec, radars, phantom, tracking, states)
        _summary(rec, t_last + 1, [first[k] for k in sorted(first)], summaries, max_spread,
                 counts, level_name)
        written = rec.count
    lat = np.array(latencies)
    uavs = tuple(dict.fromkeys(a.uav for a in agents))
    return Merged(uavs, written, max_spread, counts["decision"], counts["late"],
                  counts["repair"], counts["divergence"],
                  float(np.median(lat)) if lat.size else None,
                  float(lat.max()) if lat.size else None)


def _summary(rec: Recorder, t_ns: int, agents: list[Agent],
             summaries: dict[int, list[tuple[int, str]]], max_spread: float | None,
             counts: dict[str, int], level_name: dict[int, str]) -> None:
    """The team's summary, ``flight`` lines at ``t_ns`` (after everything): the lead's
    result line, each UAV's line from its agent's last summary (an agent with none: not
    finished, an error), the team's coherence spread and its vote."""
    lead = summaries.get(agents[0].lane)
    lines: list[tuple[str, str]] = [
        (level_name.get(lead[0][0], "info"), lead[0][1]) if lead else
        ("error", f"flight: {agents[0].uav}'s agent left no summary (it did not finish)")]
    for a in agents:
        own = [(lv, text) for lv, text in summaries.get(a.lane, [])
               if text.strip().startswith(f"{a.uav}: ")]
        lines.append((level_name.get(own[0][0], "info"), own[0][1]) if own else
                     ("error", f"  {a.uav}: no summary from its agent (it did not finish)"))
    if max_spread is not None:
        lines.append(("info", f"  max coherence spread {max_spread:.2f} m (the team's, "
                              "merged)"))
    lines.append(("info", f"  team: {counts['decision']} decisions, {counts['late']} at the "
                          f"deadline with a ballot missing, {counts['repair']} repairs, "
                          f"{counts['divergence']} divergences seen"))
    for level, text in lines:
        foxglove.log(rec, t_ns, level, "flight", text)


def _metrics(rec: Recorder, radars: np.ndarray, phantom: list, tracking: list[list],
             states: list[list]) -> float | None:
    """The team's ``/metrics`` at the lead's metrics times (the first agent's), from the
    lead's phantom samples ``(t, x, y)``, each agent's ``(t, tracking_error)`` records and
    its states ``(t, x, y, vx, vy)`` (each in file order); the largest spread."""
    ph_t = np.array(sorted(phantom), float).reshape(-1, 3)
    by_time = [sorted(recs, key=lambda r: r[0]) for recs in tracking]
    times = [t for t, _ in by_time[0]]
    tracked = [(np.array([t for t, _ in recs], float), [d for _, d in recs])
               for recs in by_time]
    rows = [np.array(sorted(st), float).reshape(-1, 5) for st in states]
    n = len(rows)
    best: float | None = None
    for t in times:
        merged: dict[str, float] = {}
        for ts, per_time in tracked:
            k = int(np.searchsorted(ts, t, side="right")) - 1
            if k >= 0:
                merged.update(per_time[k])
        spread = None
        if len(ph_t) and ph_t[0, 0] <= t <= ph_t[-1, 0] and n > 1:
            uavs = []
            for st in rows:
                k = int(np.searchsorted(st[:, 0], t, side="right")) - 1
                if k < 0:
                    break
                s = st[k]
                uavs.append((s[1] + s[3] * (t - s[0]), s[2] + s[4] * (t - s[0])))
            if len(uavs) == n:
                ph = np.array([np.interp(t, ph_t[:, 0], ph_t[:, 1]),
                               np.interp(t, ph_t[:, 0], ph_t[:, 2])])
                spread = float(echo.planar_spread(radars, ph, np.array(uavs)))
                best = spread if best is None else max(best, spread)
        rec.write("/metrics", "phantom.Metrics", METRICS_SCHEMA, round(max(t, 0.0) * 1e9),
                  {"t": t, "tracking_error": merged, "coherence_spread": spread})
    return best
