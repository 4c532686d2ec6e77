"""Mission files (TOML) to a validated :class:`~mission.model.Mission`, in one pass.

Every rejection is a :class:`MissionError` naming the file, the key path and the value.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mission import scenarios
from mission.errors import MissionError, shown
from mission.model import (
    END_MODES,
    START_MODES,
    Guidance,
    Launch,
    Link,
    Mission,
    Origin,
    Phantom,
    Radar,
    Uav,
)
from planner.controllers import uav_turn_rate_target
from planner.errors import NoInitialHeading
from planner.geodesy import Geodetic
from planner.guidance import TrackingGains
from planner.initial import heading_root_argument, initial_state
from planner.limits import LimitFailure, quantities
from planner.model import Gains, Limits, PhantomStart, Settings

# A UAV given by position must lie this close (m) to its radar-phantom line.
LOS_TOLERANCE = 1.0
MAX_FILE_CHARS = 1_000_000
MAX_COORDINATE = 1e7  # m: positions and altitudes within this of the origin
MAX_LIMIT = 1e6  # every limit (m/s, m/s^2, rad/s, m) below this
ID_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,32}")
MAX_OUTPUT_SAMPLES = 2_000_000  # max_time / dt * samples: the plan's size
_MISSING = object()


class _Table:
    """One TOML table being read: typed getters, then :meth:`done` rejects leftovers."""

    def __init__(self, data: object, path: str, file: str) -> None:
        self.file, self.path = file, path
        if not isinstance(data, dict):
            raise MissionError(file, path or "(top level)", "must be a table", data, True)
        self.data: dict = data
        self.seen: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, reason: str, value: object = _MISSING) -> MissionError:
        return MissionError(self.file, self.key(name), reason, None if value is _MISSING
                            else value, value is not _MISSING)

    def _get(self, name: str, required: bool) -> object:
        self.seen.add(name)
        if name not in self.data:
            if required:
                raise self.fail(name, "missing")
            return _MISSING
        return self.data[name]

    def has(self, name: str) -> bool:
        return name in self.data

    def number(self, name: str, default: float | None = None, *, required: bool = True,
               check: Callable[[float], bool] | None = None, must: str = "") -> float | None:
        raw = self._get(name, required and default is None)
        if raw is _MISSING:
            return default
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise self.fail(name, "must be a number", raw)
        try:
            value = float(raw)
        except OverflowError:
            raise self.fail(name, "must be finite", raw) from None
        if not math.isfinite(value):
            raise self.fail(name, "must be finite", raw)
        if check is not None and not check(value):
            raise self.fail(name, f"must be {must}", raw)
        return value

    def coordinate(self, name: str, default: float | None = None) -> float:
        """A position or altitude (m): finite and within ``MAX_COORDINATE`` of the origin
        (a mission spans a region, not the solar system)."""
        value = self.number(name, default, check=lambda v: abs(v) <= MAX_COORDINATE,
                            must=f"within {MAX_COORDINATE:g} m of the origin")
        assert value is not None
        return value

    def integer(self, name: str, default: int, check: Callable[[int], bool], must: str) -> int:
        raw = self._get(name, False)
        if raw is _MISSING:
            return default
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise self.fail(name, "must be an integer", raw)
        if not check(raw):
            raise self.fail(name, f"must be {must}", raw)
        return raw

    def string(self, name: str, default: str | None = None,
               choices: tuple[str, ...] | None = None, max_len: int = 200) -> str:
        raw = self._get(name, default is None)
        if raw is _MISSING:
            return default  # type: ignore[return-value]
        if not isinstance(raw, str) or not raw:
            raise self.fail(name, "must be a non-empty string", raw)
        if len(raw) > max_len:
            raise self.fail(name, f"must be at most {max_len} characters", raw)
        if choices is not None and raw not in choices:
            raise self.fail(name, "must be one of " + ", ".join(choices), raw)
        return raw

    def ident(self, name: str) -> str:
        """An id: 1-32 letters, digits, ``_``, ``-`` or ``.`` (it names topics and
        lines)."""
        raw = self.string(name, max_len=32)
        if not ID_PATTERN.fullmatch(raw):
            raise self.fail(name, "must be letters, digits, '_', '-' or '.'", raw)
        return raw

    def table(self, name: str, required: bool = True) -> _Table | None:
        raw = self._get(name, required)
        return None if raw is _MISSING else _Table(raw, self.key(name), self.file)

    def tables(self, name: str) -> list[_Table]:
        raw = self._get(name, True)
        if not isinstance(raw, list) or not raw:
            raise self.fail(name, "must be a non-empty array of tables", raw)
        return [_Table(item, f"{self.key(name)}[{i}]", self.file) for i, item in enumerate(raw)]

    def done(self) -> None:
        extra = sorted(set(self.data) - self.seen)
        if extra:
            raise self.fail(extra[0], "unknown key (expected one of: "
                            + ", ".join(sorted(self.seen)) + ")")


def _positive(v: float) -> bool:
    return v > 0.0


def _limits(t: _Table, base: Limits | None = None) -> Limits:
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


_REQUIRED_LIMITS = ("speed_min", "speed_max", "force_max", "torque_max")


def load(source: str | Path) -> Mission:
    """Load a mission file, or a built-in scenario by name (see :mod:`mission.scenarios`)."""
    text, label = read_source(source)
    return parse(text, label)


def read_source(source: str | Path) -> tuple[str, str]:
    path = Path(source)
    try:
        is_file = path.is_file()
    except OSError as exc:  # a name too long, and the like
        raise MissionError(shown(str(source)), None, f"cannot read: {exc.strerror}") from None
    if is_file:
        try:
            return path.read_text(encoding="utf-8"), str(path)
        except (OSError, UnicodeDecodeError) as exc:
            raise MissionError(str(path), None, f"cannot read: {exc}") from None
    name = str(source)
    if name in scenarios.names():
        return scenarios.text(name), f"<scenario {name}>"
    reason = ("is a directory" if path.is_dir() else
              "no such file or built-in scenario (built-ins: "
              + ", ".join(scenarios.names()) + ")")
    raise MissionError(name, None, reason)


def parse(text: str, file: str) -> Mission:
    """Validate a mission given as TOML text; ``file`` names it in errors."""
    if len(text) > MAX_FILE_CHARS:
        raise MissionError(file, None, f"too large ({len(text)} characters; a mission is "
                           f"at most {MAX_FILE_CHARS})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(file, None, f"invalid TOML: {exc}") from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise MissionError(file, None, f"invalid TOML: {exc}") from None
    except RecursionError:
        raise MissionError(file, None, "invalid TOML: nested too deeply") from None
    return parse_data(data, file)


def parse_data(data: dict, file: str) -> Mission:
    """Validate a mission given as TOML data (a sweep's variants are edited data)."""
    top = _Table(data, "", file)
    name = top.string("name", Path(file).stem)
    top.string("description", "", max_len=10_000)

    o = top.table("origin")
    origin = Origin(
        lat=o.number("lat", check=lambda v: -90.0 <= v <= 90.0, must="in [-90, 90] degrees"),
        lon=o.number("lon", check=lambda v: -180.0 <= v <= 180.0, must="in [-180, 180] degrees"),
        alt=o.number("alt", 0.0, check=lambda v: -1000.0 <= v <= 1e5,
                     must="in [-1000, 100000] m"))
    o.done()

    radars = []
    for t in top.tables("radars"):
        radars.append(Radar(
            t.ident("id"), t.coordinate("x"), t.coordinate("y"), t.coordinate("alt", 0.0),
            t.number("range_cell", required=False, check=lambda v: 0.0 < v <= 1e5,
                     must="in (0, 100000] m"),
            t.number("beam_width", required=False, check=lambda v: 0.0 < v <= 90.0,
                     must="in (0, 90] degrees")))
        t.done()
    _unique(top, "radars", [r.id for r in radars])

    phantom = _phantom(top.table("phantom"))
    for i, r in enumerate(radars):
        if math.hypot(r.x - phantom.start.x, r.y - phantom.start.y) < 1.0:
            raise MissionError(file, f"radars[{i}].x", "is at the phantom's start: no line "
                               "of sight", r.x, True)
    default_uav_limits = None
    ul = top.table("uav_limits", required=False)
    if ul is not None:
        default_uav_limits = _limits(ul)
    uav_tables = top.tables("uavs")
    uavs = [_uav(t, default_uav_limits, phantom, radars, origin) for t in uav_tables]
    _unique(top, "uavs", [u.id for u in uavs])
    _engagement(top, radars, uavs, uav_tables)
    settings = _settings(top.table("planner", required=False))
    link = _link(top.table("link", required=False))
    launch = _launch(top.table("launch", required=False))
    wind, layers = _wind(top.table("wind", required=False))
    top.done()
    mission = Mission(name, file, origin, tuple(radars), phantom, tuple(uavs), settings, link,
                      launch, wind, layers)
    _initial_feasibility(mission, uav_tables)
    _initial_airspeeds(mission, "wind")
    return mission


MAX_WIND = 100.0  # m/s, either component


def _wind(t: _Table | None) -> tuple[tuple[float, float], tuple]:
    """``[wind]``: ``east``, ``north`` (m/s, the way the air moves; 20, 0 is a westerly),
    and optionally ``[[wind.layers]]``, each ``above`` (m over the origin: from there up to
    the next layer), ``east``, ``north``, in ascending order."""
    if t is None:
        return (0.0, 0.0), ()

    def comp(tab: _Table, name: str) -> float:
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


def with_wind(m: Mission, wind: tuple[float, float], where: str = "--wind") -> Mission:
    """``m`` in another wind (a command line's ``--wind``), checked as the file's would be."""
    if not all(math.isfinite(w) and abs(w) <= MAX_WIND for w in wind):
        raise MissionError(m.source, where, f"each component within +-{MAX_WIND:g} m/s",
                           wind, True)
    m = dataclasses.replace(m, wind=(float(wind[0]), float(wind[1])), wind_layers=())
    _initial_airspeeds(m, where)
    return m


def _initial_airspeeds(m: Mission, where: str) -> None:
    """Reject a UAV whose start airspeed in the mission's wind is outside its band: the
    first limit the planner would report, at t = 0, named here already."""
    if m.wind == (0.0, 0.0) and not m.wind_layers:
        return
    problem = m.problem()
    state = initial_state(problem)
    ys = state[None]
    east, north = problem.wind_at(np.array([m.start_alt(i) for i in range(len(m.uavs))]))
    east, north = np.broadcast_to(east, (len(m.uavs),)), np.broadcast_to(north, (len(m.uavs),))
    q = quantities(ys, np.zeros_like(ys), (east, north))
    for i, u in enumerate(m.uavs):
        a = float(q[0, 0, 1, i])
        lo, hi = u.limits.speed_min, u.limits.speed_max
        here = (float(east[i]), float(north[i]))
        if not lo <= a <= hi:
            fail = LimitFailure(u.id, "speed", 0.0, a, 0.0, lo if a < lo else hi, here)
            raise MissionError(m.source, where, fail.describe(), here, True)


def _unique(top: _Table, key: str, ids: list[str]) -> None:
    seen: set[str] = set()
    for i, ident in enumerate(ids):
        if ident in seen:
            raise MissionError(top.file, f"{key}[{i}].id", "duplicate id", ident, True)
        seen.add(ident)


def _phantom(t: _Table) -> Phantom:
    lim_t = t.table("limits")
    limits = _limits(lim_t)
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


def _uav(t: _Table, default_limits: Limits | None, phantom: Phantom,
         radars: list[Radar], origin: Origin) -> Uav:
    ident = t.ident("id")
    radar_id = t.ident("radar")
    radar = next((r for r in radars if r.id == radar_id), None)
    if radar is None:
        raise t.fail("radar", "names no radar (radars: " + ", ".join(r.id for r in radars)
                     + ")", radar_id)
    lim_t = t.table("limits", required=default_limits is None)
    limits = _limits(lim_t, default_limits) if lim_t is not None else default_limits
    assert limits is not None
    unknown = sorted(set(t.data) - _UAV_KEYS)
    if unknown:  # before the either-or checks, so a misspelt key is named as such
        raise t.fail(unknown[0], "unknown key (expected one of: " + ", ".join(sorted(_UAV_KEYS))
                     + ")")
    lam = _los_fraction(t, radar, phantom)
    p = phantom.start
    if t.has("speed") == t.has("speed_ratio"):
        raise t.fail("speed_ratio", "give exactly one of speed_ratio and speed")
    if t.has("speed_ratio"):
        k = t.number("speed_ratio", check=_positive, must="> 0")
        key = "speed_ratio"
    else:
        k = t.number("speed", check=_positive, must="> 0") / p.speed
        key = "speed"
    lo, hi = k * phantom.limits.speed_min, k * phantom.limits.speed_max
    if lo < limits.speed_min - 1e-9 or hi > limits.speed_max + 1e-9:
        raise t.fail(key, f"maps the phantom's speed band to [{lo:.4g}, {hi:.4g}] m/s, "
                     f"outside the UAV's [{limits.speed_min:g}, {limits.speed_max:g}]",
                     t.data[key])
    alt = t.coordinate("alt") if t.has("alt") else None  # None: on the 3-D line of sight
    home = _home(t.table("home", required=False), origin)
    t.done()
    return Uav(ident, radar_id, lam, k, alt, limits, home)


_UAV_KEYS = frozenset(("id", "radar", "limits", "los_fraction", "x", "y", "speed_ratio",
                       "speed", "alt", "home"))


def _home(t: _Table | None, origin: Origin) -> tuple[float, float, float] | None:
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


def _launch(t: _Table | None) -> Launch:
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
    )
    t.done()
    return launch


