"""Helpers for integration tests: simulators in their own processes, flight logs."""

from __future__ import annotations

import heapq
import json
import os
import random
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from google.protobuf import json_format
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders

ROOT = Path(__file__).resolve().parents[1]
# paper to a nearer waypoint (18 s of run, a turn in it): for flights that test the link
SHORT = str(ROOT / "tests" / "missions" / "short.toml")


def port_base(n: int = 4) -> int:
    """A block of free loopback ports for a flight of ``n`` vehicles (the bridge's P+i and
    the simulator's P+listen_offset(n)+i), away from PX4's 14540 and from other flights."""
    from mavlink_bridge.link import free_port_base
    from mission.vehicles import listen_offset

    offsets = [*range(n), *(listen_offset(n) + i for i in range(n))]
    return free_port_base(offsets, random.randrange(20000, 50000))


class Sim:
    """``phantom sim`` in its own process; ``stop()`` returns its report lines."""

    def __init__(self, *args: str, mission: str = "paper", timeout: float = 30.0,
                 lockstep: bool = False, wait: bool = True) -> None:
        """``wait``: until it says it runs (a flight in lockstep need not wait: it waits
        for the simulator's first step itself, so both start at once)."""
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mission.cli", "sim", mission, *args,
             *(["--lockstep"] if lockstep else [])],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        self.lines: list[str] = []
        deadline = time.monotonic() + timeout
        for line in self.proc.stdout if wait else ():
            self.lines.append(line.rstrip())
            if line.startswith("sim: running"):
                break
            if time.monotonic() > deadline:
                break
        else:
            if wait:
                raise RuntimeError("simulator did not start: " + self.proc.stderr.read())
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(5)

    def stop(self) -> list[str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(10)
        self._reader.join(5)
        return [line for line in self.lines if line.startswith("sim: U")]

    def __enter__(self) -> Sim:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)


def phantom(*args: str, cwd: Path | None = None, timeout: float = 120.0
            ) -> subprocess.CompletedProcess:
    """``phantom ARGS`` as a user runs it, in its own process (unbuffered: what it printed
    before an end it did not choose is there)."""
    return subprocess.run([sys.executable, "-m", "mission.cli", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT, timeout=timeout,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})


def fly(*args: str, mission: str = "paper", timeout: float = 120.0, lockstep: bool = False
        ) -> subprocess.CompletedProcess:
    """``phantom fly MISSION --quiet ARGS`` (in lockstep: with ``--lockstep``)."""
    return phantom("fly", mission, "--quiet", *args, *(["--lockstep"] if lockstep else []),
                   timeout=timeout)


def lockstep_flight(*fly_args: str, mission: str = "paper", sim_args: tuple[str, ...] = (),
                    vehicles: int = 4, timeout: float = 180.0
                    ) -> tuple[subprocess.CompletedProcess, list[str]]:
    """``phantom sim --lockstep`` and ``phantom fly --lockstep`` on a free block of ports:
    the flight as it is on any machine, however loaded. Returns the flight's result and
    the simulator's report lines."""
    base = str(port_base(vehicles))
    with Sim("--port-base", base, *sim_args, mission=mission, lockstep=True,
             wait=False) as sim:
        res = fly("--port-base", base, *fly_args, mission=mission, timeout=timeout,
                  lockstep=True)
        lines = sim.stop()
    return res, lines


def run_time(out: Path) -> float:
    """How far a running flight is: its log's latest U1 state (mission s; 0 before)."""
    from logs.errors import LogError
    from logs.reader import LogReader

    try:
        return max((m["t"] for _, _, m in LogReader(out).messages(
            ["/vehicle/U1/state"], ordered=False)), default=0.0)
    except LogError:
        return 0.0  # not written yet


def summary_value(stdout: str, vid: str, what: str = "max tracking error") -> float:
    """A number from a flight summary line, e.g. U2's max tracking error (m)."""
    return float(stdout.split(f"{vid}: {what} ")[1].split(" ")[0])


class _Topics(dict):
    """Topic -> [(log time ns, message)], in log-time order; each topic decoded when it is
    first looked at (a flight log holds some 50,000 messages, a test reads a few topics of
    them): JSON as JSON, protobuf by the protobuf library from the schema in the file, as
    ``json_format`` gives it (bytes as base64, like the JSON logs before)."""

    def __getitem__(self, topic: str) -> list[tuple[int, dict]]:
        got = super().__getitem__(topic)
        if got and isinstance(got[0][1], tuple):
            got[:] = [(t, _decoded(data, decode)) for t, (data, decode) in got]
        return got

    def get(self, topic, default=None):
        return self[topic] if topic in self else default  # noqa: SIM401 (decodes)

    def items(self):
        return ((k, self[k]) for k in self)

    def values(self):
        return (self[k] for k in self)


