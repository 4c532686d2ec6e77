"""ArduPlane SITL instances for a mission: one real autopilot process per UAV (PX4's:
:mod:`mission.px4`, on the same process handling).

Instance ``i`` runs as ``-I (instance_base + i) --sysid i+1`` in its own working directory,
stands at the UAV's home facing its runway heading, and sends MAVLink to
``udpclient:127.0.0.1:port_base + i``, where ``phantom fly`` listens by default. Every
process is started so that it dies with its parent (Linux), and is stopped by its PID.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from mission.model import Mission
from mission.vehicles import BASE_PORT, homes, sysid
from planner.geodesy import Geodetic

ENV_BINARY = "PHANTOM_ARDUPLANE"
PR_SET_PDEATHSIG = 1


class SitlError(Exception):
    """A SITL binary that cannot be found or started (one line for the CLI)."""


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Ask Linux to SIGTERM this process when its parent dies (no-op elsewhere)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def child_kwargs() -> dict:
    """``subprocess.Popen`` arguments for a child that must not outlive its parent."""
    return {"preexec_fn": _die_with_parent} if sys.platform.startswith("linux") else {}


def stop_children(procs: list[subprocess.Popen]) -> None:
    """Each child still running asked to end (SIGTERM, all at once: each closes its log),
    then killed if it has not within 5 s."""
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def find_binary(path: str | None) -> Path:
    """The ArduPlane SITL binary: ``path``, else ``$PHANTOM_ARDUPLANE``."""
    given = path or os.environ.get(ENV_BINARY)
    if not given:
        raise SitlError(f"no ArduPlane SITL binary: give --arduplane PATH or set {ENV_BINARY}")
    p = Path(given)
    if not p.is_file():
        raise SitlError(f"{p}: no such file (the ArduPlane SITL binary)")
    if not os.access(p, os.X_OK):
        raise SitlError(f"{p}: not executable")
    return p


@dataclass(frozen=True)
class SitlOptions:
    binary: Path
    speedup: float = 1.0
    port_base: int = BASE_PORT
    instance_base: int = 0
    defaults: tuple[Path, ...] = ()
    wind_speed: float = 0.0  # m/s: SIM_WIND_SPD
    wind_from: float = 0.0  # degrees the wind comes from: SIM_WIND_DIR
    workdir: Path = Path("runs") / "sitl"


def default_parm(binary: Path) -> tuple[Path, ...]:
    """ArduPilot's plane.parm beside the binary, when it is there."""
    p = binary.parent / "plane.parm"
    return (p,) if p.is_file() else ()


@dataclass(frozen=True)
class Instance:
    """One autopilot process: its UAV, working directory, command line, the directory it
    runs in, its environment's additions, and its log file."""

    vid: str
    workdir: Path
    cmd: list[str]
    cwd: Path
    env: dict[str, str]
    log: Path


class Instances:
    """The autopilot processes of one mission, one per UAV; a context manager that stops
    them all (each by its PID). Subclasses say what each runs (:meth:`instances`) and
    write what it needs first (:meth:`prepare`)."""

    name = "SITL"

    def __init__(self, m: Mission, opts: object, only: tuple[str, ...] | None = None
                 ) -> None:
        self.m, self.opts = m, opts
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self.only = only

    def instances(self) -> list[Instance]:
        raise NotImplementedError

    def prepare(self, inst: Instance) -> None:
        """Write the instance's files before it starts."""

    def commands(self) -> list[tuple[str, Path, list[str]]]:
        """Per UAV: id, working directory, command line."""
        return [(i.vid, i.workdir, i.cmd) for i in self.instances()]

    def start(self) -> None:
        insts = self.instances()
        for inst in insts:
            inst.workdir.mkdir(parents=True, exist_ok=True)
            self.prepare(inst)
            log = open(inst.log, "wb")  # noqa: SIM115 - closed with the process
            try:
                proc = subprocess.Popen(inst.cmd, cwd=inst.cwd, stdout=log,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        env={**os.environ, **inst.env}, **child_kwargs())
            except OSError as exc:
                self.stop()
                raise SitlError(f"{inst.cmd[0]}: cannot start: {exc.strerror}") from None
            finally:
                log.close()
            self.procs.append((inst.vid, proc))
        time.sleep(0.5)
        for inst, (vid, proc) in zip(insts, self.procs, strict=True):
            if proc.poll() is not None:
                self.stop()
                tail = inst.log.read_text(errors="replace")[-300:]
                raise SitlError(f"{self.name} for {vid} exited at once (status "
                                f"{proc.returncode}): " + " ".join(tail.split()))

    def stop(self) -> None:
        stop_children([proc for _, proc in self.procs])
        self.procs.clear()

    def __enter__(self) -> Instances:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Sitl(Instances):
    """ArduPlane SITL, one instance per UAV."""

    name = "SITL"
    opts: SitlOptions

    def instances(self) -> list[Instance]:
        o, m = self.opts, self.m
        geo = Geodetic(m.origin.lat, m.origin.lon, m.origin.alt)
        out = []
        for i, (u, h) in enumerate(zip(m.uavs, homes(m), strict=True)):
            if self.only is not None and u.id not in self.only:
                continue
            lat, lon, _ = geo.to_geodetic(h.x, h.y, h.alt)
            runway = math.degrees(math.pi / 2 - h.heading) % 360.0
            wd = o.workdir / u.id
            extra = wd / "phantom.parm"
            defaults = ",".join(str(p.resolve()) for p in (*o.defaults, extra))
            cmd = [str(o.binary.resolve()), "--model", "plane", "--speedup", f"{o.speedup:g}",
                   "--defaults", defaults, "-I", str(o.instance_base + i),
                   "--sysid", str(sysid(i)),
                   "--home", f"{lat:.7f},{lon:.7f},{m.origin.alt + h.alt:.2f},{runway:.1f}",
                   "--serial0", f"udpclient:127.0.0.1:{o.port_base + i}", "-w"]
            out.append(Instance(u.id, wd, cmd, wd, {}, wd / "sitl.log"))
        return out

    def prepare(self, inst: Instance) -> None:
        o = self.opts
        (inst.workdir / "phantom.parm").write_text(
            f"SIM_WIND_SPD {o.wind_speed:g}\nSIM_WIND_DIR {o.wind_from:g}\n"
            f"TKOFF_ALT {self.m.launch.takeoff_alt:g}\n")
