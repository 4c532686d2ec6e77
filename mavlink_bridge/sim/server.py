"""The simulator process: N autopilot endpoints on UDP, one clock, one vectorised step.

The loop advances every vehicle in ticks of simulated time, sends each telemetry message
when its interval is due (stamped with the state's own ``time_boot_ms``), and waits on
all sockets for the next event. ``speedup`` scales the clock, so every interval and
timestamp stays consistent with it. In lockstep (:mod:`mavlink_bridge.lockstep`) the clock
is the steps': the loop steps only as far as the bridge has granted, then waits for it.
"""

from __future__ import annotations

import heapq
import math
import selectors
import signal
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from mavlink_bridge.channel import Channel, Message, signing_key
from mavlink_bridge.clock import Clock, SteppedClock
from mavlink_bridge.link import UdpTransport
from mavlink_bridge.lockstep import RESEND, SimLockstep
from mavlink_bridge.sim import flavours
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.autopilot import Autopilot
from mavlink_bridge.sim.telemetry import FIELDS, GLOBAL_POSITION_INT, fields
from planner.geodesy import Geodetic

AUTOPILOT_COMPID = 1


@dataclass(frozen=True)
class SimVehicle:
    """One endpoint: where it sends (``url``), the port it listens on, its initial
    state (ENU m, rad, m/s, rad/s, m above the origin) and limits."""

    id: str
    sysid: int
    url: str
    local_port: int | None
    x: float
    y: float
    heading: float
    speed: float
    turn_rate: float
    alt: float
    v_min: float
    v_max: float
    w_max: float
    r_min: float
    f_max: float
    decel: float
    tau_max: float
    on_ground: bool = False
    g_tan_bank: float = math.inf  # g tan(bank limit), m/s^2


REBOOT_S = 2.0  # s of simulated time a rebooting vehicle is silent
DUE_EPS = 1e-6  # s: what is due this close after a step is sent at it
PHASES = 4  # ticks the vehicles' telemetry is spread over (each vehicle keeps one), from the
# first after the whole tenths of a second
PHASE_GROUP = 16  # vehicles a phase takes in turn: a small team's telemetry in one wake
# a vehicle flying steadily (in the air, following setpoints or circling) is supervised
# (battery, setpoint timeout, fence, a timed loiter's end) every SUPERVISE_EVERY ticks, at
# 10 Hz as ArduPlane's and PX4's checks run, the team spread over the ticks; one taking off,
# landing, on the ground or flying to a point every tick. At 1,024 vehicles supervising
# each every tick was a fifth of the simulator's time.
SUPERVISE_EVERY = 5
FIX_TEAM = 16  # vehicles from which a step's positions are converted for the team at once
# (four in arrays took 55 us, one at a time 11)


@dataclass(frozen=True)
class SimConfig:
    vehicles: tuple[SimVehicle, ...]
    origin: tuple[float, float, float]
    speedup: float = 1.0
    gcs_sysid: int | None = None  # obey only this system (None: any, as ArduPilot does)
    signing: str | None = None
    timeout: float = 1.5  # s of simulated time without setpoints before loitering
    flavour: str = "ardupilot"
    wind: tuple[float, float] = (0.0, 0.0)
    wind_layers: tuple[tuple[float, float, float], ...] = ()  # above, east, north
    noise: float = 0.0
    seed: int = 0
    tick: float = 0.02  # s of simulated time per dynamics step
    duration: float = math.inf  # s of simulated time, then exit
    takeoff_alt: float = 60.0  # m above home: TKOFF_ALT
    ready_after: float = 0.0  # s of simulated time before the arming checks pass
    refuse_arm: str | None = None  # fault injection: every arm refused with this reason
    # fault injection: (vehicle id, simulated time) of reboots; each is silent REBOOT_S
    reboots: tuple[tuple[str, float], ...] = ()
    # fault injection: (vehicle id, simulated time, x, y, until): from then on (until then)
    # the vehicle flies to that ENU point (and circles it) whatever its setpoints say, at
    # their altitude
    diverts: tuple[tuple[str, float, float, float, float], ...] = ()
    # weather: (simulated time, east, north) from which the wind below any layer is that
    wind_shifts: tuple[tuple[float, float, float], ...] = ()
    lockstep: bool = False  # step only as far as the bridge grants (mavlink_bridge.lockstep)


