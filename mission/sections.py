"""The section readers of a mission file: each turns one TOML table (a
:class:`~mission.toml_table.Table`) into its part of the :class:`~mission.model.Mission`,
range-checked, defaults filled in.
"""

from __future__ import annotations

import math

import numpy as np

from mission.errors import MissionError
from mission.model import (
    AGENT_LOST_CHOICES,
    END_MODES,
    NO_GO_CHOICES,
    START_MODES,
    Guidance,
    Launch,
    Link,
    Origin,
    Phantom,
    Radar,
    Team,
    Uav,
)
from mission.toml_table import MAX_COORDINATE, Table, positive
from planner.geodesy import Geodetic
from planner.guidance import TrackingGains
from planner.model import Gains, Limits, PhantomStart, Settings
from planner.safety import Envelope

# A UAV given by position must lie this close (m) to its radar-phantom line.
LOS_TOLERANCE = 1.0
MAX_LIMIT = 1e6  # every limit (m/s, m/s^2, rad/s, m) below this
_REQUIRED_LIMITS = ("speed_min", "speed_max", "force_max", "torque_max")
MAX_OUTPUT_SAMPLES = 2_000_000  # max_time / dt * samples: the plan's size
MAX_WIND = 100.0  # m/s, either component


def origin(o: Table) -> Origin:
    """``[origin]``: the ENU frame's geodetic origin (``lat``, ``lon`` degrees, ``alt`` m
    above mean sea level)."""
    org = Origin(
        lat=o.number("lat", check=lambda v: -90.0 <= v <= 90.0, must="in [-90, 90] degrees"),
        lon=o.number("lon", check=lambda v: -180.0 <= v <= 180.0, must="in [-180, 180] degrees"),
        alt=o.number("alt", 0.0, check=lambda v: -1000.0 <= v <= 1e5,
                     must="in [-1000, 100000] m"))
    o.done()
    return org


def radars(top: Table) -> list[Radar]:
    """``[[radars]]``: each an ``id``, a position, and optionally its range cell and beam
    width; ids unique."""
    found = []
    for t in top.tables("radars"):
        found.append(Radar(
            t.ident("id"), t.coordinate("x"), t.coordinate("y"), t.coordinate("alt", 0.0),
            t.number("range_cell", required=False, check=lambda v: 0.0 < v <= 1e5,
                     must="in (0, 100000] m"),
            t.number("beam_width", required=False, check=lambda v: 0.0 < v <= 90.0,
                     must="in (0, 90] degrees")))
        t.done()
    unique(top, "radars", [r.id for r in found])
    return found


def limits_from(t: Table, base: Limits | None = None) -> Limits:
    def num(name: str) -> float | None:
        current = None if base is None else getattr(base, name)
        return t.number(name, current, required=current is None and name in _REQUIRED_LIMITS,
                        check=lambda v: 0.0 < v < MAX_LIMIT, must=f"> 0 and < {MAX_LIMIT:g}")

    names = ("speed_min", "speed_max", "force_max", "torque_max", "turn_rate_max",
             "min_turn_radius", "force_min", "climb_rate_max")
    values = {name: num(name) for name in names}
    current = None if base is None or base.bank_max is None else math.degrees(base.bank_max)
    bank = t.number("bank_max", current, required=False, check=lambda v: 0.0 < v < 90.0,
                    must="in (0, 90) degrees")
    lim = Limits(**values, bank_max=None if bank is None else math.radians(bank))
    t.done()
    if lim.speed_min >= lim.speed_max:
        raise t.fail("speed_max", f"must exceed speed_min ({lim.speed_min:g})", lim.speed_max)
    if lim.turn_rate_max is None and lim.min_turn_radius is None and lim.bank_max is None:
        raise t.fail("min_turn_radius", "missing (give min_turn_radius, turn_rate_max or "
                     "bank_max)")
    return lim


