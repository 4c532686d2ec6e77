"""The ``phantom`` command line."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from mission import scenarios
from mission.errors import MissionError
from mission.loader import load

EXIT_OK, EXIT_NOT_REACHED, EXIT_ERROR = 0, 1, 2


class CliError(Exception):
    """A usage problem found after parsing (one line, exit status 2)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="phantom", description="Cooperative multi-UAV phantom-track planner "
        "(Maithripala & Jayasuriya). MISSION is a TOML file or a built-in scenario name.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    c = sub.add_parser("check", help="validate a mission file and say what it holds")
    c.add_argument("mission", metavar="MISSION")
    pl = sub.add_parser("plan", help="plan a mission and write the plan as MCAP")
    pl.add_argument("mission", metavar="MISSION")
    pl.add_argument("--out", metavar="FILE.mcap",
                    help="output file (default: runs/<mission>-<timestamp>-plan.mcap)")
    pl.add_argument("--vote", choices=("binary", "graded"),
                    help="override the mission's vote policy")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    sc = sub.add_parser("scenario", help="built-in scenario tools")
    scs = sc.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = scs.add_parser("show", help="print a built-in scenario as an editable file")
    show.add_argument("name", metavar="NAME")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from logs.errors import LogError
    from planner.errors import PlannerError

    try:
        return _COMMANDS[args.command](args)
    except (MissionError, PlannerError, LogError, CliError) as exc:
        print(f"phantom: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("phantom: interrupted", file=sys.stderr)
        return 130


def _check(args: argparse.Namespace) -> int:
    m = load(args.mission)
    print(f"{m.source}: ok: mission {m.name!r}, {len(m.radars)} radars, {len(m.uavs)} UAVs, "
          f"{len(m.phantom.waypoints)} waypoint(s), vote {m.settings.vote}, "
          f"dt {m.settings.dt:g} s")
    return EXIT_OK


def _scenarios(args: argparse.Namespace) -> int:
    for name in scenarios.names():
        print(f"{name:10s} {scenarios.description(name)}")
    return EXIT_OK


def _scenario(args: argparse.Namespace) -> int:
    try:
        sys.stdout.write(scenarios.text(args.name))
    except KeyError:
        raise CliError(f"no built-in scenario {args.name!r} (built-ins: "
                       + ", ".join(scenarios.names()) + ")") from None
    return EXIT_OK


def default_run_path(name: str, kind: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{name}-{stamp}-{kind}.mcap"


def _plan(args: argparse.Namespace) -> int:
    import dataclasses

    import planner
    from logs.recorder import Recorder
    from logs.topics import write_plan
    from planner import kernel

    m = load(args.mission)
    if args.vote:
        m = dataclasses.replace(m, settings=dataclasses.replace(m.settings, vote=args.vote))
    out = Path(args.out) if args.out else default_run_path(m.name, "plan")
    if out.exists() and out.is_dir():
        raise CliError(f"{out}: is a directory")
    problem = m.problem()
    kernel.warm()
    t0 = time.perf_counter()
    result = planner.plan(problem)
    wall = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    with Recorder(partial) as rec:
        write_plan(rec, m.to_dict(), result)
    os.replace(partial, out)
    _summary(m, result, wall, out, rec.count)
    stop = result.stop
    if stop is not None and stop.kind == "infeasible":
        print(f"phantom: error: {m.source}: {stop.message}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK if stop is not None and stop.kind == "reached" else EXIT_NOT_REACHED


def _summary(m, result, wall: float, out: Path, count: int) -> None:
    counts = result.counts()
    n_h = len(result.decisions)
    span = result.t_end
    rate = f", {span / wall:,.0f}x real time" if wall > 0 and span > 0 else ""
    parts = f"goal {counts['goal']}, feasible {counts['feasible']}"
    if m.settings.vote == "graded":
        parts += f", partial {counts['partial']}"
    print(f"mission {m.name!r}: {len(m.uavs)} UAVs, vote {m.settings.vote}, "
          f"dt {m.settings.dt:g} s")
    print(f"horizons: {n_h} ({parts}); planned {span:.1f} s in {wall:.3f} s{rate}")
    print(f"stop: {result.stop.message if result.stop else 'none'}")
    if result.horizons:
        print(f"largest line-of-sight deviation: {result.los_deviation():.3g} m")
        tight = ", ".join(f"{v} {lim} {round(mar, 3) + 0.0:.3f}"
                          for v, (lim, mar) in result.tightest().items())
        print(f"tightest limit margin (0 = on the bound): {tight}")
    print(f"wrote {out} ({count} messages)")


_COMMANDS = {"check": _check, "plan": _plan, "scenarios": _scenarios, "scenario": _scenario}


if __name__ == "__main__":
    raise SystemExit(main())
