"""The distributed team: ``agent`` (one UAV's planner, its vehicle link, its log, its
vote on the team network) and ``team`` (the simulator and every agent, on one machine)."""

from __future__ import annotations

import argparse
import os
import secrets
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mission.cli.common import (
    EXIT_ERROR,
    EXIT_OK,
    CliError,
    _make_parent,
    _mission,
    _signing,
    default_run_path,
)
from mission.errors import shown

TEAM_KEY_ENV = "PHANTOM_TEAM_KEY"
TEAM_PORT_OFFSET = 1000  # agent i's team-network port: --port-base + this + i (default)
START_IN = 3.0  # wall s from the last agent's readiness to mission t = 0
RESPAWN_MAX = 3  # restarts of one agent (--respawn)


def _team_port_base(args: argparse.Namespace) -> int:
    return args.team_port_base if args.team_port_base is not None \
        else args.port_base + TEAM_PORT_OFFSET


def _delay(text: str | None) -> tuple[float, float]:
    """``MS[,JITTER_MS]`` as seconds."""
    if not text:
        return 0.0, 0.0
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) not in (1, 2) or not all(0.0 <= v <= 60_000.0 for v in parts):
        raise CliError(f"--team-delay {shown(text)}: expected MS or MS,JITTER_MS, each "
                       "0-60000")
    return parts[0] / 1e3, (parts[1] if len(parts) == 2 else 0.0) / 1e3


def _loss(value: float) -> float:
    if not 0.0 <= value <= 1.0:
        raise CliError(f"--team-loss {value:g}: a probability, 0-1")
    return value


