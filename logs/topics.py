"""The plan's topics: JSON Schemas and messages (SI units, ENU metres, mission seconds).

``/mission``        the validated mission, once, at t = 0
``/plan/phantom``   t, x, y, heading, speed, turn_rate, force, torque, alt, climb_rate
                    (UAV 0's copy)
``/plan/uav/<id>``  the same fields plus ``radar``
``/phantom/fix``    ``foxglove.LocationFix`` of the phantom, twice a mission second

The samples are protobuf (``phantom.PlanSample``, and ``phantom.UavPlanSample`` with the
radar, :mod:`logs.codec`), the rest JSON.
``/plan/horizon``   t, dt, mode, alpha, votes, failures, margins, copy_spread, waypoint
``/plan/stop``      t, kind, message, failure: why planning ended
"""

from __future__ import annotations

import math

import numpy as np

from logs import foxglove
from logs.codec import Codec, Field
from logs.recorder import Recorder
from planner.engine import Horizon, Stop
from planner.geodesy import Geodetic
from planner.limits import LIMITS, LimitFailure
from planner.plan import FIELDS, Plan, columns

_NUM = {"type": "number"}
_FAILURE = {"type": ["object", "null"], "properties": {
    "vehicle": {"type": "string"}, "limit": {"type": "string", "enum": list(LIMITS)},
    "t": _NUM, "value": _NUM, "margin": _NUM}}

_UNITS = {"t": "mission time, s", "x": "east, m", "y": "north, m",
          "heading": "rad counter-clockwise from east", "speed": "m/s",
          "turn_rate": "rad/s", "force": "m/s^2 per unit mass",
          "torque": "rad/s^2 per unit inertia", "alt": "above the mission origin, m",
          "climb_rate": "m/s up"}
SAMPLE = Codec("phantom.PlanSample", [Field(f, doc=_UNITS[f]) for f in FIELDS],
               "Reference sample of the phantom: SI units, ENU metres")
UAV_SAMPLE = Codec("phantom.UavPlanSample", [*SAMPLE.fields, Field(
    "radar", "string", "the radar whose line of sight the UAV keeps")],
    "Reference sample of a UAV: SI units, ENU metres")
HORIZON_SCHEMA = {
    "title": "phantom.Horizon",
    "type": "object",
    "properties": {
        "t": _NUM, "dt": _NUM,
        "mode": {"type": ["string", "number"],
                 "description": '"goal", "feasible", or the applied alpha (graded vote)'},
        "alpha": _NUM,
        "votes": {"type": "object", "additionalProperties": {"type": ["string", "number",
                                                                      "null"]}},
        "failures": {"type": "object", "additionalProperties": _FAILURE},
        "margins": {"type": "object", "additionalProperties": {
            "type": "object", "properties": {lim: _NUM for lim in LIMITS}}},
        "copy_spread": _NUM, "waypoint": {"type": "integer"},
    },
    "required": ["t", "dt", "mode", "votes", "failures"],
}
STOP_SCHEMA = {"title": "phantom.Stop", "type": "object", "properties": {
    "t": _NUM, "kind": {"type": "string", "enum": ["reached", "max_time", "infeasible"]},
    "message": {"type": "string"}, "failure": _FAILURE}, "required": ["t", "kind", "message"]}
MISSION_SCHEMA = {"title": "phantom.Mission", "type": "object",
                  "description": "The validated mission, as loaded (SI units)."}


def ns(t: float) -> int:
    """Mission seconds to log-time nanoseconds."""
    return round(t * 1e9)


def failure_dict(f: LimitFailure | None) -> dict | None:
    if f is None:
        return None
    return {"vehicle": f.vehicle, "limit": f.limit, "t": f.t, "value": f.value,
            "margin": f.margin if math.isfinite(f.margin) else -1e300}


def horizon_message(h: Horizon, uav_ids: tuple[str, ...]) -> dict:
    margins = {"phantom": {lim: float(h.margins[k, 0].min()) for k, lim in enumerate(LIMITS)}}
    for i, u in enumerate(uav_ids):
        margins[u] = {lim: float(h.margins[k, 1, i]) for k, lim in enumerate(LIMITS)}
    margins = {v: {k: (m if math.isfinite(m) else -1e300) for k, m in d.items()}
               for v, d in margins.items()}
    return {"t": h.t, "dt": h.dt, "mode": h.mode, "alpha": h.alpha, "votes": h.votes,
            "failures": {u: failure_dict(f) for u, f in h.failures.items()},
            "margins": margins, "copy_spread": h.copy_spread, "waypoint": h.waypoint}


