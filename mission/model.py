"""A validated mission: frozen values, built once by :mod:`mission.loader`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from planner.model import Limits, PhantomStart, Problem, Settings


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the local ENU frame: degrees, metres above the ellipsoid."""

    lat: float
    lon: float
    alt: float


@dataclass(frozen=True)
class Radar:
    id: str
    x: float
    y: float


@dataclass(frozen=True)
class Phantom:
    start: PhantomStart
    limits: Limits
    waypoints: tuple[tuple[float, float], ...]
    alt: float


@dataclass(frozen=True)
class Uav:
    """One UAV: ``los_fraction`` = ``r/R`` at t = 0, ``speed_ratio`` = ``v_i/v``."""

    id: str
    radar: str
    los_fraction: float
    speed_ratio: float
    alt: float
    limits: Limits


@dataclass(frozen=True)
class Link:
    """How the bridge talks to the vehicles. ``signing_key``: 64 hex digits or a
    passphrase (MAVLink 2 signing on both sides), ``None`` for none."""

    profile: str = "generic"
    setpoint_rate: float = 10.0
    gcs_sysid: int = 255
    signing_key: str | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Mission:
    name: str
    source: str
    origin: Origin
    radars: tuple[Radar, ...]
    phantom: Phantom
    uavs: tuple[Uav, ...]
    settings: Settings
    link: Link = field(default_factory=Link)

    def radar(self, radar_id: str) -> Radar:
        return next(r for r in self.radars if r.id == radar_id)

    def problem(self) -> Problem:
        """The planner's view: one subsystem per UAV, in file order."""
        return Problem(
            uav_ids=tuple(u.id for u in self.uavs),
            radar_ids=tuple(u.radar for u in self.uavs),
            radars=np.array([[self.radar(u.radar).x, self.radar(u.radar).y]
                             for u in self.uavs], float),
            los_fraction=np.array([u.los_fraction for u in self.uavs]),
            speed_ratio=np.array([u.speed_ratio for u in self.uavs]),
            phantom=self.phantom.start,
            phantom_limits=self.phantom.limits,
            uav_limits=tuple(u.limits for u in self.uavs),
            waypoints=np.array(self.phantom.waypoints, float),
            settings=self.settings,
        )

    def to_dict(self) -> dict:
        """Plain data (JSON-ready) of the whole validated mission; a signing key is
        never written out, only whether one is set."""
        d = asdict(self)
        d["link"]["signing_key"] = "<set>" if self.link.signing_key else None
        return d
