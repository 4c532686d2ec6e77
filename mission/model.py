"""A validated mission: frozen values, built once by :mod:`mission.loader`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from planner.guidance import TrackingGains
from planner.model import Limits, PhantomStart, Problem, Settings
from planner.safety import Envelope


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
    alt: float = 0.0  # m above the origin
    range_cell: float | None = None  # m: its range resolution, if the mission states it
    beam_width: float | None = None  # degrees: its angular resolution (azimuth, elevation)


@dataclass(frozen=True)
class Phantom:
    """``alt``: m above the origin at the start; ``waypoint_alts``: each waypoint's (the
    phantom climbs or descends to it on a straight 3-D line, within its climb rate)."""

    start: PhantomStart
    limits: Limits
    waypoints: tuple[tuple[float, float], ...]
    alt: float
    waypoint_alts: tuple[float, ...] = ()


@dataclass(frozen=True)
class Uav:
    """One UAV: ``los_fraction`` = ``r/R`` at t = 0, ``speed_ratio`` = ``v_i/v``;
    ``home``: where it stands on the ground before a ground start (ENU m, m above the
    origin), ``None`` for the default (see :attr:`Launch.home_distance`); ``alt``: a
    constant altitude (m above the origin, the paper's planar model), ``None`` to fly on
    the 3-D line of sight from its radar to the phantom."""

    id: str
    radar: str
    los_fraction: float
    speed_ratio: float
    alt: float | None
    limits: Limits
    home: tuple[float, float, float] | None = None


START_MODES = ("air", "ground")
END_MODES = ("loiter", "rtl")
NO_GO_CHOICES = ("abort", "hold", "graded")
AGENT_LOST_CHOICES = ("continue", "abort")


@dataclass(frozen=True)
class Launch:
    """How a flight begins and ends.

    ``start``: ``"air"`` (vehicles wait in the air at their start states, as the built-in
    simulator's do by default) or ``"ground"`` (take off from ``home``, join up, then run).
    ``takeoff_alt``: m above home at which the take-off ends. ``home_distance``: default
    home, m behind the start point on the start heading. ``run_in``: s of straight flight
    at the start speed before the gate. ``end``: what the vehicles do after the run (or
    on abort): ``"loiter"`` where they are, or ``"rtl"``. ``ready_timeout``: s to wait
    for each vehicle to be ready to arm (the autopilot's own checks) and armed.
    ``no_go``: what a no-go before the gates does (the mission re-planned in the measured
    wind is infeasible): ``"abort"`` (recovery, exit 2), ``"hold"`` (loiter and check
    again, up to ``hold_timeout`` s; ground starts) or ``"graded"`` (fly the graded vote
    if it is feasible)."""

    start: str = "air"
    takeoff_alt: float = 60.0
    home_distance: float = 3000.0
    run_in: float = 15.0
    end: str = "loiter"
    ready_timeout: float = 120.0
    no_go: str = "abort"
    hold_timeout: float = 300.0


@dataclass(frozen=True)
class Team:
    """The distributed team (``phantom agent``, ``phantom team``). ``on_agent_lost``: what
    the other agents do once one is declared lost (no ballot from it on the horizon
    before): ``"continue"`` without its radar (restarted, it rejoins), or ``"abort"``:
    every vehicle to recovery (``launch.end``), exit 2."""

    on_agent_lost: str = "continue"


@dataclass(frozen=True)
class Link:
    """How the bridge talks to the vehicles. ``signing_key``: 64 hex digits or a
    passphrase (MAVLink 2 signing on both sides), ``None`` for none."""

    profile: str = "generic"
    setpoint_rate: float = 10.0
    gcs_sysid: int = 255
    signing_key: str | None = field(default=None, repr=False)
    guidance: Guidance = field(default_factory=lambda: Guidance())


@dataclass(frozen=True)
class Guidance:
    """The ardupilot profile's outer loop (``[link.guidance]``): the tracking gains and
    the largest bank (degrees) it may ask for."""

    gains: TrackingGains = field(default_factory=TrackingGains)
    bank_max: float = 45.0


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
    launch: Launch = field(default_factory=Launch)
    wind: tuple[float, float] = (0.0, 0.0)  # m/s east, north: the way the air moves
    # (above, east, north): from ``above`` m over the origin up, ascending; ``wind`` below
    wind_layers: tuple[tuple[float, float, float], ...] = ()
    safety: Envelope = field(default_factory=Envelope)  # separation, fence, altitude band
    team: Team = field(default_factory=Team)  # the distributed team's rules

    def radar(self, radar_id: str) -> Radar:
        return next(r for r in self.radars if r.id == radar_id)

    def start_alt(self, i: int) -> float:
        """UAV ``i``'s altitude at t = 0: its own, or on its 3-D line of sight."""
        u = self.uavs[i]
        if u.alt is not None:
            return u.alt
        b = self.radar(u.radar)
        return b.alt + u.los_fraction * (self.phantom.alt - b.alt)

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
            wind=self.wind,
            wind_layers=np.array(self.wind_layers, float) if self.wind_layers else None,
            radar_alt=np.array([self.radar(u.radar).alt for u in self.uavs], float),
            phantom_alt=self.phantom.alt,
            waypoint_alt=np.array(self.phantom.waypoint_alts or
                                  [self.phantom.alt] * len(self.phantom.waypoints), float),
            uav_alt=np.array([np.nan if u.alt is None else u.alt for u in self.uavs], float),
        )

    def to_dict(self) -> dict:
        """Plain data (JSON-ready) of the whole validated mission; a signing key is
        never written out, only whether one is set."""
        d = asdict(self)
        d["link"]["signing_key"] = "<set>" if self.link.signing_key else None
        return d
