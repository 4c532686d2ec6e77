"""Plain values the planner consumes: vehicle limits, gains, settings, the problem.

Everything is SI: metres, seconds, radians (heading counter-clockwise from east),
m/s, rad/s; forces and torques are per unit mass and inertia (m/s^2, rad/s^2).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

GRAVITY = 9.80665  # m/s^2


@dataclass(frozen=True)
class Limits:
    """Operating and actuator limits of one vehicle (paper eq. 2).

    The turn-rate bound is ``min(turn_rate_max, v / min_turn_radius, g tan(bank_max) / v)``
    (the last a coordinated turn's at the bank limit, rad); any may be ``None`` (but not
    all). ``force_min`` is the largest deceleration (a magnitude).
    """

    speed_min: float
    speed_max: float
    force_max: float
    torque_max: float
    turn_rate_max: float | None = None
    min_turn_radius: float | None = None
    force_min: float | None = None
    climb_rate_max: float | None = None  # m/s up or down; None: unbounded
    bank_max: float | None = None  # rad: the coordinated turn's bank limit

    @classmethod
    def from_dict(cls, d: dict) -> Limits:
        """From a mission's plain data (``/mission`` in a log): its known keys (a log written
        before a limit existed has not got it: the default)."""
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})

    @property
    def decel_max(self) -> float:
        return self.force_max if self.force_min is None else self.force_min

    def turn_bound(self, v: np.ndarray | float) -> np.ndarray | float:
        """Largest admissible |turn rate| at speed ``v`` (rad/s); a float for a float ``v``,
        in floats (a flight checks every position it hears: numpy costs 3 us a call)."""
        if isinstance(v, float):
            out = math.inf if self.turn_rate_max is None else self.turn_rate_max
            if self.min_turn_radius is not None:
                out = min(out, v / self.min_turn_radius)
            if self.bank_max is not None:
                out = min(out, GRAVITY * math.tan(self.bank_max) / max(v, 1e-9))
            return out
        bound: np.ndarray | float = np.inf if self.turn_rate_max is None \
            else self.turn_rate_max
        if self.min_turn_radius is not None:
            bound = np.minimum(bound, np.asarray(v) / self.min_turn_radius)
        if self.bank_max is not None:
            bound = np.minimum(bound, GRAVITY * np.tan(self.bank_max)
                               / np.maximum(np.asarray(v, float), 1e-9))
        return bound


@dataclass(frozen=True)
class Gains:
    """Controller gains (the paper does not give its values).

    ``k_w``: phantom turn-rate tracking (1/s); ``k_beta``: heading-to-waypoint (1/s);
    ``k_v``: speed tracking (1/s); ``k_wi``: UAV turn-rate tracking, eq. 8 (1/s).
    """

    k_w: float = 1.0
    k_beta: float = 0.05
    k_v: float = 0.1
    k_wi: float = 1.0


@dataclass(frozen=True)
class Settings:
    """Receding-horizon settings.

    ``dt``: horizon (s); ``samples``: integration steps (and output samples) per horizon;
    ``heading_threshold``: |beta - theta| above which the phantom aims for ``speed_min`` (rad);
    ``goal_radius``: a waypoint is reached inside this distance (m); ``max_time`` (s);
    ``vote``: ``"binary"`` (the paper's) or ``"graded"``; ``ladder_depth``: graded ladder
    ``1, 1/2, ..., 1/2**(depth-1), 0``.
    """

    dt: float = 1.0
    samples: int = 10
    heading_threshold: float = 0.5
    goal_radius: float = 1000.0
    max_time: float = 300.0
    vote: str = "binary"
    ladder_depth: int = 5
    gains: Gains = field(default_factory=Gains)

    def ladder(self) -> tuple[float, ...]:
        """Candidate scales of the team-goal departure, best first, ending with 0."""
        if self.vote == "binary":
            return (1.0, 0.0)
        return (*tuple(0.5 ** k for k in range(self.ladder_depth)), 0.0)


@dataclass(frozen=True)
class PhantomStart:
    """Initial phantom state."""

    x: float
    y: float
    heading: float
    speed: float
    turn_rate: float = 0.0


def wind_at(base: tuple[float, float], layers: np.ndarray | None, alt):
    """Wind (east, north) at altitudes ``alt``: the highest of ``layers`` (rows ``above,
    east, north``, ascending) at or below each altitude, ``base`` below them all; ``base``
    itself (two floats) without layers."""
    if layers is None or not len(layers):
        return base
    k = np.searchsorted(layers[:, 0], np.asarray(alt, float), side="right")
    east = np.concatenate([[base[0]], layers[:, 1]])[k]
    north = np.concatenate([[base[1]], layers[:, 2]])[k]
    return east, north


@dataclass(frozen=True)
class Problem:
    """One planning problem: N radar-UAV subsystems sharing one phantom.

    ``radars``: (N, 2) ENU positions of the radar each UAV engages, in UAV order;
    ``los_fraction``: (N,) initial ``r_i/R_i``; ``speed_ratio``: (N,) ``v_i/v``;
    ``waypoints``: (W, 2); ``wind``: (east, north) m/s, the way the air moves, constant:
    the UAVs' limits bound their air-relative motion in it (:mod:`planner.limits`).
    Altitudes (m above the origin, :mod:`planner.vertical`): ``radar_alt`` (N,) of each
    UAV's radar, ``phantom_alt`` at the start, ``waypoint_alt`` (W,), ``uav_alt`` (N,) a
    UAV's own constant altitude or NaN for one on its 3-D line of sight; defaults: radars
    at 0, waypoints at the start altitude, every UAV on its line of sight.
    """

    uav_ids: tuple[str, ...]
    radar_ids: tuple[str, ...]
    radars: np.ndarray
    los_fraction: np.ndarray
    speed_ratio: np.ndarray
    phantom: PhantomStart
    phantom_limits: Limits
    uav_limits: tuple[Limits, ...]
    waypoints: np.ndarray
    settings: Settings = field(default_factory=Settings)
    wind: tuple[float, float] = (0.0, 0.0)
    wind_layers: np.ndarray | None = None  # (L, 3): above (m), east, north, ascending
    radar_alt: np.ndarray | None = None
    phantom_alt: float = 0.0
    waypoint_alt: np.ndarray | None = None
    uav_alt: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.uav_ids)

    def wind_at(self, alt):
        """The wind at altitudes ``alt`` (m above the origin), see :func:`wind_at`."""
        return wind_at(self.wind, self.wind_layers, alt)

    def radar_alts(self) -> np.ndarray:
        return np.zeros(self.n) if self.radar_alt is None else np.asarray(self.radar_alt, float)

    def waypoint_alts(self) -> np.ndarray:
        return (np.full(len(self.waypoints), self.phantom_alt) if self.waypoint_alt is None
                else np.asarray(self.waypoint_alt, float))

    def lanes(self, idx: list[int]) -> Problem:
        """The problem of UAVs ``idx`` alone (in that order), each with its radar and its
        copy of the phantom: one agent's share of the team (:mod:`planner.team`)."""
        pick = np.asarray(idx, dtype=int)

        def some(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.asarray(a)[pick]

        return dataclasses.replace(
            self, uav_ids=tuple(self.uav_ids[i] for i in idx),
            radar_ids=tuple(self.radar_ids[i] for i in idx), radars=self.radars[pick],
            los_fraction=self.los_fraction[pick], speed_ratio=self.speed_ratio[pick],
            uav_limits=tuple(self.uav_limits[i] for i in idx),
            radar_alt=some(self.radar_alt), uav_alt=some(self.uav_alt))

    def fixed_alts(self) -> np.ndarray:
        return np.full(self.n, np.nan) if self.uav_alt is None else np.asarray(self.uav_alt,
                                                                               float)
