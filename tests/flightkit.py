"""Helpers for integration tests: simulators in their own processes, flight logs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]


class Sim:
    """``phantom sim`` in its own process; ``stop()`` returns its report lines."""

    def __init__(self, *args: str, mission: str = "paper", timeout: float = 30.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mission.cli", "sim", mission, *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        self.lines: list[str] = []
        deadline = time.monotonic() + timeout
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            if line.startswith("sim: running"):
                break
            if time.monotonic() > deadline:
                break
        else:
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


def fly(*args: str, mission: str = "paper", timeout: float = 120.0
        ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mission.cli", "fly", mission, "--quiet",
                           *args], capture_output=True, text=True, cwd=ROOT, timeout=timeout,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})


def topics(path: Path) -> dict[str, list[tuple[int, dict]]]:
    out: dict[str, list[tuple[int, dict]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time,
                                                      json.loads(message.data)))
    return out


def report_value(lines: list[str], vid: str, key: str) -> int:
    line = next(x for x in lines if x.startswith(f"sim: {vid} ") and "received" in x)
    return int(line.split(f"{key} ")[1].split(",")[0])
