"""Foxglove's well-known schemas, so Foxglove shows a log without configuration.

``foxglove.LocationFix`` (Map panel), ``foxglove.FrameTransform`` and
``foxglove.SceneUpdate`` (3D panel), ``foxglove.Log`` (Log panel): protobuf, as Foxglove's
SDK encodes them, their schemas in the file. Logs before 0.2 held the same messages as
JSON (timestamps ``{sec, nsec}`` there, ``{seconds, nanos}`` here).
"""

from __future__ import annotations

import functools

from foxglove import channels as ch
from foxglove import messages as fm

from logs.recorder import Recorder

FRAME = "enu"  # the mission's local frame
WORLD = "world"

LEVELS = {"debug": fm.LogLevel.Debug, "info": fm.LogLevel.Info, "warn": fm.LogLevel.Warning,
          "error": fm.LogLevel.Error, "fatal": fm.LogLevel.Fatal}
COLORS = {"radar": (0.9, 0.6, 0.1, 1.0), "los": (0.6, 0.6, 0.6, 0.6),
          "uav": (0.1, 0.5, 0.9, 1.0), "phantom": (0.9, 0.1, 0.2, 1.0)}
_UNKNOWN = fm.LocationFixPositionCovarianceType.Unknown
_NO_COVARIANCE = [0.0] * 9
FIX_EVERY = 0.5  # mission s between a Map fix and the next (the states hold every position)


def stamp(tn: int) -> fm.Timestamp:
    tn = max(0, tn)
    return fm.Timestamp(tn // 1_000_000_000, tn % 1_000_000_000)


@functools.cache
def _color(kind: str) -> fm.Color:
    r, g, b, a = COLORS[kind]
    return fm.Color(r=r, g=g, b=b, a=a)


_IDENTITY = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_UAV_SIZE = fm.Vector3(x=400.0, y=400.0, z=400.0)


def _pose(x: float, y: float, z: float) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=_IDENTITY)


@functools.cache
def _radar_shapes(radars: tuple[tuple[str, float, float], ...]
                  ) -> tuple[list[fm.CubePrimitive], list[fm.TextPrimitive]]:
    """The radars' cubes and labels (they do not move: made once, in every scene)."""
    return ([fm.CubePrimitive(pose=_pose(x, y, 100.0), size=fm.Vector3(x=400.0, y=400.0, z=200.0),
                              color=_color("radar")) for _, x, y in radars],
            [_text(x, y, 600.0, 14.0, "radar", rid) for rid, x, y in radars])


def _text(x: float, y: float, z: float, size: float, kind: str, label: str
          ) -> fm.TextPrimitive:
    return fm.TextPrimitive(pose=_pose(x, y, z), billboard=True, font_size=size,
                            scale_invariant=True, color=_color(kind), text=label)


def location_fix(rec: Recorder, topic: str, tn: int, lat: float, lon: float, alt: float,
                 frame_id: str) -> None:
    rec.write_foxglove(topic, ch.LocationFixChannel, tn, fm.LocationFix(
        timestamp=stamp(tn), frame_id=frame_id, latitude=lat, longitude=lon, altitude=alt,
        position_covariance=_NO_COVARIANCE, position_covariance_type=_UNKNOWN))


def frame_transform(rec: Recorder, tn: int) -> None:
    """The mission frame in the world frame (identity: Foxglove needs the pair)."""
    rec.write_foxglove("/tf", ch.FrameTransformChannel, tn, fm.FrameTransform(
        timestamp=stamp(tn), parent_frame_id=WORLD, child_frame_id=FRAME,
        translation=fm.Vector3(x=0.0, y=0.0, z=0.0),
        rotation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))


def scene(rec: Recorder, tn: int, radars: list[tuple[str, float, float]],
          phantom: tuple[float, float, float],
          uavs: list[tuple[str, str, float, float, float]]) -> None:
    """Radars (cubes), lines of sight radar -> phantom, UAVs and the phantom (spheres).

    ``uavs``: (id, radar id, x, y, alt); positions ENU metres.
    """
    ts = stamp(tn)
    life = fm.Duration(0, 0)  # until replaced

    def entity(ident: str, **shapes) -> fm.SceneEntity:
        return fm.SceneEntity(timestamp=ts, frame_id=FRAME, id=ident, lifetime=life,
                              frame_locked=False, **shapes)

    px, py, pz = phantom
    cubes, labels = _radar_shapes(tuple(radars))
    entities = [entity("radars", cubes=cubes, texts=labels)]
    entities.append(entity("lines_of_sight", lines=[
        fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0, 0.0),
                         thickness=2.0, scale_invariant=True,
                         points=[fm.Point3(x=x, y=y, z=0.0), fm.Point3(x=px, y=py, z=pz)],
                         color=_color("los")) for _, x, y in radars]))
    entities.append(entity("phantom", spheres=[
        fm.SpherePrimitive(pose=_pose(px, py, pz), size=fm.Vector3(x=800.0, y=800.0, z=800.0),
                           color=_color("phantom"))]))
    color = _color("uav")
    entities.append(entity("uavs", spheres=[
        fm.SpherePrimitive(pose=_pose(x, y, z), size=_UAV_SIZE, color=color)
        for _, _, x, y, z in uavs],
        texts=[_text(x, y, z + 500.0, 12.0, "uav", uid) for uid, _, x, y, z in uavs]))
    rec.write_foxglove("/scene", ch.SceneUpdateChannel, tn,
                       fm.SceneUpdate(deletions=[], entities=entities))


def log(rec: Recorder, tn: int, level: str, name: str, message: str) -> None:
    rec.write_foxglove("/log", ch.LogChannel, max(0, tn), fm.Log(
        timestamp=stamp(tn), level=LEVELS.get(level, fm.LogLevel.Info), message=message,
        name=name, file="", line=0))