def stop_message(stop: Stop) -> dict:
    return {"t": stop.t, "kind": stop.kind, "message": stop.message,
            "failure": failure_dict(stop.failure)}


class PlanWriter:
    """Writes a plan as it grows: the mission, each horizon's samples, the stop.

    A horizon's last sample is the next one's first; it is written only for the final
    horizon (:meth:`finish`), so every sample time appears once.
    """

    def __init__(self, rec: Recorder, uav_ids: tuple[str, ...], radar_ids: tuple[str, ...],
                 geo: Geodetic | None = None) -> None:
        self.rec, self.ids = rec, uav_ids
        self.geo = geo
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # the final sample, held
        self._radar = [UAV_SAMPLE.string("radar", r) for r in radar_ids]
        self._topics = [f"/plan/uav/{u}" for u in uav_ids]
        self._logs: list | None = None  # their channels' log functions, made at the first
        self._next_fix = -math.inf

    def mission(self, mission: dict) -> None:
        self.rec.write("/mission", "phantom.Mission", MISSION_SCHEMA, 0, mission)

    def _samples(self, times: np.ndarray, cols: np.ndarray) -> None:
        """Sample times ``times`` (K,): ``cols`` (K, 2, N, 9) as
        :func:`planner.plan.columns` gives them; packed in arrays (one buffer for every
        sample of a horizon), written one message a sample and vehicle."""
        k, _, n, _ = cols.shape
        values = np.empty((k, 2, n, 10))
        values[..., 0] = times[:, None, None]
        values[..., 1:] = cols
        values[..., 3] = np.pi - (np.pi - values[..., 3]) % (2.0 * np.pi)  # (-pi, pi]
        data, size = SAMPLE.pack_rows(values), SAMPLE.row_size
        if self._logs is None:
            self._logs = [self.rec.proto_log(topic, UAV_SAMPLE) for topic in self._topics]
        phantom = self.rec.proto_log("/plan/phantom", SAMPLE)
        records: list[tuple[object, bytes, int]] = []
        add = records.append
        for j, t in enumerate(times.tolist()):
            tn = ns(t)
            base = j * 2 * n * size
            add((phantom, data[base:base + size], tn))
            if self.geo is not None and t >= self._next_fix:
                self._next_fix = t + foxglove.FIX_EVERY
                x, y, alt = cols[j, 0, 0, 0], cols[j, 0, 0, 1], cols[j, 0, 0, 7]
                lat, lon, alt = self.geo.to_geodetic(float(x), float(y), float(alt))
                foxglove.location_fix(self.rec, "/phantom/fix", tn, lat, lon, alt, "phantom")
            at = base + n * size
            for log, radar in zip(self._logs, self._radar, strict=True):
                add((log, data[at:at + size] + radar, tn))
                at += size
        self.rec.write_many(records)

    def horizon(self, h: Horizon) -> None:
        self.rec.write("/plan/horizon", "phantom.Horizon", HORIZON_SCHEMA, ns(h.t),
                       horizon_message(h, self.ids))
        if not h.times.size:
            return
        cols = columns(h.states, h.rates, h.alts, h.climbs)  # (K+1, 2, N, 9)
        self._samples(h.times[:-1], cols[:-1])
        self._last = (h.times[-1:], cols[-1:])

    def finish(self, stop: Stop | None) -> None:
        if self._last is not None:
            self._samples(*self._last)
        if stop is not None:
            self.rec.write("/plan/stop", "phantom.Stop", STOP_SCHEMA, ns(stop.t),
                           stop_message(stop))


def write_plan(rec: Recorder, mission: dict, plan: Plan, geo: Geodetic | None = None) -> None:
    """Write the mission, every sample of the plan, its horizons and its stop."""
    w = PlanWriter(rec, plan.problem.uav_ids, plan.problem.radar_ids, geo)
    w.mission(mission)
    for h in plan.decisions:
        w.horizon(h)
    w.finish(plan.stop)
