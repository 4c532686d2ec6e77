"""A mission's fence and altitude band given to every autopilot's own fence, so that a
vehicle stays inside if the bridge dies: the polygons and circles uploaded with the mission
protocol (MAV_MISSION_TYPE_FENCE), the band as each vehicle's height above its own home,
the breach action, and the fence enabled, each confirmed (MISSION_ACK, PARAM_VALUE).
Which parameters do it is the profile's (:class:`~mavlink_bridge.profiles.FenceParams`).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.acknowledged import Item
from mavlink_bridge.bridge import Bridge
from mavlink_bridge.errors import BridgeError
from mavlink_bridge.profiles import FENCE_ALT_MAX, FENCE_ALT_MIN, FENCE_POLYGON
from mavlink_bridge.session import VehicleSession
from planner.geodesy import Geodetic
from planner.safety import Envelope


def fence_items(env: Envelope, geo: Geodetic) -> list[Item]:
    """The fence as the mission protocol carries it (MAV_MISSION_TYPE_FENCE): each
    polygon's vertices (param1 its vertex count), each exclusion circle (param1 its
    radius), in degrees times 1e7 (MAV_FRAME_GLOBAL)."""
    items: list[Item] = []

    def polygon(poly: tuple, cmd: int) -> None:
        for x, y in poly:
            lat, lon, _ = geo.to_geodetic(x, y, 0.0)
            items.append((mavlink.MAV_FRAME_GLOBAL, cmd, float(len(poly)), 0.0, 0.0, 0.0,
                          round(float(lat) * 1e7), round(float(lon) * 1e7), 0.0))

    if env.inclusion:
        polygon(env.inclusion, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
    for poly in env.exclusions:
        polygon(poly, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    for x, y, r in env.circles:
        lat, lon, _ = geo.to_geodetic(x, y, 0.0)
        items.append((mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                      float(r), 0.0, 0.0, 0.0, round(float(lat) * 1e7),
                      round(float(lon) * 1e7), 0.0))
    return items


def give(bridge: Bridge, env: Envelope, geo: Geodetic, floor: bool = True) -> list[str]:
    """Upload ``env`` to every vehicle of ``bridge`` and enable each one's fence
    (``floor``: the band's lower bound too, where the autopilot has one); returns what was
    given, in words."""
    fp = bridge.profile.fence
    ints = fp.integers
    items = fence_items(env, geo)
    bridge.upload(mavlink.MAV_MISSION_TYPE_FENCE, lambda s: items, "the fence upload")

    def home_up(s: VehicleSession) -> float:  # the home's altitude above the origin
        if s.state is None or s.rel_alt is None:
            raise BridgeError("no position for the altitude band", s.id, s.url)
        return s.state.alt - s.rel_alt

    said = [f"{len(items)} fence points"] if items else []
    kinds = FENCE_POLYGON if items else 0
    if env.alt_max is not None and fp.alt_max is not None:
        top = env.alt_max
        bridge.set_param(fp.alt_max, lambda s: top - home_up(s))
        kinds |= FENCE_ALT_MAX
        said.append(f"alt_max {top:g} m")
    if floor and env.alt_min is not None and fp.alt_min is not None:
        bottom = env.alt_min
        bridge.set_param(fp.alt_min, lambda s: bottom - home_up(s))
        kinds |= FENCE_ALT_MIN
        said.append(f"alt_min {bottom:g} m")
    if fp.kinds is not None:
        bridge.set_param(fp.kinds, float(kinds), integer=fp.kinds in ints)
    bridge.set_param(*fp.action, integer=fp.action[0] in ints)
    if fp.enable is not None:
        bridge.set_param(fp.enable, 1.0, integer=fp.enable in ints)
    return said
