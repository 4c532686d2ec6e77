"""A flight's own topics, beside the plan's (all ``t`` in mission seconds, ENU metres).

``/vehicle/<id>/state``     t, x, y, alt, heading, speed: decoded from the vehicle's telemetry
``/vehicle/<id>/setpoint``  t, x, y, alt, vx, vy, heading: what the bridge sent
``/metrics``                t, tracking_error (id -> m), coherence_spread (m)
``/log``                    link events as ``foxglove.Log``
"""

from __future__ import annotations

import math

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
    "coherence_spread": {"type": ["number", "null"]}}, "required": ["t", "tracking_error"]}
LOG_SCHEMA = {  # foxglove.Log, as Foxglove's Log panel reads it
    "title": "foxglove.Log", "type": "object", "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                       "nsec": {"type": "integer"}}},
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, "
                  "5 fatal"},
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer"}}}
LEVELS = {"debug": 1, "info": 2, "warn": 3, "error": 4, "fatal": 5}


def _round(v: float) -> float:
    return v if math.isfinite(v) else 0.0


class FlightWriter:
    def __init__(self, rec: Recorder) -> None:
        self.rec = rec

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

    def metrics(self, t: float, tracking: dict[str, float], spread: float | None) -> None:
        self.rec.write("/metrics", "phantom.Metrics", METRICS_SCHEMA, ns(t), {
            "t": t, "tracking_error": {k: _round(v) for k, v in tracking.items()},
            "coherence_spread": None if spread is None else _round(spread)})

    def log(self, t: float, level: str, name: str, message: str) -> None:
        tn = max(0, ns(t))
        self.rec.write("/log", "foxglove.Log", LOG_SCHEMA, tn, {
            "timestamp": {"sec": tn // 1_000_000_000, "nsec": tn % 1_000_000_000},
            "level": LEVELS.get(level, 2), "message": message, "name": name,
            "file": "", "line": 0})
