"""Planning without vehicles: check, plan, sweep, design, scenarios."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from mission import scenarios
from mission.cli.common import (
    EXIT_ERROR,
    EXIT_NOT_REACHED,
    EXIT_OK,
    CliError,
    Progress,
    _error,
    _make_parent,
    _mission,
    _wind_arg,
    default_run_path,
)
from mission.loader import load


def _check(args: argparse.Namespace) -> int:
    m = _mission(args)
    if m.safety.active:  # the envelope is kept over the whole plan: plan it
        import planner
        from mission.safety import planned
        from planner import kernel

        kernel.warm()
        safe = planned(m, planner.plan(m.problem()))
        breach = safe.breach()
        if breach is not None:
            _error(f"{m.source}: {breach}")
            return EXIT_ERROR
    print(f"{m.source}: ok: mission {m.name!r}, {len(m.radars)} radars, {len(m.uavs)} UAVs, "
          f"{len(m.phantom.waypoints)} waypoint(s), vote {m.settings.vote}, "
          f"dt {m.settings.dt:g} s" + (f", wind ({m.wind[0]:g}, {m.wind[1]:g}) m/s"
                                       if m.wind != (0.0, 0.0) else ""))
    if m.safety.active:
        for line in safe.lines():
            print(line)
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

def _plan(args: argparse.Namespace) -> int:
    import dataclasses

    import planner
    from logs.errors import LogError
    from logs.recorder import Recorder
    from logs.topics import write_plan
    from planner import kernel
    from planner.geodesy import Geodetic

    m = _mission(args)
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
    from mission.safety import planned

    safe = planned(m, result)
    breach = safe.breach()
    if breach is not None:  # refused: no plan file
        _error(f"{m.source}: {breach}")
        return EXIT_ERROR
    _make_parent(out)
    partial = out.with_name(out.name + ".partial")
    o = m.origin
    try:
        with Recorder(partial) as rec:
            write_plan(rec, m.to_dict(), result, Geodetic(o.lat, o.lon, o.alt))
        os.replace(partial, out)
    except (LogError, OSError) as exc:
        partial.unlink(missing_ok=True)  # a plan is whole or not there
        if isinstance(exc, LogError):
            raise
        raise CliError(f"{out}: cannot write: {exc.strerror or exc}") from None
    _summary(m, result, wall, out, rec.count)
    for line in safe.lines():
        print(line)
    if args.verify and result.horizons:
        from planner.verify import verify

        print(verify(result).line())
    stop = result.stop
    if stop is not None and stop.kind == "infeasible":
        _error(f"{m.source}: {stop.message}")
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

def _sweep(args: argparse.Namespace) -> int:
    from mission import sweep
    from mission.loader import read_source

    variations = []
    try:
        variations = [sweep.variation(v) for v in args.vary]
    except sweep.SweepError as exc:
        raise CliError(str(exc)) from None
    if not 1 <= args.samples <= 1_000_000:
        raise CliError(f"--samples {args.samples}: must be in 1..1000000")
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise CliError(f"--workers {args.workers}: must be in 1..1024")
    if not (math.isfinite(args.noise) and 0.0 <= args.noise <= 1000.0):
        raise CliError(f"--noise {args.noise:g}: must be in 0..1000 m")
    if args.noise and not args.fly:
        raise CliError("--noise: only with --fly")
    text, file = read_source(args.mission)
    load(args.mission)  # the base mission itself must be valid
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"{out}: not a folder")
    existing = list(out.glob("part-*.parquet")) if out.is_dir() else []
    if existing and not args.resume:
        raise CliError(f"{out}: holds a sweep already (--resume to go on with it)")
    out.mkdir(parents=True, exist_ok=True)
    cases = list(enumerate(sweep.design(variations, args.samples, args.design, args.seed)))
    done = sweep.done_cases(out) if args.resume else set()
    todo = [c for c in cases if c[0] not in done]
    print(f"sweep {file}: {len(cases)} cases ({len(done)} done before), "
          f"{len(variations)} varied keys, on " + (args.scheduler or
                                                 f"{args.workers or os.cpu_count()} local workers"))
    bar = Progress(f"sweep {len(todo)} cases", total=len(todo), unit="cases")
    finished = [0]
    t0 = time.perf_counter()

    def progress(n: int) -> None:
        finished[0] += n
        bar(finished[0] / max(len(todo), 1))

    try:
        sweep.run(text, file, todo, out, args.workers, args.scheduler, progress, args.fly,
                  args.noise, args.seed)
    except OSError as exc:
        raise CliError(f"--scheduler {args.scheduler}: {exc}") from None
    finally:
        bar.done()
    wall = time.perf_counter() - t0
    table = sweep.read(out)
    rows = table.to_pylist() if table is not None else []
    by: dict[str, int] = {}
    for r in rows:
        by[r["outcome"]] = by.get(r["outcome"], 0) + 1
    feasible = by.get("reached", 0)
    rate = f", {len(todo) / wall:,.0f} cases/s" if wall > 0 and todo else ""
    print(f"{'planned and flew' if args.fly else 'planned'} {len(todo)} cases in "
          f"{wall:.1f} s{rate}")
    print("outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(by.items())))
    print(f"feasible (reached the last waypoint): {feasible} of {len(rows)} "
          f"({100 * feasible / max(len(rows), 1):.1f} %)")
    classes: dict[str, int] = {}
    for r in rows:
        if r.get("failure_class"):
            classes[r["failure_class"]] = classes.get(r["failure_class"], 0) + 1
    if classes:
        print("first failures: " + ", ".join(
            f"{k} {v}" for k, v in sorted(classes.items(), key=lambda kv: -kv[1])[:8]))
    flown = [r for r in rows if r.get("tracking") is not None
             and math.isfinite(r["tracking"])]
    if flown:
        track = sorted(r["tracking"] for r in flown)
        coh = sorted(r["coherence"] for r in flown)
        print(f"flown {len(flown)}: max tracking error median {track[len(track) // 2]:.2f} m, "
              f"worst {track[-1]:.2f} m; max coherence spread median "
              f"{coh[len(coh) // 2]:.2f} m, worst {coh[-1]:.2f} m")
    from logs.sweep_report import render

    figures = render(rows, out, file)
    print(f"wrote {out} ({len(list(out.glob('part-*.parquet')))} parts, {len(figures)} "
          f"figures, {out / 'index.html'})")
    return EXIT_OK

def _design(args: argparse.Namespace) -> int:
    from mission.design import design, rewrite
    from mission.loader import read_source

    if not 10 <= args.evals <= 100_000:
        raise CliError(f"--evals {args.evals}: must be in 10..100000")
    text, file = read_source(args.mission)
    m = load(args.mission)
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise CliError(f"{out}: is a directory")
    t0 = time.perf_counter()
    before, after = design(m, args.objective, args.evals)
    new = rewrite(text, file, after)
    _make_parent(out)
    try:
        out.write_text(new, encoding="utf-8")
    except OSError as exc:
        raise CliError(f"{out}: cannot write: {exc.strerror or exc}") from None

    def line(o) -> str:
        goal = f"{o.t_goal:.1f} s" if math.isfinite(o.t_goal) else "not reached"
        return (f"smallest UAV margin {o.margin:.3f}, goal {goal}; los_fraction "
                + ", ".join(f"{v:.4f}" for v in o.los_fraction) + "; speed_ratio "
                + ", ".join(f"{v:.4f}" for v in o.speed_ratio))

    print(f"design {file} ({args.objective}), {after.evaluations} plans in "
          f"{time.perf_counter() - t0:.1f} s")
    print("before: " + line(before))
    print("after:  " + line(after))
    print(f"wrote {out}")
    return EXIT_OK


def add_plan_parsers(sub) -> None:
    """check and plan."""
    c = sub.add_parser("check", help="validate a mission file and say what it holds")
    c.add_argument("mission", metavar="MISSION")
    _wind_arg(c)
    pl = sub.add_parser("plan", help="plan a mission and write the plan as MCAP")
    pl.add_argument("mission", metavar="MISSION")
    pl.add_argument("--out", metavar="FILE.mcap",
                    help="output file (default: runs/<mission>-<timestamp>-plan.mcap)")
    pl.add_argument("--vote", choices=("binary", "graded"),
                    help="override the mission's vote policy")
    _wind_arg(pl)
    pl.add_argument("--verify", action="store_true",
                    help="integrate the plan's closed loop again with scipy's DOP853 (events "
                         "at every switch) and report the largest difference")


def add_batch_parsers(sub) -> None:
    """sweep, design, scenarios and scenario."""
    sw = sub.add_parser("sweep", help="plan many variants of a mission in parallel (Dask) "
                        "and write one Parquet row per case")
    sw.add_argument("mission", metavar="MISSION")
    sw.add_argument("--vary", action="append", required=True, metavar="KEY=SPEC",
                    help="a mission key path (phantom.heading, uavs[1].los_fraction, "
                         "wind.east) and its values: start:stop:step, a,b,c, uniform(a,b) "
                         "or normal(m,s); repeatable (grids combine, random keys are drawn "
                         "together)")
    sw.add_argument("--samples", type=int, default=64, metavar="N",
                    help="points of the random design (default 64)")
    sw.add_argument("--design", choices=("lhs", "sobol"), default="lhs",
                    help="random design: Latin hypercube or scrambled Sobol (default lhs)")
    sw.add_argument("--seed", type=int, default=0)
    sw.add_argument("--fly", action="store_true",
                    help="also fly each plan in-process against the simulator's vehicle "
                         "model (the mission's wind; no sockets): tracking and coherence")
    sw.add_argument("--noise", type=float, default=0.0, metavar="M",
                    help="with --fly: reported-position noise, m (1 sigma; default 0)")
    how = sw.add_mutually_exclusive_group()
    how.add_argument("--workers", type=int, metavar="N",
                     help="a local Dask cluster of N processes (default: one per core)")
    how.add_argument("--scheduler", metavar="ADDRESS",
                     help="an existing Dask cluster, e.g. tcp://127.0.0.1:8786")
    sw.add_argument("--out", required=True, metavar="DIR",
                    help="folder for part-*.parquet (created if missing)")
    sw.add_argument("--resume", action="store_true",
                    help="skip the cases DIR already holds (a killed sweep goes on)")
    dg = sub.add_parser("design", help="choose each UAV's los_fraction and speed_ratio for a "
                        "wider margin (or a shorter time) and write the improved mission")
    dg.add_argument("mission", metavar="MISSION")
    dg.add_argument("--objective", choices=("margin", "time"), default="margin",
                    help="widen the smallest UAV limit margin (default), or reach the goal "
                         "soonest with every limit kept")
    dg.add_argument("--evals", type=int, default=400, metavar="N",
                    help="plans the search may make (default 400)")
    dg.add_argument("--out", required=True, metavar="BETTER.toml")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    sc = sub.add_parser("scenario", help="built-in scenario tools")
    scs = sc.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = scs.add_parser("show", help="print a built-in scenario as an editable file")
    show.add_argument("name", metavar="NAME")


COMMANDS = {"check": _check, "plan": _plan, "sweep": _sweep, "design": _design,
            "scenarios": _scenarios, "scenario": _scenario}
