"""PX4 SITL instances for a mission: one real PX4 (SIH fixed-wing model, no Gazebo) per UAV,
from a bundle such as PX4's ``build/px4_sitl_default`` made self-contained (``bin/px4``,
``etc/``, ``commands.txt``), given by path or ``$PHANTOM_PX4``.

Instance ``i`` runs in its own working directory, its ROMFS read from the bundle (which
stays read-only): ``bin/`` holds links to the binary and PX4's ``px4-alias.sh``, and the
two start-up hooks PX4 sources from its ``PATH`` before its own (``px4-rc.params``,
``px4-rc.mavlink``), written here: the UAV's system id and take-off altitude, and one
MAVLink link, the offboard one ("onboard" mode, as on a companion computer), listening on
``port_base + listen_offset + i`` and sending to ``port_base + i``, where ``phantom fly``
listens. No other port is opened (PX4's own start-up would open six per instance, on
fixed numbers). PX4's instance number (``-i``) names its lock and socket in ``/tmp``, so
each flight takes numbers no running PX4 holds. The plane stands at the UAV's home, nose
north (SIH has no runway heading). ``--speedup`` is ``PX4_SIM_SPEED_FACTOR``.
"""

from __future__ import annotations

import fcntl
import os
from dataclasses import dataclass
from pathlib import Path

from mission.model import Mission
from mission.sitl import Instance, Instances, SitlError
from mission.vehicles import BASE_PORT, homes, listen_offset, sysid
from planner.geodesy import Geodetic

ENV_BUNDLE = "PHANTOM_PX4"
MODEL = "sihsim_airplane"
MAX_INSTANCE = 1000  # PX4's instance numbers tried for a free one


def find_bundle(path: str | None) -> Path:
    """The PX4 SITL bundle: ``path``, else ``$PHANTOM_PX4``; checked for its binary, its
    ROMFS and its command list."""
    given = path or os.environ.get(ENV_BUNDLE)
    if not given:
        raise SitlError(f"no PX4 SITL bundle: give --px4 PATH or set {ENV_BUNDLE}")
    p = Path(given)
    for part in ("bin/px4", "etc/init.d-posix/rcS", "commands.txt"):
        if not (p / part).is_file():
            raise SitlError(f"{p}: not a PX4 SITL bundle (no {part})")
    if not os.access(p / "bin/px4", os.X_OK):
        raise SitlError(f"{p / 'bin/px4'}: not executable")
    return p


def free_instances(n: int, start: int = 0) -> list[int]:
    """``n`` PX4 instance numbers from ``start`` whose lock (``/tmp/px4_lock-N``, held by
    a running PX4) is free."""
    found = []
    for k in range(start, MAX_INSTANCE):
        lock = Path(f"/tmp/px4_lock-{k}")
        try:
            with open(lock, "a") as f:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(f, fcntl.LOCK_UN)
        except BlockingIOError:
            continue  # a running PX4 holds it
        except OSError:
            continue  # not ours to open
        found.append(k)
        if len(found) == n:
            return found
    raise SitlError(f"no {n} free PX4 instance numbers below {MAX_INSTANCE}")


@dataclass(frozen=True)
class Px4Options:
    bundle: Path
    speedup: float = 1.0
    port_base: int = BASE_PORT
    workdir: Path = Path("runs") / "px4"


class Px4Sitl(Instances):
    """PX4 SIH, one instance per UAV."""

    name = "PX4"

    opts: Px4Options

    def __init__(self, m: Mission, opts: Px4Options, only: tuple[str, ...] | None = None
                 ) -> None:
        super().__init__(m, opts, only)
        self._numbers: list[int] | None = None

    def instances(self) -> list[Instance]:
        o, m = self.opts, self.m
        geo = Geodetic(m.origin.lat, m.origin.lon, m.origin.alt)
        chosen = [(i, u, h) for i, (u, h) in enumerate(zip(m.uavs, homes(m), strict=True))
                  if self.only is None or u.id in self.only]
        if self._numbers is None:
            self._numbers = free_instances(len(chosen))
        bundle = o.bundle.resolve()
        out = []
        for (_, u, h), number in zip(chosen, self._numbers, strict=True):
            lat, lon, _ = geo.to_geodetic(h.x, h.y, h.alt)
            wd = (o.workdir / u.id).resolve()
            env = {"PX4_SIM_MODEL": MODEL, "PX4_SIMULATOR": "sihsim",
                   "PX4_HOME_LAT": f"{lat:.7f}", "PX4_HOME_LON": f"{lon:.7f}",
                   "PX4_HOME_ALT": f"{m.origin.alt + h.alt:.2f}",
                   "PX4_SIM_SPEED_FACTOR": f"{o.speedup:g}"}
            cmd = [str(wd / "bin" / "px4"), "-i", str(number), "-d", str(bundle / "etc")]
            out.append(Instance(u.id, wd, cmd, wd / "root", env, wd / "px4.log"))
        return out

    def ports(self, index: int) -> tuple[int, int]:
        """Where instance ``index`` of the mission listens and where it sends."""
        o = self.opts
        return o.port_base + listen_offset(len(self.m.uavs)) + index, o.port_base + index

    def prepare(self, inst: Instance) -> None:
        """The instance's ``bin/`` (links to the bundle's binary, one per PX4 command, as
        its start-up calls them) and its two hooks; its ``root/`` to run in."""
        bundle = self.opts.bundle.resolve()
        index = next(i for i, u in enumerate(self.m.uavs) if u.id == inst.vid)
        listen, send = self.ports(index)
        bin_dir = inst.workdir / "bin"
        bin_dir.mkdir(parents=True, exist_ok=True)
        inst.cwd.mkdir(parents=True, exist_ok=True)
        commands = (bundle / "commands.txt").read_text().split()
        for name in ("px4", *(f"px4-{c}" for c in commands)):
            link = bin_dir / name
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(bundle / "bin" / "px4")
        (bin_dir / "px4-alias.sh").write_bytes((bundle / "bin" / "px4-alias.sh").read_bytes())
        params = {"MAV_SYS_ID": sysid(index), "MIS_TAKEOFF_ALT": self.m.launch.takeoff_alt}
        (bin_dir / "px4-rc.params").write_text(
            "#!/bin/sh\n# phantom: this UAV's parameters (after the airframe's)\n"
            "param set-default SDLOG_MODE -1\n"
            + "".join(f"param set {k} {v:g}\n" for k, v in params.items()))
        (bin_dir / "px4-rc.mavlink").write_text(
            "#!/bin/sh\n# phantom: one link, the offboard one, on this flight's ports\n"
            f"mavlink start -x -u {listen} -r 4000000 -f -m onboard -o {send}\n")
