"""Ground stations against the built-in simulator: MAVProxy and MAVSDK-Python driven
through the conversations a user has with a vehicle, and what each showed. Not run in CI
(it needs the ground stations, which the project does not depend on):

    python -m venv /tmp/gcs && /tmp/gcs/bin/pip install MAVProxy mavsdk
    python bench/interop_check.py --gcs-python /tmp/gcs/bin/python [--port-base 55540]

MAVProxy (ArduPlane flavour, paper's U1, in the air): `param fetch`, `wp list`,
`fence list`, `mode GUIDED`, `arm throttle`, `guided LAT LON ALT`, `rtl`, `status
HEARTBEAT`: each one OK or FAILED with every line MAVProxy printed after it.

MAVSDK, once per flavour (ArduPlane: paper's U1, an air start; PX4: plane's U1, a ground
start): health, get_all_params, a mission upload and download, arm, takeoff, disarm in
flight (which the autopilot must refuse), goto_location, offboard position and velocity,
do_orbit, return_to_launch and land, each checked to move the vehicle as asked; and every
``TelemetryAsync.subscribe_*`` (found by introspection), each waited on for its first value
while in the air. Each step is OK, refused(intended) (an autopilot's own refusal the real
one gives too: the COMMAND_ACK it answered is shown), or FAILED; each subscription OK or
TIMEOUT, with the MAVLink message MAVSDK makes it from. The MAVSDK side,
``bench/interop_mavsdk.py``, runs under the ground stations' Python. ``--flavour`` flies one flavour
only, ``--skip STEP`` leaves a step out, ``--no-mavproxy`` the MAVProxy part. Exit status 0
when nothing failed and nothing timed out.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from interop_mavsdk import FAILED, FLIGHTS, OK, REFUSED, SKIPPABLE, TELEMETRY_WAIT, TIMEOUT

ROOT = Path(__file__).resolve().parents[1]

# -- MAVProxy -------------------------------------------------------------------------------
FAILURE = re.compile(r"time ?out|failed|FAILED|DENIED|UNSUPPORTED|Traceback|[Ee]rror")
MAVPROXY_COMMANDS = [  # (seconds to wait after it, command)
    (12, "param fetch"), (4, "wp list"), (4, "fence list"), (3, "mode GUIDED"),
    (3, "arm throttle"), (6, "guided {lat} {lon} 120"), (4, "rtl"), (2, "status HEARTBEAT"),
]
# what each MAVProxy command must show, beside having no error line
MAVPROXY_EXPECT = {
    "param fetch": r"Received \d+ parameters|parameters",
    "wp list": r"Requesting \d+ waypoints|waypoints",
    "fence list": r"fence|Fence",
    "mode GUIDED": r"GUIDED",
    "arm throttle": r"ARMED|Armed|ARM",
    "guided": r"REPOSITION|ACCEPTED|Guided|GUIDED",
    "rtl": r"RTL",
    "status HEARTBEAT": r"HEARTBEAT",
}

# -- the parent: simulator, ground stations, summary ----------------------------------------
def sim(mission: str, port_base: int, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "mission.cli", "sim", mission,
                             "--vehicles", "U1", "--port-base", str(port_base), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    for line in proc.stdout:
        if line.startswith("sim: running"):
            return proc
    raise RuntimeError("the simulator did not start: " + proc.stderr.read())


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def mavproxy(python: str, port_base: int) -> list[tuple[str, str, str]]:
    """MAVProxy's commands against paper's U1: (command, status, what it printed)."""
    vehicle = sim("paper", port_base)
    out: list[tuple[float, str]] = []
    marks: list[tuple[float, str]] = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            mp = subprocess.Popen(
                [python, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port_base}",
                 "--state-basedir", tmp, "--nowait"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True, cwd=tmp)
            reader = threading.Thread(target=lambda: out.extend(
                (time.monotonic(), line.rstrip()) for line in mp.stdout), daemon=True)
            reader.start()
            time.sleep(6)
            for wait, command in MAVPROXY_COMMANDS:
                command = command.format(lat=47.42, lon=8.60)
                marks.append((time.monotonic(), command))
                mp.stdin.write(command + "\n")
                mp.stdin.flush()
                time.sleep(wait)
            mp.stdin.close()  # end of input: MAVProxy stops
            try:
                mp.wait(10)
            except subprocess.TimeoutExpired:
                mp.kill()
                mp.wait()
            reader.join(2)
    finally:
        stop(vehicle)
    results = []
    for k, (t0, command) in enumerate(marks):
        t1 = marks[k + 1][0] if k + 1 < len(marks) else math.inf
        lines = [line for t, line in out if t0 <= t < t1 and line.strip()]
        bad = [line for line in lines if FAILURE.search(line)]
        want = MAVPROXY_EXPECT[command.split()[0] if command.startswith("guided")
                               else command]
        shown = any(re.search(want, line) for line in lines)
        status = OK if not bad and shown else FAILED
        detail = " | ".join(bad or ([] if shown else [f"nothing matching {want!r}"]))
        results.append((command, status, detail + ("\n" if detail else "") + "\n".join(
            "      " + line for line in lines[:14])))
    return results


def mavsdk(python: str, port_base: int, flavour: str, skip: list[str]) -> list[dict]:
    """The MAVSDK flight of one flavour: its steps and subscriptions, as reported."""
    vehicle = sim(FLIGHTS[flavour], port_base, "--flavour", flavour)
    try:
        res = subprocess.run([python, str(Path(__file__).with_name("interop_mavsdk.py")),
                              f"udpin://127.0.0.1:{port_base}", "--flavour", flavour,
                              *(f"--skip={x}" for x in skip)],
                             capture_output=True, text=True, timeout=1200)
        crashed = vehicle.poll() is not None
    finally:
        stop(vehicle)
    rows = []
    if crashed:  # the simulator died under the ground station: its last words
        err = [x for x in vehicle.stderr.read().splitlines() if x.strip()]
        rows.append({"kind": "step", "name": "simulator", "status": FAILED,
                     "detail": f"exited {vehicle.returncode} during the flight: "
                     + " / ".join(err[-4:])})
    for line in res.stdout.splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    if not rows or res.returncode != 0:
        rows.append({"kind": "step", "name": "mavsdk process", "status": FAILED,
                     "detail": f"exit {res.returncode}: " + res.stderr[-1500:]})
    return rows


def summary(title: str, rows: list[dict]) -> bool:
    print(f"== {title}")
    for r in (r for r in rows if r["kind"] == "step"):
        print(f"  {r['name']:<26} {r['status']:<18} {r['detail']}")
    tel = [r for r in rows if r["kind"] == "telemetry"]
    if tel:
        late = [r for r in tel if r["status"] != OK]
        print(f"  telemetry: {len(tel) - len(late)} of {len(tel)} subscriptions gave a value "
              f"in {TELEMETRY_WAIT:.0f} s")
        for r in tel:
            print(f"    {r['name']:<32} {r['status']:<8} "
                  + (f"needs {r['detail']}" if r["status"] == TIMEOUT else r["detail"]))
    return all(r["status"] in (OK, REFUSED) for r in rows)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gcs-python", metavar="PY",
                   help="a Python with MAVProxy and mavsdk installed")
    p.add_argument("--port-base", type=int, default=55540)
    p.add_argument("--flavour", choices=sorted(FLIGHTS), action="append",
                   help="the MAVSDK flights to fly (default both)")
    p.add_argument("--no-mavproxy", action="store_true", help="skip the MAVProxy part")
    p.add_argument("--skip", action="append", default=[], choices=SKIPPABLE,
                   help="leave out a MAVSDK step (repeatable)")
    args = p.parse_args()
    if not args.gcs_python:
        p.error("--gcs-python is required")
    clean = {}
    if not args.no_mavproxy:
        print("== MAVProxy against `phantom sim paper` (ardupilot flavour, U1 in the air)")
        steps = mavproxy(args.gcs_python, args.port_base)
        for command, status, detail in steps:
            print(f"  {command:<26} {status:<18} {detail}")
        clean["MAVProxy"] = bool(steps) and all(s == OK for _, s, _ in steps)
    for k, flavour in enumerate(args.flavour or sorted(FLIGHTS)):
        title = f"MAVSDK against `phantom sim {FLIGHTS[flavour]} --flavour {flavour}`"
        rows = mavsdk(args.gcs_python, args.port_base + 100 * (k + 1), flavour, args.skip)
        clean[f"MAVSDK {flavour}"] = summary(title, rows)
    print("; ".join(f"{name} {'clean' if ok else 'NOT clean'}" for name, ok in clean.items()))
    return 0 if clean and all(clean.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