def _address(text: str, what: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not sep or not host or not 0 < p < 65536:
        raise CliError(f"{what} {shown(text)}: expected HOST:PORT")
    return host, p


def _agreed(m) -> None:
    """What a distributed team cannot yet agree on is refused: a no-go that holds (each
    agent would hold alone) or switches to the graded vote (each agent its own rule)."""
    if m.launch.no_go != "abort":
        raise CliError(f'{m.source}: launch.no_go = "{m.launch.no_go}": a distributed '
                       'team aborts on a no-go (launch.no_go = "abort"); a hold or a '
                       "switch to the graded vote is not agreed between its agents yet")


def _stdin_time() -> float | None:
    """The start time once a line of it is on standard input (never blocks)."""
    if not select.select([sys.stdin], [], [], 0.0)[0]:
        return None
    line = sys.stdin.readline()
    try:
        return float(line)
    except ValueError:
        raise CliError(f"--start-at stdin: {shown(line.strip())} is not a Unix time"
                       ) from None


def _agent(args: argparse.Namespace) -> int:
    import dataclasses

    from mavlink_bridge.channel import signing_key
    from mission.cli.flying import _flight
    from mission.flight.conductor import TeamOptions

    team = _mission(args)
    ids = [u.id for u in team.uavs]
    if args.uav not in ids:
        raise CliError(f"--uav {shown(args.uav)}: no UAV of that id in {team.source} "
                       f"({', '.join(ids[:8])}{' ...' if len(ids) > 8 else ''})")
    _agreed(team)
    lane = ids.index(args.uav)
    base = _team_port_base(args)
    peers = {i: ("127.0.0.1", base + i) for i in range(len(ids)) if i != lane}
    for item in args.peer:
        vid, sep, addr = item.partition("=")
        if not sep or vid not in ids:
            raise CliError(f"--peer {shown(item)}: expected ID=HOST:PORT, ID a UAV of "
                           f"{team.source}")
        if vid != args.uav:
            peers[ids.index(vid)] = _address(addr, "--peer")
    listen = _address(args.team_listen, "--team-listen") if args.team_listen \
        else ("127.0.0.1", base + lane)
    secret = os.environ.get(TEAM_KEY_ENV) or args.team_key or _signing(args, team)
    delay, jitter = _delay(args.team_delay)
    if args.start_at is None:
        raise CliError("--start-at: the Unix time of the team's mission t = 0, the same for "
                       "every agent, or stdin (phantom team gives it)")
    ready = None
    if args.start_at == "stdin":
        start_at: float | Callable[[], float | None] = _stdin_time

        def ready() -> None:
            print("agent: ready", flush=True)
    else:
        try:
            start_at = float(args.start_at)
        except ValueError:
            raise CliError(f"--start-at {shown(args.start_at)}: a Unix time (s), or stdin"
                           ) from None
    opts = TeamOptions(team, lane, listen, peers, start_at,
                       signing_key(secret) if secret else None, delay, jitter,
                       _loss(args.team_loss), seed=lane, ready=ready)
    m = dataclasses.replace(team, uavs=(team.uavs[lane],))
    out = Path(args.out) if args.out else default_run_path(f"{team.name}-{args.uav}", "agent")
    return _flight(args, m, out, {}, args.heartbeat_timeout, team=opts)


def _kill(text: str, ids: list[str], source: str) -> tuple[str, float]:
    """``--kill-agent ID@T``: the UAV and the mission time."""
    vid, sep, at = text.rpartition("@")
    try:
        t = float(at)
    except ValueError:
        t = -1.0
    if not sep or not vid or not 0.0 <= t <= 86_400.0:
        raise CliError(f"--kill-agent {shown(text)}: expected ID@T, T mission s (0-86400)")
    if vid not in ids:
        raise CliError(f"--kill-agent {shown(text)}: no UAV {shown(vid)} in {source}")
    return vid, t


def _team(args: argparse.Namespace) -> int:
    from mavlink_bridge import profiles
    from mavlink_bridge.link import free_port_base
    from mission.cli.flying import start_sim
    from mission.sitl import child_kwargs, stop_children
    from mission.vehicles import BASE_PORT, listen_offset

    m = _mission(args)
    n = len(m.uavs)
    _agreed(m)
    _delay(args.team_delay)
    _loss(args.team_loss)
    if not 0.0 < args.speedup <= 1000.0:
        raise CliError(f"--speedup {args.speedup:g}: must be > 0 (and at most 1000)")
    if args.respawn and m.team.on_agent_lost == "abort":
        raise CliError(f'--respawn: {m.source} has team.on_agent_lost = "abort": a lost '
                       "agent ends the team's flight, nothing rejoins it")
    ids = [u.id for u in m.uavs]
    args.kill_agent = [_kill(text, ids, m.source) for text in args.kill_agent]
    if args.port_base is None:
        offsets = [*range(n), *(listen_offset(n) + i for i in range(n)),
                   *(TEAM_PORT_OFFSET + i for i in range(n))]
        args.port_base = free_port_base(offsets, BASE_PORT)
    out = Path(args.out_dir) if args.out_dir else default_run_path(m.name, "team").with_suffix("")
    if out.exists():
        raise CliError(f"{out}: exists; a team's logs are never overwritten")
    _make_parent(out / "x")
    env = dict(os.environ)
    env[TEAM_KEY_ENV] = secrets.token_hex(32)  # the team network signed, by environment
    common = ["--speedup", f"{args.speedup:g}", "--port-base", str(args.port_base)]
    sim = start_sim(args.mission, args.speedup, args.port_base,
                    profiles.get(m.link.profile).flavour, env)
    runs: list[_Run] = []  # every agent process, restarted ones too, in order
    ready = threading.Semaphore(0)

    def start(vid: str, at: str, k: int = 0) -> _Run:
        name = vid if k == 0 else f"{vid}.{k}"  # (a restarted agent: a log of its own)
        cmd = [sys.executable, "-m", "mission.cli", "agent", args.mission, "--uav", vid,
               *common, "--start-at", at, "--quiet", "--out", str(out / f"{name}.mcap"),
               "--team-loss", f"{args.team_loss:g}"]
        if args.team_delay:
            cmd += ["--team-delay", args.team_delay]
        log = out / f"{name}.txt"
        p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, env=env, **child_kwargs())
        copy = threading.Thread(target=_copy, args=(p, log, ready), daemon=True)
        copy.start()
        runs.append(r := _Run(vid, k, p, log, copy))
        return r

    try:
        for u in m.uavs:
            start(u.id, "stdin")
        print(f"team: {n} agents and the simulator, logs in {out}", flush=True)
        for _ in m.uavs:  # every one at its start state, or one gone
            while not ready.acquire(timeout=0.5):
                gone = next((r for r in runs if r.p.poll() is not None), None)
                if gone is not None:
                    gone.copy.join(5.0)  # its last words into its file
                    said = [ln[len("phantom: error: "):]
                            for ln in gone.log.read_text().splitlines()
                            if ln.startswith("phantom: error: ")]
                    raise CliError(f"agent {gone.vid} ended before the start (exit "
                                   f"{gone.p.returncode}): "
                                   f"{said[-1] if said else 'see ' + str(gone.log)}")
        start_at = time.time() + START_IN  # every agent told, and its clock set, by then
        for r in runs:
            assert r.p.stdin is not None
            r.p.stdin.write(f"{start_at:.6f}\n")
            r.p.stdin.flush()
        print("team: every agent ready; " + (
            f"mission t = 0 at {start_at:.1f}" if m.launch.start == "air" else
            f"the take-off at {start_at:.1f} (mission t = 0 at the gates, agreed)"),
            flush=True)
        _supervise(runs, start_at, args, lambda vid, k: start(vid, f"{start_at:.6f}", k))
    finally:
        stop_children([r.p for r in runs] + [sim])
    last: dict[str, int] = {}
    for r in runs:
        r.copy.join(5.0)  # everything it said is in its file
        lines = r.log.read_text().splitlines()
        keep = [ln for ln in lines if ln.startswith(("flight:", "  team:", "phantom:"))
                or "max tracking error" in ln or ln.startswith(("  rejoin:", "gate: "))]
        what = f"exit {r.p.returncode}" + (f": killed at t={r.killed:.1f} s by --kill-agent"
                                          if r.killed is not None else "")
        print(f"{r.vid}{' again' * (r.k > 0)} ({what})"
              + (": " + " | ".join(ln.strip() for ln in keep) if keep else
                 " (no summary: it did not finish)"))
        last[r.vid] = r.p.returncode
    print(f"team: the agents' logs in {out}; one flight log of them: phantom log merge "
          f"{out} --out {out}.mcap")
    return EXIT_OK if all(c == 0 for c in last.values()) else EXIT_ERROR


