"""Mission files (TOML) to a validated :class:`~mission.model.Mission`, in one pass.

Every rejection is a :class:`MissionError` naming the file, the key path and the value.
The rooms: :mod:`mission.toml_table` (the typed reader), :mod:`mission.sections` (one
reader per section) and :mod:`mission.checks` (the physics at t = 0); this module reads
the source and puts the sections together.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from mission import checks, scenarios, sections
from mission.errors import MissionError, shown
from mission.model import Mission
from mission.sections import MAX_WIND
from mission.toml_table import Table

MAX_FILE_CHARS = 1_000_000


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
    top = Table(data, "", file)
    name = top.string("name", Path(file).stem)
    top.string("description", "", max_len=10_000)
    origin = sections.origin(top.table("origin"))
    radars = sections.radars(top)
    phantom = sections.phantom(top.table("phantom"))
    for i, r in enumerate(radars):
        if math.hypot(r.x - phantom.start.x, r.y - phantom.start.y) < 1.0:
            raise MissionError(file, f"radars[{i}].x", "is at the phantom's start: no line "
                               "of sight", r.x, True)
    default_uav_limits = None
    ul = top.table("uav_limits", required=False)
    if ul is not None:
        default_uav_limits = sections.limits_from(ul)
    uav_tables = top.tables("uavs")
    uavs = [sections.uav(t, default_uav_limits, phantom, radars, origin) for t in uav_tables]
    sections.unique(top, "uavs", [u.id for u in uavs])
    sections.engagement(top, radars, uavs, uav_tables)
    settings = sections.settings(top.table("planner", required=False))
    link = sections.link(top.table("link", required=False))
    launch = sections.launch(top.table("launch", required=False))
    wind, layers = sections.wind(top.table("wind", required=False))
    safety = sections.safety(top.table("safety", required=False), origin)
    team = sections.team(top.table("team", required=False))
    top.done()
    mission = Mission(name, file, origin, tuple(radars), phantom, tuple(uavs), settings, link,
                      launch, wind, layers, safety, team)
    checks.initial_feasibility(mission, uav_tables)
    checks.initial_airspeeds(mission, "wind")
    return mission


def with_wind(m: Mission, wind: tuple[float, float], where: str = "--wind",
              feasible: bool = True) -> Mission:
    """``m`` in another wind (a command line's ``--wind``), checked as the file's would be
    (``feasible``: its start states flyable in it, as a plan needs)."""
    if not all(math.isfinite(w) and abs(w) <= MAX_WIND for w in wind):
        raise MissionError(m.source, where, f"each component within +-{MAX_WIND:g} m/s",
                           wind, True)
    m = dataclasses.replace(m, wind=(float(wind[0]), float(wind[1])), wind_layers=())
    if feasible:
        checks.initial_airspeeds(m, where)
    return m
