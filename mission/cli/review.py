"""After the flight: log info and export, replay, report."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from mission.cli.common import EXIT_OK, CliError, _make_parent, _reading


def _log(args: argparse.Namespace) -> int:
    from logs.info import describe
    from logs.reader import LogReader
    from logs.tlog import export

    if args.action == "merge":
        return _merge(args)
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

def _merge(args: argparse.Namespace) -> int:
    from logs.merge import merge

    paths: list[Path] = []
    for f in args.files:
        p = Path(f)
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise CliError(f"{p}: no .mcap file in it")
            paths.extend(found)
        elif p.is_file():
            paths.append(p)
        else:
            raise CliError(f"{p}: no such file or folder")
    out = Path(args.out)
    if out.exists():
        raise CliError(f"{out}: exists; a log is never overwritten")
    if out.resolve() in {p.resolve() for p in paths}:
        raise CliError(f"{out}: is one of the logs merged")
    _make_parent(out)
    try:
        merged = merge(paths, out)
    except BaseException:
        out.unlink(missing_ok=True)  # half a merge is no log
        raise
    print("\n".join(merged.lines()))
    print(f"wrote {out}")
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


def add_parsers(sub) -> None:
    """log, replay and report."""
    lg = sub.add_parser("log", help="inspect and export logs")
    lgs = lg.add_subparsers(dest="action", required=True, metavar="ACTION")
    info = lgs.add_parser("info", help="duration, vehicles, topics, message counts, gaps")
    info.add_argument("file", metavar="FILE.mcap")
    exp = lgs.add_parser("export", help="rebuild a MAVLink .tlog from a flight log")
    exp.add_argument("file", metavar="FILE.mcap")
    exp.add_argument("--tlog", required=True, metavar="OUT.tlog")
    mg = lgs.add_parser("merge", help="a distributed team's agent logs (phantom agent, "
                                      "phantom team) into one flight log")
    mg.add_argument("files", nargs="+", metavar="LOG.mcap|DIR",
                    help="the agents' logs, or a folder of them (phantom team's --out-dir)")
    mg.add_argument("--out", required=True, metavar="OUT.mcap")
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


COMMANDS = {"log": _log, "replay": _replay, "report": _report}
