"""What every command shares: errors, the parser class, mission and signing
options, output paths, the progress bar."""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from datetime import datetime
from pathlib import Path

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

def _mission(args: argparse.Namespace, sim: bool = False) -> Mission:
    """The mission file or scenario, in the wind ``--wind`` gives (else its own). For the
    simulator (``sim``) of a ground start the wind is only weather: the mission need not
    be feasible in it (the flight's go/no-go decides that)."""
    from mission.loader import with_wind

    m = load(args.mission)
    raw = getattr(args, "wind", None)
    if raw:
        try:
            east, north = (float(v) for v in raw.split(","))
        except ValueError:
            raise CliError(f"--wind {raw!r}: expected E,N in m/s") from None
        m = with_wind(m, (east, north), feasible=not (sim and m.launch.start == "ground"))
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

def default_run_path(name: str, kind: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{name}-{stamp}-{kind}.mcap"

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