def wind(t: Table | None) -> tuple[tuple[float, float], tuple]:
    """``[wind]``: ``east``, ``north`` (m/s, the way the air moves; 20, 0 is a westerly),
    and optionally ``[[wind.layers]]``, each ``above`` (m over the origin: from there up to
    the next layer), ``east``, ``north``, in ascending order."""
    if t is None:
        return (0.0, 0.0), ()

    def comp(tab: Table, name: str) -> float:
        value = tab.number(name, 0.0, check=lambda v: abs(v) <= MAX_WIND,
                           must=f"within +-{MAX_WIND:g} m/s")
        assert value is not None
        return value

    wind = (comp(t, "east"), comp(t, "north"))
    layers: list[tuple[float, float, float]] = []
    if t.has("layers"):
        for lt in t.tables("layers"):
            above = lt.coordinate("above")
            if layers and above <= layers[-1][0]:
                raise lt.fail("above", f"must be above the layer before ({layers[-1][0]:g} m)",
                              above)
            layers.append((above, comp(lt, "east"), comp(lt, "north")))
            lt.done()
    t.done()
    return wind, tuple(layers)


def unique(top: Table, key: str, ids: list[str]) -> None:
    seen: set[str] = set()
    for i, ident in enumerate(ids):
        if ident in seen:
            raise MissionError(top.file, f"{key}[{i}].id", "duplicate id", ident, True)
        seen.add(ident)


def phantom(t: Table) -> Phantom:
    lim_t = t.table("limits")
    limits = limits_from(lim_t)
    speed = t.number("speed", check=lambda v: limits.speed_min <= v <= limits.speed_max,
                     must=f"within the phantom's speed band [{limits.speed_min:g}, "
                          f"{limits.speed_max:g}] m/s")
    turn = t.number("turn_rate", 0.0)
    if abs(turn) > limits.turn_bound(speed) + 1e-12:
        raise t.fail("turn_rate", f"exceeds the phantom's turn-rate bound "
                     f"{float(limits.turn_bound(speed)):.4g} rad/s at {speed:g} m/s", turn)
    start = PhantomStart(t.coordinate("x"), t.coordinate("y"),
                         t.number("heading", check=lambda v: abs(v) <= 100.0,
                                  must="in [-100, 100] rad"), speed, turn)
    alt = t.coordinate("alt", 0.0)
    waypoints: list[tuple[float, float]] = []
    alts: list[float] = []
    for w in t.tables("waypoints"):
        waypoints.append((w.coordinate("x"), w.coordinate("y")))
        alts.append(w.coordinate("alt", alts[-1] if alts else alt))  # default: level
        w.done()
    t.done()
    return Phantom(start, limits, tuple(waypoints), alt, tuple(alts))


def uav(t: Table, default_limits: Limits | None, phantom: Phantom,
         radars: list[Radar], origin: Origin) -> Uav:
    ident = t.ident("id")
    radar_id = t.ident("radar")
    radar = next((r for r in radars if r.id == radar_id), None)
    if radar is None:
        raise t.fail("radar", "names no radar (radars: " + ", ".join(r.id for r in radars)
                     + ")", radar_id)
    lim_t = t.table("limits", required=default_limits is None)
    limits = limits_from(lim_t, default_limits) if lim_t is not None else default_limits
    assert limits is not None
    unknown = sorted(set(t.data) - _UAV_KEYS)
    if unknown:  # before the either-or checks, so a misspelt key is named as such
        raise t.fail(unknown[0], "unknown key (expected one of: " + ", ".join(sorted(_UAV_KEYS))
                     + ")")
    lam = los_fraction(t, radar, phantom)
    p = phantom.start
    if t.has("speed") == t.has("speed_ratio"):
        raise t.fail("speed_ratio", "give exactly one of speed_ratio and speed")
    if t.has("speed_ratio"):
        k = t.number("speed_ratio", check=positive, must="> 0")
        key = "speed_ratio"
    else:
        k = t.number("speed", check=positive, must="> 0") / p.speed
        key = "speed"
    lo, hi = k * phantom.limits.speed_min, k * phantom.limits.speed_max
    if lo < limits.speed_min - 1e-9 or hi > limits.speed_max + 1e-9:
        raise t.fail(key, f"maps the phantom's speed band to [{lo:.4g}, {hi:.4g}] m/s, "
                     f"outside the UAV's [{limits.speed_min:g}, {limits.speed_max:g}]",
                     t.data[key])
    alt = t.coordinate("alt") if t.has("alt") else None  # None: on the 3-D line of sight
    home = home_from(t.table("home", required=False), origin)
    t.done()
    return Uav(ident, radar_id, lam, k, alt, limits, home)


