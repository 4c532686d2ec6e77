"""Damaged flight logs: every reader must recover or say what is wrong in one line.

    python bench/fuzz_logs.py [N] [SEED] [LOG.mcap]

flies ``short`` in lockstep (or takes LOG.mcap), then N times (default 20) scrambles 64
bytes at a seeded random place of a copy and runs every reader on it (``log info``,
``log export``, ``replay --rrd``, ``replay --mavlink``, ``report``), and prints
``case=fuzz_logs runs=<r> recovered=<exit 0> refused=<exit 2, one line> bad=<anything
else>``; ``bad`` must be 0 (tests/test_logs.py does one place, the middle, in the suite).
"""

from __future__ import annotations

import random
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.flightkit import SHORT, lockstep_flight  # noqa: E402

COMMANDS = (["log", "info"], ["log", "export", "--tlog", "{tmp}/o.tlog"],
            ["replay", "--rrd", "{tmp}/o.rrd"],
            ["replay", "--mavlink", "udpout:127.0.0.1:9", "--speed", "1000"],
            ["report", "--out", "{tmp}/rep"])


def _run(cmd: list[str], path: Path, tmp: Path) -> tuple[int, str]:
    head = cmd[:2] if cmd[0] == "log" else cmd[:1]
    args = [*head, str(path), *(a.format(tmp=tmp) for a in cmd[len(head):])]
    res = subprocess.run([sys.executable, "-m", "mission.cli", *args], capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    return res.returncode, res.stderr


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    rng = random.Random(int(sys.argv[2]) if len(sys.argv) > 2 else 0)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if len(sys.argv) > 3:
            log = Path(sys.argv[3])
        else:
            log = tmp / "flight.mcap"
            res, _ = lockstep_flight("--speedup", "10", "--out", str(log), mission=SHORT)
            if res.returncode != 0:
                print(res.stdout + res.stderr, file=sys.stderr)
                return 1
        original = log.read_bytes()
        recovered = refused = bad = 0
        for k in range(n):
            data = bytearray(original)
            at = rng.randrange(len(data) - 64)
            data[at:at + 64] = bytes(b ^ 0x5A for b in data[at:at + 64])
            path = tmp / "damaged.mcap"
            path.write_bytes(bytes(data))
            for cmd in COMMANDS:
                code, err = _run(cmd, path, tmp)
                lines = err.strip().splitlines()
                if code == 0 and "Traceback" not in err:
                    recovered += 1
                elif code == 2 and len(lines) == 1 and str(path) in lines[0]:
                    refused += 1
                else:
                    bad += 1
                    print(f"bad: run {k} at byte {at}: {' '.join(cmd)}: exit {code}: "
                          f"{err.strip()[-300:]}", file=sys.stderr)
    print(f"case=fuzz_logs runs={n * len(COMMANDS)} recovered={recovered} refused={refused} "
          f"bad={bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