@dataclass
class _Run:
    """One agent process of ``phantom team`` (``k``: its restarts before it)."""

    vid: str
    k: int
    p: subprocess.Popen
    log: Path
    copy: threading.Thread
    killed: float | None = None  # mission t it was killed at (--kill-agent)


def _supervise(runs: list[_Run], start_at: float, args: argparse.Namespace,
               again: Callable[[str, int], _Run]) -> None:
    """Until every agent has ended: each ``--kill-agent`` done at its time, and with
    ``--respawn`` an agent that ended in error (its team still flying) started again,
    up to ``RESPAWN_MAX`` times."""
    kills = sorted(((t, vid) for vid, t in args.kill_agent), reverse=True)
    while True:
        t = (time.time() - start_at) * args.speedup
        while kills and kills[-1][0] <= t:
            _, vid = kills.pop()
            r = next((r for r in reversed(runs) if r.vid == vid), None)
            if r is not None and r.p.poll() is None:
                r.p.kill()
                r.killed = t
                print(f"team: {vid}'s agent killed at t={t:.1f} s (--kill-agent)",
                      flush=True)
        live = {r.vid: r for r in runs}  # each UAV's latest
        codes = {vid: r.p.poll() for vid, r in live.items()}
        if None not in codes.values():
            return
        done = 0 in codes.values()  # the team is landing: nothing to rejoin
        for vid, r in live.items():
            if codes[vid] not in (None, 0) and args.respawn and not done and r.k < RESPAWN_MAX:
                print(f"team: {r.vid}'s agent ended (exit {r.p.returncode}) at t={t:.1f} s; "
                      "started again (--respawn)", flush=True)
                again(r.vid, r.k + 1)
        time.sleep(0.05)