_UAV_KEYS = frozenset(("id", "radar", "limits", "los_fraction", "x", "y", "speed_ratio",
                       "speed", "alt", "home"))


def home_from(t: Table | None, origin: Origin) -> tuple[float, float, float] | None:
    """A UAV's home: ``x``/``y`` (ENU m) or ``lat``/``lon`` (degrees); ``alt`` m above
    the origin (default 0, the origin's ground)."""
    if t is None:
        return None
    if (t.has("x") or t.has("y")) and (t.has("lat") or t.has("lon")):
        raise t.fail("lat", "give either x and y or lat and lon, not both")
    alt = t.coordinate("alt", 0.0)
    if t.has("lat") or t.has("lon"):
        lat = t.number("lat", check=lambda v: -90.0 <= v <= 90.0, must="in [-90, 90] degrees")
        lon = t.number("lon", check=lambda v: -180.0 <= v <= 180.0,
                       must="in [-180, 180] degrees")
        x, y, _ = Geodetic(origin.lat, origin.lon, origin.alt).to_enu(lat, lon, origin.alt)
    else:
        x, y = t.coordinate("x"), t.coordinate("y")
    t.done()
    return (float(x), float(y), alt)


def launch(t: Table | None) -> Launch:
    d = Launch()
    if t is None:
        return d
    launch = Launch(
        start=t.string("start", d.start, START_MODES),
        takeoff_alt=t.number("takeoff_alt", d.takeoff_alt, check=lambda v: 5.0 <= v <= 5000.0,
                             must="in [5, 5000] m"),
        home_distance=t.number("home_distance", d.home_distance,
                               check=lambda v: 0.0 <= v <= 1e5, must="in [0, 100000] m"),
        run_in=t.number("run_in", d.run_in, check=lambda v: 0.0 <= v <= 600.0,
                        must="in [0, 600] s"),
        end=t.string("end", d.end, END_MODES),
        ready_timeout=t.number("ready_timeout", d.ready_timeout,
                               check=lambda v: 1.0 <= v <= 3600.0, must="in [1, 3600] s"),
        no_go=t.string("no_go", d.no_go, NO_GO_CHOICES),
        hold_timeout=t.number("hold_timeout", d.hold_timeout,
                              check=lambda v: 10.0 <= v <= 7200.0, must="in [10, 7200] s"),
    )
    if launch.no_go == "hold" and launch.start != "ground":
        raise t.fail("no_go", 'hold needs launch.start = "ground" (an air start has no '
                     "holding point: abort or graded)", launch.no_go)
    t.done()
    return launch


def team(t: Table | None) -> Team:
    d = Team()
    if t is None:
        return d
    out = Team(on_agent_lost=t.string("on_agent_lost", d.on_agent_lost, AGENT_LOST_CHOICES))
    t.done()
    return out


