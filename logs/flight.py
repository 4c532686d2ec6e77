"""A flight's own topics, beside the plan's (all ``t`` in mission seconds, ENU metres).

``/vehicle/<id>/state``     t, x, y, alt, heading, speed: decoded from the vehicle's telemetry
``/vehicle/<id>/setpoint``  t, x, y, alt, vx, vy, heading: what the bridge sent
``/metrics``                t, tracking_error (id -> m), coherence_spread (m, planar),
                            coherence_spread_3d (m), radars (id -> echo errors), in_cell
``/wind``                   t, mission and planned wind, each vehicle's estimate and its source
``/log``                    link events as ``foxglove.Log``
``/link``                   t, vehicle, event, source, text: what happened to a link (impostors)
``/vehicle/<id>/fix``       ``foxglove.LocationFix`` from telemetry
``/mavlink/<id>/raw``       every datagram, both directions, base64 (a .tlog rebuilds from it)
``/mavlink/<id>/<in|out>/<NAME>``  every MAVLink message, decoded
"""

from __future__ import annotations

import base64
import math

from logs import foxglove
from logs.recorder import Recorder
from logs.topics import ns

_NUM = {"type": "number"}
STATE_SCHEMA = {"title": "phantom.VehicleState", "type": "object", "properties": {
    k: _NUM for k in ("t", "x", "y", "alt", "heading", "speed")},
    "required": ["t", "x", "y", "alt", "heading", "speed"]}
SETPOINT_SCHEMA = {"title": "phantom.Setpoint", "type": "object", "properties": {
    k: _NUM for k in ("t", "x", "y", "alt", "vx", "vy", "heading")},
    "required": ["t", "x", "y", "alt", "vx", "vy", "heading"]}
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
RAW_SCHEMA = {"title": "phantom.MavlinkRaw", "type": "object", "properties": {
    "t": _NUM, "direction": {"type": "string", "enum": ["in", "out"]},
    "data": {"type": "string", "contentEncoding": "base64"}},
    "required": ["t", "direction", "data"]}


def _json_type(v: object) -> dict:
    if isinstance(v, bool):
        return {"type": "boolean"}
    if isinstance(v, int):
        return {"type": "integer"}
    if isinstance(v, float):
        return {"type": "number"}
    if isinstance(v, list | tuple):
        return {"type": "array"}
    return {"type": "string"}


def mavlink_schema(name: str, fields: dict) -> dict:
    return {"title": f"mavlink.{name}", "type": "object",
            "properties": {k: _json_type(v) for k, v in fields.items()}}


def _jsonable(fields: dict) -> dict:
    """``fields`` as JSON can hold them: as they are when they can (most messages: ints,
    finite floats and strings), else a copy with NaN and infinities as null and bytes as
    text."""
    for v in fields.values():
        kind = type(v)
        if not (kind is int or kind is str or (kind is float and v - v == 0.0)):
            return _converted(fields)
    return fields


def _converted(fields: dict) -> dict:
    out = {}
    for k, v in fields.items():
        if isinstance(v, float) and not math.isfinite(v):
            v = None  # NaN marks "unused" in MAVLink commands; JSON has no NaN
        elif isinstance(v, bytes | bytearray):
            v = v.decode("latin-1")
        elif isinstance(v, list):
            v = [None if isinstance(x, float) and not math.isfinite(x) else x for x in v]
        out[k] = v
    return out


class FlightWriter:
    def __init__(self, rec: Recorder) -> None:
        self.rec = rec
        self._schemas: dict[str, dict] = {}

    def state(self, vid: str, t: float, x: float, y: float, alt: float, heading: float,
              speed: float) -> None:
        self.rec.write(f"/vehicle/{vid}/state", "phantom.VehicleState", STATE_SCHEMA, ns(t),
                       {"t": t, "x": x, "y": y, "alt": alt, "heading": heading,
                        "speed": speed})

    def setpoint(self, vid: str, t: float, x: float, y: float, alt: float, vx: float,
                 vy: float, heading: float) -> None:
        self.rec.write(f"/vehicle/{vid}/setpoint", "phantom.Setpoint", SETPOINT_SCHEMA,
                       ns(t), {"t": t, "x": x, "y": y, "alt": alt, "vx": vx, "vy": vy,
                               "heading": heading})

    def metrics(self, t: float, tracking: dict[str, float], spread: float | None,
                view: dict | None = None) -> None:
        msg = {"t": t, "tracking_error": {k: _round(v) for k, v in tracking.items()},
               "coherence_spread": None if spread is None else _round(spread)}
        if view is not None:
            msg["coherence_spread_3d"] = _round(view["spread"])
            msg["radars"] = {r: {k: _round(v) for k, v in d.items()}
                             for r, d in view["radars"].items()}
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

    def fix(self, vid: str, t: float, lat: float, lon: float, alt: float) -> None:
        foxglove.location_fix(self.rec, f"/vehicle/{vid}/fix", ns(t), lat, lon, alt, vid)

    def raw(self, vid: str, t: float, direction: str, data: bytes) -> None:
        """A datagram as it crossed the link (``direction`` "in" or "out")."""
        self.rec.write(f"/mavlink/{vid}/raw", "phantom.MavlinkRaw", RAW_SCHEMA, ns(t),
                       {"t": t, "direction": direction,
                        "data": base64.b64encode(data).decode("ascii")})

    def mavlink(self, vid: str, t: float, direction: str, name: str, fields: dict) -> None:
        """One MAVLink message, decoded: ``/mavlink/<id>/<in|out>/<NAME>``."""
        topic = f"/mavlink/{vid}/{direction}/{name}"
        schema = self._schemas.get(name)
        if schema is None:
            schema = self._schemas[name] = mavlink_schema(name, fields)
        self.rec.write(topic, f"mavlink.{name}", schema, ns(t), _jsonable(fields))
