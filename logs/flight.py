"""A flight's own topics, beside the plan's (all ``t`` in mission seconds, ENU metres).

``/vehicle/<id>/state``     t, x, y, alt, heading, speed: decoded from the vehicle's telemetry
``/vehicle/<id>/setpoint``  t, x, y, alt, vx, vy, heading: what the bridge sent
``/metrics``                t, tracking_error (id -> m), coherence_spread (m, planar),
                            coherence_spread_3d (m), radars (id -> echo errors), in_cell
``/wind``                   t, mission and planned wind, each vehicle's estimate and its source
``/log``                    link events as ``foxglove.Log``
``/link``                   t, vehicle, event, source, text: what happened to a link (impostors)
``/vehicle/<id>/fix``       ``foxglove.LocationFix`` from telemetry, twice a mission second
``/mavlink/<id>/raw``       every datagram, both directions (a .tlog rebuilds from it); a
                           message holds half a wall second's of one direction
``/mavlink/<id>/<in|out>/<NAME>``  every MAVLink message, decoded

States, setpoints, raw datagrams and decoded MAVLink are protobuf (:mod:`logs.codec`), the
rest JSON; logs before 0.2 hold JSON throughout (raw datagrams base64 there).
"""

from __future__ import annotations

import math
import struct
from typing import Any

from logs import foxglove
from logs.codec import Codec, Field, encode_mavlink
from logs.recorder import Recorder
from logs.topics import ns

_NUM = {"type": "number"}
_T = Field("t", doc="mission time, s")
STATE = Codec("phantom.VehicleState", [
    _T, Field("x", doc="east of the mission origin, m"),
    Field("y", doc="north of the mission origin, m"),
    Field("alt", doc="altitude above the mission origin, m"),
    Field("heading", doc="course over the ground, rad counter-clockwise from east"),
    Field("speed", doc="ground speed, m/s")],
    "A vehicle's state, decoded from its telemetry (ENU metres, SI units)")
SETPOINT = Codec("phantom.Setpoint", [
    _T, Field("x", doc="east, m"), Field("y", doc="north, m"),
    Field("alt", doc="above the mission origin, m"), Field("vx", doc="east, m/s"),
    Field("vy", doc="north, m/s"), Field("heading", doc="rad counter-clockwise from east")],
    "What the bridge sent the vehicle (ENU metres, SI units)")
RAW = Codec("phantom.MavlinkRaw", [
    _T, Field("direction", "string", "in: from the vehicle, out: to it"),
    Field("data", "bytes", "the datagrams' bytes, as they crossed the link, in order",
          repeated=True),
    Field("times", "double", "each datagram's mission time, s (with one datagram: t)",
          repeated=True)],
    "Datagrams of a vehicle's MAVLink link, one direction, in the order they crossed it "
    "(an older log's: one a message, its data a single bytes field)")
METRICS_SCHEMA = {"title": "phantom.Metrics", "type": "object", "properties": {
    "t": _NUM, "tracking_error": {"type": "object", "additionalProperties": _NUM},
    "coherence_spread": {"type": ["number", "null"]},
    "coherence_spread_3d": {"type": ["number", "null"],
                            "description": "largest distance between two radars' echoes, m"},
    "radars": {"type": "object", "description": "per radar: its echo against the planned "
               "phantom: azimuth_error and elevation_error mrad, cross_range m",
               "additionalProperties": {"type": "object", "properties": {
                   k: _NUM for k in ("azimuth_error", "elevation_error", "cross_range")}}},
    "in_cell": {"type": "object", "additionalProperties": {"type": "boolean"},
                "description": "per radar that states its resolution: every echo in one cell"}},
    "required": ["t", "tracking_error"]}

_PAIR = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}
WIND_SCHEMA = {"title": "phantom.Wind", "type": "object", "description":
               "Wind, m/s (east, north), the way the air moves", "properties": {
                   "t": _NUM, "mission": _PAIR, "planned": _PAIR,
                   "vehicles": {"type": "object", "additionalProperties": _PAIR},
                   "source": {"type": "object", "additionalProperties": {
                       "type": "string", "enum": ["autopilot", "estimated"]}}},
               "required": ["t", "mission", "planned", "vehicles"]}


def _round(v: float) -> float:
    return v if math.isfinite(v) else 0.0


FLIGHT_SCHEMA = {"title": "phantom.Flight", "type": "object", "properties": {
    "start_unix": _NUM, "speedup": _NUM, "profile": {"type": "string"},
    "track_tolerance": _NUM, "lockstep": {
        "type": "boolean", "description": "the flight's clock was the built-in simulator's "
        "steps (phantom sim/fly --lockstep): deterministic, as fast as the machine goes"}}}