def los_fraction(t: Table, radar: Radar, phantom: Phantom) -> float:
    p = phantom.start
    if t.has("los_fraction") and (t.has("x") or t.has("y")):
        raise t.fail("los_fraction", "give either los_fraction or x and y, not both")
    if not (t.has("x") or t.has("y")):
        return t.number("los_fraction", check=lambda v: 0.0 < v < 1.0, must="in (0, 1)")
    x, y = t.coordinate("x"), t.coordinate("y")
    los = np.array([p.x - radar.x, p.y - radar.y])
    rel = np.array([x - radar.x, y - radar.y])
    length = float(np.hypot(*los))
    off = abs(los[0] * rel[1] - los[1] * rel[0]) / length
    if off > LOS_TOLERANCE:
        raise t.fail("x", f"is {off:.1f} m off the line of sight from radar {radar.id} to "
                     f"the phantom (tolerance {LOS_TOLERANCE:g} m)", x)
    lam = float(rel @ los) / length**2
    if not 0.0 < lam < 1.0:
        raise t.fail("x", f"lies at r/R = {lam:.3g}, not between the radar and the phantom", x)
    return lam


def engagement(top: Table, radars: list[Radar], uavs: list[Uav],
                tables: list[Table]) -> None:
    by_radar: dict[str, int] = {}
    for i, u in enumerate(uavs):
        if u.radar in by_radar:
            raise tables[i].fail("radar", f"is already engaged by {uavs[by_radar[u.radar]].id}"
                                 " (one UAV per radar)", u.radar)
        by_radar[u.radar] = i
    for i, r in enumerate(radars):
        if r.id not in by_radar:
            raise MissionError(top.file, f"radars[{i}].id", "is engaged by no UAV", r.id, True)


def link(t: Table | None) -> Link:
    d = Link()
    if t is None:
        return d
    link = Link(
        profile=t.string("profile", d.profile, ("generic", "px4", "ardupilot")),
        setpoint_rate=t.number("setpoint_rate", d.setpoint_rate, check=lambda v: v >= 2.0,
                               must=">= 2 Hz"),
        gcs_sysid=t.integer("gcs_sysid", d.gcs_sysid, lambda v: 1 <= v <= 255, "in [1, 255]"),
        signing_key=t.string("signing_key", "", max_len=1024) or None,
        guidance=guidance(t.table("guidance", required=False)),
    )
    t.done()
    return link


_GAIN_RANGES = {  # [link.guidance] keys: (low, high, unit), exclusive of 0
    "omega": (0.0, 2.0, "rad/s"), "zeta": (0.0, 3.0, ""), "k_x": (0.0, 2.0, "1/s"),
    "speed_authority": (0.0, 1.0, ""), "lead": (0.0, 5.0, "s")}


def guidance(t: Table | None) -> Guidance:
    d = Guidance()
    if t is None:
        return d
    values = {}
    for name, (lo, hi, unit) in _GAIN_RANGES.items():
        def within(v: float, lo: float = lo, hi: float = hi) -> bool:
            return lo < v <= hi
        values[name] = t.number(name, getattr(d.gains, name), check=within,
                                must=f"in ({lo:g}, {hi:g}] {unit}".rstrip())
    g = Guidance(TrackingGains(**values),
                 t.number("bank_max", d.bank_max, check=lambda v: 5.0 <= v <= 80.0,
                          must="in [5, 80] deg"))
    t.done()
    return g


def settings(t: Table | None) -> Settings:
    if t is None:
        return Settings()
    d = Settings()
    g = t.table("gains", required=False)
    gains = Gains()
    if g is not None:
        gains = Gains(**{name: g.number(name, getattr(gains, name), check=positive, must="> 0")
                         for name in ("k_w", "k_beta", "k_v", "k_wi")})
        g.done()
    s = Settings(
        dt=t.number("dt", d.dt, check=lambda v: 0.01 <= v <= 60.0, must="in [0.01, 60] s"),
        samples=t.integer("samples", d.samples, lambda v: 10 <= v <= 1000, "in [10, 1000]"),
        heading_threshold=t.number("heading_threshold", d.heading_threshold,
                                   check=lambda v: 0.0 < v <= math.pi, must="in (0, pi] rad"),
        goal_radius=t.number("goal_radius", d.goal_radius, check=positive, must="> 0 m"),
        max_time=t.number("max_time", d.max_time, check=lambda v: 0.0 < v <= 86400.0,
                          must="in (0, 86400] s"),
        vote=t.string("vote", d.vote, ("binary", "graded")),
        ladder_depth=t.integer("ladder_depth", d.ladder_depth, lambda v: 1 <= v <= 30,
                               "in [1, 30]"),
        gains=gains,
    )
    t.done()
    if s.max_time / s.dt * s.samples > MAX_OUTPUT_SAMPLES:
        raise t.fail("max_time", f"makes a plan of {s.max_time / s.dt * s.samples:.3g} "
                     f"samples (max_time / dt * samples; at most {MAX_OUTPUT_SAMPLES:g})",
                     s.max_time)
    return s


