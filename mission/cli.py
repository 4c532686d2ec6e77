"""The ``phantom`` command line."""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import time
import warnings
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from mission import scenarios
from mission.errors import MissionError, shown
from mission.loader import load
from mission.model import Mission

EXIT_OK, EXIT_NOT_REACHED, EXIT_ERROR = 0, 1, 2


class CliError(Exception):
    """A usage problem found after parsing (one line, exit status 2)."""


SIGNING_ENV = "PHANTOM_SIGNING_KEY"
MAX_KEY_FILE = 4096


def _signing_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--signing-key", metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits or a passphrase (visible to other "
                        "users in ps: prefer --signing-key-file or $PHANTOM_SIGNING_KEY)")
    p.add_argument("--signing-key-file", metavar="PATH",
                   help="read the signing key from the first line of PATH")


def _signing(args: argparse.Namespace, m: Mission) -> str | None:
    """The signing key: --signing-key-file, --signing-key, $PHANTOM_SIGNING_KEY, then the
    mission's link.signing_key; None for an unsigned link."""
    if args.signing_key_file:
        path = Path(args.signing_key_file)
        try:
            with path.open("rb") as f:
                raw = f.read(MAX_KEY_FILE + 1)
        except OSError as exc:
            raise CliError(f"--signing-key-file {path}: {exc.strerror or exc}") from None
        try:
            lines = raw.decode().splitlines()
        except UnicodeDecodeError:
            raise CliError(f"--signing-key-file {path}: not text") from None
        key = lines[0].strip() if lines else ""
        if len(raw) > MAX_KEY_FILE or not key:
            raise CliError(f"--signing-key-file {path}: expected one line with the key")
        return key
    return args.signing_key or os.environ.get(SIGNING_ENV) or m.link.signing_key

def _lockstep_arg(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--lockstep", action="store_true", help=what + " (the built-in "
                   "simulator steps only once the bridge has answered: deterministic, as "
                   "fast as the machine goes; sim and fly both take it)")


def _wind_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--wind", metavar="E,N", help="wind, m/s east,north, the way the air "
                   "moves (20,0 blows from the west; default: the mission's [wind], none)")


def _mission(args: argparse.Namespace) -> Mission:
    """The mission file or scenario, in the wind ``--wind`` gives (else its own)."""
    from mission.loader import with_wind

    m = load(args.mission)
    raw = getattr(args, "wind", None)
    if raw:
        try:
            east, north = (float(v) for v in raw.split(","))
        except ValueError:
            raise CliError(f"--wind {raw!r}: expected E,N in m/s") from None
        m = with_wind(m, (east, north))
    return m


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("phantom-track")
    except PackageNotFoundError:  # run from a checkout that is not installed
        return "unknown"