LINK_SCHEMA = {"title": "phantom.LinkEvent", "type": "object", "properties": {
    "t": _NUM, "vehicle": {"type": "string"},
    "event": {"type": "string", "enum": ["impostor"], "description": "impostor: another "
              "address sends as the vehicle's system id (its frames are ignored)"},
    "source": {"type": "string", "description": "the sender, host:port"},
    "text": {"type": "string"}}, "required": ["t", "vehicle", "event", "source"]}
GO_SCHEMA = {"title": "phantom.GoNoGo", "type": "object", "description":
             "the go/no-go before the gates: the mission re-planned with its vote in the "
             "wind the vehicles measured, and what followed", "properties": {
    "t": _NUM, "decision": {"type": "string", "enum": ["go", "no-go"]},
    "wind": {"type": "array", "items": _NUM, "description": "m/s east, north: the team's "
             "mean of the winds the check planned in"},
    "vote": {"type": "string", "enum": ["binary", "graded"]},
    "action": {"type": "string", "description": "what followed: fly, hold, abort, graded"},
    "least_margin": {"type": "object", "description": "a go's tightest UAV limit, in its "
                     "own unit", "properties": {"vehicle": {"type": "string"},
                                                "limit": {"type": "string"},
                                                "value": _NUM, "unit": {"type": "string"}}},
    "failure": {"type": "object", "description": "a no-go's limit failure", "properties": {
        "vehicle": {"type": "string"}, "limit": {"type": "string"}, "t": _NUM,
        "value": _NUM, "bound": _NUM}},
    "text": {"type": "string", "description": "the decision, in one line"}},
    "required": ["t", "decision", "wind", "vote", "text"]}

_LANES = {"type": "array", "items": {"type": "integer"}}
TEAM_SCHEMAS: dict[str, dict] = {
    "agent": {"title": "phantom.TeamAgent", "type": "object", "description":
              "who this log's agent is: its lane and UAV in the team, and the team's mission "
              "(the log's /mission is its UAV's alone)", "properties": {
                  "t": _NUM, "lane": {"type": "integer"}, "uav": {"type": "string"},
                  "mission": {"type": "object"}}},
    "ballot": {"title": "phantom.TeamBallot", "type": "object", "description":
               "a ballot of another agent, heard for the first time (planner.team)",
               "properties": {
                   "t": _NUM, "horizon": {"type": "integer"}, "lane": {"type": "integer"},
                   "via": {"type": "integer", "description": "the agent it came from "
                           "(the voter, or a relay)"},
                   "latency": {**_NUM, "description": "wall s from its casting to its reading"},
                   "feasible": {"type": "array", "items": {"type": "boolean"}},
                   "digest": {"type": "string"}}},
    "decision": {"title": "phantom.TeamDecision", "type": "object", "description":
                 "the agent's choice for a horizon", "properties": {
                     "t": _NUM, "horizon": {"type": "integer"},
                     "level": {"type": ["integer", "null"]}, "voters": _LANES,
                     "missing": _LANES, "late": {"type": "boolean", "description":
                                                 "taken at the deadline, a ballot missing"}}},
    "repair": {"title": "phantom.TeamRepair", "type": "object", "description":
               "a late ballot changed a decision: the horizons flown again from there",
               "properties": {"t": _NUM, "horizon": {"type": "integer"},
                              "flown": {"type": "integer"}}},
    "member": {"title": "phantom.TeamMember", "type": "object", "description":
               "a lane left out of the voters (not heard from on the horizons before) or "
               "back among them", "properties": {
                   "t": _NUM, "horizon": {"type": "integer"}, "lane": {"type": "integer"},
                   "change": {"type": "string", "enum": ["lost", "joined"]}}},
    "rejoin": {"title": "phantom.TeamRejoin", "type": "object", "description":
               "a restarted agent's way back into its team: its first ask for the levels "
               "the team flew, caught up on them, its first ballot", "properties": {
                   "t": _NUM, "horizon": {"type": "integer"},
                   "step": {"type": "string", "enum": ["asked", "caught up", "voted"]}}},
    "divergence": {"title": "phantom.TeamDivergence", "type": "object", "description":
                   "another agent's digest of the team phantom unlike this agent's",
                   "properties": {"t": _NUM, "horizon": {"type": "integer"},
                                  "lane": {"type": "integer"}}},
}