MAX_SEPARATION = 10_000.0  # m: separation_min at most this


def safety(t: Table | None, origin: Origin) -> Envelope:
    """``[safety]``: ``separation_min`` (m, 3-D, between any two UAVs), ``alt_min`` and
    ``alt_max`` (m above the origin), and an optional ``[safety.fence]``: an inclusion
    polygon (``points``, ENU m, or ``latlon``, degrees) and ``[[safety.fence.exclude]]``
    areas, each a polygon the same way or a circle (``x``, ``y``, ``radius``)."""
    if t is None:
        return Envelope()
    sep = t.number("separation_min", 0.0, check=lambda v: 0.0 <= v <= MAX_SEPARATION,
                   must=f"in [0, {MAX_SEPARATION:g}] m")
    band = dict(check=lambda v: abs(v) <= 1e5, must="within 100000 m of the origin's altitude")
    lo = t.number("alt_min", required=False, **band)  # type: ignore[arg-type]
    hi = t.number("alt_max", required=False, **band)  # type: ignore[arg-type]
    if lo is not None and hi is not None and hi <= lo:
        raise t.fail("alt_max", f"must exceed alt_min ({lo:g} m)", hi)
    fence = t.table("fence", required=False)
    inclusion: tuple = ()
    exclusions: list = []
    circles: list = []
    if fence is not None:
        if fence.has("points") or fence.has("latlon"):
            inclusion = _polygon(fence, origin)
        if fence.has("exclude"):
            for ex in fence.tables("exclude"):
                if ex.has("radius"):
                    circles.append((ex.coordinate("x"), ex.coordinate("y"),
                                    ex.number("radius", check=lambda v: 0.0 < v <= 1e6,
                                              must="in (0, 1000000] m")))
                else:
                    exclusions.append(_polygon(ex, origin))
                ex.done()
        fence.done()
        if not (inclusion or exclusions or circles):
            raise fence.fail("points", "missing: a fence is a polygon (points or latlon), "
                             "exclusion areas ([[safety.fence.exclude]]), or both")
    t.done()
    return Envelope(float(sep or 0.0), lo, hi, inclusion, tuple(exclusions), tuple(circles))


def _polygon(t: Table, origin: Origin) -> tuple[tuple[float, float], ...]:
    """A polygon: ``points`` (ENU m) or ``latlon`` (degrees), not both; no two
    consecutive vertices the same and a non-zero area."""
    if t.has("points") and t.has("latlon"):
        raise t.fail("latlon", "give either points or latlon, not both")
    if t.has("latlon"):
        geo = Geodetic(origin.lat, origin.lon, origin.alt)
        ll = t.points("latlon", lambda a, b: -90.0 <= a <= 90.0 and -180.0 <= b <= 180.0,
                      "[lat, lon] in degrees")
        pts: list[tuple[float, float]] = []
        for a, b in ll:
            e, n, _ = geo.to_enu(a, b, origin.alt)
            pts.append((float(e), float(n)))
        name = "latlon"
    else:
        pts = t.points("points", lambda a, b: max(abs(a), abs(b)) <= MAX_COORDINATE,
                       f"[x, y] within {MAX_COORDINATE:g} m of the origin")
        name = "points"
    p = np.asarray(pts)
    area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
    if abs(area) < 1.0:
        raise t.fail(name, "encloses no area (its points are in a line or repeated)")
    return tuple((float(a), float(b)) for a, b in pts)
