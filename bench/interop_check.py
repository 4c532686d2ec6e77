"""Ground stations against the built-in simulator: MAVProxy and MAVSDK-Python driven
through the conversations a user has with a vehicle, and what each showed. Not run in CI
(it needs the ground stations, which the project does not depend on):

    python -m venv /tmp/gcs && /tmp/gcs/bin/pip install MAVProxy mavsdk
    python bench/interop_check.py --gcs-python /tmp/gcs/bin/python [--port-base 55540]

MAVProxy (ArduPlane flavour, paper's U1, in the air): `param fetch`, `wp list`,
`fence list`, `mode GUIDED`, `arm throttle`, `guided LAT LON ALT`, `rtl`: every line it
printed after each, and any error or time-out. MAVSDK (px4 flavour, plane's U1, on the
ground): health_all_ok, get_all_params, download_mission, arm, takeoff, goto_location,
offboard position and velocity, return_to_launch and land, each checked to move the vehicle
as asked. Exit status 0 when both ran clean.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FAILURE = re.compile(r"time ?out|failed|FAILED|DENIED|UNSUPPORTED|Traceback|[Ee]rror")

MAVPROXY_COMMANDS = [  # (seconds to wait after it, command)
    (12, "param fetch"), (4, "wp list"), (4, "fence list"), (3, "mode GUIDED"),
    (3, "arm throttle"), (6, "guided {lat} {lon} 120"), (4, "rtl"), (2, "status HEARTBEAT"),
]

MAVSDK_SCRIPT = r'''
import asyncio, json, math, sys, time
from mavsdk.asyncio import Mavsdk, Configuration, ComponentType
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw

URL = sys.argv[1]

def report(step, ok, detail):
    print(json.dumps({"step": step, "ok": bool(ok), "detail": str(detail)}), flush=True)

async def first(agen):
    async for x in agen:
        return x

async def until(agen_factory, cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        x = await asyncio.wait_for(first(agen_factory()), 5)
        if cond(x):
            return x
        await asyncio.sleep(0.2)
    return None

def metres(a, b):
    dn = (b.latitude_deg - a.latitude_deg) * 111_320.0
    de = (b.longitude_deg - a.longitude_deg) * 111_320.0 * math.cos(math.radians(a.latitude_deg))
    return math.hypot(dn, de)

async def step(name, coro, timeout=20):
    try:
        r = await asyncio.wait_for(coro, timeout)
        return r
    except Exception as e:
        report(name, False, f"{type(e).__name__}: {e}")
        raise

async def main():
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await sdk.add_any_connection(URL)
    system = await sdk.first_autopilot(timeout_s=10.0)
    report("first_autopilot", system is not None, "connected")
    tel, act, par = TelemetryAsync(system), ActionAsync(system), ParamAsync(system)
    mission, off = MissionRawAsync(system), OffboardAsync(system)
    ok = await until(lambda: tel.subscribe_health_all_ok(), bool, 15)
    report("health_all_ok", ok, ok)
    p = await step("get_all_params", par.get_all_params())
    n = len(p.int_params) + len(p.float_params)
    report("get_all_params", n > 0, f"{n} parameters: " + ", ".join(
        x.name for x in list(p.int_params) + list(p.float_params)))
    items = await step("download_mission", mission.download_mission())
    report("download_mission", True, f"{len(items)} items")
    await step("arm", act.arm())
    armed = await until(lambda: tel.subscribe_armed(), bool, 5)
    report("arm", armed, "armed")
    alt = await act.get_takeoff_altitude()
    await step("takeoff", act.takeoff())
    up = await until(lambda: tel.subscribe_position(),
                     lambda q: q.relative_altitude_m >= 0.8 * alt, 90)
    report("takeoff", up is not None, f"climbed to {up.relative_altitude_m:.0f} m of {alt:.0f}"
           if up else "did not climb")
    here = await first(tel.subscribe_position())
    target_lat = here.latitude_deg + 0.004
    await step("goto_location", act.goto_location(target_lat, here.longitude_deg,
                                                    here.absolute_altitude_m, 0.0))
    class T: pass
    goal = T(); goal.latitude_deg, goal.longitude_deg = target_lat, here.longitude_deg
    d0 = metres(here, goal)
    near = await until(lambda: tel.subscribe_position(), lambda q: metres(q, goal) < 150, 60)
    report("goto_location", near is not None, f"{d0:.0f} m to go -> within 150 m"
           if near else "did not get there")
    pv = await first(tel.subscribe_position_velocity_ned())
    await off.set_position_ned(PositionNedYaw(pv.position.north_m - 500.0,
                                              pv.position.east_m, pv.position.down_m, 180.0))
    await step("offboard start", off.start())
    await asyncio.sleep(1.0)
    mode = await asyncio.wait_for(first(tel.subscribe_flight_mode()), 5)
    start = pv.position.north_m
    moved = await until(lambda: tel.subscribe_position_velocity_ned(),
                        lambda q: q.position.north_m < start - 200.0, 40)
    offboard = "OFFBOARD" in str(mode) or mode == 7  # MAVSDK's FlightMode.OFFBOARD is 7
    report("offboard position", offboard and moved is not None,
           f"mode {'OFFBOARD' if offboard else mode}: flew "
           f"{start - moved.position.north_m:.0f} m south" if moved
           else f"mode {mode}: did not move south")
    await off.set_velocity_ned(VelocityNedYaw(0.0, 22.0, 0.0, 90.0))
    east = await until(lambda: tel.subscribe_position_velocity_ned(),
                       lambda q: q.velocity.east_m_s > 15.0 and abs(q.velocity.north_m_s) < 5,
                       40)
    report("offboard velocity", east is not None,
           f"v east {east.velocity.east_m_s:.1f} m/s" if east else "not flying east")
    await off.stop()
    home = await first(tel.subscribe_home())
    await step("return_to_launch", act.return_to_launch())
    here = await first(tel.subscribe_position())
    d_home = metres(here, home)
    rtl = await until(lambda: tel.subscribe_position(),
                      lambda q: metres(q, home) < max(200.0, 0.5 * d_home), 90)
    report("return_to_launch", rtl is not None, f"{d_home:.0f} m from home -> closer"
           if rtl else "not homing")
    await step("land", act.land())
    down = await until(lambda: tel.subscribe_in_air(), lambda a: not a, 120)
    report("land", down is not None, "landed" if down is not None else "still in the air")

try:
    asyncio.run(asyncio.wait_for(main(), 400))
except Exception as e:
    report("run", False, f"{type(e).__name__}: {e}")
'''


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


def mavproxy(python: str, port_base: int) -> bool:
    print("== MAVProxy against `phantom sim paper` (ardupilot flavour, U1 in the air)")
    vehicle = sim("paper", port_base)
    out: list[tuple[float, str]] = []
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
            time.sleep(4)
            marks = []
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
            reader.join(2)
    finally:
        stop(vehicle)
    clean = True
    for k, (t0, command) in enumerate(marks):
        t1 = marks[k + 1][0] if k + 1 < len(marks) else float("inf")
        lines = [line for t, line in out if t0 <= t < t1 and line.strip()]
        bad = [line for line in lines if FAILURE.search(line)]
        clean &= not bad
        print(f"-- {command}: {'ERROR' if bad else 'ok'}")
        for line in lines[:12]:
            print("   " + line)
    return clean


def mavsdk(python: str, port_base: int) -> bool:
    print("== MAVSDK-Python against `phantom sim plane --flavour px4` (U1 on the ground)")
    vehicle = sim("plane", port_base, "--flavour", "px4")
    clean = True
    try:
        with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
            f.write(MAVSDK_SCRIPT)
        res = subprocess.run([python, f.name, f"udpin://127.0.0.1:{port_base}"],
                             capture_output=True, text=True, timeout=600)
        Path(f.name).unlink()
    finally:
        stop(vehicle)
    steps = []
    for line in res.stdout.splitlines():
        try:
            steps.append(json.loads(line))
        except ValueError:
            continue
    for s in steps:
        clean &= s["ok"]
        print(f"-- {s['step']}: {'ok' if s['ok'] else 'FAILED'}: {s['detail']}")
    if not steps or res.returncode != 0:
        clean = False
        print(res.stderr[-2000:])
    return clean


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gcs-python", required=True, metavar="PY",
                   help="a Python with MAVProxy and mavsdk installed")
    p.add_argument("--port-base", type=int, default=55540)
    args = p.parse_args()
    ok_mp = mavproxy(args.gcs_python, args.port_base)
    ok_sdk = mavsdk(args.gcs_python, args.port_base + 100)
    print(f"MAVProxy {'clean' if ok_mp else 'NOT clean'}; "
          f"MAVSDK {'clean' if ok_sdk else 'NOT clean'}")
    return 0 if ok_mp and ok_sdk else 1


if __name__ == "__main__":
    sys.exit(main())
