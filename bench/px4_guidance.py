"""How real PX4 (SIH fixed wing, OFFBOARD) flies a moving reference, per way of sending it:
the measurements behind the px4 profile. Needs a PX4 SITL bundle (not run in CI):

    python bench/px4_guidance.py --px4 ../shared/px4 [--speedup 5] [--port-base 47100]

One PX4 instance (the `sih` scenario's U1 home) takes off to 60 m, then flies OFFBOARD
against a reference that starts 30 m ahead of it on its course at 11.5 m/s, goes straight
for 40 s, turns left at 0.03 rad/s (a 383 m radius) for 60 s, then goes straight again.
Each variant is a fresh instance:

- ``pos``: SET_POSITION_TARGET_GLOBAL_INT with the position only;
- ``posvel``: position and velocity (a line to follow);
- ``posvelacc``: position, velocity and the turn's normal acceleration (its curvature);
- ``+trim``: with the along-track loop closed through FW_AIRSPD_TRIM (PARAM_SET), the
  trim being the reference's speed plus 0.15 1/s times the along-track error.

Printed per variant: the largest cross-track and along-track errors after the first 30 s,
and the RMS distance. ``--probe`` instead holds a straight line and steps FW_AIRSPD_TRIM
from 11 to 18 m/s, printing the ground speed, airspeed, climb rate and throttle each makes.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.loader import load  # noqa: E402
from mission.px4 import Px4Options, Px4Sitl  # noqa: E402
from planner.geodesy import Geodetic  # noqa: E402

M = mavutil.mavlink
IGNORE_VEL, IGNORE_ACC, IGNORE_YAW, IGNORE_YAW_RATE = 56, 448, 1024, 2048
VARIANTS = ("pos", "posvel", "posvelacc", "pos+trim", "posvel+trim", "posvelacc+trim")
V_REF, W_REF, K_ALONG = 11.5, 0.03, 0.15
TRIM_STEPS = (11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0)


class Vehicle:
    """One PX4 instance on its offboard link: its latest position, mode and airspeed."""

    def __init__(self, url: str, geo: Geodetic) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=255)
        self.geo = geo
        self.pos: tuple[float, ...] | None = None  # t, x, y, up, vx, vy
        self.mode = 0
        self.air = 0.0
        self.throttle = 0

    def pump(self, wait: float = 0.0) -> None:
        end = time.monotonic() + wait
        while True:
            msg = self.conn.recv_match(blocking=wait > 0,
                                       timeout=max(0.0, end - time.monotonic()))
            if msg is None:
                if time.monotonic() >= end:
                    return
                continue
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT":
                x, y, up = self.geo.to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
                self.pos = (msg.time_boot_ms * 1e-3, x, y, up, msg.vy * 0.01, msg.vx * 0.01)
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.mode = msg.custom_mode
            elif kind == "VFR_HUD":
                self.air, self.throttle = msg.airspeed, msg.throttle
            if wait == 0 and time.monotonic() >= end:
                return

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def take_off(self, alt_amsl: float, speedup: float) -> None:
        while self.pos is None:
            self.pump(0.5)
            self.heartbeat()
        for _ in range(10):  # its checks settle
            self.pump(0.5)
            self.heartbeat()
        nan = math.nan
        self.conn.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan,
                                        alt_amsl)
        self.pump(0.3)
        self.conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                        0, 0)
        deadline = time.monotonic() + 200.0 / speedup + 30.0
        while not (self.pos[3] > 55.0 and (self.mode >> 24) == 3):  # AUTO.LOITER, up
            if time.monotonic() > deadline:
                raise SystemExit("PX4 did not take off")
            self.pump(0.5)
            self.heartbeat()

    def trim(self, value: float) -> None:
        self.conn.mav.param_set_send(1, 1, b"FW_AIRSPD_TRIM", value, M.MAV_PARAM_TYPE_REAL32)


def reference(t0: float, x0: float, y0: float, c0: float):
    """The reference at time t: (x, y, heading, turn rate)."""
    rx, ry = x0 + 30 * math.cos(c0), y0 + 30 * math.sin(c0)

    def at(t: float) -> tuple[float, float, float, float]:
        s = t - t0
        if s < 40:
            return rx + V_REF * s * math.cos(c0), ry + V_REF * s * math.sin(c0), c0, 0.0
        ax, ay = rx + V_REF * 40 * math.cos(c0), ry + V_REF * 40 * math.sin(c0)
        r = V_REF / W_REF
        cx, cy = ax - r * math.sin(c0), ay + r * math.cos(c0)  # a left turn
        h = c0 + W_REF * min(s - 40, 60)
        px, py = cx + r * math.sin(h), cy - r * math.cos(h)
        if s <= 100:
            return px, py, h, W_REF
        d = s - 100
        return px + V_REF * d * math.cos(h), py + V_REF * d * math.sin(h), h, 0.0
    return at


def send(v: Vehicle, variant: str, ref, t: float, up: float) -> None:
    x, y, h, w = ref(t)
    vx, vy = V_REF * math.cos(h), V_REF * math.sin(h)
    mask = IGNORE_YAW | IGNORE_YAW_RATE
    if not variant.startswith("posvelacc"):
        mask |= IGNORE_ACC
    if not variant.startswith("posvel"):
        mask |= IGNORE_VEL
    lat, lon, alt = v.geo.to_int(x, y, up)
    v.conn.mav.set_position_target_global_int_send(
        int(t * 1000), 1, 1, M.MAV_FRAME_GLOBAL_INT, mask, lat, lon, alt, vy, vx, 0.0,
        w * vx, -w * vy, 0.0, 0.0, 0.0)  # NED: north, east; the turn's w x v


def errors(pos: tuple[float, ...], ref) -> tuple[float, float]:
    t, x, y = pos[:3]
    rx, ry, h, _ = ref(t)
    dx, dy = rx - x, ry - y
    return dx * math.cos(h) + dy * math.sin(h), -dx * math.sin(h) + dy * math.cos(h)


def fly(bundle: Path, variant: str, speedup: float, base: int, workdir: Path) -> str:
    m = load("sih")
    geo = Geodetic(m.origin.lat, m.origin.lon, m.origin.alt)
    with Px4Sitl(m, Px4Options(bundle, speedup, base, workdir / variant), only=("U1",)):
        v = Vehicle(f"udpin:127.0.0.1:{base}", geo)
        v.take_off(m.origin.alt + 60.0, speedup)
        t0, x0, y0, up0, vx0, vy0 = v.pos
        ref = reference(t0, x0, y0, math.atan2(vy0, vx0))
        for _ in range(10):  # PX4 leaves OFFBOARD unless setpoints already stream
            send(v, variant, ref, v.pos[0] + 0.1, up0)
            v.pump(0.1 / speedup)
        v.conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        if variant == "probe":
            return probe(v, ref, up0, speedup)
        rows, nxt, trim_sent = [], 0.0, (None, -math.inf)
        while v.pos[0] - t0 < 150:
            t = v.pos[0]
            if t >= nxt:
                nxt = t + 0.1
                send(v, variant, ref, t + 0.1, up0)
                v.heartbeat()
                along, cross = errors(v.pos, ref)
                if "+trim" in variant:
                    trim = round(min(max(V_REF + K_ALONG * along, 10.5), 16.0) * 2) / 2
                    if trim != trim_sent[0] and t - trim_sent[1] > 0.5:
                        v.trim(trim)
                        trim_sent = (trim, t)
                if t - t0 > 30:
                    rows.append((along, cross))
            v.pump(0.02 / speedup)
    worst_cross = max(abs(c) for _, c in rows)
    worst_along = max(abs(a) for a, _ in rows)
    rms = math.sqrt(statistics.mean(a * a + c * c for a, c in rows))
    return (f"{variant:<16} after 30 s: max |cross| {worst_cross:6.1f} m, max |along| "
            f"{worst_along:6.1f} m, RMS distance {rms:6.1f} m")


def probe(v: Vehicle, ref, up: float, speedup: float) -> str:
    """A straight line at each trim in turn: what the airframe makes of it."""
    lines, t_step, k, samples, nxt = [], v.pos[0], -1, [], 0.0
    straight = reference(v.pos[0], *v.pos[1:3], ref(v.pos[0])[2])
    while k < len(TRIM_STEPS):
        t = v.pos[0]
        if t >= nxt:
            nxt = t + 0.1
            send(v, "posvel", lambda s: (*straight(s)[:3], 0.0), t + 0.1, up)
            v.heartbeat()
        if t - t_step > 25:
            if k >= 0:
                late = samples[len(samples) // 2:]
                gs = statistics.mean(math.hypot(p[4], p[5]) for p in late)
                climb = (late[-1][3] - late[0][3]) / (late[-1][0] - late[0][0])
                lines.append(f"trim {TRIM_STEPS[k]:4.1f}: ground {gs:5.2f} m/s, airspeed (EAS) "
                             f"{v.air:5.2f}, climb {climb:+.2f} m/s, throttle {v.throttle} %")
            k, t_step, samples = k + 1, t, []
            if k < len(TRIM_STEPS):
                v.trim(TRIM_STEPS[k])
        samples.append(v.pos)
        v.pump(0.02 / speedup)
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--px4", required=True, metavar="PATH", help="the PX4 SITL bundle")
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--port-base", type=int, default=47100)
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--probe", action="store_true", help="step the trim instead")
    p.add_argument("--workdir", default="runs/px4-guidance")
    args = p.parse_args()
    variants = ["probe"] if args.probe else args.variants.split(",")
    for k, variant in enumerate(variants):
        print(fly(Path(args.px4), variant, args.speedup, args.port_base + 100 * k,
                  Path(args.workdir)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
