"""Flying: the built-in simulator, ArduPlane SITL, fly and demo."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from mission.cli import sitl
from mission.cli.common import (
    EXIT_ERROR,
    EXIT_NOT_REACHED,
    EXIT_OK,
    SIGNING_ENV,
    CliError,
    _error,
    _lockstep_arg,
    _make_parent,
    _mission,
    _signing,
    _signing_args,
    _wind_arg,
    default_run_path,
)
from mission.errors import shown
from mission.model import Mission

# the built-in simulator's flavours (mavlink_bridge.sim.flavours.FLAVOURS, not imported here:
# the parser must not load pymavlink)
FLAVOURS = ("ardupilot", "px4")


def _sim(args: argparse.Namespace) -> int:
    from mavlink_bridge import profiles
    from mavlink_bridge.errors import BridgeError
    from mavlink_bridge.sim.server import serve
    from mission.vehicles import sim_config

    m = _mission(args, sim=True)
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
                     flavour=args.flavour or profiles.get(m.link.profile).flavour,
                     wind=m.wind, wind_layers=m.wind_layers, noise=args.noise,
                     seed=args.seed,
                     duration=args.duration or float("inf"), ready_after=args.ready_after,
                     refuse_arm=args.refuse_arm, reboots=_reboots(args.reboot, m),
                     diverts=_diverts(args.divert, m),
                     wind_shifts=_wind_shifts(args.wind_shift),
                     lockstep=args.lockstep)
    try:
        return serve(cfg)
    except BridgeError as exc:
        raise CliError(str(exc)) from None

def _flight(args: argparse.Namespace, m, out: Path, urls: dict[str, str],
            heartbeat_timeout: float, team=None) -> int:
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
        from logs.viewer import check_mode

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
                         base_port=args.port_base, end=args.end, lockstep=args.lockstep,
                         team=team)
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
        from logs.viewer import Served
        from mavlink_bridge.link import free_tcp_port, tcp_listening

        grpc, web = free_tcp_port(args.bind, 9876), free_tcp_port(args.bind, 9090)
        probe = "127.0.0.1" if args.bind in ("0.0.0.0", "::") else args.bind
        served = Served(args.bind, grpc, web, lambda: tcp_listening(probe, grpc))
        opts = dataclasses.replace(opts, served=served)
        print(f"rerun: open {served.url}", flush=True)
    try:
        with Recorder(out, hold_errors=True) as rec:
            flight = Flight(m, opts, rec)
            report = flight.run()
    except BaseException:
        if served is not None:
            served.stop()
        raise
    for line in report.lines():
        print(line)
    if team is not None:
        c = flight.live.counts  # type: ignore[attr-defined]
        print(f"  team: {c['decisions']} horizons decided, {c['late']} at the deadline with "
              f"a ballot missing, {c['repairs']} repairs, {c['divergences']} divergences "
              f"seen, {c['heard']} ballots heard")
        for line in flight.rejoined:
            print(f"  {line}")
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
    if report.reason.startswith(("safety:", "team:")):  # stopped, the vehicles in recovery
        _error(report.reason)
        return EXIT_ERROR
    lost = [(v.lost_at, vid) for vid, v in report.vehicles.items() if v.lost_at is not None]
    if lost:
        _error(_lost_line(report, [vid for _, vid in sorted(lost)]))
        return EXIT_ERROR
    faulty = [(vid, v.fault) for vid, v in report.vehicles.items() if v.fault is not None]
    if faulty:
        _error(f"vehicle {faulty[0][0]}: {faulty[0][1]}")
        return EXIT_ERROR
    return EXIT_OK if report.ok else EXIT_NOT_REACHED


def _lost_line(report, lost: list[str]) -> str:
    """The error of a flight that lost vehicles (``lost``, the first first); with the
    setpoint rate not kept, the likely cause: more vehicles than the machine keeps up
    with."""
    from logs.info import listed, natural

    n = len(report.vehicles)
    line = f"vehicle {lost[0]} lost" if len(lost) == 1 else \
        f"vehicles lost: {listed(sorted(lost, key=natural))} ({len(lost)} of {n}; " \
        f"{lost[0]} first)"
    kept = report.rate_kept
    if kept is not None and kept < 0.9:
        line += (f"; the flight kept {100 * kept:.0f} % of its {report.rate_hz:g} Hz setpoint "
                 f"rate: this machine may not keep up with {n} vehicles (fly fewer, or at "
                 "a lower --rate)")
    return line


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

def _time_and_pair(text: str) -> tuple[float, float, float]:
    """``T:A,B`` as three floats; NaN for what does not read."""
    when, _, pair = text.partition(":")
    try:
        a, b = (float(v) for v in pair.split(","))
        return float(when), a, b
    except ValueError:
        return math.nan, math.nan, math.nan

def _diverts(items: list[str], m: Mission
             ) -> tuple[tuple[str, float, float, float, float], ...]:
    """``ID@T:X,Y`` (from T on) or ``ID@T-T2:X,Y`` (from T until T2)."""
    out = []
    ids = {u.id for u in m.uavs}
    for item in items:
        vid, _, rest = item.partition("@")
        when, colon, point = rest.partition(":")
        start, dash, end = when.partition("-")
        t, x, y = _time_and_pair(start + colon + point)
        try:
            until = float(end) if dash else math.inf
        except ValueError:
            until = math.nan
        if vid not in ids or not t >= 0 or not until > t \
                or not (math.isfinite(x) and math.isfinite(y)):
            raise CliError(f"--divert {item!r}: expected ID@T:X,Y or ID@T-T2:X,Y, a UAV of "
                           f"{m.source}, times >= 0 s (T2 after T) and an ENU point in "
                           "metres")
        out.append((vid, t, x, y, until))
    return tuple(out)

def _wind_shifts(items: list[str]) -> tuple[tuple[float, float, float], ...]:
    out = []
    for item in items:
        t, e, n = _time_and_pair(item)
        if not t >= 0 or not all(math.isfinite(v) and abs(v) <= 100.0 for v in (e, n)):
            raise CliError(f"--wind-shift {item!r}: expected T:E,N, a time >= 0 s and a "
                           "wind within +-100 m/s")
        out.append((t, e, n))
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
    from mavlink_bridge.link import free_port_base
    from mission.vehicles import BASE_PORT, listen_offset

    m = _mission(args)
    out = Path(args.out) if args.out else default_run_path(m.name, "flight")
    if args.port_base is None:  # demo's two sides agree on their ports: take free ones
        n = len(m.uavs)
        offsets = [*range(n), *(listen_offset(n) + i for i in range(n))]
        args.port_base = free_port_base(offsets, BASE_PORT)
    if args.arduplane is not None or args.px4 is not None:
        return sitl.demo(args, m, out, _flight)
    from mavlink_bridge import profiles

    extra = ["--lockstep"] if args.lockstep else []
    if args.wind:  # else the simulator takes the mission's own (with its layers)
        extra.append(f"--wind={args.wind}")
    env = dict(os.environ)
    key = _signing(args, m)
    if key:  # to the child by its environment, not its command line (visible in ps)
        env[SIGNING_ENV] = key
    from mission.sitl import stop_children

    sim = start_sim(args.mission, args.speedup, args.port_base,
                    profiles.get(args.profile or m.link.profile).flavour, env, extra)
    try:
        return _flight(args, m, out, {}, 10.0)
    finally:
        stop_children([sim])


def start_sim(mission: str, speedup: float, port_base: int, flavour: str,
              env: dict[str, str], extra: list[str] | None = None) -> subprocess.Popen:
    """``phantom sim MISSION`` in its own process (``demo``'s, ``team``'s), once it says it
    is running; a CliError with its last words if it does not start."""
    from mission.sitl import child_kwargs, stop_children

    cmd = [sys.executable, "-m", "mission.cli", "sim", mission, "--speedup", f"{speedup:g}",
           "--flavour", flavour, "--port-base", str(port_base), *(extra or [])]
    sim = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env=env, **child_kwargs())
    assert sim.stdout is not None and sim.stderr is not None
    for line in sim.stdout:
        if line.startswith("sim: running"):
            return sim
    said = sim.stderr.read().strip()[-300:]
    stop_children([sim])
    raise CliError("the simulator did not start: " + said)


def add_parsers(sub) -> None:
    """sim, sitl (:mod:`mission.cli.sitl`), fly and demo."""
    sim = sub.add_parser("sim", help="run one simulated autopilot endpoint per UAV")
    sim.add_argument("mission", metavar="MISSION")
    sim.add_argument("--speedup", type=float, default=1.0, metavar="S",
                     help="simulated seconds per wall second (default 1)")
    sim.add_argument("--vehicles", metavar="IDS", help="comma-separated UAV ids (default all)")
    sim.add_argument("--flavour", choices=FLAVOURS,
                     help="heartbeat autopilot and mode numbering (default: the one of the "
                          "mission's link.profile: px4 for px4, else ardupilot)")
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
    sim.add_argument("--divert", metavar="ID@T[-T2]:X,Y", action="append", default=[],
                     help="fault injection: from simulated time T s (until T2), vehicle ID "
                          "flies to the ENU point X,Y m (and circles it) whatever it is "
                          "sent; repeatable")
    sim.add_argument("--wind-shift", metavar="T:E,N", action="append", default=[],
                     help="weather: from simulated time T s the wind is E,N m/s (below any "
                          "layer); repeatable")
    _lockstep_arg(sim, "step in lockstep with the bridge")
    sitl.add_parser(sub)
    for name, helptext in (("fly", "plan online and fly a mission on MAVLink vehicles"),
                           ("demo", "sim + fly in one command, log to runs/<timestamp>.mcap")):
        f = sub.add_parser(name, help=helptext)
        f.add_argument("mission", metavar="MISSION", nargs="?" if name == "demo" else None,
                       default="paper" if name == "demo" else None)
        fly_args(f, name)
        if name == "fly":
            f.add_argument("--connect", action="append", default=[], metavar="ID=URL",
                           help="vehicle address (default udpin:127.0.0.1:<14540+i>)")
            f.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S",
                           help="seconds to wait for every vehicle's first heartbeat, and in "
                           "lockstep the longest a simulator may go without a step "
                           "(default 10)")
        else:
            sitl.sitl_args(f, demo=True)


def fly_args(f: argparse.ArgumentParser, name: str) -> None:
    """The options ``fly`` and ``demo`` share (``agent``'s too: :mod:`mission.cli.team`)."""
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


COMMANDS = {"sim": _sim, "sitl": sitl.run, "fly": _fly, "demo": _demo}

