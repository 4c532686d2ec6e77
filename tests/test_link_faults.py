"""A hostile or broken link through a whole flight, over real loopback UDP: garbage
datagrams, unsigned commands to a signing vehicle, a reboot, a second vehicle with the
same system id, spoofed heartbeats and a replayed signed capture. Each is counted, named
and survived, or ends the flight in one line; every flight in lockstep."""

from __future__ import annotations

import contextlib
import itertools
import os
import socket
import subprocess
import sys
import threading
import time

import pytest

from tests.flightkit import (
    ROOT,
    SHORT,
    Sim,
    fly,
    lockstep_flight,
    port_base,
    report_value,
    summary_value,
    topics,
)

pytestmark = pytest.mark.integration
SPEEDUP = "10"
UAVS = ("U1", "U2", "U3", "U4")


def test_malformed_and_random_datagrams_are_ignored_and_counted(tmp_path):
    base = port_base()
    out = tmp_path / "noisy.mcap"
    stop = threading.Event()

    def noise() -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        while not stop.is_set():
            for port in (base, base + 1, base + 40, base + 41):  # the bridge's and the sim's
                sock.sendto(os.urandom(40) + b"\xfd\x09\x00\x00" + os.urandom(20),
                            ("127.0.0.1", port))
            time.sleep(0.01)
        sock.close()

    with Sim("--speedup", SPEEDUP, "--port-base", str(base), mission=SHORT,
             lockstep=True) as sim:
        th = threading.Thread(target=noise)
        th.start()
        try:
            res = fly("--speedup", SPEEDUP, "--port-base", str(base), "--out", str(out),
                      mission=SHORT, lockstep=True)
        finally:
            stop.set()
            th.join()
        lines = sim.stop()
    assert res.returncode == 0, res.stdout + res.stderr
    malformed_bridge = int(res.stdout.split("malformed ")[1].split(",")[0])
    assert malformed_bridge > 50
    assert report_value(lines, "U1", "malformed") > 50
    assert report_value(lines, "U3", "malformed") == 0  # nothing was sent to U3
    worst = max(max(m["tracking_error"].values()) for _, m in topics(out)["/metrics"])
    assert worst <= 5.0


def test_signing_rejects_unsigned_commands_and_flies_signed(tmp_path):
    base = str(port_base())
    key = "phantom-track test key"
    # the refused flights give up after 2 s of wall time without a step or a heartbeat
    with Sim("--speedup", "20", "--port-base", base, "--signing-key", key, mission=SHORT,
             lockstep=True) as sim:
        unsigned = fly("--speedup", "20", "--port-base", base, "--heartbeat-timeout", "2",
                       "--out", str(tmp_path / "u.mcap"), mission=SHORT, lockstep=True)
        wrong = fly("--speedup", "20", "--port-base", base, "--signing-key", "wrong key",
                    "--heartbeat-timeout", "2", "--out", str(tmp_path / "w.mcap"),
                    mission=SHORT, lockstep=True)
        keyfile = tmp_path / "key"
        keyfile.write_text(key + "\n")  # a key file keeps the key out of ps
        signed = fly("--speedup", "20", "--port-base", base, "--signing-key-file",
                     str(keyfile), "--out", str(tmp_path / "s.mcap"), mission=SHORT,
                     lockstep=True)
        lines = sim.stop()
    # unsigned: the vehicle drops the bridge's messages (in lockstep, its steps too: the
    # simulator never moves); wrong key: each side drops the other's
    assert unsigned.returncode == 2, unsigned.stderr
    assert "the vehicle signs its messages" in unsigned.stderr  # the diagnosis, not a guess
    assert wrong.returncode == 2 and "no heartbeat" in wrong.stderr, wrong.stderr
    assert "wrongly signed messages arrived" in wrong.stderr
    for res in (unsigned, wrong):
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert signed.returncode == 0, signed.stdout + signed.stderr
    assert report_value(lines, "U1", "bad signature") > 0


def test_a_vehicle_that_reboots_inside_the_loss_window_fails_the_flight(tmp_path):
    out = tmp_path / "f.mcap"
    res, _ = lockstep_flight("--speedup", SPEEDUP, "--out", str(out), mission=SHORT,
                             sim_args=("--speedup", SPEEDUP, "--reboot", "U2@10"))
    # silent 2 s (under the 3 s loss window), back disarmed with its clock restarted
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "U2: rebooted" in err[0] and "Traceback" not in res.stderr, err
    assert "vehicle fault: U2 rebooted" in res.stdout
    events = [m["message"] for _, m in topics(out)["/log"]]
    assert any(e.startswith("rebooted (time_boot_ms went back") for e in events), events


_SECOND_SIM = """
import dataclasses, sys
from mavlink_bridge.sim.server import serve
from mission.loader import load
from mission.vehicles import sim_config
cfg = sim_config(load(sys.argv[1]), 1.0, None, int(sys.argv[2]))
# the same vehicles, sending to the same bridge ports, from ports of their own
cfg = dataclasses.replace(cfg, vehicles=tuple(
    dataclasses.replace(v, local_port=None) for v in cfg.vehicles))
serve(cfg)
"""


