"""The flight's log feed: what happens on the links, queued where it happens (a list
append) and written on the next tick, so recording never delays a setpoint on its way
out; the 3-D scene for Foxglove; the chunk flushes that bound what a crash loses."""

from __future__ import annotations

import math
import time
from collections import deque

from logs import foxglove
from logs.flight import FlightWriter
from logs.recorder import Recorder
from mavlink_bridge.clock import Clock
from mavlink_bridge.session import VehicleSession, VehicleState
from mavlink_bridge.setpoints import Setpoint
from mission.flight.live import LivePlan
from mission.model import Mission
from planner.geodesy import Geodetic

FLUSH_S = 0.3  # wall seconds between chunk flushes of the flight log
DRAIN_BUDGET_S = 0.01  # wall seconds of link-traffic writing per tick (10 Hz) at most
TRAFFIC_MAX = 50_000  # link-traffic records queued for the log at most ...
TRAFFIC_MAX_AGE = 0.5  # ... and none older than this (wall s): dropped, counted
IDLE_MAX_AGE = 30.0  # wall s a decoded message may wait outside streaming (the handshake,
# a ground start's preflight): the bridge mostly waits for acknowledgements then, so the
# log may fall behind and catch up (a 1,024-vehicle team's 20,000 commands and
# acknowledgements lost half of theirs at TRAFFIC_MAX_AGE)
RAW_BATCH_S = 0.5  # wall s of a vehicle's raw datagrams, one direction, in one message: a
# large team's link traffic is a few log messages a vehicle a second, not one a datagram
DECODE_ALL_UP_TO = 16  # vehicles: a larger team's high-rate streams are logged raw only
# the high-rate streams (what the log holds already, on /vehicle/<id>/state and
# /setpoint, or what a large team's reviewer reads from the raw frames): in a large team
# they are not decoded into /mavlink/<id>/<dir>/<NAME> copies
STREAMS = frozenset({
    "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "TIMESYNC", "LOCAL_POSITION_NED",
    "SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED", "RAW_IMU",
    "SCALED_PRESSURE", "GPS_RAW_INT", "BATTERY_STATUS", "SYS_STATUS", "MISSION_CURRENT",
    "EXTENDED_SYS_STATE", "WIND", "HIGHRES_IMU", "ATTITUDE_QUATERNION", "ODOMETRY",
    "SYSTEM_TIME", "HEARTBEAT"})


