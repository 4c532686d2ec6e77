"""Frames and units at the MAVLink edge.

Planner: ENU metres from the mission's geodetic origin, heading counter-clockwise from
east. MAVLink: NED, yaw clockwise from north, lat/lon in degE7, altitudes in mm. Global
positions come from :class:`planner.geodesy.Geodetic`.
"""

from __future__ import annotations

import math


def yaw_from_heading(heading: float) -> float:
    """ENU heading (CCW from east) to NED yaw (CW from north), in (-pi, pi]."""
    yaw = math.pi / 2.0 - heading
    return math.pi - (math.pi - yaw) % (2.0 * math.pi)


def heading_from_yaw(yaw: float) -> float:
    """NED yaw to ENU heading, in (-pi, pi]."""
    return yaw_from_heading(yaw)  # the map is its own inverse