def test_a_second_vehicle_with_the_same_system_id_is_refused(tmp_path):
    """Two real simulators of the same team, both sending to the bridge's ports: both
    answer the handshake's first command (sent to every candidate before the lock), so
    the flight is refused before it starts, naming both addresses."""
    base = port_base()
    with Sim("--port-base", str(base), mission=SHORT):
        second = subprocess.Popen([sys.executable, "-c", _SECOND_SIM, SHORT, str(base)],
                                  cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True)
        try:
            assert second.stdout.readline().startswith("sim: U1")  # it is up
            res = fly("--port-base", str(base), "--out", str(tmp_path / "f.mcap"),
                      mission=SHORT)
        finally:
            second.kill()
            second.wait(5)
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "two vehicles answer as system" in err[0], err
    assert err[0].count("127.0.0.1:") >= 3 and "not flown" in err[0], err  # link, both


class _Sender:
    """A local process's socket sending ``frames`` in turn to ``port`` every ``every`` s
    until stopped (an attacker on the same host)."""

    def __init__(self, port: int, frames: list[bytes], every: float = 0.01) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.address = f"127.0.0.1:{self.sock.getsockname()[1]}"
        self.port, self.frames, self.every = port, frames, every
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        for data in itertools.cycle(self.frames):
            if self._stop.wait(self.every):
                return
            with contextlib.suppress(OSError):
                self.sock.sendto(data, ("127.0.0.1", self.port))
                self.sent += 1

    def __enter__(self) -> _Sender:
        self._thread.start()
        while self.sent < 3 and self._thread.is_alive():  # sending before what it attacks
            time.sleep(self.every)
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def test_spoofed_heartbeats_through_a_flight_are_impostors_not_faults(tmp_path):
    """MAVLink 1 heartbeats claiming U2's system id, from another local socket, every
    10 ms from before the connection to the end of the run: the vehicle is the sender
    that answered the handshake; the spoofer is counted, reported once, and ignored."""
    from pymavlink.dialects.v10 import ardupilotmega as mavlink1

    mav = mavlink1.MAVLink(None, srcSystem=2, srcComponent=1)
    spoof = mavlink1.MAVLink_heartbeat_message(1, 3, 0, 0, 3, 3).pack(mav)
    assert spoof[0] == 0xFE  # MAVLink 1
    base = port_base()
    out = tmp_path / "f.mcap"
    with Sim("--port-base", str(base), mission=SHORT, lockstep=True, wait=False) as sim, \
            _Sender(base + 1, [spoof]) as spoofer:
        res = fly("--port-base", str(base), "--out", str(out), mission=SHORT, lockstep=True)
        sim.stop()
    assert res.returncode == 0, res.stdout + res.stderr
    # (how many it sent is the wall time the flight took: a lockstepped flight on a fast
    # machine took 1 s; the ones the bridge counted are below)
    said = [line.strip() for line in res.stdout.splitlines() if "impostor" in line]
    assert len(said) == 1 and said[0].startswith(f"U2: impostor {spoofer.address} sent "), said
    n = int(said[0].split(" sent ")[1].split()[0])
    assert 0 < n <= spoofer.sent
    events = [m for _, m in topics(out)["/link"]]
    assert [(e["vehicle"], e["event"], e["source"]) for e in events] == [
        ("U2", "impostor", spoofer.address)]
    for vid in UAVS:
        assert summary_value(res.stdout, vid) < 5.0


def test_a_replayed_signed_capture_cannot_stop_a_signed_flight(tmp_path):
    """Every datagram U1 sent in one signed flight, replayed to U1's port from another
    socket throughout the next signed flight, from before it connects to its end: each
    fails the timestamp check (the vehicle's own frames are newer), and none is a
    sender."""
    key = "replay-test-key"
    first = tmp_path / "first.mcap"
    res, _ = lockstep_flight("--out", str(first), "--signing-key", key, mission=SHORT,
                             sim_args=("--signing-key", key))
    assert res.returncode == 0, res.stdout + res.stderr
    import base64

    capture = [base64.b64decode(d) for _, m in topics(first)["/mavlink/U1/raw"]
               if m["direction"] == "in" for d in m["data"]]
    assert len(capture) > 200
    base = port_base()
    with Sim("--port-base", str(base), "--signing-key", key, mission=SHORT, lockstep=True,
             wait=False) as sim, _Sender(base, capture, every=0.001) as replayer:
        res = fly("--port-base", str(base), "--out", str(tmp_path / "second.mcap"),
                  "--signing-key", key, mission=SHORT, lockstep=True)
        sim.stop()
    assert res.returncode == 0, res.stdout + res.stderr
    assert "impostor" not in res.stdout, res.stdout
    rejected = int(res.stdout.split("bad signature ")[1].split()[0])
    # how many came is the wall time the lockstepped flight took (1 s on a fast machine:
    # a count of a second's worth failed there); each frame that came was rejected
    assert rejected >= 20 and replayer.sent > 0, (rejected, replayer.sent)
    for vid in UAVS:
        assert summary_value(res.stdout, vid) < 5.0