class _Parser(argparse.ArgumentParser):
    """argparse, with a value that starts with a minus and a digit taken as a value (a
    negative number, or a list of numbers: ``--wind -10,5``), never as an option: no
    option of this tool starts with a digit. Subcommands' parsers are of this class too."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="phantom", description="Cooperative multi-UAV phantom-track planner "
        "(Maithripala & Jayasuriya). MISSION is a TOML file or a built-in scenario name.")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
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
    sim = sub.add_parser("sim", help="run one simulated autopilot endpoint per UAV")
    sim.add_argument("mission", metavar="MISSION")
    sim.add_argument("--speedup", type=float, default=1.0, metavar="S",
                     help="simulated seconds per wall second (default 1)")
    sim.add_argument("--vehicles", metavar="IDS", help="comma-separated UAV ids (default all)")
    sim.add_argument("--flavour", choices=("ardupilot", "px4"), default="ardupilot",
                     help="heartbeat autopilot and mode numbering (default ardupilot)")
    _signing_args(sim)
    sim.add_argument("--gcs-sysid", type=int, metavar="N", help="obey commands from "
                     "system N only (as ArduPilot's SYSID_ENFORCE; default: any system)")
    _wind_arg(sim)
    sim.add_argument("--noise", type=float, default=0.0, metavar="M",
                     help="reported-position noise, m (1 sigma)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--timeout", type=float, default=1.5, metavar="S",
                     help="seconds without setpoints before loitering (default 1.5)")
    sim.add_argument("--duration", type=float, metavar="S", help="stop after S sim seconds")
    sim.add_argument("--port-base", type=int, default=14540, metavar="P",
                     help="vehicle i sends to P+i and listens on P+40+i (default 14540)")
    sim.add_argument("--ready-after", type=float, default=0.0, metavar="S",
                     help="seconds after boot before the pre-arm checks pass (default 0)")
    sim.add_argument("--refuse-arm", metavar="REASON",
                     help="fault injection: refuse every arm, saying 'Arm: REASON'")
    sim.add_argument("--reboot", metavar="ID@T", action="append", default=[],
                     help="fault injection: vehicle ID reboots at simulated time T s (silent "
                          "2 s, then up disarmed with its clock restarted); repeatable")
    _lockstep_arg(sim, "step in lockstep with the bridge")
    st = sub.add_parser("sitl", help="run one ArduPlane SITL instance per UAV (real "
                        "autopilots), until Ctrl-C")
    st.add_argument("mission", metavar="MISSION")
    _sitl_args(st)
    st.add_argument("--port-base", type=int, default=14540, metavar="P",
                    help="instance i sends MAVLink to udp 127.0.0.1:P+i (default 14540)")
    for name, helptext in (("fly", "plan online and fly a mission on MAVLink vehicles"),
                           ("demo", "sim + fly in one command, log to runs/<timestamp>.mcap")):
        f = sub.add_parser(name, help=helptext)
        f.add_argument("mission", metavar="MISSION", nargs="?" if name == "demo" else None,
                       default="paper" if name == "demo" else None)
        f.add_argument("--profile", choices=("generic", "px4", "ardupilot"),
                       help="autopilot profile (default: the mission's link.profile, generic)")
        f.add_argument("--speedup", type=float, default=1.0 if name == "fly" else 10.0,
                       metavar="S", help="mission seconds per wall second")
        f.add_argument("--rate", type=float, metavar="HZ", help="setpoint rate per vehicle, "
                       ">= 2 (default: the mission's link.setpoint_rate, 10)")
        f.add_argument("--out", metavar="FILE.mcap", help="flight log (default: "
                       "runs/<mission>-<timestamp>-flight.mcap; never overwritten)")
        _signing_args(f)
        _wind_arg(f)
        f.add_argument("--quiet", action="store_true", help="no live status line")
        f.add_argument("--track-tolerance", type=float, default=25.0, metavar="M",
                       help="a vehicle further than M metres from its reference is not "
                            "tracked: the run fails (default 25)")
        f.add_argument("--rerun", metavar="spawn|serve|FILE.rrd",
                       help="live Rerun view: a local viewer, a web viewer served at a URL "
                            "(kept serving after the flight until Ctrl-C), or a file")
        f.add_argument("--bind", default="127.0.0.1", metavar="IP",
                       help="address the served Rerun viewer listens on (default 127.0.0.1;"
                            " 0.0.0.0 for every interface)")
        f.add_argument("--port-base", type=int, default=14540 if name == "fly" else None,
                       metavar="P", help="listen for vehicle i on udpin:127.0.0.1:P+i "
                       "(default 14540" + (", or a free block when that is taken)"
                                          if name == "demo" else ")"))
        f.add_argument("--end", choices=("loiter", "rtl"),
                       help="after the run (or on abort): loiter where the vehicles are, or "
                       "return to launch (default: the mission's launch.end, loiter)")
        _lockstep_arg(f, "fly in lockstep with " + (
            "the simulator" if name == "demo" else "a simulator started with --lockstep"))
        if name == "fly":
            f.add_argument("--connect", action="append", default=[], metavar="ID=URL",
                           help="vehicle address (default udpin:127.0.0.1:<14540+i>)")
            f.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S",
                           help="seconds to wait for every vehicle's first heartbeat, and in "
                           "lockstep the longest a simulator may go without a step "
                           "(default 10)")
        else:
            _sitl_args(f, demo=True)
    lg = sub.add_parser("log", help="inspect and export logs")
    lgs = lg.add_subparsers(dest="action", required=True, metavar="ACTION")
    info = lgs.add_parser("info", help="duration, vehicles, topics, message counts, gaps")
    info.add_argument("file", metavar="FILE.mcap")
    exp = lgs.add_parser("export", help="rebuild a MAVLink .tlog from a flight log")
    exp.add_argument("file", metavar="FILE.mcap")
    exp.add_argument("--tlog", required=True, metavar="OUT.tlog")
    rp = sub.add_parser("replay", help="replay a log: to Rerun, or to a ground station")
    rp.add_argument("file", metavar="FILE.mcap")
    how = rp.add_mutually_exclusive_group(required=True)
    how.add_argument("--rrd", metavar="OUT.rrd", help="write a Rerun recording")
    how.add_argument("--spawn", action="store_true", help="open it in a Rerun viewer")
    how.add_argument("--mavlink", metavar="URL",
                     help="re-send the recorded telemetry, e.g. udpout:127.0.0.1:14550")
    rp.add_argument("--speed", type=float, default=1.0, metavar="X",
                    help="with --mavlink: X times the recorded pace (default 1)")
    rep = sub.add_parser("report", help="render the paper's figures (PNG) and an index.html")
    rep.add_argument("file", metavar="FILE.mcap")
    rep.add_argument("--out", required=True, metavar="DIR",
                     help="folder for the figures (PNG) and index.html; created if missing")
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
    return p


def _sitl_args(p: argparse.ArgumentParser, demo: bool = False) -> None:
    p.add_argument("--arduplane", metavar="PATH", required=False,
                   help=("fly ArduPlane SITL instead of the built-in simulator: " if demo
                         else "") + "the SITL binary (default: $PHANTOM_ARDUPLANE)")
    p.add_argument("--defaults", metavar="FILE[,FILE]",
                   help="SITL parameter files (default: plane.parm beside the binary)")
    p.add_argument("--instance-base", type=int, default=0, metavar="N",
                   help="SITL instance numbers from N (each opens TCP 5760+10*(N+i)...)")
    p.add_argument("--sitl-wind", metavar="SPEED,FROM",
                   help="SITL wind: m/s and the direction it comes from, degrees")
    if not demo:
        p.add_argument("--speedup", type=float, default=1.0, metavar="S",
                       help="SITL clock rate (default 1; fly at the same --speedup)")


def _sitl_options(args: argparse.Namespace, m, workdir: Path):
    import numpy as np

    from mission.sitl import SitlOptions, default_parm, find_binary

    binary = find_binary(args.arduplane)
    if args.defaults:
        defaults = tuple(Path(p) for p in args.defaults.split(","))
        missing = [p for p in defaults if not p.is_file()]
        if missing:
            raise CliError(f"--defaults: {missing[0]}: no such file")
    else:
        defaults = default_parm(binary)
    # the mission's wind (m/s east, north) as SITL gives it: speed and where it comes from
    # (SITL's is one wind: with layers, the one at the team's mean start altitude)
    e, n = m.problem().wind_at(float(np.mean([m.start_alt(i) for i in range(len(m.uavs))])))
    speed = math.hypot(e, n)
    direction = math.degrees(math.atan2(-e, -n)) % 360.0 if speed else 0.0
    if args.sitl_wind:
        try:
            speed, direction = (float(v) for v in args.sitl_wind.split(","))
        except ValueError:
            raise CliError(f"--sitl-wind {args.sitl_wind!r}: expected SPEED,FROM "
                           "(m/s, degrees)") from None
    if not args.speedup > 0:
        raise CliError(f"--speedup {args.speedup:g}: must be > 0")
    return SitlOptions(binary, args.speedup, args.port_base, args.instance_base, defaults,
                       speed, direction, workdir)


def _sitl(args: argparse.Namespace) -> int:
    from mission.sitl import Sitl

    m = _mission(args)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    opts = _sitl_options(args, m, Path("runs") / f"sitl-{m.name}-{stamp}")
    with Sitl(m, opts) as sitl:
        for vid, wd, cmd in sitl.commands():
            print(f"sitl: {vid} in {wd}: {' '.join(cmd)}", flush=True)
        print(f"sitl: running {len(sitl.procs)} ArduPlane instances at {opts.speedup:g}x "
              "(Ctrl-C to stop)", flush=True)
        try:
            while all(p.poll() is None for _, p in sitl.procs):
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        dead = [(vid, p.returncode) for vid, p in sitl.procs if p.poll() is not None]
    if dead:
        _error(f"SITL for {dead[0][0]} exited (status {dead[0][1]})")
        return EXIT_ERROR
    return EXIT_OK


ERROR_CHARS = 300  # an error line keeps its start and end within this many characters


def error_line(text: str) -> str:
    """``text`` as one line of at most :data:`ERROR_CHARS`: what and where come first,
    the value and the hint last, so a long middle gives way."""
    text = " ".join(text.split())
    if len(text) <= ERROR_CHARS:
        return text
    keep = (ERROR_CHARS - 5) // 2
    return f"{text[:keep]} ... {text[-keep:]}"


def _error(text: str) -> None:
    print(error_line(f"phantom: error: {text}"), file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    # numpy's floating-point warnings are not for a user (the planner reports what went
    # wrong, in one line): an error says what, once
    warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"(numpy|planner)")
    if args.command in ("fly", "demo", "sitl"):
        from logs.recorder import interrupt

        # Ctrl-C and SIGTERM close the log as they interrupt: never in mid-record
        signal.signal(signal.SIGINT, interrupt)
        signal.signal(signal.SIGTERM, interrupt)
    from logs.errors import LogError
    from mavlink_bridge.errors import BridgeError
    from mission.sitl import SitlError
    from planner.errors import PlannerError

    try:
        return _COMMANDS[args.command](args)
    except (MissionError, PlannerError, LogError, BridgeError, CliError, SitlError) as exc:
        _error(f"{exc}")
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("phantom: interrupted", file=sys.stderr)
        return 130


def _check(args: argparse.Namespace) -> int:
    m = _mission(args)
    print(f"{m.source}: ok: mission {m.name!r}, {len(m.radars)} radars, {len(m.uavs)} UAVs, "
          f"{len(m.phantom.waypoints)} waypoint(s), vote {m.settings.vote}, "
          f"dt {m.settings.dt:g} s" + (f", wind ({m.wind[0]:g}, {m.wind[1]:g}) m/s"
                                       if m.wind != (0.0, 0.0) else ""))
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


def _sim(args: argparse.Namespace) -> int:
    from mavlink_bridge.errors import BridgeError
    from mavlink_bridge.sim.server import serve
    from mission.vehicles import sim_config

    m = _mission(args)
    only = None
    if args.vehicles:
        only = tuple(v.strip() for v in args.vehicles.split(",") if v.strip())
        unknown = set(only) - {u.id for u in m.uavs}
        if unknown:
            raise CliError(f"--vehicles: no UAV {shown(sorted(unknown)[0])} in {m.source}")
    if not args.speedup > 0:
        raise CliError(f"--speedup {args.speedup:g}: must be > 0")
    cfg = sim_config(m, args.speedup, only, args.port_base, gcs_sysid=args.gcs_sysid,
                     signing=_signing(args, m), timeout=args.timeout,
                     flavour=args.flavour,
                     wind=m.wind, wind_layers=m.wind_layers, noise=args.noise,
                     seed=args.seed,
                     duration=args.duration or float("inf"), ready_after=args.ready_after,
                     refuse_arm=args.refuse_arm, reboots=_reboots(args.reboot, m),
                     lockstep=args.lockstep)
    try:
        return serve(cfg)
    except BridgeError as exc:
        raise CliError(str(exc)) from None


def _flight(args: argparse.Namespace, m, out: Path, urls: dict[str, str],
            heartbeat_timeout: float) -> int:
    import dataclasses

    from logs.errors import LogError
    from logs.recorder import Recorder
    from mission.flight import Flight, FlightOptions

    if not args.speedup > 0:
        raise CliError(f"--speedup {args.speedup:g}: must be > 0")
    if args.rate is not None and not args.rate >= 2.0:
        raise CliError(f"--rate {args.rate:g}: setpoints must stream at 2 Hz or more")
    if out.exists():
        raise CliError(f"{out}: exists; a flight log is never overwritten (choose another "
                       "--out or remove it)")
    if args.rerun:  # before the log is opened
        from logs.rerun_view import check_mode

        try:
            check_mode(args.rerun)
        except LogError as exc:
            raise CliError(f"--rerun {args.rerun}: {exc.reason}") from None
        if args.rerun not in ("spawn", "serve") and not Path(
                args.rerun).resolve().parent.is_dir():
            raise CliError(f"--rerun {args.rerun}: no folder {Path(args.rerun).parent}")
    profile = args.profile or m.link.profile
    opts = FlightOptions(profile=profile, speedup=args.speedup,
                         rate_hz=args.rate or m.link.setpoint_rate, urls=urls,
                         signing=_signing(args, m),
                         heartbeat_timeout=heartbeat_timeout, status=not args.quiet,
                         rerun=args.rerun, track_tolerance=args.track_tolerance,
                         base_port=args.port_base, end=args.end, lockstep=args.lockstep)
    from mavlink_bridge.errors import BadUrl, short
    from mavlink_bridge.link import parse_url

    ids = {u.id for u in m.uavs}
    for vid, url in urls.items():  # checked before the log is opened: a retry finds no file
        if vid not in ids:
            raise CliError(f"--connect {short(vid, 40)}={short(url)}: no UAV {shown(vid)} in "
                           f"{m.source}")
        try:
            parse_url(url)
        except BadUrl as exc:
            raise CliError(f"--connect {short(vid, 40)}={short(url)}: {exc.reason}") from None
    _make_parent(out)
    served = None
    if args.rerun == "serve":
        from logs.rerun_view import Served
        from mavlink_bridge.link import free_tcp_port, tcp_listening

        grpc, web = free_tcp_port(args.bind, 9876), free_tcp_port(args.bind, 9090)
        probe = "127.0.0.1" if args.bind in ("0.0.0.0", "::") else args.bind
        served = Served(args.bind, grpc, web, lambda: tcp_listening(probe, grpc))
        opts = dataclasses.replace(opts, served=served)
        print(f"rerun: open {served.url}", flush=True)
    try:
        with Recorder(out, hold_errors=True) as rec:
            report = Flight(m, opts, rec).run()
    except BaseException:
        if served is not None:
            served.stop()
        raise
    for line in report.lines():
        print(line)
    if rec.failed is not None:  # the vehicles are loitering and the summary is out
        _error(f"{rec.failed} (the log holds the flight up to then)")
        return EXIT_ERROR
    print(f"wrote {out}")
    if args.rerun and args.rerun.endswith(".rrd"):
        print(f"wrote {args.rerun} (Rerun: rerun {args.rerun})")
    if served is not None:
        _serve_on(served)
    if report.reason == "interrupted":
        print("phantom: interrupted; the log is closed", file=sys.stderr)
        return 130
    lost = [vid for vid, v in report.vehicles.items() if v.lost_at is not None]
    if lost:
        _error(f"vehicle {lost[0]} lost: {report.reason}")
        return EXIT_ERROR
    faulty = [(vid, v.fault) for vid, v in report.vehicles.items() if v.fault is not None]
    if faulty:
        _error(f"vehicle {faulty[0][0]}: {faulty[0][1]}")
        return EXIT_ERROR
    return EXIT_OK if report.ok else EXIT_NOT_REACHED


def _serve_on(served) -> None:
    """After the flight, the served viewer stays up (the recording is in its memory) until
    Ctrl-C or SIGTERM."""
    print(f"rerun: serving the flight at {served.url} until Ctrl-C", flush=True)
    try:
        while served.proc.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        served.stop()


class Progress:
    """A progress bar on stderr for long batch work (reading a log, a sweep), a terminal
    only: redrawn at most 5 times a second, cleared when done. Given the ``total`` count of
    ``unit``, it shows the rate and the time left too."""

    def __init__(self, label: str, out=sys.stderr, total: int | None = None,
                 unit: str = "") -> None:
        self.label, self.out, self.total, self.unit = label, out, total, unit
        self.tty = bool(getattr(out, "isatty", lambda: False)())
        self._last = 0.0
        self._start = time.monotonic()
        self._shown = False
        self._width = 0

    def __call__(self, fraction: float) -> None:
        now = time.monotonic()
        if not self.tty or now - self._last < 0.2:
            return
        self._last, self._shown = now, True
        width = 30
        fraction = min(max(fraction, 0.0), 1.0)
        filled = int(width * fraction)
        line = f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:3.0f}%"
        elapsed = now - self._start
        if self.total and fraction > 0 and elapsed > 0:
            left = int(elapsed * (1.0 - fraction) / fraction)
            line += (f", {fraction * self.total / elapsed:,.0f} {self.unit}/s, "
                     f"{left // 60}:{left % 60:02d} left")
        self._width = max(self._width, len(line))
        self.out.write("\r" + line.ljust(self._width))
        self.out.flush()

    def done(self) -> None:
        if self._shown:
            self.out.write("\r" + " " * self._width + "\r")
            self.out.flush()


def _reading(log, what: str) -> Progress:
    """Hook a progress bar onto a log reader."""
    bar = Progress(f"{what} {Path(log.path).name}")
    log.progress = bar
    return bar


def _make_parent(out: Path) -> None:
    """The output's folder, created if missing (as ``plan`` and ``fly`` do); a parent that
    is a file, or a folder that cannot be made, is one line."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"{out}: cannot create its folder: {exc.strerror or exc}") from None