SAFETY_SCHEMA = {"title": "phantom.Safety", "type": "object", "description":
                 "the safety envelope watched from telemetry: a sample each mission second, "
                 "and the breach that stops a flight", "properties": {
    "t": _NUM, "event": {"type": "string", "enum": ["sample", "breach"]},
    "least_separation": {"type": "number", "description": "m, 3-D, between the closest "
                         "two airborne vehicles"},
    "pair": {"type": "array", "items": {"type": "string"}},
    "least_margin": {"type": "number", "description": "m to the fence or the altitude band"
                     " (negative: outside)"},
    "vehicle": {"type": "string"}, "edge": {"type": "string", "description":
                                            "what the least margin is to"},
    "text": {"type": "string", "description": "the breach, in one line"}},
    "required": ["t", "event"]}


class FlightWriter:
    def __init__(self, rec: Recorder) -> None:
        self.rec = rec
        # each vehicle's channels, made once (a team of hundreds writes thousands a
        # second): vehicle -> its channel's log function (Recorder.proto_log)
        self._state_log: dict[str, Any] = {}
        self._setpoint_log: dict[str, Any] = {}
        self._raw_topic: dict[str, str] = {}
        self._raw_dir = {d: RAW.string("direction", d) for d in ("in", "out")}

    def state_record(self, vid: str, t: float, x: float, y: float, alt: float,
                     heading: float, speed: float) -> tuple[Any, bytes, int]:
        """A ``/vehicle/<id>/state`` message as :meth:`write` takes it."""
        log = self._state_log.get(vid) or self._state_log.setdefault(
            vid, self.rec.proto_log(f"/vehicle/{vid}/state", STATE))
        return log, STATE.pack(t, x, y, alt, heading, speed), round(t * 1e9)

    def setpoint_record(self, vid: str, t: float, x: float, y: float, alt: float,
                        vx: float, vy: float, heading: float) -> tuple[Any, bytes, int]:
        """A ``/vehicle/<id>/setpoint`` message as :meth:`write` takes it."""
        log = self._setpoint_log.get(vid) or self._setpoint_log.setdefault(
            vid, self.rec.proto_log(f"/vehicle/{vid}/setpoint", SETPOINT))
        return log, SETPOINT.pack(t, x, y, alt, vx, vy, heading), round(t * 1e9)

    def write(self, records: list[tuple[Any, bytes, int]]) -> None:
        """States and setpoints (:meth:`state_record`, :meth:`setpoint_record`), in one
        batch (:meth:`Recorder.write_many`)."""
        self.rec.write_many(records)

    def state(self, vid: str, t: float, x: float, y: float, alt: float, heading: float,
              speed: float) -> None:
        """One state, written now (a flight's go in batches: :meth:`write`)."""
        self.rec.write_many([self.state_record(vid, t, x, y, alt, heading, speed)])

    def setpoint(self, vid: str, t: float, x: float, y: float, alt: float, vx: float,
                 vy: float, heading: float) -> None:
        """One setpoint, written now (a flight's go in batches: :meth:`write`)."""
        self.rec.write_many([self.setpoint_record(vid, t, x, y, alt, vx, vy, heading)])

    def metrics(self, t: float, tracking: dict[str, float], spread: float | None,
                view: dict | None = None) -> None:
        finite = all(map(math.isfinite, tracking.values()))
        msg = {"t": t, "tracking_error": tracking if finite else
               {k: _round(v) for k, v in tracking.items()},
               "coherence_spread": None if spread is None else _round(spread)}
        if view is not None:
            msg["coherence_spread_3d"] = _round(view["spread"])
            # a view that says its figures are all finite is written as it is (a large
            # team's: hundreds of radars ten times a second)
            msg["radars"] = view["radars"] if view.get("finite") else {
                r: {k: _round(v) for k, v in d.items()} for r, d in view["radars"].items()}
            if "in_cell" in view:
                msg["in_cell"] = view["in_cell"]
        self.rec.write("/metrics", "phantom.Metrics", METRICS_SCHEMA, ns(t), msg)

    def wind(self, t: float, mission: tuple[float, float], planned: tuple[float, float],
             vehicles: dict[str, tuple[float, float]], source: dict[str, str]) -> None:
        """``/wind``: the mission's, the one the planner used, and each vehicle's."""
        self.rec.write("/wind", "phantom.Wind", WIND_SCHEMA, ns(t), {
            "t": t, "mission": list(mission), "planned": list(planned),
            "vehicles": {k: [_round(v[0]), _round(v[1])] for k, v in vehicles.items()},
            "source": source})

    def start(self, unix_time: float, speedup: float, profile: str,
              track_tolerance: float | None = None, lockstep: bool = False) -> None:
        """``/flight``, once at t = 0: when the mission clock started (Unix seconds), the
        tracking tolerance the run is judged by (m), and whether it flew in lockstep (its
        clock the simulator's steps: Unix times are the simulator's, not the machine's)."""
        msg = {"start_unix": unix_time, "speedup": speedup, "profile": profile,
               "lockstep": lockstep}
        if track_tolerance is not None:
            msg["track_tolerance"] = track_tolerance
        self.rec.write("/flight", "phantom.Flight", FLIGHT_SCHEMA, 0, msg)

    def log(self, t: float, level: str, name: str, message: str) -> None:
        foxglove.log(self.rec, ns(t), level, name, message)

    def link(self, t: float, vid: str, event: str, source: str, text: str) -> None:
        """``/link``: an event on a vehicle's link, once per source (an impostor)."""
        self.rec.write("/link", "phantom.LinkEvent", LINK_SCHEMA, ns(t), {
            "t": t, "vehicle": vid, "event": event, "source": source, "text": text})

    def safety(self, t: float, event: str, sample: dict, text: str = "") -> None:
        """``/safety``: the envelope's figures now, or a breach (before the gates: at log
        time 0, ``t`` the mission time)."""
        self.rec.write("/safety", "phantom.Safety", SAFETY_SCHEMA, ns(max(t, 0.0)), {
            **sample, "t": t, "event": event, **({"text": text} if text else {})})

    def team(self, kind: str, t: float, record: dict) -> None:
        """``/team/<kind>``: the agent's vote (``TEAM_SCHEMAS``: ballot, decision, repair,
        divergence, member, rejoin), at mission ``t``."""
        schema = TEAM_SCHEMAS[kind]
        self.rec.write(f"/team/{kind}", str(schema["title"]), schema, ns(max(t, 0.0)),
                       {**record, "t": t})

    def go(self, t: float, record: dict) -> None:
        """``/flight/go``: a go/no-go decision (before the gates: at log time 0, ``t`` the
        mission time)."""
        self.rec.write("/flight/go", "phantom.GoNoGo", GO_SCHEMA, ns(max(t, 0.0)),
                       {**record, "t": t})

    def fix(self, vid: str, t: float, lat: float, lon: float, alt: float) -> None:
        foxglove.location_fix(self.rec, f"/vehicle/{vid}/fix", ns(t), lat, lon, alt, vid)

    def raw(self, vid: str, direction: str, times: list[float], datagrams: list[bytes]
            ) -> None:
        """Datagrams as they crossed the link (``direction`` "in" or "out"), at mission
        ``times``: one message, at the first one's time."""
        topic = self._raw_topic.get(vid) or self._raw_topic.setdefault(
            vid, f"/mavlink/{vid}/raw")
        t, k = times[0], len(times)
        body = b"".join(map(_bytes_field, datagrams))
        if k > 1:  # field 4, packed: its tag, the length, the doubles
            body += _varint_field(0x22, 8 * k) + struct.pack(f"<{k}d", *times)
        self.rec.write_proto(topic, RAW, round(t * 1e9),
                             RAW.pack(t) + self._raw_dir[direction] + body)

    def mavlink(self, vid: str, t: float, direction: str, msg: object) -> None:
        """One MAVLink message (pymavlink's), decoded: ``/mavlink/<id>/<in|out>/<NAME>``."""
        codec, data = encode_mavlink(msg)
        self.rec.write_proto(f"/mavlink/{vid}/{direction}/{codec.name[8:]}", codec,
                             round(t * 1e9), data)