@dataclass
class Simulator:
    config: SimConfig
    clock: Clock = field(init=False)

    def __post_init__(self) -> None:
        c = self.config
        vs = c.vehicles
        self.clock = SteppedClock(c.speedup) if c.lockstep else Clock(c.speedup)
        self.geo = Geodetic(*c.origin)
        arr = lambda name: np.array([getattr(v, name) for v in vs], float)  # noqa: E731
        self.state = V.FleetState(arr("x"), arr("y"), arr("heading"), arr("speed"),
                                    arr("turn_rate"), arr("alt"), ~arr("on_ground").astype(bool))
        self.limits = V.VehicleLimits(arr("v_min"), arr("v_max"), arr("w_max"), arr("r_min"),
                                      arr("f_max"), arr("decel"), arr("tau_max"),
                                      arr("g_tan_bank"))
        self.cmd = V.FleetCommand.idle(len(vs), self.state.alt)
        self.wind = V.Wind(*c.wind, noise=c.noise, rng=np.random.default_rng(c.seed),
                           layers=np.array(c.wind_layers, float) if c.wind_layers else None)
        key = signing_key(c.signing) if c.signing else None
        self.autopilots: list[Autopilot] = []
        flavour = flavours.get(c.flavour)
        for i, v in enumerate(vs):
            ch = Channel(UdpTransport(v.url, v.local_port), v.sysid, AUTOPILOT_COMPID, key)
            # home: where it stands (a ground start), or the ground below where it booted
            # in the air (flat ground at the origin's altitude)
            home = (v.x, v.y, v.alt if v.on_ground else 0.0)
            # the autopilot's bank limit: the airframe's, else the flavour's default
            bank = (math.degrees(math.atan(v.g_tan_bank / V.GRAVITY)) if math.isfinite(
                v.g_tan_bank) else flavour.bank_default)
            self.autopilots.append(Autopilot(
                i, v.id, v.sysid, ch, self.geo, c.gcs_sysid, flavour, home,
                c.timeout, 1.2 * v.r_min, takeoff_alt=c.takeoff_alt, ready_after=c.ready_after,
                refuse_arm=c.refuse_arm,
                airspeeds=(v.v_min, 0.5 * (v.v_min + v.v_max), v.v_max), bank_max=bank))
            self.autopilots[-1].wind = self._wind_here(i)
        for i in range(len(self.autopilots)):
            self._apply_params(i)
            self.autopilots[i].unix = self.clock.unix
        self.lockstep = SimLockstep([ap.ch for ap in self.autopilots], self.clock,
                                    c.gcs_sysid) if isinstance(self.clock, SteppedClock) \
            else None
        self._reboots = sorted((t, vid) for vid, t in c.reboots)
        self._shifts = sorted(c.wind_shifts)
        for vid, t, x, y, until in c.diverts:
            for ap in self.autopilots:
                if ap.id == vid:
                    ap.divert = (t, x, y, until)
        self.t_state = 0.0
        self.dv = np.zeros(len(vs))  # each vehicle's airspeed rate over the last step
        self._ticks = 0  # steps taken
        # each vehicle's streams: message id -> when it is next due; and the vehicles'
        # wakes, one a vehicle (its streams' first), in a heap of (t, vehicle): a large
        # team's streams each in the heap were 25,000 pops a second at 1,024 vehicles
        self._next: list[dict[int, float]] = [
            {m: self._on_grid(i, 0.0, ap.intervals[m]) for m in ap.intervals}
            for i, ap in enumerate(self.autopilots)]
        self._wake_at = [min(n.values(), default=math.inf) for n in self._next]
        self._wakes = [(t, i) for i, t in enumerate(self._wake_at) if t < math.inf]
        heapq.heapify(self._wakes)
        self._asked: set[int] = set()  # vehicles with a REQUEST_MESSAGE to answer
        self._stop = False
        self._floats_of = self.state  # the state self._floats reads out
        self._floats = self.state.floats()
        self._fixes_of: V.FleetState | None = None  # the state self._fixes converts
        self._fixes: list[tuple[int, int, float]] = []

    # -- one iteration ---------------------------------------------------------------
    def advance(self, now: float) -> None:
        tick = self.config.tick
        while self._reboots and self._reboots[0][0] <= self.t_state:
            _, vid = self._reboots.pop(0)
            for i, ap in enumerate(self.autopilots):
                if ap.id == vid:
                    ap.reboot(self.t_state, REBOOT_S, self.state, self.cmd)
                    while ap.changed_intervals:
                        self._reschedule(i, ap.changed_intervals.pop())
        while self._shifts and self._shifts[0][0] <= self.t_state:
            _, self.wind.east, self.wind.north = self._shifts.pop(0)
            for i, ap in enumerate(self.autopilots):
                ap.wind = self._wind_here(i)
        aps = self.autopilots
        while self.t_state + tick <= now + 1e-9:
            for i in self._supervised().tolist():
                aps[i].supervise(self.t_state, self.state, self.cmd)
            before = self.state.v
            self.state = V.step(self.state, self.cmd, self.limits, self.t_state, tick,
                                self.wind, self.geo.alt0)
            self.dv = (self.state.v - before) / tick
            self.t_state += tick
            self._ticks += 1
            if self.wind.layers is not None:  # the air each vehicle is in now
                for i, ap in enumerate(self.autopilots):
                    ap.wind = self._wind_here(i)

    def _supervised(self) -> np.ndarray:
        """The vehicles supervised this tick: every one not flying steadily, and every
        ``SUPERVISE_EVERY``-th of the rest, in turn."""
        mode = self.cmd.mode
        steady = self.state.airborne & ((mode == V.TRACK) | (mode == V.LINE)
                                        | (mode == V.LOITER))
        landing = [i for i, ap in enumerate(self.autopilots) if ap.landing]
        if landing:
            steady[landing] = False
        steady[self._ticks % SUPERVISE_EVERY::SUPERVISE_EVERY] = False
        return np.flatnonzero(~steady)

    def send_due(self) -> None:
        """Send every message whose interval has come, at the state's time: each
        vehicle's together, in one datagram, as an autopilot's UDP port sends a loop's."""
        t = self.t_state
        wakes, wake_at = self._wakes, self._wake_at
        batches: dict[int, list[Message | tuple[int, tuple]]] = {}
        until = t + DUE_EPS  # sums of intervals and of ticks round apart
        while wakes and wakes[0][0] <= until:
            tw, i = heapq.heappop(wakes)
            if tw != wake_at[i]:
                continue  # superseded by an earlier wake (a SET_MESSAGE_INTERVAL)
            ap, nexts = self.autopilots[i], self._next[i]
            due = sorted((tn, m) for m, tn in nexts.items() if tn <= until)
            for _, msg_id in due:
                interval = ap.intervals.get(msg_id, math.inf)
                if not math.isfinite(interval):
                    del nexts[msg_id]  # off: looked at, not sent
                    continue
                if t >= ap.silent_until:
                    batches.setdefault(i, []).append(self._stream(ap, msg_id, t))
                # the next on the vehicle's grid (after a stall too: no burst to catch up)
                nexts[msg_id] = self._on_grid(i, t + 2 * DUE_EPS, interval)
            wake_at[i] = min(nexts.values(), default=math.inf)
            if wake_at[i] < math.inf:
                heapq.heappush(wakes, (wake_at[i], i))
        for i in self._asked:
            ap = self.autopilots[i]
            while ap.pending_requests:
                batches.setdefault(i, []).append(
                    self._stream(ap, ap.pending_requests.pop(0), t))
        self._asked.clear()
        for i, msgs in batches.items():
            ap = self.autopilots[i]
            if self.lockstep is not None:
                self.lockstep.mark(i)
            msgs.extend(ap.outbox)
            ap.outbox.clear()
            ap.ch.send_many(msgs)

    def _reschedule(self, i: int, msg_id: int) -> None:
        # the first at once (as before), the rest on the vehicle's grid
        self._next[i][msg_id] = self.t_state
        if self.t_state < self._wake_at[i]:
            self._wake_at[i] = self.t_state
            heapq.heappush(self._wakes, (self.t_state, i))

    def _on_grid(self, i: int, t: float, interval: float) -> float:
        """The first time from ``t`` on vehicle ``i``'s grid of ``interval``: its streams
        keep one phase whenever they were asked for, so that the messages of one loop go
        out together in one datagram, as an autopilot's do (each with the phase of its
        SET_MESSAGE_INTERVAL, a large team's went a datagram each); vehicles are spread
        over ``PHASES`` ticks in groups of ``PHASE_GROUP``. A stream that is off (or
        ``interval`` not positive) is due at ``t``: it is looked at and not sent."""
        if not 0.0 < interval < math.inf:
            return t
        phase = ((i // PHASE_GROUP) % PHASES + 1) * self.config.tick
        k = math.ceil((t - phase) / interval - 1e-9)
        return phase + k * interval

    def _wind_here(self, i: int) -> tuple[float, float]:
        e, n = self.wind.at(self.state.alt[i])
        return float(e), float(n)

    def _stream(self, ap: Autopilot, msg_id: int, t: float) -> Message | tuple[int, tuple]:
        """What stream ``msg_id`` sends now: the high-rate ones (``telemetry.FIELDS``) as
        (id, fields), framed with no message object between; the others as messages."""
        noise = (0.0, 0.0)
        if self.wind.noise > 0:
            noise = tuple(self.wind.rng.normal(0.0, self.wind.noise, 2))
        # read out once a step, not once a message: each step makes a new state (only the
        # supervision before it writes into the old one)
        if self._floats_of is not self.state:
            self._floats_of, self._floats = self.state, self.state.floats()
        if msg_id in FIELDS:
            fix = None
            if msg_id == GLOBAL_POSITION_INT and self.wind.noise <= 0 \
                    and len(self.autopilots) >= FIX_TEAM:
                fix = self._fix(ap.index)
            return msg_id, fields(ap, msg_id, t, ap.boot_ms(t), self._floats, noise,
                                  self._wind_here(ap.index), fix)
        c = ap.ch.counters
        return ap.telemetry(msg_id, t, ap.boot_ms(t), self._floats,
                            c.malformed + c.bad_signature, noise, self._wind_here(ap.index),
                            float(self.dv[ap.index]))

    def _fix(self, i: int) -> tuple[int, int, float]:
        """Vehicle ``i``'s (lat degE7, lon degE7, alt m) now: the team's converted at
        once, the first time a step asks (one at a time was a tenth of the simulator's
        time at 1,024 vehicles)."""
        if self._fixes_of is not self.state:
            s = self.state
            lat, lon, alt = self.geo.to_geodetic_many(s.x, s.y, s.alt)
            self._fixes_of = s
            self._fixes = list(zip(np.round(lat * 1e7).astype(np.int64).tolist(),
                                   np.round(lon * 1e7).astype(np.int64).tolist(),
                                   alt.tolist(), strict=True))
        return self._fixes[i]

    def receive(self, i: int) -> None:
        ap = self.autopilots[i]
        now = self.clock.now()
        ls = self.lockstep
        if ls is None:
            self.advance(now)  # the state as it is when the message arrives
        if ls is not None:
            ls.mark(i)  # answers are sent at the step the simulator stands at
        for msg in ap.ch.poll():
            if ls is not None and ls.take(i, msg):
                continue  # the bridge's grant: the simulator's, not the autopilot's
            if self.t_state >= ap.silent_until:  # a rebooting vehicle hears nothing
                ap.handle(msg, now, self.state, self.cmd)
        if ap.pending_requests:
            self._asked.add(i)
        while ap.outbox:
            ap.ch.send(ap.outbox.pop(0))
        while ap.changed_intervals:
            self._reschedule(i, ap.changed_intervals.pop())
        if ap.params_changed:
            self._apply_params(i)

    def _apply_params(self, i: int) -> None:
        """What a parameter changes in how vehicle ``i`` flies: its bank limit (ArduPlane's
        ROLL_LIMIT_DEG, PX4's FW_R_LIM) bounds its turn rate, never past the airframe's."""
        ap = self.autopilots[i]
        ap.params_changed = False
        bank = min(max(ap.param("bank_max"), 1.0), 89.0)
        airframe = self.config.vehicles[i].g_tan_bank
        self.limits.g_tan_bank[i] = min(airframe, V.GRAVITY * math.tan(math.radians(bank)))

    # -- the loop ----------------------------------------------------------------------
    def run(self, on_ready=None) -> None:
        sel = selectors.DefaultSelector()
        for i, ap in enumerate(self.autopilots):
            sel.register(ap.ch.transport.fileno(), selectors.EVENT_READ, i)
        self.clock.start()
        if on_ready is not None:
            on_ready(self)
        try:
            if self.lockstep is not None:
                self._run_lockstep(sel)
            while self.lockstep is None and not self._stop \
                    and self.t_state < self.config.duration:
                now = self.clock.now()
                self.advance(now)
                self.send_due()
                # wake for what is due, or a message: the dynamics catch up then (the
                # same ticks, stepped in a batch rather than one wake each)
                due = self._wakes[0][0] if self._wakes else self.t_state + 1.0
                tick = self.config.tick  # the first step at or after it: it goes then
                next_t = self.t_state + tick * max(1, math.ceil((due - self.t_state) / tick
                                                                - 1e-9))
                timeout = max(0.0, self.clock.wall_until(next_t))
                for key, _ in sel.select(timeout):
                    self.receive(key.data)
        finally:
            sel.close()
            for ap in self.autopilots:
                ap.ch.close()

    def _run_lockstep(self, sel: selectors.BaseSelector) -> None:
        """Step as far as every link has granted, say where the simulator stands, and
        wait for the next grants (saying it again every ``RESEND`` wall seconds)."""
        ls, clock, tick = self.lockstep, self.clock, self.config.tick
        assert ls is not None and isinstance(clock, SteppedClock)
        duration = self.config.duration
        ls.stand()
        said = time.monotonic()
        while not self._stop and self.t_state < duration:
            g = ls.granted()
            if g is not None and g > clock.ms:
                if not ls.started:  # the world starts with its first telemetry, at t = 0
                    ls.started = True
                    self.send_due()
                while self.t_state + tick <= g / 1000.0 + 1e-9 and self.t_state < duration:
                    clock.set_ms(round((self.t_state + tick) * 1000.0))
                    self.advance(clock.now())
                    self.send_due()
                clock.set_ms(g)
                ls.stand()
                said = time.monotonic()
            for key, _ in sel.select(RESEND):
                self.receive(key.data)
            if time.monotonic() - said >= RESEND:  # still waiting (whatever else arrived)
                ls.stand(force=True)
                said = time.monotonic()

    def stop(self, *_: object) -> None:
        self._stop = True

    def report(self) -> list[str]:
        """One line per vehicle: what its link saw."""
        out = []
        for ap in self.autopilots:
            c = ap.ch.counters
            out.append(f"{ap.id} sysid {ap.sysid}: received {c.received}, sent {c.sent}, "
                       f"malformed {c.malformed}, bad signature {c.bad_signature}, "
                       f"ignored commands {ap.stats.ignored_commands}, "
                       f"unsupported commands {ap.stats.unsupported_commands}, "
                       f"setpoints {ap.stats.setpoints}")
        return out


def serve(config: SimConfig, out=sys.stdout) -> int:
    """Run until SIGINT/SIGTERM (or ``duration``); print the per-vehicle report."""
    sim = Simulator(config)
    signal.signal(signal.SIGINT, sim.stop)
    signal.signal(signal.SIGTERM, sim.stop)

    def ready(s: Simulator) -> None:
        for v in config.vehicles:
            print(f"sim: {v.id} sysid {v.sysid} sending to {v.url}, listening on "
                  f"127.0.0.1:{v.local_port or 'an ephemeral port'}", file=out, flush=True)
        print(f"sim: running {len(config.vehicles)} vehicles at {config.speedup:g}x "
              "(Ctrl-C to stop)", file=out, flush=True)

    sim.run(ready)
    for line in sim.report():
        print("sim: " + line, file=out, flush=True)
    return 0