def _los_fraction(t: _Table, radar: Radar, phantom: Phantom) -> float:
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


def _engagement(top: _Table, radars: list[Radar], uavs: list[Uav],
                tables: list[_Table]) -> None:
    by_radar: dict[str, int] = {}
    for i, u in enumerate(uavs):
        if u.radar in by_radar:
            raise tables[i].fail("radar", f"is already engaged by {uavs[by_radar[u.radar]].id}"
                                 " (one UAV per radar)", u.radar)
        by_radar[u.radar] = i
    for i, r in enumerate(radars):
        if r.id not in by_radar:
            raise MissionError(top.file, f"radars[{i}].id", "is engaged by no UAV", r.id, True)


def _link(t: _Table | None) -> Link:
    d = Link()
    if t is None:
        return d
    link = Link(
        profile=t.string("profile", d.profile, ("generic", "px4", "ardupilot")),
        setpoint_rate=t.number("setpoint_rate", d.setpoint_rate, check=lambda v: v >= 2.0,
                               must=">= 2 Hz"),
        gcs_sysid=t.integer("gcs_sysid", d.gcs_sysid, lambda v: 1 <= v <= 255, "in [1, 255]"),
        signing_key=t.string("signing_key", "", max_len=1024) or None,
        guidance=_guidance(t.table("guidance", required=False)),
    )
    t.done()
    return link


