"""One simulated autopilot's state: its flavour, link, parameters, mode, mission, clocks
and battery, with the small queries every part of it asks (:mod:`.modes`,
:mod:`.setpoints`, :mod:`.commands`, :mod:`.telemetry` act on it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.channel import Channel, Message
from mavlink_bridge.sim import vehicle as V
from mavlink_bridge.sim.flavours import PX4_AUTO_DISARM, Flavour
from mavlink_bridge.sim.services import Missions, Params
from planner.geodesy import Geodetic

# The battery: a 3S LiPo of 5 Ah, 12.6 V full to 10.5 V empty; amperes drawn flying, armed on
# the ground, and disarmed; the level below which it warns (as BATT_LOW_MAH / BATT_LOW_VOLT)
BATTERY_MAH, CELLS, CELL_FULL, CELL_EMPTY = 5000.0, 3, 4.2, 3.5
BATTERY_AMPS = (10.0, 3.0, 0.5)
BATTERY_LOW = 0.2


@dataclass
class Stats:
    ignored_commands: int = 0  # from a system other than the ground station, or not for us
    unsupported_commands: int = 0
    setpoints: int = 0


class Battery:
    """Drained by what the vehicle draws: flying, armed on the ground, or idle."""

    def __init__(self) -> None:
        self.consumed_mah = 0.0
        self._t: float | None = None
        self.warned = False

    def drain(self, t: float, amps: float) -> bool:
        """Draw ``amps`` since the last call; True once, when it has just run low."""
        last, self._t = self._t, t
        if last is not None and t > last:
            self.consumed_mah = min(self.consumed_mah + amps * (t - last) / 3.6, BATTERY_MAH)
        if not self.warned and self.remaining < BATTERY_LOW:
            self.warned = True
            return True
        return False

    @property
    def remaining(self) -> float:
        return 1.0 - self.consumed_mah / BATTERY_MAH

    @property
    def volts(self) -> float:
        return CELLS * (CELL_EMPTY + (CELL_FULL - CELL_EMPTY) * self.remaining)


INTEGER_ROLES = ("fence_enable", "fence_type", "fence_action", "sysid")  # integer params


class Core:
    """One vehicle's autopilot state. ``index`` is its slot in the vectorised state."""

    def __init__(self, index: int, ident: str, sysid: int, channel: Channel, geo: Geodetic,
                 gcs_sysid: int | None, flavour: Flavour, home: tuple[float, float, float],
                 timeout: float, loiter_radius: float, takeoff_alt: float = 60.0,
                 ready_after: float = 0.0, refuse_arm: str | None = None,
                 airspeeds: tuple[float, float, float] = (0.0, 0.0, math.inf),
                 bank_max: float = 45.0) -> None:
        self.index, self.id, self.sysid, self.ch, self.geo = index, ident, sysid, channel, geo
        self.gcs_sysid, self.fl, self.timeout = gcs_sysid, flavour, timeout
        self.home = home  # ENU (x, y, alt above origin) of the local NED origin
        self._home_amsl: tuple[tuple[float, float, float], float] | None = None  # (home, AMSL)
        self.ready_after, self.refuse_arm = ready_after, refuse_arm
        # the parameters this simulator flies by, under the flavour's own names
        values = {"takeoff_alt": takeoff_alt, "loiter_radius": loiter_radius,
                  "airspeed_min": airspeeds[0], "airspeed_cruise": airspeeds[1],
                  "airspeed_max": airspeeds[2], "bank_max": bank_max,
                  "sysid": float(sysid), "heading_p": 100.0 * V.GUIDED_P,
                  "disarm_preflight": PX4_AUTO_DISARM,
                  # the fence: ArduPlane's defaults (off; polygons; RTL; 100 m, -10 m), PX4's
                  "fence_enable": 0.0, "fence_type": 4.0,
                  "fence_action": 2.0 if flavour.name == "px4" else 1.0,
                  "fence_alt_max": 0.0 if flavour.name == "px4" else 100.0,
                  "fence_alt_min": -10.0}
        self.names = flavour.params  # role -> this flavour's parameter name
        self.params = Params({name: values[role] for role, name in self.names.items()},
                             bytewise=flavour.name == "px4",
                             integers=frozenset(self.names[r] for r in INTEGER_ROLES
                                                if r in self.names))
        self.missions = Missions()
        self.battery = Battery()
        self.stats = Stats()
        self.armed = False
        self.armed_at: float | None = None
        self.started = False  # flying its commands (an air start's gate is open)
        self.custom_mode = flavour.boot_mode
        self.intervals = flavour.intervals
        self.wind = (0.0, 0.0)  # m/s east, north: the air the vehicle flies in (the server's)
        self.outbox: list[Message] = []  # sent by the server after the current message
        self.pending_requests: list[int] = []
        self.changed_intervals: list[int] = []
        self.last_setpoint: float | None = None
        self.prev_position: tuple[float, float, float] | None = None
        self.prev_velocity: tuple[float, float, float] | None = None
        self.goto_speed = 0.0
        self.gcs_offset: float | None = None
        # each ground station's clock, from its TIMESYNC requests (sysid -> least offset)
        self.sync_offsets: dict[int, float] = {}
        # AUTO: what the current mission item waits for: ("goto"|"takeoff"|"hold", until)
        self.auto: tuple[str, float] | None = None
        self.landed_at: float | None = None  # touchdown time of a landing
        self.landing = False
        self.last_alt: tuple[float, float] | None = None  # (t, alt) for vertical speed
        self.climb_rate = 0.0
        self.unix = time.time  # the Unix clock its SYSTEM_TIME reports (lockstep: the steps')
        self.boot_t = 0.0  # simulated time of the last (re)boot
        self.silent_until = 0.0  # a rebooting vehicle sends and hears nothing until then
        # fault: (from t, x, y, until t)
        self.divert: tuple[float, float, float, float] | None = None
        # the fence (:mod:`.fence`): kinds breached now, when next checked, the uploaded
        # items' shape (items, envelope), whether the floor was reached
        self.fence_breached = 0
        self.fence_next = 0.0
        self.fence_shape: tuple | None = None
        self.fence_floor_armed = False

    @property
    def flavour(self) -> str:
        return self.fl.name

    @property
    def params_changed(self) -> bool:
        return self.params.changed

    @params_changed.setter
    def params_changed(self, value: bool) -> None:
        self.params.changed = value

    def param(self, role: str) -> float:
        """A parameter by what it does (:data:`.flavours.PARAM_NAMES`)."""
        return self.params[self.names[role]]

    def set_param(self, role: str, value: float) -> None:
        self.params[self.names[role]] = value

    @property
    def loiter_radius(self) -> float:
        return self.param("loiter_radius")

    @property
    def takeoff_alt(self) -> float:
        return self.param("takeoff_alt")

    @property
    def guided(self) -> bool:
        return self.fl.guided(self.custom_mode)

    @property
    def home_amsl(self) -> float:
        """Home's altitude above mean sea level, by the one geodetic conversion every
        reported position uses (ENU up drifts from it away from the origin: the earth's
        curvature, 20 m at 16 km). Worked out again only when home moves."""
        home = self.home
        if self._home_amsl is None or self._home_amsl[0] is not home:
            self._home_amsl = (home, self.geo.to_geodetic(*home)[2])
        return self._home_amsl[1]

    def up_here(self, s: V.FleetState, amsl: float) -> float:
        """The simulator's altitude (ENU up) of ``amsl`` where the vehicle is."""
        i = self.index
        lat, lon, _ = self.geo.to_geodetic(s.x[i], s.y[i], s.alt[i])
        return self.geo.to_enu(lat, lon, amsl)[2]

    def boot_ms(self, t: float) -> int:
        """``time_boot_ms`` at simulated time ``t``: from the last (re)boot."""
        return int((t - self.boot_t) * 1000)

    def text(self, severity: int, text: str) -> None:
        self.outbox.append(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def amps(self, s: V.FleetState | V.Floats) -> float:
        return BATTERY_AMPS[0 if self.armed and s.airborne[self.index] else
                            1 if self.armed else 2]

    def climb(self, t: float, alt: float) -> float:
        """Vertical speed (m/s, up) from the altitude's change since the last sample."""
        last = self.last_alt
        if last is None or t - last[0] >= 0.05:
            self.climb_rate = 0.0 if last is None or t <= last[0] \
                else (alt - last[1]) / (t - last[0])
            self.last_alt = (t, alt)
        return self.climb_rate