def _reboots(items: list[str], m: Mission) -> tuple[tuple[str, float], ...]:
    out = []
    ids = {u.id for u in m.uavs}
    for item in items:
        vid, sep, when = item.partition("@")
        try:
            t = float(when)
        except ValueError:
            t = math.nan
        if not sep or vid not in ids or not t >= 0:
            raise CliError(f"--reboot {item!r}: expected ID@T, a UAV of {m.source} and a "
                           "time >= 0 s")
        out.append((vid, t))
    return tuple(out)


def _parse_connect(items: list[str]) -> dict[str, str]:
    urls = {}
    for item in items:
        vid, sep, url = item.partition("=")
        if not sep or not vid or not url:
            raise CliError(f"--connect {shown(item)}: expected ID=URL")
        urls[vid] = url
    return urls


def _fly(args: argparse.Namespace) -> int:
    m = _mission(args)
    out = Path(args.out) if args.out else default_run_path(m.name, "flight")
    return _flight(args, m, out, _parse_connect(args.connect), args.heartbeat_timeout)


def _demo(args: argparse.Namespace) -> int:
    import subprocess

    from mavlink_bridge.link import free_port_base
    from mission.vehicles import BASE_PORT, listen_offset

    m = _mission(args)
    out = Path(args.out) if args.out else default_run_path(m.name, "flight")
    if args.port_base is None:  # demo's two sides agree on their ports: take free ones
        n = len(m.uavs)
        offsets = [*range(n), *(listen_offset(n) + i for i in range(n))]
        args.port_base = free_port_base(offsets, BASE_PORT)
    if args.arduplane is not None:
        return _demo_sitl(args, m, out)
    from mavlink_bridge import profiles

    cmd = [sys.executable, "-m", "mission.cli", "sim", args.mission, "--speedup",
           str(args.speedup),
           "--flavour", profiles.get(args.profile or m.link.profile).flavour,
           "--port-base", str(args.port_base)]
    if args.lockstep:
        cmd.append("--lockstep")
    if args.wind:  # else the simulator takes the mission's own (with its layers)
        cmd.append(f"--wind={args.wind}")
    env = dict(os.environ)
    key = _signing(args, m)
    if key:  # to the child by its environment, not its command line (visible in ps)
        env[SIGNING_ENV] = key
    from mission.sitl import child_kwargs

    sim = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env=env, **child_kwargs())
    try:
        for line in sim.stdout:
            if line.startswith("sim: running"):
                break
        else:
            raise CliError("the simulator did not start: " + sim.stderr.read().strip()[-300:])
        return _flight(args, m, out, {}, 10.0)
    finally:
        sim.terminate()
        try:
            sim.wait(5)
        except subprocess.TimeoutExpired:
            sim.kill()


