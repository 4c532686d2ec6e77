"""Rerun: one blueprint and one set of entity paths for live flights and replays.

Views: a top-down 2-D view of radars, lines of sight, phantom and UAV tracks; a map view;
time series of speed and turn rate with their limits, force and torque, ``v_i/v`` and
``r_i/R_i``, tracking error and coherence spread. Timeline ``mission_time`` (duration).

Replays send whole time series with ``rr.send_columns`` (about 100x faster than per-call
``rr.log``); positions go at one sample per mission second.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from logs.errors import LogError
from logs.reader import LogReader
from logs.viewer import Served, check_mode
from planner.geodesy import Geodetic
from planner.model import Limits

TIMELINE = "mission_time"
APP = "phantom_track"
COLORS = {"radar": (230, 150, 30), "phantom": (230, 30, 50), "plan": (120, 120, 120),
          "uav": (30, 130, 230), "los": (160, 160, 160)}


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="Top-down (m; east right, north up)", origin="/top"),
                rrb.MapView(name="Map", origin="/map"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Speed (m/s) and limits", origin="/speed"),
                rrb.TimeSeriesView(name="Turn rate (rad/s) and limits", origin="/turn_rate"),
                rrb.TimeSeriesView(name="Force (m/s²) and torque (rad/s²)", origin="/control"),
                rrb.TimeSeriesView(name="v_i/v and r_i/R_i", origin="/ratio"),
                rrb.TimeSeriesView(name="Tracking error and coherence spread (m)",
                                   origin="/metrics"),
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def top(xy: object) -> np.ndarray:
    """ENU metres (x east, y north) on the top-down view, whose 2-D space puts y down (Rerun
    ignores view coordinates in 2-D views): north is drawn up."""
    a = np.array(xy, float)
    a[..., 1] *= -1.0
    return a


def open_recording(mode: str, served: Served | None = None) -> rr.RecordingStream:
    """``mode``: a ``.rrd`` path, ``"spawn"`` (a local viewer) or ``"serve"`` (streamed to
    ``served``, a :class:`Served` web viewer)."""
    check_mode(mode)
    rec = rr.RecordingStream(APP)
    if mode == "spawn":
        rec.spawn(default_blueprint=blueprint())
    elif mode == "serve":
        assert served is not None
        rec.connect_grpc(served.grpc_uri, default_blueprint=blueprint())
    else:
        try:
            rec.save(mode, default_blueprint=blueprint())
        except Exception as exc:  # rerun reports I/O errors as its own exception types
            raise LogError(mode, f"cannot write: {exc}") from None
    return rec


def static_scene(rec: rr.RecordingStream, mission: dict) -> Geodetic:
    """Radars in both views, and the limits as flat series; returns the mission frame."""
    o = mission["origin"]
    geo = Geodetic(o["lat"], o["lon"], o["alt"])
    radars = mission["radars"]
    pts = [[r["x"], r["y"]] for r in radars]
    rec.log("/top/radars", rr.Points2D(top(pts), labels=[r["id"] for r in radars], radii=300.0,
                                       colors=COLORS["radar"]), static=True)
    rec.log("/map/radars", rr.GeoPoints(lat_lon=[geo.to_geodetic(x, y, 0.0)[:2] for x, y in pts],
                                        radii=rr.Radius.ui_points(8.0), colors=COLORS["radar"]),
            static=True)
    return geo


def send_series(rec: rr.RecordingStream, path: str, t: np.ndarray | list[float],
                v: np.ndarray | list[float]) -> None:
    if len(t):
        rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                         columns=rr.Scalars.columns(scalars=np.asarray(v, float)))


def set_time(rec: rr.RecordingStream, t: float) -> None:
    rec.set_time(TIMELINE, duration=t)


@dataclass
class _Series:
    # lists while they grow (add), or whole columns (arrays) from LogReader.table
    t: Any = field(default_factory=list)
    v: Any = field(default_factory=list)

    def add(self, t: float, v: float) -> None:
        self.t.append(t)
        self.v.append(v)


def _numbers(topic: str) -> bool:
    """A topic of samples or states: read as columns (:meth:`LogReader.table`)."""
    return (topic == "/plan/phantom" or topic.startswith("/plan/uav/")
            or (topic.startswith("/vehicle/") and topic.endswith("/state")))


_PLAN = ("t", "x", "y", "speed", "turn_rate", "force", "torque")


def replay_to_rerun(log: LogReader, rec: rr.RecordingStream) -> int:
    """Convert a plan or flight log; returns the number of messages read."""
    names = log.topic_names()
    if names is None:  # an unfinished log: every topic is read to learn its names
        names = sorted({topic for topic, *_ in log.raw(ordered=False)})
    mission = None
    series: dict[str, _Series] = defaultdict(_Series)
    tracks: dict[str, np.ndarray] = {}
    tables, rest = log.table(
        {t: _PLAN if t.startswith("/plan/") else ("t", "x", "y", "speed")
         for t in names if _numbers(t)}, ["/mission", "/metrics", "/safety"])
    n = sum(len(a) for a in tables.values()) + len(rest)
    plans = {t: a for t, a in tables.items() if t.startswith("/plan/")}
    states = {t: a for t, a in tables.items() if not t.startswith("/plan/")}
    for topic, a in plans.items():
        who = "phantom" if topic == "/plan/phantom" else topic.rsplit("/", 1)[1]
        tracks[f"plan/{who}"] = a[:, :3]
        for k, what in ((3, "/speed"), (4, "/turn_rate"), (5, "/control/force"),
                        (6, "/control/torque")):
            series[f"{what}/{who}"] = _Series(a[:, 0], a[:, k])
    for topic, a in states.items():
        vid = topic.split("/")[2]
        tracks[f"flown/{vid}"] = a[:, :3]
        series[f"/speed/{vid}/flown"] = _Series(a[:, 0], a[:, 3])
    for topic, _, m in rest:
        if topic == "/mission":
            mission = m
        elif topic == "/metrics":
            for vid, err in m["tracking_error"].items():
                series[f"/metrics/tracking_error/{vid}"].add(m["t"], err)
            if m.get("coherence_spread") is not None:
                series["/metrics/coherence_spread"].add(m["t"], m["coherence_spread"])
            if m.get("coherence_spread_3d") is not None:
                series["/metrics/coherence_spread_3d"].add(m["t"], m["coherence_spread_3d"])
            for rid, e in m.get("radars", {}).items():
                series[f"/metrics/echo/{rid}/azimuth_error"].add(m["t"], e["azimuth_error"])
                series[f"/metrics/echo/{rid}/elevation_error"].add(m["t"],
                                                                   e["elevation_error"])
        elif topic == "/safety" and m["t"] >= 0.0:  # the safety envelope, flown
            if m.get("least_separation") is not None:
                series["/metrics/safety/least_separation"].add(m["t"], m["least_separation"])
            if m.get("least_margin") is not None:
                series["/metrics/safety/fence_margin"].add(m["t"], m["least_margin"])
    if mission is None:
        raise LogError(log.path, "no /mission message: not a phantom-track log")
    geo = static_scene(rec, mission)
    _limits(rec, mission, series)
    _ratios(mission, tracks, series)
    for path, s in series.items():
        order = np.argsort(s.t, kind="stable")
        send_series(rec, path, np.asarray(s.t)[order], np.asarray(s.v)[order])
    _tracks(rec, mission, geo, tracks)
    return n


def _limits(rec: rr.RecordingStream, mission: dict, series: dict[str, _Series]) -> None:
    plan_t = series.get("/speed/phantom")
    if plan_t is None or not len(plan_t.t):
        return
    limit_lines(rec, mission, np.array([min(plan_t.t), max(plan_t.t)]))


def limit_lines(rec: rr.RecordingStream, mission: dict, ends: np.ndarray) -> None:
    """Every speed and turn-rate limit as a flat line from ``ends[0]`` to ``ends[1]``."""
    lims = {u["id"]: u["limits"] for u in mission["uavs"]}
    lims["phantom"] = mission["phantom"]["limits"]

    def turn_bound(lm: dict) -> float:  # at the top speed, by the planner's own rule
        return float(Limits.from_dict(lm).turn_bound(lm["speed_max"]))

    # one line per value, named by whose limit it is: "U1-U4 speed max (30 m/s)"
    for kind, name, unit, value in (("speed", "min", "m/s", lambda lm: lm["speed_min"]),
                                    ("speed", "max", "m/s", lambda lm: lm["speed_max"]),
                                    ("turn_rate", "bound", "rad/s", turn_bound)):
        by_value: dict[float, list[str]] = defaultdict(list)
        for who, lm in lims.items():
            by_value[round(float(value(lm)), 9)].append(who)
        for lim, whos in by_value.items():
            label = f"{_ids_label(whos)} {kind.replace('_', ' ')} {name} ({lim:.4g} {unit})"
            path = f"/{kind}/limit_{name}/{whos[0]}"
            rec.log(path, rr.SeriesLines(colors=[200, 60, 60], widths=1.0, names=label),
                    static=True)
            send_series(rec, path, ends, [lim, lim])


def _ids_label(whos: list[str]) -> str:
    """``U1-U4`` for a run of numbered ids, else the ids joined."""
    if len(whos) > 2 and all(w[:1] == whos[0][:1] and w[1:].isdigit() for w in whos):
        return f"{whos[0]}-{whos[-1]}"
    return ", ".join(whos)


def _ratios(mission: dict, tracks: dict, series: dict[str, _Series]) -> None:
    """``v_i/v`` and ``r_i/R_i`` of the plan (paper Fig. 7)."""
    ph = np.array(tracks.get("plan/phantom", []))
    if not len(ph):
        return
    radars = {r["id"]: (r["x"], r["y"]) for r in mission["radars"]}
    ph_speed = dict(zip(np.asarray(series["/speed/phantom"].t).tolist(),
                        np.asarray(series["/speed/phantom"].v).tolist(), strict=True))
    for u in mission["uavs"]:
        tr = np.array(tracks.get(f"plan/{u['id']}", []))
        if not len(tr):
            continue
        bx, by = radars[u["radar"]]
        n = min(len(tr), len(ph))
        r = np.hypot(tr[:n, 1] - bx, tr[:n, 2] - by)
        big_r = np.hypot(ph[:n, 1] - bx, ph[:n, 2] - by)
        s = series[f"/ratio/r/{u['id']}"]
        s.t, s.v = list(tr[:n, 0]), list(r / big_r)
        sp = series[f"/speed/{u['id']}"]
        ratio = series[f"/ratio/v/{u['id']}"]
        ratio.t = sp.t
        ratio.v = [v / ph_speed.get(t, math.nan) for t, v in zip(
            np.asarray(sp.t).tolist(), np.asarray(sp.v).tolist(), strict=True)]


def _tracks(rec: rr.RecordingStream, mission: dict, geo: Geodetic, tracks: dict) -> None:
    """Whole paths (static), and positions with lines of sight once a mission second."""
    radars = {r["id"]: (r["x"], r["y"]) for r in mission["radars"]}
    radar_of = {u["id"]: u["radar"] for u in mission["uavs"]}
    for key, pts in tracks.items():
        kind, who = key.split("/")
        xy = np.array(pts)[:, 1:]
        color = COLORS["phantom"] if who == "phantom" else (
            COLORS["plan"] if kind == "plan" else COLORS["uav"])
        rec.log(f"/top/{kind}/{who}", rr.LineStrips2D([top(xy)], colors=color, radii=30.0),
                static=True)
        step = max(1, len(xy) // 2000)
        ll = [geo.to_geodetic(x, y, 0.0)[:2] for x, y in xy[::step]]
        rec.log(f"/map/{kind}/{who}", rr.GeoLineStrings(lat_lon=[ll], colors=color,
                                                        radii=rr.Radius.ui_points(2.0)),
                static=True)
    # positions and lines of sight, one sample per mission second, as columns
    kind = "flown" if any(k.startswith("flown/") for k in tracks) else "plan"
    secs, phantom_xy = _per_second(tracks.get("plan/phantom", []))
    if not len(secs):
        return
    _position_columns(rec, geo, "phantom", secs, phantom_xy, COLORS["phantom"], 400.0, 8.0)
    for uid, rid in radar_of.items():
        t_u, xy = _per_second(tracks.get(f"{kind}/{uid}", []))
        if not len(t_u):
            continue
        _position_columns(rec, geo, f"uav/{uid}", t_u, xy, COLORS["uav"], 250.0, 6.0)
        ph = dict(zip(secs.tolist(), map(tuple, phantom_xy), strict=True))
        keep = [k for k, s in enumerate(t_u.tolist()) if s in ph]
        bx, by = radars[rid]
        strips = [top(np.array([[bx, by], ph[t_u[k]]])) for k in keep]
        if strips:
            rec.send_columns(f"/top/los/{uid}",
                             indexes=[rr.TimeColumn(TIMELINE, duration=t_u[keep])],
                             columns=rr.LineStrips2D.columns(strips=strips).partition(
                                 [1] * len(strips)))
            rec.log(f"/top/los/{uid}", rr.LineStrips2D.from_fields(
                colors=COLORS["los"], radii=10.0), static=True)


def _per_second(pts: np.ndarray | list) -> tuple[np.ndarray, np.ndarray]:
    """The first sample of every whole mission second: times (S,), positions (S, 2), of
    rows (t, x, y)."""
    if not len(pts):
        return np.empty(0), np.empty((0, 2))
    a = np.asarray(pts, dtype=float)
    a = a[np.argsort(a[:, 0], kind="stable")]
    _, first = np.unique(np.floor(a[:, 0]), return_index=True)
    return np.floor(a[first, 0]), a[first, 1:]


def _position_columns(rec: rr.RecordingStream, geo: Geodetic, who: str, t: np.ndarray,
                      xy: np.ndarray, color: tuple[int, int, int], radius: float,
                      ui_radius: float) -> None:
    index = [rr.TimeColumn(TIMELINE, duration=t)]
    rec.send_columns(f"/top/{who}", indexes=index,
                     columns=rr.Points2D.columns(positions=top(xy)))
    rec.log(f"/top/{who}", rr.Points2D.from_fields(radii=radius, colors=color), static=True)
    ll = np.array([geo.to_geodetic(x, y, 0.0)[:2] for x, y in xy])
    rec.send_columns(f"/map/{who}", indexes=index, columns=rr.GeoPoints.columns(positions=ll))
    rec.log(f"/map/{who}", rr.GeoPoints.from_fields(radii=rr.Radius.ui_points(ui_radius),
                                                    colors=color), static=True)


def log_positions(rec: rr.RecordingStream, geo: Geodetic, radars: dict[str, tuple],
                  phantom_xy: tuple[float, float], uavs: list[tuple[str, str, float, float]]
                  ) -> None:
    """Phantom, UAVs (id, radar id, x, y) and lines of sight, at the current time."""
    px, py = phantom_xy
    rec.log("/top/phantom", rr.Points2D(top([[px, py]]), radii=400.0,
                                        colors=COLORS["phantom"]))
    rec.log("/map/phantom", rr.GeoPoints(lat_lon=[geo.to_geodetic(px, py, 0.0)[:2]],
                                         radii=rr.Radius.ui_points(8.0),
                                         colors=COLORS["phantom"]))
    for uid, rid, x, y in uavs:
        bx, by = radars[rid]
        rec.log(f"/top/los/{uid}", rr.LineStrips2D([top([[bx, by], [px, py]])],
                                                   colors=COLORS["los"], radii=10.0))
        rec.log(f"/top/uav/{uid}", rr.Points2D(top([[x, y]]), radii=250.0, labels=[uid],
                                               colors=COLORS["uav"]))
        rec.log(f"/map/uav/{uid}", rr.GeoPoints(lat_lon=[geo.to_geodetic(x, y, 0.0)[:2]],
                                                radii=rr.Radius.ui_points(6.0),
                                                colors=COLORS["uav"]))


class LiveRerun:
    """Rerun during a flight: fed by the flight loop, the same paths as a replay."""

    def __init__(self, mode: str, mission: dict, batch_s: float = 1.0,
                 served: Served | None = None) -> None:
        self.rec = open_recording(mode, served)
        self.mission = mission
        self.geo = static_scene(self.rec, mission)
        self.radars = {r["id"]: (r["x"], r["y"]) for r in mission["radars"]}
        limit_lines(self.rec, mission, np.array([0.0, mission["settings"]["max_time"]]))
        # horizons are sent in batches, once ``batch_s`` wall seconds: one chunk per series
        # and batch rather than per horizon (a live .rrd as compact as a replayed one, and
        # the flight loop's time kept for its setpoints)
        self.batch_s = batch_s
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]] = []
        self._sent_wall = time.monotonic()

    def horizon(self, times: np.ndarray, phantom: np.ndarray, uavs: np.ndarray,
                ids: tuple[str, ...]) -> None:
        """Plan samples of one horizon: ``phantom`` (K, 7), ``uavs`` (K, N, 7); sent with
        the others of its batch."""
        self._pending.append((times, phantom, uavs, ids))
        if time.monotonic() - self._sent_wall >= self.batch_s:
            self.send_horizons()

    def send_horizons(self) -> None:
        """Every horizon not yet sent, concatenated into one column per series."""
        self._sent_wall = time.monotonic()
        if not self._pending:
            return
        times = np.concatenate([p[0] for p in self._pending])
        phantom = np.concatenate([p[1] for p in self._pending])
        uavs = np.concatenate([p[2] for p in self._pending])
        ids = self._pending[0][3]
        self._pending.clear()
        rec = self.rec
        names = ("phantom", *ids)
        cols = (phantom, *(uavs[:, i] for i in range(len(ids))))
        for who, c in zip(names, cols, strict=True):
            send_series(rec, f"/speed/{who}", times, c[:, 3])
            send_series(rec, f"/turn_rate/{who}", times, c[:, 4])
            send_series(rec, f"/control/force/{who}", times, c[:, 5])
            send_series(rec, f"/control/torque/{who}", times, c[:, 6])
        for i, u in enumerate(self.mission["uavs"]):
            bx, by = self.radars[u["radar"]]
            r = np.hypot(uavs[:, i, 0] - bx, uavs[:, i, 1] - by)
            big_r = np.hypot(phantom[:, 0] - bx, phantom[:, 1] - by)
            send_series(rec, f"/ratio/r/{u['id']}", times, r / big_r)
            send_series(rec, f"/ratio/v/{u['id']}", times, uavs[:, i, 3] / phantom[:, 3])

    def positions(self, t: float, phantom_xy: tuple[float, float],
                  uavs: list[tuple[str, str, float, float]],
                  tracking: dict[str, float], spread: float | None,
                  view: dict | None = None) -> None:
        """``view``: the radars' view of the echoes (``/metrics``'s ``coherence_spread_3d``
        and per-radar angle errors), when every vehicle reported."""
        rec = self.rec
        set_time(rec, t)
        log_positions(rec, self.geo, self.radars, phantom_xy, uavs)
        for uid, err in tracking.items():
            rec.log(f"/metrics/tracking_error/{uid}", rr.Scalars(err))
        if spread is not None:
            rec.log("/metrics/coherence_spread", rr.Scalars(spread))
        if view is not None:
            rec.log("/metrics/coherence_spread_3d", rr.Scalars(view["spread"]))
            for rid, e in view["radars"].items():
                rec.log(f"/metrics/echo/{rid}/azimuth_error", rr.Scalars(e["azimuth_error"]))
                rec.log(f"/metrics/echo/{rid}/elevation_error",
                        rr.Scalars(e["elevation_error"]))

    def close(self) -> None:
        self.send_horizons()
        self.rec.flush()
        self.rec.disconnect()
