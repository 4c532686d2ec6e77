"""The ``phantom`` command line: one module per family of commands, each owning its
subparsers and handlers (:mod:`~mission.cli.planning`, :mod:`~mission.cli.flying`,
:mod:`~mission.cli.review`), and what they share (:mod:`~mission.cli.common`)."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import warnings
from collections.abc import Sequence

from mission.cli import flying, planning, review, team
from mission.cli.common import (
    EXIT_ERROR,
    CliError,
    Progress,
    _error,
    _Parser,
    _version,
    error_line,
)
from mission.errors import MissionError

_COMMANDS = {**planning.COMMANDS, **flying.COMMANDS, **team.COMMANDS, **review.COMMANDS}


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="phantom", description="Cooperative multi-UAV phantom-track planner "
        "(Maithripala & Jayasuriya). MISSION is a TOML file or a built-in scenario name.")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    planning.add_plan_parsers(sub)
    flying.add_parsers(sub)
    team.add_parsers(sub)
    review.add_parsers(sub)
    planning.add_batch_parsers(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    # numpy's floating-point warnings are not for a user (the planner reports what went
    # wrong, in one line): an error says what, once
    warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"(numpy|planner)")
    if args.command in ("fly", "demo", "sitl", "agent"):
        from logs.recorder import interrupt

        # Ctrl-C and SIGTERM close the log as they interrupt: never in mid-record
        signal.signal(signal.SIGINT, interrupt)
        signal.signal(signal.SIGTERM, interrupt)
    from logs.errors import LogError
    from mavlink_bridge.errors import BridgeError
    from mission.sitl import SitlError
    from planner.errors import PlannerError

    try:
        code = _COMMANDS[args.command](args)
        sys.stdout.flush()  # (a reader gone shows here, not as Python exits)
        return code
    except (MissionError, PlannerError, LogError, BridgeError, CliError, SitlError) as exc:
        _error(f"{exc}")
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("phantom: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # its reader went away (phantom plan paper | head): quietly,
        # as a pipe's writer does; nothing more goes to standard output
        with contextlib.suppress(OSError, ValueError, AttributeError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


__all__ = ["CliError", "Progress", "error_line", "main"]