def _demo_sitl(args: argparse.Namespace, m, out: Path) -> int:
    """``demo --arduplane``: SITL instances, then the flight with the ardupilot profile."""
    import dataclasses

    from mission.sitl import Sitl

    if args.profile not in (None, "ardupilot"):
        raise CliError("--arduplane flies the ardupilot profile (drop --profile)")
    if args.lockstep:
        raise CliError("--lockstep is the built-in simulator's: SITL runs on its own clock "
                       "(drop --lockstep)")
    args.profile = "ardupilot"
    if m.launch.start != "ground":
        m = dataclasses.replace(m, launch=dataclasses.replace(m.launch, start="ground"))
    opts = _sitl_options(args, m, out.with_suffix("").with_name(out.stem + "-sitl"))
    with Sitl(m, opts):
        return _flight(args, m, out, {}, 30.0)


def _log(args: argparse.Namespace) -> int:
    from logs.info import describe
    from logs.reader import LogReader
    from logs.tlog import export

    log = LogReader(args.file)
    if args.action == "info":
        print("\n".join(describe(log)))
        return EXIT_OK
    start = next((m.get("start_unix", 0.0) for _, _, m in log.messages(["/flight"])), 0.0)
    _make_parent(Path(args.tlog))  # as plan and fly do
    bar = _reading(log, "exporting")
    try:
        n = export(log, args.tlog, start)
    finally:
        bar.done()
    print(f"wrote {args.tlog} ({n} packets)")
    return EXIT_OK


