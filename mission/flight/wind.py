"""The wind loop: once a mission second, each airborne vehicle's wind estimate (the
autopilot's own, or the bridge's) becomes the wind its lane is planned in."""

from __future__ import annotations

import math

import numpy as np

from logs.flight import FlightWriter
from mavlink_bridge.session import VehicleSession
from mission.flight.live import LivePlan
from mission.model import Mission

WIND_EVERY = 1.0  # mission s between wind estimates taken into the plan (and /wind)
WIND_DEPARTS = 2.0  # m/s: an estimate this far from the mission's wind is on the status line
WIND_MIN_AGL = 5.0  # m: a ground start's wind estimates count once it flies this high


class WindLoop:
    def __init__(self, mission: Mission, live: LivePlan, writer: FlightWriter | None) -> None:
        self.m, self.live, self.writer = mission, live, writer
        self.estimates: dict[str, tuple[float, float]] = {}
        self._next = -math.inf

    def reset(self) -> None:
        """The next :meth:`tick` takes the estimates (the clock was set back)."""
        self._next = -math.inf

    def mission_wind(self, s: VehicleSession) -> tuple[float, float]:
        """The mission's wind where ``s`` flies (its layer, with layers)."""
        alt = s.state.alt if s.state is not None else self.m.start_alt(s.index)
        e, n = self.live.problem.wind_at(alt)
        return float(e), float(n)

    def tick(self, t: float, sessions: list[VehicleSession]) -> None:
        """Each airborne vehicle's estimate into its lane's next horizons (a vehicle
        without one keeps the mission's where it flies), and ``/wind`` records them."""
        if t < self._next:
            return
        self._next = t + WIND_EVERY
        air_start = self.m.launch.start == "air"  # in the air from the start
        est = {s.id: s.wind for s in sessions if s.wind is not None
               and not s.lost and (air_start or (s.rel_alt or 0.0) >= WIND_MIN_AGL)}
        if est:
            self.estimates = est
            lanes = [est.get(s.id) or self.mission_wind(s) for s in sessions]
            self.live.planner.set_wind(np.array([w[0] for w in lanes]),
                                       np.array([w[1] for w in lanes]))
        if self.writer is not None and t >= 0.0:
            self.writer.wind(t, self.m.wind, self.planned(), est,
                             {s.id: s.wind_source for s in sessions if s.id in est})

    def planned(self) -> tuple[float, float]:
        """The team's mean of the winds its lanes are planned in."""
        w = self.live.planner.wind
        return float(np.mean(w[0])), float(np.mean(w[1]))

    def departs(self, sessions: list[VehicleSession]) -> bool:
        """Whether some vehicle's estimate is off the mission's wind where it flies."""
        return any(math.hypot(w[0] - m[0], w[1] - m[1]) > WIND_DEPARTS
                   for s in sessions if (w := self.estimates.get(s.id))
                   for m in (self.mission_wind(s),))

    def line(self, sessions: list[VehicleSession]) -> str | None:
        """The summary's wind line, when the wind was estimated and mattered."""
        calm = self.m.wind == (0.0, 0.0) and not self.m.wind_layers
        if not self.estimates or (calm and not self.departs(sessions)):
            return None
        w, m = self.planned(), self.m.wind
        sources = {s.wind_source for s in sessions if s.id in self.estimates}
        return (f"wind: planned in ({w[0]:.1f}, {w[1]:.1f}) m/s estimated by "
                + " and ".join(sorted("the autopilots" if x == "autopilot" else "the bridge"
                                      for x in sources))
                + f"; the mission's ({m[0]:g}, {m[1]:g})")