def _copy(p: subprocess.Popen, log: Path, ready: threading.Semaphore) -> None:
    """An agent's output into its log file; its readiness line released."""
    assert p.stdout is not None
    with log.open("w") as f:
        for line in p.stdout:
            f.write(line)
            f.flush()
            if line.startswith("agent: ready"):
                ready.release()


def _team_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--team-delay", metavar="MS[,JITTER]",
                   help="the team network only: each datagram sent is late by MS +/- JITTER "
                        "milliseconds (uniform)")
    p.add_argument("--team-loss", type=float, default=0.0, metavar="P",
                   help="the team network only: each datagram sent is lost with "
                        "probability P")


def add_parsers(sub) -> None:
    from mission.cli.flying import fly_args

    a = sub.add_parser("agent", help="one UAV's planner agent of a distributed team: its "
                                     "vehicle, its log, its vote on the team network",
                       description="One UAV's planner agent of MISSION's distributed team "
                       "(--uav and --start-at are required): its own vehicle link and log, "
                       "its vote on the team network.")
    a.add_argument("mission", metavar="MISSION",
                   help="the team's mission file or built-in scenario (every agent the same)")
    a.add_argument("--uav", required=True, metavar="ID", help="the UAV this agent flies")
    fly_args(a, "fly")
    a.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the vehicle's first heartbeat (default 10)")
    a.add_argument("--start-at", metavar="UNIX|stdin",
                   help="the Unix time of mission t = 0, the same for every agent (a "
                        "ground start: of the take-off); stdin: say 'agent: ready' at the "
                        "start state, then read it from standard input (phantom team does "
                        "this). A time already past: the agent was restarted, and rejoins "
                        "its team in flight")
    a.add_argument("--team-port-base", type=int, metavar="T",
                   help="agent i listens on 127.0.0.1:T+i for the others' ballots "
                        f"(default --port-base + {TEAM_PORT_OFFSET})")
    a.add_argument("--team-listen", metavar="HOST:PORT",
                   help="this agent's team-network address (another host's agents reach "
                        "it there; default 127.0.0.1:T+i)")
    a.add_argument("--peer", action="append", default=[], metavar="ID=HOST:PORT",
                   help="where agent ID listens (default 127.0.0.1:T+its index); "
                        "repeatable")
    a.add_argument("--team-key", metavar="KEY",
                   help=f"the team network's signing key (default ${TEAM_KEY_ENV}, else "
                        "the vehicles' signing key; none: unsigned)")
    _team_args(a)
    t = sub.add_parser("team", help="the built-in simulator and one agent per UAV, each its "
                                    "own process, on this machine",
                       description="Fly MISSION's distributed team: the built-in simulator "
                       "and one `phantom agent` process per UAV, voting on a signed team "
                       "network on loopback; each agent's summary at the end, exit 0 when "
                       "every UAV's last agent's is.")
    t.add_argument("mission", metavar="MISSION", nargs="?", default="paper",
                   help="a mission file or built-in scenario (default paper)")
    t.add_argument("--speedup", type=float, default=1.0, metavar="S",
                   help="simulated seconds per wall second (default 1)")
    t.add_argument("--port-base", type=int, metavar="P",
                   help="the vehicles' ports (default: a free block)")
    t.add_argument("--out-dir", metavar="DIR", help="the agents' logs (default: "
                   "runs/<mission>-<timestamp>-team/)")
    t.add_argument("--kill-agent", action="append", default=[],
                   metavar="ID@T", help="fault injection: SIGKILL UAV ID's agent at mission "
                   "t = T s (a ground start: T s after the take-off's start; repeatable)")
    t.add_argument("--respawn", action="store_true",
                   help=f"start an agent that ended in error again (up to {RESPAWN_MAX} "
                        "times), as a companion computer's supervisor would: it rejoins "
                        "the team (its log ID.K.mcap)")
    _team_args(t)


COMMANDS = {"agent": _agent, "team": _team}