def _replay(args: argparse.Namespace) -> int:
    from logs.reader import LogReader

    if args.speed != 1.0 and not args.mavlink:
        raise CliError("--speed paces a --mavlink replay only (Rerun replays are written "
                       "whole)")
    log = LogReader(args.file)
    if args.mavlink:
        from logs.tlog import raw_frames
        from mavlink_bridge.replay import replay

        if not args.speed > 0:
            raise CliError(f"--speed {args.speed:g}: must be > 0")
        frames = [(t * 1e-9, data) for t, data in raw_frames(log, "in")]
        span = frames[-1][0] - frames[0][0]
        print(f"replaying {len(frames)} datagrams ({span:.1f} s at {args.speed:g}x) "
              f"to {args.mavlink}", flush=True)
        n = replay(frames, args.mavlink, args.speed)
        print(f"sent {n} datagrams")
        return EXIT_OK
    from logs.rerun_view import open_recording, replay_to_rerun

    rec = open_recording(args.rrd if args.rrd else "spawn")
    t0 = time.perf_counter()
    bar = _reading(log, "replaying")
    try:
        n = replay_to_rerun(log, rec)
    finally:
        bar.done()
    rec.flush()
    rec.disconnect()
    where = args.rrd or "a Rerun viewer"
    print(f"replayed {n} messages to {where} in {time.perf_counter() - t0:.2f} s")
    return EXIT_OK


def _report(args: argparse.Namespace) -> int:
    from logs.reader import LogReader
    from logs.report import render

    log = LogReader(args.file)
    bar = _reading(log, "reading")
    try:
        figures = render(log, Path(args.out))
    finally:
        bar.done()
    for f in figures:
        print(f"wrote {f.path}")
    print(f"wrote {Path(args.out) / 'index.html'}")
    return EXIT_OK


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


_COMMANDS = {"design": _design, "sweep": _sweep, "check": _check, "log": _log,
             "replay": _replay, "report": _report, "plan": _plan, "scenarios": _scenarios,
             "scenario": _scenario, "sim": _sim, "fly": _fly, "demo": _demo, "sitl": _sitl}


if __name__ == "__main__":
    raise SystemExit(main())