_GAIN_RANGES = {  # [link.guidance] keys: (low, high, unit), exclusive of 0
    "omega": (0.0, 2.0, "rad/s"), "zeta": (0.0, 3.0, ""), "k_x": (0.0, 2.0, "1/s"),
    "speed_authority": (0.0, 1.0, ""), "lead": (0.0, 5.0, "s")}


def _guidance(t: _Table | None) -> Guidance:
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


def _settings(t: _Table | None) -> Settings:
    if t is None:
        return Settings()
    d = Settings()
    g = t.table("gains", required=False)
    gains = Gains()
    if g is not None:
        gains = Gains(**{name: g.number(name, getattr(gains, name), check=_positive, must="> 0")
                         for name in ("k_w", "k_beta", "k_v", "k_wi")})
        g.done()
    s = Settings(
        dt=t.number("dt", d.dt, check=lambda v: 0.01 <= v <= 60.0, must="in [0.01, 60] s"),
        samples=t.integer("samples", d.samples, lambda v: 10 <= v <= 1000, "in [10, 1000]"),
        heading_threshold=t.number("heading_threshold", d.heading_threshold,
                                   check=lambda v: 0.0 < v <= math.pi, must="in (0, pi] rad"),
        goal_radius=t.number("goal_radius", d.goal_radius, check=_positive, must="> 0 m"),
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


def _initial_feasibility(m: Mission, tables: list[_Table]) -> None:
    """Reject what is infeasible at t = 0: no heading root, or a UAV already over a limit."""
    problem = m.problem()
    p = m.phantom.start
    arg = heading_root_argument(problem.radars, problem.los_fraction, problem.speed_ratio,
                                p.x, p.y, p.heading)
    try:
        state = initial_state(problem)
    except NoInitialHeading as exc:
        i = problem.uav_ids.index(exc.fields["uav"])
        raise tables[i].fail("los_fraction", "no heading keeps the UAV on the line of sight "
                             f"(|r/R / (v_i/v) * sin(th - phi)| = {abs(arg[i]):.3g} >= 1)",
                             m.uavs[i].los_fraction) from None
    wi = uav_turn_rate_target(state, problem.radars.T)
    for i, u in enumerate(m.uavs):
        bound = float(u.limits.turn_bound(state[3, 1, i]))
        if not abs(wi[i]) <= bound:
            raise tables[i].fail("los_fraction", f"needs an initial turn rate of "
                                 f"{wi[i]:.4g} rad/s, over the UAV's bound {bound:.4g}",
                                 u.los_fraction)
