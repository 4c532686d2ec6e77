"""Real autopilots: ``phantom sitl`` (one ArduPlane or PX4 SITL instance per UAV, until
Ctrl-C) and ``phantom demo --arduplane / --px4`` (the instances, then the flight)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

from mission.cli.common import EXIT_ERROR, EXIT_OK, CliError, _error, _mission
from mission.model import Mission


def sitl_args(p: argparse.ArgumentParser, demo: bool = False) -> None:
    fly = "fly them instead of the built-in simulator: " if demo else ""
    p.add_argument("--arduplane", metavar="PATH", required=False,
                   help=f"ArduPlane SITL; {fly}the SITL binary (default: $PHANTOM_ARDUPLANE)")
    p.add_argument("--px4", metavar="PATH", nargs="?", const="",
                   help=f"PX4 SITL (SIH fixed wing); {fly}the bundle, with bin/px4 and etc/ "
                        "(default: $PHANTOM_PX4)")
    p.add_argument("--defaults", metavar="FILE[,FILE]",
                   help="ArduPlane parameter files (default: plane.parm beside the binary)")
    p.add_argument("--instance-base", type=int, default=0, metavar="N",
                   help="ArduPlane instance numbers from N (each opens TCP 5760+10*(N+i)...)")
    p.add_argument("--sitl-wind", metavar="SPEED,FROM",
                   help="ArduPlane SITL wind: m/s and the direction it comes from, degrees")
    if not demo:
        p.add_argument("--speedup", type=float, default=1.0, metavar="S",
                       help="SITL clock rate (default 1; fly at the same --speedup)")


def add_parser(sub) -> None:
    st = sub.add_parser("sitl", help="run one ArduPlane or PX4 SITL instance per UAV (real "
                        "autopilots), until Ctrl-C")
    st.add_argument("mission", metavar="MISSION")
    sitl_args(st)
    st.add_argument("--port-base", type=int, default=14540, metavar="P",
                    help="instance i sends MAVLink to udp 127.0.0.1:P+i (default 14540)")


def _arduplane_options(args: argparse.Namespace, m: Mission, workdir: Path):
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
    return SitlOptions(binary, args.speedup, args.port_base, args.instance_base, defaults,
                       speed, direction, workdir)


def _px4_options(args: argparse.Namespace, m: Mission, workdir: Path):
    from mission.px4 import Px4Options, find_bundle

    for flag, given, why in (
            ("--defaults", args.defaults, "PX4 has its own parameters"),
            ("--sitl-wind", args.sitl_wind, "PX4's SIH has no wind"),
            ("--instance-base", args.instance_base, "PX4's numbers are chosen free")):
        if given:
            raise CliError(f"{flag} is ArduPlane SITL's ({why}): drop it")
    return Px4Options(find_bundle(args.px4 or None), args.speedup, args.port_base, workdir)


def instances(args: argparse.Namespace, m: Mission, workdir: Path):
    """The SITL instances the options ask for: PX4's with ``--px4``, else ArduPlane's."""
    if not args.speedup > 0:
        raise CliError(f"--speedup {args.speedup:g}: must be > 0")
    if args.px4 is not None:
        if args.arduplane is not None:
            raise CliError("--arduplane and --px4: give one of them")
        from mission.px4 import Px4Sitl

        return Px4Sitl(m, _px4_options(args, m, workdir))
    from mission.sitl import Sitl

    return Sitl(m, _arduplane_options(args, m, workdir))


def run(args: argparse.Namespace) -> int:
    """``phantom sitl``: the instances until Ctrl-C, or until one exits."""
    m = _mission(args)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    with instances(args, m, Path("runs") / f"sitl-{m.name}-{stamp}") as sitl:
        for vid, wd, cmd in sitl.commands():
            print(f"sitl: {vid} in {wd}: {' '.join(cmd)}", flush=True)
        print(f"sitl: running {len(sitl.procs)} {sitl.name} instances at {args.speedup:g}x "
              "(Ctrl-C to stop)", flush=True)
        try:
            while all(p.poll() is None for _, p in sitl.procs):
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        dead = [(vid, p.returncode) for vid, p in sitl.procs if p.poll() is not None]
        name = sitl.name
    if dead:
        _error(f"{name} for {dead[0][0]} exited (status {dead[0][1]})")
        return EXIT_ERROR
    return EXIT_OK


def demo(args: argparse.Namespace, m: Mission, out: Path,
         flight: Callable[[argparse.Namespace, Mission, Path, dict, float], int]) -> int:
    """``demo --arduplane`` / ``--px4``: SITL instances from the ground, then the flight
    with their profile."""
    profile = "px4" if args.px4 is not None else "ardupilot"
    flag = "--px4" if args.px4 is not None else "--arduplane"
    if args.profile not in (None, profile):
        raise CliError(f"{flag} flies the {profile} profile (drop --profile)")
    if args.lockstep:
        raise CliError("--lockstep is the built-in simulator's: SITL runs on its own clock "
                       "(drop --lockstep)")
    args.profile = profile
    if m.launch.start != "ground":
        m = dataclasses.replace(m, launch=dataclasses.replace(m.launch, start="ground"))
    with instances(args, m, out.with_suffix("").with_name(out.stem + "-sitl")):
        return flight(args, m, out, {}, 30.0)
