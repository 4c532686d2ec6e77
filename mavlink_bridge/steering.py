"""The outer loop for an autopilot that takes no trajectory (ArduPlane GUIDED): the
bridge closes the loop itself, from the vehicle's telemetry, and asks for a course, an
airspeed and an altitude (:class:`~mavlink_bridge.setpoints.Steer`). For one that follows
lines but flies them at its trim airspeed (PX4), the along-track part alone, with
integral action on the airspeed flown (:class:`SpeedTrim`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from mavlink_bridge.frames import yaw_from_heading
from mavlink_bridge.profiles import Profile
from mavlink_bridge.setpoints import Setpoint, Steer
from planner import guidance
from planner.geodesy import Geodetic
from planner.model import GRAVITY, Limits


@dataclass(frozen=True)
class GuidanceSettings:
    """Tracking gains, the vehicle's limits (its speed band as the airspeeds it may be
    asked for, and its turn-rate bound; ``None``: unbounded), the largest bank (rad), and
    the autopilot's heading-controller gain (``GUIDED_P``, centidegrees of bank per radian
    of course error) to assume when the vehicle does not report it."""

    gains: guidance.TrackingGains = field(default_factory=guidance.TrackingGains)
    limits: Limits | None = None
    bank_max: float = math.radians(45.0)
    heading_p: float = 5000.0


@dataclass(frozen=True)
class Measured:
    """What the loop closes on, from one vehicle's telemetry: its latest state (ENU m,
    m/s, mission s), its yaw rate (rad/s, ENU; None: not reported), its wind estimate
    (m/s east, north), its AMSL altitude (m) and its reported GUIDED_P (None: not)."""

    t: float
    x: float
    y: float
    vx: float
    vy: float
    heading: float
    speed: float
    yaw_rate: float | None
    wind: tuple[float, float]
    amsl: float | None
    heading_p: float | None


def steer(sp: Setpoint, m: Measured, g: GuidanceSettings, geo: Geodetic) -> Steer:
    """The tracking law's turn rate becomes a course ahead of the measured one by the
    error that makes the autopilot's heading controller bank for that turn (its gain
    ``GUIDED_P``, centidegrees of bank per radian); the ground speed becomes an airspeed
    through the estimated wind."""
    course = math.atan2(m.vy, m.vx) if m.speed > 3.0 else m.heading
    # the state dead-reckoned from its telemetry time to the setpoint's
    dt = min(max(sp.t - m.t, 0.0), 1.0)
    x, y = m.x + m.vx * dt, m.y + m.vy * dt
    if m.yaw_rate is not None:
        course += m.yaw_rate * dt
    cmd = guidance.track((sp.x, sp.y, sp.heading, sp.speed, sp.turn_rate), x, y, course,
                         m.speed, g.gains)
    air = guidance.airspeed_for(cmd.ground_speed, course, m.wind)
    turn = cmd.turn_rate
    if g.limits is not None:  # within the vehicle's band and its turn bound there
        air = min(max(air, g.limits.speed_min), g.limits.speed_max)
        bound = float(g.limits.turn_bound(air))
        turn = min(max(turn, -bound), bound)
    bank = guidance.bank_for(turn, air)
    bank = min(max(bank, -g.bank_max), g.bank_max)
    p = m.heading_p or g.heading_p
    target = course + math.degrees(bank) * 100.0 / p
    compass = math.degrees(yaw_from_heading(target)) % 360.0
    _, _, alt_amsl = geo.to_geodetic(sp.x, sp.y, sp.alt)
    # asked for as the autopilot flies it: equivalent airspeed at its altitude
    eas = air / guidance.eas2tas(m.amsl if m.amsl is not None else alt_amsl)
    return Steer(compass, eas, alt_amsl, GRAVITY * math.tan(g.bank_max))


TRIM_KI = 0.05  # 1/s: the trim's integral gain on the airspeed shortfall
TRIM_OFFSET = (-2.0, 2.0)  # m/s: the most the integral moves the trim off the ask
# m/s: a larger shortfall is a transient (an acceleration TECS is still making, a climb),
# not integrated: winding it up would overshoot the speed band once it is made
TRIM_WINDOW = 2.0


@dataclass
class SpeedTrim:
    """The trim airspeed to set (PX4's FW_AIRSPD_TRIM) for an airspeed wanted: PX4's TECS
    flies short of its trim near full throttle (SIH: trim 14 gives 13.2 m/s), so the
    shortfall of the airspeed flown (VFR_HUD) is integrated into the trim."""

    offset: float = 0.0
    t: float | None = None

    def trim(self, wanted: float, flown: float | None, t: float) -> float:
        """``wanted`` and ``flown``: equivalent airspeeds (m/s); ``t``: mission s."""
        last, self.t = self.t, t
        if flown is not None and last is not None and 0.0 < t - last <= 1.0 \
                and abs(wanted - flown) < TRIM_WINDOW:
            self.offset = min(max(self.offset + TRIM_KI * (wanted - flown) * (t - last),
                                  TRIM_OFFSET[0]), TRIM_OFFSET[1])
        return wanted + self.offset


ABREAST_STEPS = 4  # secant steps to the reference's point abreast of the vehicle ...
ABREAST_TOLERANCE = 0.5  # ... m along track: close enough ...
ABREAST_SPAN = 60.0  # ... mission s: never further from the reference's time than this


class Position(Protocol):
    """A dated position and ground velocity (ENU m, m/s, mission s)."""

    @property
    def t(self) -> float: ...
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def vx(self) -> float: ...
    @property
    def vy(self) -> float: ...


def abreast(profile: Profile, reference: Callable[[int, float], Setpoint], index: int,
            state: Position | None, sp: Setpoint) -> Setpoint | None:
    """For a profile whose autopilot follows paths (PX4's NPFG follows the line through
    the point it is given): the reference's point abreast of the vehicle, found by a
    few secant steps in time from ``sp``'s, so that the line is the path's tangent
    where the vehicle is, however far ahead or behind it is (the along-track loop
    closes on ``sp`` itself). None for other profiles, or with no position yet."""
    st = state
    if not profile.follows_paths or st is None:
        return None
    dt = sp.t - st.t
    px, py = st.x + st.vx * dt, st.y + st.vy * dt  # the vehicle at sp's time
    tau, line = sp.t, sp
    for _ in range(ABREAST_STEPS):
        v = max(line.speed, 1.0)
        ahead = ((line.x - px) * line.vx + (line.y - py) * line.vy) / v
        if abs(ahead) < ABREAST_TOLERANCE:
            break
        tau = min(max(tau - ahead / v, sp.t - ABREAST_SPAN), sp.t + ABREAST_SPAN)
        line = reference(index, tau)
    return line._replace(t=sp.t)
