"""Fixed-wing vehicles as a pure, vectorised step: ``step(state, cmd, limits, dt, ...)``.

Each vehicle is a unicycle with first-order-controlled speed and turn rate, bounded by
the mission's limits (speed band, turn rate, force, torque). A trajectory-tracking
controller (Kanayama-style, with position and velocity feed-forward) follows a moving
reference; LINE follows a path (a point, its direction and curvature) at the commanded
airspeed, as PX4's NPFG does in fixed-wing offboard; the other modes fly to a point,
circle, fly straight, hold a course over the ground, take off, or hold still (a vehicle
that has not started yet). A vehicle on the
ground does not move unless it takes off: it rolls along its heading, accelerating at its
force limit, lifts off at its minimum speed and climbs straight ahead. Airspeed ``v`` and
air heading ``th`` are the unicycle's; the wind adds to the ground velocity. Arrays are
(N,) over vehicles, SI units, ENU, heading counter-clockwise from east.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.guidance import air_relative, eas2tas
from planner.model import GRAVITY, wind_at

HOLD, STRAIGHT, TRACK, GOTO, LOITER, TAKEOFF, COURSE, LINE = range(8)
CLIMB_RATE = 5.0  # m/s, up and down

# Tracking gains: along-track (1/s), cross-track (1/m^2 of the unicycle law), heading (1/m);
# inner loops (1/s). Chosen for ~100 m/s vehicles with 1500 m turn radius.
K_X, K_Y, K_TH = 0.5, 4e-5, 0.012
K_V, K_W = 0.8, 2.0
K_HEADING = 0.5  # go-to and loiter heading gain (1/s)
# LINE's cross-track loop, as natural frequency (rad/s) and damping, whatever the speed
# (PX4's NPFG is set by a period and damping, NPFG_PERIOD, NPFG_DAMPING)
LINE_OMEGA, LINE_ZETA = 0.25, 0.8
LOITER_APPROACH_S = 6.0  # s of flight over which a loiter's cross-track error is taken out
GUIDED_P = 50.0  # COURSE: degrees of bank per radian of course error (ArduPlane's GUIDED_P,
#                  5000 centidegrees per radian)


@dataclass
class FleetState:
    """Positions (m), heading (rad), speed (m/s), turn rate (rad/s), altitude (m above
    the mission origin), all (N,)."""

    x: np.ndarray
    y: np.ndarray
    th: np.ndarray
    v: np.ndarray
    w: np.ndarray
    alt: np.ndarray
    airborne: np.ndarray = None  # type: ignore[assignment]  # bool; default: all in the air

    def __post_init__(self) -> None:
        if self.airborne is None:
            self.airborne = np.ones(self.x.shape, bool)

    def copy(self) -> FleetState:
        return FleetState(*(a.copy() for a in (self.x, self.y, self.th, self.v, self.w,
                                                 self.alt, self.airborne)))

    def floats(self) -> Floats:
        """The same state as Python floats, for arithmetic one vehicle at a time (on numpy
        scalars it costs about twice as much, with the same results)."""
        return Floats(self.x.tolist(), self.y.tolist(), self.th.tolist(), self.v.tolist(),
                      self.w.tolist(), self.alt.tolist(), self.airborne.tolist())


@dataclass(frozen=True)
class Floats:
    """A :class:`FleetState` read out as lists (``FleetState.floats``): not written to."""

    x: list[float]
    y: list[float]
    th: list[float]
    v: list[float]
    w: list[float]
    alt: list[float]
    airborne: list[bool]


@dataclass
class VehicleLimits:
    """Per-vehicle bounds (N,): the turn-rate bound is ``min(w_max, v / r_min,
    g_tan_bank / v)`` (the last a coordinated turn's at the bank limit)."""

    v_min: np.ndarray
    v_max: np.ndarray
    w_max: np.ndarray
    r_min: np.ndarray
    f_max: np.ndarray
    decel: np.ndarray
    tau_max: np.ndarray
    g_tan_bank: np.ndarray = field(default_factory=lambda: np.array(np.inf))  # no bank limit

    def turn_bound(self, v: np.ndarray) -> np.ndarray:
        return np.minimum(np.minimum(self.w_max, v / self.r_min),
                          self.g_tan_bank / np.maximum(v, 1e-9))


@dataclass
class FleetCommand:
    """What each vehicle is asked to do, (N,) arrays.

    TRACK: reference ``(px, py)`` at ``t_ref`` moving at ``(vx, vy)``, turning at ``w_ref``,
    altitude ``alt_ref``. GOTO: fly to ``(px, py)`` at ``speed``. LOITER: circle
    ``(cx, cy)`` of ``radius``, direction ``turn`` (+1 counter-clockwise). COURSE: hold
    the ground course ``course`` (rad, CCW from east) at airspeed ``speed``. TAKEOFF: roll,
    lift off and climb to ``alt_ref`` on the current heading, then fly straight at
    ``speed``.
    """

    mode: np.ndarray
    px: np.ndarray
    py: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    w_ref: np.ndarray
    t_ref: np.ndarray
    alt_ref: np.ndarray
    speed: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    radius: np.ndarray
    turn: np.ndarray
    course: np.ndarray
    accel: np.ndarray  # COURSE: lateral acceleration limit, m/s^2

    @classmethod
    def idle(cls, n: int, alt: np.ndarray) -> FleetCommand:
        z = np.zeros(n)
        return cls(np.full(n, HOLD), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(),
                   z.copy(), alt.copy(), z.copy(), z.copy(), z.copy(), np.ones(n), np.ones(n),
                   z.copy(), np.full(n, GRAVITY))


@dataclass
class Wind:
    """Wind (m/s, ENU): ``east``, ``north`` below every layer, and ``layers`` (L, 3) of
    ``above`` (m over the origin), east, north, ascending; reported-position noise (m,
    1 sigma)."""

    east: float = 0.0
    north: float = 0.0
    noise: float = 0.0
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    layers: np.ndarray | None = None

    def at(self, alt: np.ndarray) -> tuple:
        """The wind at altitudes ``alt`` (m over the origin): floats, or arrays."""
        return wind_at((self.east, self.north), self.layers, alt)


def _clip(a, lo, hi):
    """``np.clip`` without its dispatch (a fifth of the time on a few vehicles)."""
    return np.minimum(np.maximum(a, lo), hi)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def _air_heading(course: np.ndarray, v: np.ndarray, we: float, wn: float) -> np.ndarray:
    """The air heading that makes good the ground ``course`` at airspeed ``v`` in the wind
    (the course less the crab angle)."""
    cross = -we * np.sin(course) + wn * np.cos(course)
    return course - np.arcsin(_clip(cross / np.maximum(v, 1e-6), -1.0, 1.0))


def reference_at(cmd: FleetCommand, t: float) -> tuple[np.ndarray, ...]:
    """The TRACK reference extrapolated to ``t``: position, heading and speed (N,)."""
    tau = t - cmd.t_ref
    speed = np.hypot(cmd.vx, cmd.vy)
    th0 = np.arctan2(cmd.vy, cmd.vx)
    mid = th0 + 0.5 * cmd.w_ref * tau  # constant-turn arc, midpoint heading
    return (cmd.px + speed * tau * np.cos(mid), cmd.py + speed * tau * np.sin(mid),
            th0 + cmd.w_ref * tau, speed)


def _line(s: FleetState, cmd: FleetCommand, speed: np.ndarray, we, wn, line: np.ndarray,
          v_cmd: np.ndarray, w_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LINE: the path through ``(px, py)`` along ``(vx, vy)`` with curvature ``w_ref /
    |v|`` (the setpoint's normal acceleration over its speed squared), from the point
    abreast of the vehicle: the tracking law with no along-track term, at the commanded
    airspeed (the velocity's magnitude is not flown, as PX4's NPFG ignores it)."""
    v_ref = np.maximum(np.hypot(cmd.vx, cmd.vy), 1.0)
    th0 = np.arctan2(cmd.vy, cmd.vx)
    kappa = cmd.w_ref / v_ref
    along = (s.x - cmd.px) * np.cos(th0) + (s.y - cmd.py) * np.sin(th0)
    mid = th0 + 0.5 * kappa * along
    lx, ly = cmd.px + along * np.cos(mid), cmd.py + along * np.sin(mid)
    lth = th0 + kappa * along
    # over the ground at the vehicle's ground speed along the path, in the air mass
    tail = we * np.cos(lth) + wn * np.sin(lth)
    cross = -we * np.sin(lth) + wn * np.cos(lth)
    v_g = tail + np.sqrt(np.maximum(s.v * s.v - cross * cross, 0.0))
    lth_air, rv_air, rw_air = air_relative(lth, v_g, kappa * v_g, (we, wn))
    c, sn = np.cos(s.th), np.sin(s.th)
    dx, dy = lx - s.x, ly - s.y
    ey = -sn * dx + c * dy
    eth = _wrap(lth_air - s.th)
    v = np.maximum(rv_air, 1.0)
    k_y, k_th = (LINE_OMEGA / v) ** 2, 2.0 * LINE_ZETA * LINE_OMEGA / v
    w_line = rw_air + rv_air * (k_y * ey + k_th * np.sin(eth))
    return np.where(line, np.where(cmd.speed > 0, speed, s.v), v_cmd), \
        np.where(line, w_line, w_cmd)


def step(s: FleetState, cmd: FleetCommand, lim: VehicleLimits, t: float, dt: float,
         wind: Wind | None = None, origin_amsl: float = 0.0) -> FleetState:
    """Advance every vehicle by ``dt`` from time ``t``; HOLD vehicles do not move.
    Commanded speeds (``cmd.speed``) are equivalent airspeeds, as an autopilot takes them:
    flown as true airspeed at the vehicle's altitude (``origin_amsl`` + ``alt``)."""
    c, sn = np.cos(s.th), np.sin(s.th)
    speed = cmd.speed * eas2tas(origin_amsl + s.alt)
    mode = cmd.mode
    we, wn = wind.at(s.alt) if wind is not None else (0.0, 0.0)
    # TRACK: unicycle tracking law with feed-forward of the reference's speed and turn rate,
    # in the air mass: a constant wind is a Galilean change of frame, which leaves the
    # position error as it is and makes the reference's velocity ``v_ref - W``, its heading
    # that velocity's and its turn rate ``w_ref (|v_ref|^2 - W . v_ref) / |v_ref - W|^2``
    rx, ry, rth, rv = reference_at(cmd, t)
    rth_air, rv_air, rw_air = air_relative(rth, rv, cmd.w_ref, (we, wn))
    dx, dy = rx - s.x, ry - s.y
    ex, ey = c * dx + sn * dy, -sn * dx + c * dy
    eth = _wrap(rth_air - s.th)
    v_cmd = rv_air * np.cos(eth) + K_X * ex
    w_cmd = rw_air + rv_air * (K_Y * ey + K_TH * np.sin(eth))
    line = mode == LINE
    if line.any():
        v_cmd, w_cmd = _line(s, cmd, speed, we, wn, line, v_cmd, w_cmd)
    # GOTO: pursue the point at the commanded speed
    goto = mode == GOTO
    if goto.any():
        bearing = _air_heading(np.arctan2(cmd.py - s.y, cmd.px - s.x), s.v, we, wn)
        v_cmd = np.where(goto, np.where(cmd.speed > 0, speed, s.v), v_cmd)
        w_cmd = np.where(goto, K_HEADING * _wrap(bearing - s.th), w_cmd)
    # LOITER: a vector field onto the circle
    loiter = mode == LOITER
    if loiter.any():
        rel_x, rel_y = s.x - cmd.cx, s.y - cmd.cy
        dist = np.hypot(rel_x, rel_y)
        tangent = np.arctan2(rel_y, rel_x) + cmd.turn * np.pi / 2
        # onto the circle over about LOITER_APPROACH_S of flight, or twice the radius: a
        # steeper field than the turn's acceleration can follow would orbit it
        gain = np.minimum(2.0 / cmd.radius, 1.0 / (LOITER_APPROACH_S * np.maximum(s.v, 1.0)))
        course = tangent + cmd.turn * np.arctan(gain * (dist - cmd.radius))
        # the circle is over the ground: its course turns at v_g / R, which the air heading
        # follows at the air-relative rate; the heading held is the course's, crabbed
        along = we * np.cos(tangent) + wn * np.sin(tangent)
        cross = -we * np.sin(tangent) + wn * np.cos(tangent)
        v_g = along + np.sqrt(np.maximum(s.v * s.v - cross * cross, 0.0))
        _, _, w_ff = air_relative(tangent, v_g, cmd.turn * v_g / cmd.radius, (we, wn))
        # the heading error closed no faster than the turn's acceleration limit can stop it
        # (sqrt(2 tau e)): a proportional law alone, saturating on a tight circle, would
        # overshoot into a limit cycle about it
        err = _wrap(_air_heading(course, s.v, we, wn) - s.th)
        stop = np.sqrt(2.0 * np.minimum(lim.tau_max, 1e6) * np.abs(err))
        w_loiter = w_ff + np.sign(err) * np.minimum(K_HEADING * np.abs(err), stop)
        v_cmd = np.where(loiter, s.v, v_cmd)
        w_cmd = np.where(loiter, w_loiter, w_cmd)
    course = mode == COURSE
    if course.any():
        heading = _air_heading(cmd.course, s.v, we, wn)
        v_cmd = np.where(course, np.where(cmd.speed > 0, speed, s.v), v_cmd)
        # ArduPlane's GUIDED heading hold: bank in proportion to the course error, within
        # the commanded lateral acceleration; a coordinated turn at that bank
        limit = np.arctan(cmd.accel / GRAVITY)
        bank = _clip(np.radians(GUIDED_P) * _wrap(heading - s.th), -limit, limit)
        w_course = GRAVITY * np.tan(bank) / np.maximum(s.v, 1.0)
        w_cmd = np.where(course, w_course, w_cmd)
    straight = (mode == STRAIGHT) | (mode == TAKEOFF)
    v_cmd = np.where(straight, np.where((mode == TAKEOFF) & (cmd.speed > 0), speed, s.v),
                     v_cmd)
    w_cmd = np.where(straight, 0.0, w_cmd)

    airborne = s.airborne
    rolling = ~airborne & (mode == TAKEOFF)
    v_lo = np.where(airborne, lim.v_min, 0.0)
    v_cmd = _clip(v_cmd, lim.v_min, lim.v_max)
    force = _clip(K_V * (v_cmd - s.v), -lim.decel, lim.f_max)
    force = np.where(rolling, lim.f_max, force)  # the take-off roll: full throttle
    v = _clip(s.v + force * dt, v_lo, lim.v_max)
    bound = np.where(airborne, lim.turn_bound(v), 0.0)
    w_cmd = _clip(w_cmd, -bound, bound)
    torque = _clip(K_W * (w_cmd - s.w), -lim.tau_max, lim.tau_max)
    w = _clip(s.w + torque * dt, -bound, bound)
    th = s.th + 0.5 * (s.w + w) * dt
    mid = 0.5 * (s.th + th)
    vm = 0.5 * (s.v + v)
    # wind moves what is in the air; the wheels hold what is on the ground
    x = s.x + (vm * np.cos(mid) + np.where(airborne, we, 0.0)) * dt
    y = s.y + (vm * np.sin(mid) + np.where(airborne, wn, 0.0)) * dt
    lift = airborne | (rolling & (v >= lim.v_min))
    alt_target = np.where((mode == HOLD) | ~lift, s.alt, cmd.alt_ref)
    alt = s.alt + _clip(alt_target - s.alt, -CLIMB_RATE * dt, CLIMB_RATE * dt)
    moving = (mode != HOLD) & (airborne | rolling)
    return FleetState(
        np.where(moving, x, s.x), np.where(moving, y, s.y), np.where(moving, th, s.th),
        np.where(moving, v, s.v), np.where(moving, w, s.w), alt, lift)
