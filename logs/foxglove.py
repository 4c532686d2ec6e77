"""Foxglove well-known schemas as JSON, so Foxglove shows a log without configuration.

``foxglove.LocationFix`` (Map panel), ``foxglove.FrameTransform`` and
``foxglove.SceneUpdate`` (3D panel), ``foxglove.Log`` (Log panel). Field names and
layouts follow Foxglove's schemas; timestamps are ``{sec, nsec}``.
"""

from __future__ import annotations

from logs.recorder import Recorder

FRAME = "enu"  # the mission's local frame
WORLD = "world"

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"},
                                          "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}

LOCATION_FIX = {"title": "foxglove.LocationFix", "type": "object", "properties": {
    "timestamp": _TIME, "frame_id": {"type": "string"},
    "latitude": {"type": "number"}, "longitude": {"type": "number"},
    "altitude": {"type": "number"},
    "position_covariance": {"type": "array", "items": {"type": "number"}},
    "position_covariance_type": {"type": "integer"}}}
FRAME_TRANSFORM = {"title": "foxglove.FrameTransform", "type": "object", "properties": {
    "timestamp": _TIME, "parent_frame_id": {"type": "string"},
    "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT}}
SCENE_UPDATE = {"title": "foxglove.SceneUpdate", "type": "object", "properties": {
    "deletions": {"type": "array"}, "entities": {"type": "array"}}}
LOG = {"title": "foxglove.Log", "type": "object", "properties": {
    "timestamp": _TIME,
    "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
    "message": {"type": "string"}, "name": {"type": "string"},
    "file": {"type": "string"}, "line": {"type": "integer"}}}
LEVELS = {"debug": 1, "info": 2, "warn": 3, "error": 4, "fatal": 5}

COLORS = {"radar": (0.9, 0.6, 0.1, 1.0), "los": (0.6, 0.6, 0.6, 0.6),
          "uav": (0.1, 0.5, 0.9, 1.0), "phantom": (0.9, 0.1, 0.2, 1.0)}


def stamp(tn: int) -> dict:
    tn = max(0, tn)
    return {"sec": tn // 1_000_000_000, "nsec": tn % 1_000_000_000}


def _color(kind: str) -> dict:
    r, g, b, a = COLORS[kind]
    return {"r": r, "g": g, "b": b, "a": a}


def _pose(x: float, y: float, z: float) -> dict:
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def location_fix(rec: Recorder, topic: str, tn: int, lat: float, lon: float, alt: float,
                 frame_id: str) -> None:
    rec.write(topic, "foxglove.LocationFix", LOCATION_FIX, tn, {
        "timestamp": stamp(tn), "frame_id": frame_id, "latitude": lat, "longitude": lon,
        "altitude": alt, "position_covariance": [0.0] * 9, "position_covariance_type": 0})


def frame_transform(rec: Recorder, tn: int) -> None:
    """The mission frame in the world frame (identity: Foxglove needs the pair)."""
    rec.write("/tf", "foxglove.FrameTransform", FRAME_TRANSFORM, tn, {
        "timestamp": stamp(tn), "parent_frame_id": WORLD, "child_frame_id": FRAME,
        "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
        "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})


def scene(rec: Recorder, tn: int, radars: list[tuple[str, float, float]],
          phantom: tuple[float, float, float],
          uavs: list[tuple[str, str, float, float, float]]) -> None:
    """Radars (cubes), lines of sight radar -> phantom, UAVs and the phantom (spheres).

    ``uavs``: (id, radar id, x, y, alt); positions ENU metres.
    """
    ts = stamp(tn)
    life = {"sec": 0, "nsec": 0}  # until replaced

    def entity(ident: str, **shapes) -> dict:
        base = {"timestamp": ts, "frame_id": FRAME, "id": ident, "lifetime": life,
                "frame_locked": False, "metadata": [], "arrows": [], "cubes": [],
                "spheres": [], "cylinders": [], "lines": [], "triangles": [], "texts": [],
                "models": []}
        base.update(shapes)
        return base

    px, py, pz = phantom
    entities = [entity("radars", cubes=[
        {"pose": _pose(x, y, 100.0), "size": {"x": 400.0, "y": 400.0, "z": 200.0},
         "color": _color("radar")} for _, x, y in radars],
        texts=[{"pose": _pose(x, y, 600.0), "billboard": True, "font_size": 14.0,
                "scale_invariant": True, "color": _color("radar"), "text": rid}
               for rid, x, y in radars])]
    entities.append(entity("lines_of_sight", lines=[
        {"type": 0, "pose": _pose(0.0, 0.0, 0.0), "thickness": 2.0, "scale_invariant": True,
         "points": [{"x": x, "y": y, "z": 0.0}, {"x": px, "y": py, "z": pz}],
         "color": _color("los"), "colors": [], "indices": []} for _, x, y in radars]))
    entities.append(entity("phantom", spheres=[
        {"pose": _pose(px, py, pz), "size": {"x": 800.0, "y": 800.0, "z": 800.0},
         "color": _color("phantom")}]))
    entities.append(entity("uavs", spheres=[
        {"pose": _pose(x, y, z), "size": {"x": 400.0, "y": 400.0, "z": 400.0},
         "color": _color("uav")} for _, _, x, y, z in uavs],
        texts=[{"pose": _pose(x, y, z + 500.0), "billboard": True, "font_size": 12.0,
                "scale_invariant": True, "color": _color("uav"), "text": uid}
               for uid, _, x, y, z in uavs]))
    rec.write("/scene", "foxglove.SceneUpdate", SCENE_UPDATE, tn,
              {"deletions": [], "entities": entities})


def log(rec: Recorder, tn: int, level: str, name: str, message: str) -> None:
    rec.write("/log", "foxglove.Log", LOG, max(0, tn), {
        "timestamp": stamp(tn), "level": LEVELS.get(level, 2), "message": message,
        "name": name, "file": "", "line": 0})
