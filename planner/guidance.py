"""Outer-loop guidance: a moving reference and a vehicle's measured state to the turn rate
and ground speed that bring it onto the reference, and the airspeed that makes that ground
speed good in wind.

Pure functions, shared by the bridge's profiles (which choose the commands that carry them
on the wire) and testable without sockets. The tracking law is Kanayama's for unicycles,
with the reference's speed and turn rate fed forward; its gains are given as the closed
loop's natural frequency and damping, so that one setting suits any airspeed:
``k_y = (omega / v)^2`` (1/m^2) and ``k_th = 2 zeta omega / v`` (1/m).

Conventions: ENU metres, heading and course counter-clockwise from east (rad), m/s, rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.model import GRAVITY


@dataclass(frozen=True)
class TrackingGains:
    """``omega`` (rad/s) and ``zeta`` of the cross-track loop; ``k_x`` (1/s) of the
    along-track loop; ``speed_authority``: the largest relative change of the reference's
    speed the along-track loop may ask for; ``lead``: seconds the vehicle's state is
    predicted ahead to cover the link's and the autopilot's delay."""

    omega: float = 0.25
    zeta: float = 0.8
    k_x: float = 0.15
    speed_authority: float = 0.25
    lead: float = 0.2


@dataclass(frozen=True)
class Command:
    """What the vehicle should fly now: turn rate (rad/s, CCW positive), ground speed
    (m/s), and the ground course (rad) it is flying that turn from."""

    turn_rate: float
    ground_speed: float
    course: float


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def track(ref: tuple[float, float, float, float, float], x: float, y: float, course: float,
          ground_speed: float, gains: TrackingGains = TrackingGains()) -> Command:
    """Kanayama tracking of ``ref = (x, y, heading, speed, turn rate)`` from the vehicle at
    ``(x, y)`` flying ``course`` at ``ground_speed`` (its state predicted by ``gains.lead``
    seconds along its course, to cover the delay before the command takes effect)."""
    rx, ry, rth, rv, rw = ref
    x += ground_speed * math.cos(course) * gains.lead
    y += ground_speed * math.sin(course) * gains.lead
    rx += rv * math.cos(rth) * gains.lead
    ry += rv * math.sin(rth) * gains.lead
    rth += rw * gains.lead
    c, s = math.cos(course), math.sin(course)
    dx, dy = rx - x, ry - y
    ex, ey = c * dx + s * dy, -s * dx + c * dy
    eth = _wrap(rth - course)
    v = max(rv, 1.0)
    k_y, k_th = (gains.omega / v) ** 2, 2.0 * gains.zeta * gains.omega / v
    w = rw + rv * (k_y * ey + k_th * math.sin(eth))
    speed = rv * math.cos(eth) + gains.k_x * ex
    lo, hi = rv * (1.0 - gains.speed_authority), rv * (1.0 + gains.speed_authority)
    return Command(w, min(max(speed, lo), hi), course)


def airspeed_for(ground_speed: float, course: float, wind: tuple[float, float]) -> float:
    """The airspeed that makes ``ground_speed`` good along ``course`` in ``wind`` (m/s,
    east and north, the way it blows): the air velocity is the ground velocity less the
    wind, with the crab angle the autopilot takes to hold the course."""
    we, wn = wind
    along = we * math.cos(course) + wn * math.sin(course)
    cross = -we * math.sin(course) + wn * math.cos(course)
    return math.hypot(ground_speed - along, cross)


def air_relative(heading, speed, turn_rate, wind: tuple[float, float]):
    """The air-relative heading, airspeed and turn rate of a ground-relative motion (heading,
    speed, turn rate at constant speed) in a constant ``wind``: the air velocity is
    ``v_g - W``; its heading turns at ``w (|v_g|^2 - W . v_g) / |v_g - W|^2``. Scalars or
    numpy arrays."""
    we, wn = wind
    gx, gy = speed * np.cos(heading), speed * np.sin(heading)
    ax, ay = gx - we, gy - wn
    air2 = ax * ax + ay * ay
    return (np.arctan2(ay, ax), np.sqrt(air2),
            turn_rate * (speed * speed - (we * gx + wn * gy)) / np.maximum(air2, 1.0))


def eas2tas(amsl):
    """True over equivalent airspeed at ``amsl`` m in the ISA troposphere,
    ``sqrt(rho_0 / rho)``: autopilots command and report equivalent airspeed (ArduPlane's
    VFR_HUD and DO_CHANGE_SPEED, PX4's too), the planner plans true airspeed. Scalars or
    numpy arrays; a float for a float, in floats (bit for bit: every airspeed a large
    team reads or asks for)."""
    if isinstance(amsl, float):
        return 1.0 / math.sqrt(max(1.0 - 2.25577e-5 * min(amsl, 11000.0), 0.1) ** 4.2559)
    ratio = np.maximum(1.0 - 2.25577e-5 * np.minimum(amsl, 11000.0), 0.1) ** 4.2559
    return 1.0 / np.sqrt(ratio)


def bank_for(turn_rate: float, airspeed: float) -> float:
    """The bank angle (rad, positive to the left) of a coordinated turn at ``turn_rate``."""
    return math.atan(airspeed * turn_rate / GRAVITY)