_SHORT = [bytes((0x1A, n)) for n in range(0x80)]


def _varint_field(tag: int, n: int) -> bytes:
    """A length-delimited field's head: its tag, and ``n`` as a varint."""
    head = bytearray((tag,))
    while n > 0x7F:
        head.append((n & 0x7F) | 0x80)
        n >>= 7
    head.append(n)
    return bytes(head)


def _bytes_field(data: bytes) -> bytes:
    """Field 3 of ``phantom.MavlinkRaw`` (bytes, one a datagram): its tag, its length as a
    varint, the bytes."""
    n = len(data)
    if n < 0x80:  # a datagram of one short message: a one-byte length
        return _SHORT[n] + data
    return _varint_field(0x1A, n) + data


def datagrams(log_time_ns: int, message: dict) -> list[tuple[int, bytes | str]]:
    """``(log time ns, datagram)`` of each datagram a ``/mavlink/<id>/raw`` message holds:
    several, or one (an older log's; its data bytes, or base64 text in a JSON log before
    0.2)."""
    data = message["data"]
    if isinstance(data, bytes | str):
        return [(log_time_ns, data)]
    times = message.get("times") or ()
    if len(times) != len(data):
        if len(data) != 1:
            raise ValueError(f"{len(data)} datagrams, {len(times)} times")
        return [(log_time_ns, data[0])]
    return [(round(t * 1e9), d) for t, d in zip(times, data, strict=True)]
