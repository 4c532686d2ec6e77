"""The MAVSDK side of ``bench/interop_check.py``, run under the ground stations' Python
(which has mavsdk): one flight of one flavour, every step and every telemetry
subscription reported as a JSON line on stdout.

    GCS_PYTHON bench/interop_mavsdk.py udpin://127.0.0.1:PORT --flavour px4 [--skip STEP]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time

from mavsdk_wire import TELEMETRY_SOURCE, Point, Wire, first, metres, offset, until

OK, REFUSED, FAILED, TIMEOUT = "OK", "refused(intended)", "FAILED", "TIMEOUT"
FLIGHTS = {"ardupilot": "paper", "px4": "plane"}  # the mission each flavour flies
SKIPPABLE = ("goto", "offboard", "orbit", "rtl", "disarm", "land")  # in the order flown
TELEMETRY_WAIT = 8.0  # s for a subscription's first value

# -- MAVSDK ---------------------------------------------------------------------------------
# MAVSDK's answers that are the autopilot's refusal (a COMMAND_ACK that is not ACCEPTED)
REFUSALS = {"COMMAND_DENIED", "COMMAND_DENIED_NOT_LANDED", "FAILED", "UNSUPPORTED", "DENIED"}
# steps the real autopilot refuses, by flavour: ArduPlane (no QuadPlane) takes off, lands and
# orbits only from a mission or its own modes; both refuse a non-forced disarm in flight
INTENDED = {"ardupilot": {"takeoff", "land", "do_orbit", "disarm in flight"},
            "px4": {"disarm in flight"}}
ARDUPLANE_GUIDED = 15


class Flight:
    """One MAVSDK session: every step reported as a JSON line on stdout."""

    def __init__(self, flavour: str, skip: set[str]) -> None:
        self.flavour, self.skip = flavour, skip
        self.wire: Wire | None = None

    def report(self, kind: str, name: str, status: str, detail: str) -> None:
        print(json.dumps({"kind": kind, "name": name, "status": status,
                          "detail": str(detail)}), flush=True)

    async def act(self, name: str, coro, timeout: float = 30.0) -> bool:
        """Await one MAVSDK call: True when it succeeded; otherwise reported, as refused
        (intended) when the autopilot refused a step the real one refuses too."""
        from mavsdk.asyncio import MavsdkError

        mark = self.wire.mark()
        try:
            await asyncio.wait_for(coro, timeout)
            return True
        except TimeoutError:
            self.report("step", name, FAILED, f"no answer in {timeout:.0f} s; vehicle: "
                        f"{self.wire.since(mark)}")
        except MavsdkError as e:
            await asyncio.sleep(0.5)  # the STATUSTEXT that may follow the ACK
            result = getattr(getattr(e, "result", None), "name", type(e).__name__)
            status = REFUSED if name in INTENDED[self.flavour] and result in REFUSALS \
                else FAILED
            self.report("step", name, status, f"MAVSDK: {result}; vehicle: "
                        f"{self.wire.since(mark)}")
        return False

    def check(self, name: str, ok: bool, detail: str) -> None:
        self.report("step", name, OK if ok else FAILED, detail)

    async def run(self, url: str) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=20.0)
        self.check("first_autopilot", system is not None, "connected" if system
                   else "no autopilot in 20 s")
        if system is None:
            return
        self.wire = Wire(MavlinkDirectAsync(system))
        self.wire.start()
        self.tel, self.action = TelemetryAsync(system), ActionAsync(system)
        self.par, self.mission = ParamAsync(system), MissionRawAsync(system)
        self.off = OffboardAsync(system)
        await self._preflight()
        if not await self._arm():
            return
        # every subscription from just before the take-off: its STATUSTEXT comes in time
        sweep = asyncio.create_task(self._telemetry())
        await asyncio.sleep(0.5)
        flying = await self._takeoff()
        await sweep
        if not flying:
            return
        for step in (self._goto, self._offboard, self._orbit, self._rtl, self._disarm,
                     self._land):
            name = step.__name__.lstrip("_")
            if name in self.skip:
                continue
            try:
                await step()
            except Exception as e:  # the link is gone, most likely: nothing more to fly
                self.report("step", name, FAILED, f"{type(e).__name__}: {e}; the vehicle's "
                            f"last: {self.wire.tail()}")
                return

    async def _preflight(self) -> None:
        from mavsdk.plugins.mission_raw import MissionItem

        ok = await until(self.tel.subscribe_health_all_ok(), bool, 20)
        self.check("health_all_ok", ok, "all ok" if ok else "not all ok in 20 s")
        if await self.act("get_all_params", self._params(), 60):
            p = self._params_got
            n = len(p.int_params) + len(p.float_params)
            self.check("get_all_params", n > 0, f"{n}: " + ", ".join(
                x.name for x in [*p.int_params, *p.float_params]))
        here = await first(self.tel.subscribe_position())
        items = []
        for seq, north in enumerate((0.0, 800.0, 1600.0)):
            lat, lon = offset(here, north, 300.0)
            items.append(MissionItem(seq, 6, 16, int(seq == 0), 1, 0.0, 0.0, 0.0, math.nan,
                                     round(lat * 1e7), round(lon * 1e7), 100.0, 0))
        if await self.act("mission upload", self.mission.upload_mission(items), 30) \
                and await self.act("mission download", self._download(), 30):
            got = self._mission_got
            same = [(i.command, i.x, i.y) for i in got] == \
                [(i.command, i.x, i.y) for i in items]
            self.check("mission upload/download", same, f"{len(items)} up, {len(got)} down"
                       + ("" if same else ": not the same items"))

    async def _params(self) -> None:
        self._params_got = await self.par.get_all_params()

    async def _download(self) -> None:
        self._mission_got = await self.mission.download_mission()

    async def _arm(self) -> bool:
        if not await self.act("arm", self.action.arm()):
            return False
        armed = await until(self.tel.subscribe_armed(), bool, 5)
        self.check("arm", armed, "armed" if armed else "ACCEPTED but not armed in 5 s")
        return bool(armed)

    async def _takeoff(self) -> bool:
        """Take off (True when in the air after it)."""
        alt = await self.action.get_takeoff_altitude()
        in_air = await first(self.tel.subscribe_in_air())
        mark = self.wire.mark()
        if await self.act("takeoff", self.action.takeoff()):
            up = await until(self.tel.subscribe_position(),
                             lambda q: q.relative_altitude_m >= 0.8 * alt, 120)
            self.check("takeoff", up is not None,
                       f"climbed to {up.relative_altitude_m:.0f} m of {alt:.0f}" if up
                       else f"did not climb; vehicle: {self.wire.since(mark)}")
        else:
            return in_air  # refused: an air start flies on, a ground start is done
        return True

    async def _telemetry(self) -> None:
        """Every telemetry subscription's first value (or its time-out)."""
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        names = sorted(n for n in dir(TelemetryAsync) if n.startswith("subscribe_"))
        values = await asyncio.gather(*(first(getattr(self.tel, n)(), TELEMETRY_WAIT)
                                        for n in names), return_exceptions=True)
        late = [n.removeprefix("subscribe_") for n, v in zip(names, values, strict=True)
                if isinstance(v, TimeoutError)]
        asked = dict(zip(late, await asyncio.gather(*(self._ask(n) for n in late)),
                         strict=True))
        for name, v in zip(names, values, strict=True):
            short = name.removeprefix("subscribe_")
            if isinstance(v, TimeoutError):
                self.report("telemetry", short, TIMEOUT,
                            f"{TELEMETRY_SOURCE.get(short, '?')}; {asked[short]}")
            elif isinstance(v, BaseException):
                self.report("telemetry", short, FAILED, f"{type(v).__name__}: {v}")
            else:
                self.report("telemetry", short, OK, " ".join(str(v).split())[:90])

    async def _ask(self, name: str) -> str:
        """Ask for a subscription's message at 2 Hz (its set_rate_*) and wait again: whether
        the vehicle has it at all."""
        from mavsdk.asyncio import MavsdkError

        set_rate = getattr(self.tel, f"set_rate_{name}", None)
        if set_rate is None:
            return "no set_rate_ to ask for it"
        try:
            await asyncio.wait_for(set_rate(2.0), 10)
        except (MavsdkError, TimeoutError) as e:
            return f"set_rate_{name}: " + getattr(getattr(e, "result", None), "name",
                                                   "no answer")
        try:
            await first(getattr(self.tel, f"subscribe_{name}")(), TELEMETRY_WAIT)
        except TimeoutError:
            return f"set_rate_{name} ACCEPTED, still nothing"
        return f"comes once asked (set_rate_{name})"

    async def _disarm(self) -> None:
        """A disarm in flight, which the autopilot must refuse (a forced one it would take)."""
        if await self.act("disarm in flight", self.action.disarm(), 15):
            self.check("disarm in flight", False, "ACCEPTED: disarmed in the air")
        elif not await first(self.tel.subscribe_armed()):
            self.check("disarm in flight", False, "refused, but disarmed in the air")

    async def _speed(self) -> float:
        fw = await first(self.tel.subscribe_fixedwing_metrics())
        return max(fw.groundspeed_m_s, 15.0)

    async def _goto(self) -> None:
        here = await first(self.tel.subscribe_position())
        pv = await first(self.tel.subscribe_position_velocity_ned())
        v = await self._speed()
        course = math.atan2(pv.velocity.east_m_s, pv.velocity.north_m_s)
        d = max(600.0, 30.0 * v)  # ahead, and 60 degrees to the right
        goal = Point(*offset(here, d * math.cos(course + 1.0), d * math.sin(course + 1.0)))
        mark = self.wire.mark()
        if not await self.act("goto_location", self.action.goto_location(
                goal.latitude_deg, goal.longitude_deg, here.absolute_altitude_m, 0.0)):
            return
        d0 = metres(here, goal)
        near = await until(self.tel.subscribe_position(),
                           lambda q: metres(q, goal) < max(150.0, 0.25 * d0), 120)
        self.check("goto_location", near is not None, f"{d0:.0f} m to go -> "
                   f"{metres(near, goal):.0f} m" if near
                   else f"did not get there; vehicle: {self.wire.since(mark)}")

    def _is_offboard(self, mode) -> bool:
        """PX4's OFFBOARD, or ArduPlane's GUIDED (which MAVSDK's telemetry, having no GUIDED,
        shows as UNKNOWN: its heartbeat's custom mode tells)."""
        name = getattr(mode, "name", str(mode))
        if self.flavour == "ardupilot":  # a named mode is not GUIDED (the heartbeat seen
            # through MavlinkDirect may lag the telemetry plugin's)
            return name == "UNKNOWN" and self.wire.custom_mode == ARDUPLANE_GUIDED
        return name == "OFFBOARD"

    def _mode(self, mode) -> str:
        return f"{mode.name} (custom {self.wire.custom_mode})"

    async def _offboard(self) -> None:
        from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw

        pv = await first(self.tel.subscribe_position_velocity_ned())
        v = await self._speed()
        d = max(800.0, 40.0 * v)  # south of it
        start = pv.position.north_m
        await self.off.set_position_ned(PositionNedYaw(
            start - d, pv.position.east_m, pv.position.down_m, 180.0))
        if not await self.act("offboard position", self.off.start()):
            return
        await asyncio.sleep(1.0)
        mode = await first(self.tel.subscribe_flight_mode())
        moved = await until(self.tel.subscribe_position_velocity_ned(),
                            lambda q: q.position.north_m < start - 0.4 * d, 150)
        self.check("offboard position", self._is_offboard(mode) and moved is not None,
                   f"mode {self._mode(mode)}: " + (f"flew {start - moved.position.north_m:.0f} m "
                                            f"south of {d:.0f}" if moved
                                            else "did not go south"))
        await self.off.set_velocity_ned(VelocityNedYaw(0.0, v, 0.0, 90.0))
        east = await until(self.tel.subscribe_position_velocity_ned(),
                           lambda q: q.velocity.east_m_s > 0.8 * v
                           and abs(q.velocity.north_m_s) < 0.25 * v, 120)
        mode = await first(self.tel.subscribe_flight_mode())
        self.check("offboard velocity", self._is_offboard(mode) and east is not None,
                   f"mode {self._mode(mode)}: " + (
                       f"v east {east.velocity.east_m_s:.1f} m/s, north "
                       f"{east.velocity.north_m_s:.1f} (asked {v:.1f} east)" if east
                       else "not flying east"))
        if await self.act("offboard stop", self.off.stop()):
            mode = await first(self.tel.subscribe_flight_mode())
            self.check("offboard stop", not self._is_offboard(mode), f"mode {mode.name}")

    async def _orbit(self) -> None:
        from mavsdk.plugins.action import OrbitYawBehavior

        here = await first(self.tel.subscribe_position())
        pv = await first(self.tel.subscribe_position_velocity_ned())
        v = await self._speed()
        radius = max(150.0, 1.5 * v * v / 9.8)  # a bank of about 34 degrees
        # clockwise (radius > 0), the centre on the right: the vehicle is on the circle
        right = math.atan2(pv.velocity.east_m_s, pv.velocity.north_m_s) + math.pi / 2
        centre = Point(*offset(here, radius * math.cos(right), radius * math.sin(right)))
        mark = self.wire.mark()
        if not await self.act("do_orbit", self.action.do_orbit(
                radius, v, OrbitYawBehavior.HOLD_FRONT_TANGENT_TO_CIRCLE,
                centre.latitude_deg, centre.longitude_deg, here.absolute_altitude_m)):
            return
        lap = 2 * math.pi * radius / v
        seen = []  # the distance from the centre every 2 s for two laps
        end = time.monotonic() + min(2 * lap, 150.0)
        while time.monotonic() < end:
            seen.append(metres(await first(self.tel.subscribe_position()), centre))
            await asyncio.sleep(2.0)
        mode = await first(self.tel.subscribe_flight_mode())
        # the second lap (the first enters it: a vehicle turning the other way in Hold
        # reverses its turn within its turn-acceleration limit, as an airframe does)
        held = seen[len(seen) // 2:]
        ok = bool(held) and all(abs(r - radius) < 0.1 * radius for r in held)
        self.check("do_orbit", ok, f"mode {self._mode(mode)}: radius {radius:.0f} m, from the "
                   "centre every 2 s: " + " ".join(f"{r:.0f}" for r in seen) if seen
                   else f"no position; vehicle: {self.wire.since(mark)}")

    async def _rtl(self) -> None:
        home = await first(self.tel.subscribe_home())
        here = await first(self.tel.subscribe_position())
        d_home = metres(here, home)
        if await self.act("return_to_launch", self.action.return_to_launch()):
            rtl = await until(self.tel.subscribe_position(),
                              lambda q: metres(q, home) < max(250.0, 0.6 * d_home), 150)
            mode = await first(self.tel.subscribe_flight_mode())
            self.check("return_to_launch", rtl is not None, f"mode {mode.name}: "
                       f"{d_home:.0f} m from home -> {metres(rtl, home):.0f} m" if rtl
                       else f"mode {mode.name}: not homing from {d_home:.0f} m")

    async def _land(self) -> None:
        if not await self.act("land", self.action.land()):
            return
        down = await until(self.tel.subscribe_in_air(), lambda a: not a, 150)
        disarmed = down is not None and await until(self.tel.subscribe_armed(),
                                                    lambda a: not a, 15) is not None
        self.check("land", down is not None, "landed, " + ("disarmed" if disarmed
                                                           else "still armed")
                   if down is not None else "still in the air")


def mavsdk_child(url: str, flavour: str, skip: set[str]) -> int:
    """The MAVSDK side (run under the ground stations' Python)."""
    flight = Flight(flavour, skip)
    try:
        asyncio.run(asyncio.wait_for(flight.run(url), 900))
    except Exception as e:  # reported, whatever it was
        flight.report("step", "run", FAILED, f"{type(e).__name__}: {e}")
        return 1
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("url")
    p.add_argument("--flavour", choices=sorted(FLIGHTS), required=True)
    p.add_argument("--skip", action="append", default=[], choices=SKIPPABLE)
    args = p.parse_args()
    return mavsdk_child(args.url, args.flavour, set(args.skip))


if __name__ == "__main__":
    sys.exit(main())