class LogFeed:
    """States and setpoints (never dropped) and link traffic (raw datagrams, decoded
    messages: a bounded queue, its drops counted in ``dropped``) for ``writer``; in
    ``lockstep`` nothing is dropped, the simulator waits for the log."""

    def __init__(self, rec: Recorder | None, writer: FlightWriter | None, clock: Clock,
                 geo: Geodetic, lockstep: bool, decode_streams: bool = True) -> None:
        self.rec, self.writer, self.clock, self.geo = rec, writer, clock, geo
        self.lockstep = lockstep
        self.decode_streams = decode_streams  # else STREAMS are in the raw frames only
        self.dropped = 0
        self._queue: list[tuple] = []
        # decoded messages: (queued wall s, vehicle, t, direction, message)
        self._traffic: deque[tuple[float, str, float, str, object]] = \
            deque(maxlen=TRAFFIC_MAX)
        # the raw datagrams' open batches, oldest first: (opened wall s, vehicle,
        # direction, times, datagrams), each written as one message RAW_BATCH_S after
        # it opened (the tap's lists, emptied then: the next datagram opens a new one)
        self._opened: deque[tuple[float, str, str, list[float], list[bytes]]] = deque()
        self._flush_wall = time.monotonic()
        self._next_scene = self._next_tf = 0.0
        self._next_fix: dict[str, float] = {}

    def _now(self) -> float:
        return max(self.clock.now(), 0.0)

    # -- taps, for the sessions and the bridge -------------------------------------------
    def raw_tap(self, vid: str):
        """The channel's tap for vehicle ``vid`` (None without a log)."""
        if self.writer is None:
            return None
        now, opened, wall = self._now, self._opened.append, time.monotonic
        batches: dict[str, tuple[list[float], list[bytes]]] = {
            d: ([], []) for d in ("in", "out")}

        def tap(direction: str, data: bytes) -> None:
            # two list appends a datagram: a large team's tens of thousands a second
            times, grams = batches[direction]
            if not times:
                opened((wall(), vid, direction, times, grams))
            times.append(now())
            grams.append(data)
        return tap

    def on_message(self, s: VehicleSession, direction: str, msg: object) -> None:
        if not self.decode_streams and msg.get_type() in STREAMS:  # type: ignore[attr-defined]
            return
        self._traffic_in(s.id, self._now(), direction, msg)

    def on_link(self, s: VehicleSession, event: str, source: str, text: str) -> None:
        if self.writer is not None:
            self.writer.link(self._now(), s.id, event, source, text)

    def state(self, vid: str, st: VehicleState) -> None:
        if self.writer is not None:
            self._queue.append(("state", vid, st))

    def setpoint(self, s: VehicleSession, sp: Setpoint) -> None:
        # the log's clock starts at the gates: join-up references (t < 0) are not recorded
        if self.writer is not None and sp.t >= 0.0:
            self._queue.append(("setpoint", s.id, sp))

    def _traffic_in(self, vid: str, t: float, direction: str, msg: object) -> None:
        """A decoded message, queued."""
        q = self._traffic
        if len(q) == q.maxlen and not self.lockstep:
            self.dropped += 1
        elif len(q) == q.maxlen:  # lockstep waits for the log rather than drop from it
            self.drain()
        q.append((time.monotonic(), vid, t, direction, msg))

    # -- writing ---------------------------------------------------------------------------
    def drain(self, budget: float = math.inf, max_age: float = TRAFFIC_MAX_AGE) -> bool:
        """Write the queued log: every state and setpoint, the raw datagrams' batches
        that are due (with no ``budget``: every open one), then decoded messages for
        ``budget`` wall seconds. A decoded message that waits longer than
        ``max_age`` is dropped (counted) rather than written late: the file keeps up with
        the flight at any team size, so a crash loses about a flush interval of it.
        Returns whether decoded messages are left."""
        w = self.writer
        if w is None:
            return False
        start = time.monotonic()
        if self.lockstep:
            budget = math.inf  # the simulator waits: every record is written, none late
        queue, self._queue = self._queue, []
        records = []
        setpoint, state, next_fix = w.setpoint_record, w.state_record, self._next_fix
        for kind, vid, x in queue:
            if kind == "setpoint":
                records.append(setpoint(vid, x.t, x.x, x.y, x.alt, x.vx, x.vy, x.heading))
            else:
                records.append(state(vid, x.t, x.x, x.y, x.alt, x.heading, x.speed))
                if x.t >= next_fix.get(vid, -math.inf):  # the Map's copy, 2 Hz
                    next_fix[vid] = x.t + foxglove.FIX_EVERY
                    w.fix(vid, x.t, *self.geo.to_geodetic(x.x, x.y, x.alt))
        w.write(records)
        # the raw datagrams' batches that are due (with no budget: every open one), all
        # of them: a few a vehicle a second, cheap, never dropped
        due = math.inf if budget == math.inf else start - RAW_BATCH_S
        opened, raw = self._opened, w.raw
        while opened and opened[0][0] <= due:
            _, vid, direction, times, grams = opened.popleft()
            raw(vid, direction, times, grams)
            times.clear()  # the tap's own lists: its next datagram opens a new batch
            grams.clear()
        # the budget is the decoded messages' own (a large team's states and raw
        # batches took all of it, and its few commands and answers a second were dropped)
        end, k = time.monotonic() + budget, 0
        traffic = self._traffic
        stale = -math.inf if budget == math.inf else start - max_age
        pop, mavlink = traffic.popleft, w.mavlink
        while traffic:
            queued, vid, t, direction, msg = pop()
            if queued < stale:
                self.dropped += 1
                continue
            mavlink(vid, t, direction, msg)
            k += 1
            if k % 64 == 0 and time.monotonic() > end:
                break
        return bool(traffic)

    def flush(self) -> None:
        """Close the open chunk every ``FLUSH_S`` wall seconds: a crash loses at most
        that."""
        wall = time.monotonic()
        if self.rec is not None and wall - self._flush_wall >= FLUSH_S:
            self._flush_wall = wall
            self.rec.flush()

    def scene(self, t: float, m: Mission, live: LivePlan,
              sessions: list[VehicleSession]) -> None:
        """The 3-D scene for Foxglove, twice a mission second."""
        if self.rec is None or t < self._next_scene or live.plan is None:
            return
        self._next_scene = t + 0.5
        tn = round(t * 1e9)
        if t >= self._next_tf:
            foxglove.frame_transform(self.rec, tn)
            self._next_tf = t + 5.0
        ph = live.plan.at(min(t, live.t_end)).phantom
        radars = [(r.id, r.x, r.y) for r in m.radars]
        uavs = [(s.id, m.uavs[s.index].radar, s.state.x, s.state.y, s.state.alt)
                for s in sessions if s.state is not None]
        foxglove.scene(self.rec, tn, radars, (float(ph[0]), float(ph[1]), float(ph[7])), uavs)