def _decoded(data: bytes, decode) -> dict:
    if decode is None:
        return json.loads(data)
    return json_format.MessageToDict(decode(data), preserving_proto_field_name=True,
                                     always_print_fields_with_no_presence=True)


def topics(path: Path) -> dict[str, list[tuple[int, dict]]]:
    """Every topic of an MCAP the project wrote, read with the mcap reader: each channel
    JSON with a JSON Schema that parses, or protobuf with its FileDescriptorSet."""
    out = _Topics()
    decoders: dict[int, object] = {}
    protobuf = ProtobufDecoders()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.id not in decoders:
                assert schema is not None, channel.topic
                if channel.message_encoding == "json":
                    assert schema.encoding == "jsonschema"
                    json.loads(schema.data)
                    decoders[channel.id] = None
                else:
                    assert (channel.message_encoding, schema.encoding) == (
                        "protobuf", "protobuf"), channel.topic
                    decoders[channel.id] = protobuf.decoder_for("protobuf", schema)
            dict.setdefault(out, channel.topic, []).append(
                (message.log_time, (message.data, decoders[channel.id])))
    for topic in out:
        dict.__getitem__(out, topic).sort(key=lambda m: m[0])  # stable: ties in file order
    return out


def report_value(lines: list[str], vid: str, key: str) -> int:
    line = next(x for x in lines if x.startswith(f"sim: {vid} ") and "received" in x)
    return int(line.split(f"{key} ")[1].split(",")[0])


class LossyLink:
    """A UDP impairment proxy between simulated vehicles and the bridge, in a thread.

    Vehicle ``i`` sends to ``sim_base + i`` (the proxy); the proxy forwards to the bridge
    at ``bridge_base + i`` from its own socket, and the bridge's answers back to the
    vehicle. Each datagram, either way, is dropped with probability ``loss`` or else
    delivered after ``delay`` +/- ``jitter`` wall seconds (uniform; so datagrams can be
    reordered). Seeded.
    """

    def __init__(self, n: int, sim_base: int, bridge_base: int, loss: float = 0.0,
                 delay: float = 0.0, jitter: float = 0.0, seed: int = 0) -> None:
        self.rng = random.Random(seed)
        self.loss, self.delay, self.jitter = loss, delay, jitter
        self.sel = selectors.DefaultSelector()
        self.pairs = []
        for i in range(n):
            outer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            outer.bind(("127.0.0.1", sim_base + i))
            inner = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            inner.bind(("127.0.0.1", 0))
            pair = {"outer": outer, "inner": inner, "vehicle": None,
                    "bridge": ("127.0.0.1", bridge_base + i)}
            self.sel.register(outer, selectors.EVENT_READ, (pair, "up"))
            self.sel.register(inner, selectors.EVENT_READ, (pair, "down"))
            self.pairs.append(pair)
        self.queue: list = []
        self.dropped = self.delivered = 0
        self._stop = False
        self._k = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop:
            now = time.monotonic()
            while self.queue and self.queue[0][0] <= now:
                _, _, sock, data, addr = heapq.heappop(self.queue)
                try:
                    sock.sendto(data, addr)
                    self.delivered += 1
                except OSError:
                    pass
            wait = min(0.005, max(0.0, self.queue[0][0] - now)) if self.queue else 0.005
            for key, _ in self.sel.select(wait):
                pair, way = key.data
                try:
                    data, addr = key.fileobj.recvfrom(65536)
                except OSError:
                    continue
                if way == "up":
                    pair["vehicle"] = addr
                    sock, dest = pair["inner"], pair["bridge"]
                else:
                    sock, dest = pair["outer"], pair["vehicle"]
                    if dest is None:
                        continue
                if self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                at = now + max(0.0, self.delay + self.rng.uniform(-self.jitter, self.jitter))
                self._k += 1
                heapq.heappush(self.queue, (at, self._k, sock, data, dest))

    def close(self) -> None:
        self._stop = True
        self.thread.join(2)
        for p in self.pairs:
            p["outer"].close()
            p["inner"].close()
        self.sel.close()

    def __enter__(self) -> LossyLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
