"""The simulated autopilot's own fence, kept as its flavour keeps it: the polygons and
circles uploaded with the mission protocol (MAV_MISSION_TYPE_FENCE), and the altitude
band of its parameters, checked at 10 Hz while it flies armed.

- ArduPlane (AC_Fence): FENCE_ENABLE turns it on, FENCE_TYPE selects the kinds (1 max
  altitude, 4 polygons and circles, 8 min altitude: enabled once the vehicle has climbed
  to it), FENCE_ALT_MAX / _MIN are metres above home. A new breach says
  ``Polygon fence breached`` (the kinds named as AC_Fence names them, NOTICE) and, with
  FENCE_ACTION 1, switches to RTL; until it is cleared (``Fence breach cleared``) other
  modes are refused, ``Mode change to GUIDED denied, in fence recovery`` (FENCE_OPTIONS'
  default on Plane).
- PX4 (the navigator's geofence): the uploaded fence, and GF_MAX_VER_DIST (m above home,
  0: none); GF_ACTION 1 warns, 2 holds (loiter), 3 returns (RTL); it says
  ``Geofence violation: approaching or outside geofence`` (or ``exceeding maximum
  altitude above Home``), CRITICAL.

Inclusion circles (5003) and return points (5000) are kept, not enforced.
"""

from __future__ import annotations

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.sim import modes
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.core import Core
from planner.safety import Envelope, margins

CHECK_EVERY = 0.1  # s of simulated time between two checks (both autopilots: 10 Hz)
ALT_MAX, POLYGON, ALT_MIN = 1, 4, 8  # FENCE_TYPE bits
_NAMES = ((ALT_MAX, "Max Alt"), (POLYGON, "Polygon"), (ALT_MIN, "Min Alt"))
INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_OUT = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def shape(items: list, ap: Core) -> Envelope:
    """The uploaded fence items as an envelope in the simulator's ENU frame (the first
    inclusion polygon; every exclusion polygon and circle)."""
    inclusion: tuple = ()
    exclusions: list = []
    circles: list = []
    k = 0
    while k < len(items):
        it = items[k]
        if it.command in (INCLUSION, EXCLUSION):
            n = max(int(it.param1), 1)
            pts = []
            for v in items[k:k + n]:
                e, nn, _ = ap.geo.to_enu(v.x * 1e-7, v.y * 1e-7, 0.0)
                pts.append((float(e), float(nn)))
            if it.command == INCLUSION and not inclusion and len(pts) >= 3:
                inclusion = tuple(pts)
            elif it.command == EXCLUSION and len(pts) >= 3:
                exclusions.append(tuple(pts))
            k += n
            continue
        if it.command == CIRCLE_OUT:
            x, y, _ = ap.geo.to_enu(it.x * 1e-7, it.y * 1e-7, 0.0)
            circles.append((float(x), float(y), float(it.param1)))
        k += 1
    return Envelope(inclusion=inclusion, exclusions=tuple(exclusions), circles=tuple(circles))


def breaches(ap: Core, s: V.FleetState, kinds: int, top: float | None,
             floor: float | None) -> int:
    """Which of ``kinds`` the vehicle is outside now (FENCE_TYPE bits)."""
    i = ap.index
    out = 0
    if kinds & POLYGON and ap.missions.items[1]:
        if ap.fence_shape is None or ap.fence_shape[0] is not ap.missions.items[1]:
            ap.fence_shape = (ap.missions.items[1], shape(ap.missions.items[1], ap))
        env = ap.fence_shape[1]
        if env.fenced:
            m, _ = margins(env, np.array([[s.x[i], s.y[i], 0.0]]))
            out |= POLYGON if m[0] < 0.0 else 0
    height = s.alt[i] - ap.home[2]
    if kinds & ALT_MAX and top is not None and height > top:
        out |= ALT_MAX
    if kinds & ALT_MIN and floor is not None:
        if height >= floor:
            ap.fence_floor_armed = True  # ArduPlane: the floor counts once reached
        elif ap.fence_floor_armed:
            out |= ALT_MIN
    return out


def names(bits: int) -> str:
    """AC_Fence's names: ``Polygon fence``, ``Max Alt and Polygon fences``."""
    found = [n for b, n in _NAMES if bits & b]
    text = found[0] if len(found) == 1 else ", ".join(found[:-1]) + " and " + found[-1]
    return text + (" fences" if len(found) > 1 else " fence")


def check(ap: Core, t: float, s: V.FleetState, cmd: V.FleetCommand) -> None:
    """The fence at ``t``: a new breach said and acted on, a cleared one said."""
    if t < ap.fence_next or not ap.armed or not s.airborne[ap.index]:
        return
    ap.fence_next = t + CHECK_EVERY
    if ap.fl.name == "px4":
        top = ap.param("fence_alt_max")
        kinds = POLYGON | (ALT_MAX if top > 0 else 0)
        now = breaches(ap, s, kinds, top if top > 0 else None, None)
        if now & ~ap.fence_breached:
            ap.text(mavlink.MAV_SEVERITY_CRITICAL, "Geofence violation: " + (
                "approaching or outside geofence" if now & POLYGON
                else "exceeding maximum altitude above Home"))
            action = int(ap.param("fence_action"))
            if action == 2:
                modes.set_mode(ap, ap.fl.hold_mode or ap.fl.boot_mode, s, cmd)
            elif action == 3:
                modes.set_mode(ap, ap.fl.rtl_mode, s, cmd)
        ap.fence_breached = now
        return
    if ap.param("fence_enable") < 1:
        ap.fence_breached = 0
        return
    now = breaches(ap, s, int(ap.param("fence_type")), ap.param("fence_alt_max"),
                   ap.param("fence_alt_min"))
    new = now & ~ap.fence_breached
    if new:
        ap.text(mavlink.MAV_SEVERITY_NOTICE, f"{names(new)} breached")
        if int(ap.param("fence_action")) == 1:
            modes.set_mode(ap, ap.fl.rtl_mode, s, cmd)
    elif ap.fence_breached and not now:
        ap.text(mavlink.MAV_SEVERITY_NOTICE, "Fence breach cleared")
    ap.fence_breached = now


def refuses(ap: Core, custom: int) -> str | None:
    """ArduPlane in fence recovery refuses a change to another mode than RTL (FENCE_OPTIONS
    bit 0, Plane's default): its STATUSTEXT, or None."""
    if ap.fl.name == "px4" or not ap.fence_breached or custom == ap.fl.rtl_mode:
        return None
    name = mavutil.mode_mapping_apm.get(custom, str(custom))
    return f"Mode change to {name} denied, in fence recovery"
