"""What a flight reports: per vehicle, as the radars see it, and the whole flight's
summary (its lines, and whether it succeeded)."""

from __future__ import annotations

from dataclasses import dataclass, field

MAX_UNMEASURED = 1.0  # mission s: a vehicle unmeasured for longer fails the run ...
MIN_UNMEASURED_WALL = 0.25  # ... and never under this many wall seconds (a process's
# scheduling hiccup at a high speed-up is not a silent vehicle)
MIN_RATE_KEPT = 0.9  # a run that kept less of the setpoint rate is not a success


@dataclass
class VehicleReport:
    max_tracking_error: float = 0.0
    lost_at: float | None = None
    limit_breaks: list[str] = field(default_factory=list)
    fault: str | None = None  # a reboot or a jumped clock
    last_measured: float | None = None  # mission time of the last tracking measurement
    max_gap: float = 0.0  # the longest stretch of the run without one (s)


MANY_RADARS = 16  # radars named one by one in the summary, at most
MANY_VEHICLES = 16  # vehicles given a summary line each, at most (past it: the team's)


@dataclass
class RadarView:
    """The run's worst figures as the radars see it (mrad, m) and, for radars that state
    their resolution, how many measurements had an echo outside the cell."""

    spread: float = 0.0
    azimuth: dict[str, float] = field(default_factory=dict)
    elevation: dict[str, float] = field(default_factory=dict)
    samples: dict[str, int] = field(default_factory=dict)
    outside: dict[str, int] = field(default_factory=dict)

    def lines(self) -> list[str]:
        if not self.azimuth:
            return []
        out = [f"max 3-D coherence spread {self.spread:.2f} m (the radars' echoes)"]
        if len(self.azimuth) <= MANY_RADARS:
            out.append("worst echo angle errors, azimuth/elevation mrad: " + ", ".join(
                f"{r} {self.azimuth[r]:.2f}/{self.elevation[r]:.2f}" for r in self.azimuth))
        else:  # a large team's: the worst of each (every radar's is in the log's /metrics)
            az = max(self.azimuth, key=self.azimuth.__getitem__)
            el = max(self.elevation, key=self.elevation.__getitem__)
            out.append(f"worst echo angle errors of {len(self.azimuth)} radars: azimuth "
                       f"{az} {self.azimuth[az]:.2f} mrad, elevation {el} "
                       f"{self.elevation[el]:.2f} mrad (each radar's: the log's /metrics)")
        if self.samples:
            bad = {r: n for r, n in self.outside.items() if n}
            named = list(bad.items())[:MANY_RADARS]
            more = f", {len(bad) - len(named)} more radars" if len(bad) > len(named) else ""
            out.append("one resolution cell for every radar: " + (
                "yes, throughout" if not bad else "NO: " + ", ".join(
                    f"{r} {n} of {self.samples[r]} measurements outside" for r, n in
                    named) + more))
        return out


@dataclass
class FlightReport:
    completed: bool
    track_tolerance: float
    reason: str
    t_end: float
    vehicles: dict[str, VehicleReport]
    max_coherence_spread: float
    setpoints_sent: int
    commands_sent: int
    commands_acked: int
    malformed: int
    bad_signature: int
    unknown: int = 0  # whole frames of message ids outside the dialect
    unknown_ids: tuple[int, ...] = ()
    gates: list = field(default_factory=list)  # GateError per UAV, for a ground start
    refusals: list[str] = field(default_factory=list)
    impostors: list[str] = field(default_factory=list)  # per vehicle and source address
    rate_kept: float | None = None  # fraction of the setpoint rate kept over the run
    rate_hz: float = 10.0
    log_dropped: int = 0  # link-traffic records the log writer dropped (it fell behind)
    max_gap: float = MAX_UNMEASURED  # mission s a vehicle may go without a measurement
    wind: str | None = None  # the wind the run was planned in, when estimated
    radar_view: RadarView = field(default_factory=RadarView)
    safety: list[str] = field(default_factory=list)  # the envelope planned and flown
    decisions: list[str] = field(default_factory=list)  # go/no-go, in order

    @property
    def ok(self) -> bool:
        if self.rate_kept is not None and self.rate_kept < MIN_RATE_KEPT:
            return False
        return self.completed and all(
            not v.limit_breaks and v.lost_at is None and v.fault is None
            and v.max_gap <= self.max_gap
            and v.max_tracking_error <= self.track_tolerance for v in self.vehicles.values())

    def _vehicle_lines(self) -> list[str]:
        """A line per vehicle; a team of more than ``MANY_VEHICLES``: one line for the
        team, and one for each vehicle that was not tracked, measured or within its limits,
        or was lost (the first ``MANY_VEHICLES`` of them)."""
        lines: dict[str, tuple[str, bool]] = {}  # vehicle -> (line, all well)
        for vid, v in self.vehicles.items():
            tail = f", lost at t={v.lost_at:.1f} s" if v.lost_at is not None else ""
            limits = "limits respected" if not v.limit_breaks else \
                "limits broken: " + "; ".join(v.limit_breaks[:3])
            tracked = "" if v.max_tracking_error <= self.track_tolerance else \
                f" (NOT TRACKED: over {self.track_tolerance:g} m)"
            if v.max_gap > self.max_gap:
                tracked += (f" (NOT MEASURED for {v.max_gap:.1f} s: no position over "
                            f"{self.max_gap:g} s)")
            if v.fault is not None:
                tail += f", {v.fault}"
            lines[vid] = (f"  {vid}: max tracking error {v.max_tracking_error:.2f} m"
                          f"{tracked}, {limits}{tail}", not (tracked or tail or v.limit_breaks))
        if len(lines) <= MANY_VEHICLES:
            return [line for line, _ in lines.values()]
        worst = max(self.vehicles, key=lambda k: self.vehicles[k].max_tracking_error)
        bad = [line for line, well in lines.values() if not well]
        out = [f"  {len(lines)} vehicles: max tracking error "
               f"{self.vehicles[worst].max_tracking_error:.2f} m ({worst}); "
               + (f"{len(bad)} with a problem (below)" if bad
                  else "every one tracked and measured, limits respected")]
        out += bad[:MANY_VEHICLES]
        if len(bad) > MANY_VEHICLES:
            out.append(f"  ... and {len(bad) - MANY_VEHICLES} more")
        return out

    def lines(self) -> list[str]:
        out = [f"flight: {self.reason} (t = {self.t_end:.1f} s)"]
        out += ["  " + g.line() for g in self.gates]
        if len(self.gates) > 1:  # (spreads of one vehicle, an agent's, say nothing)
            timing = [g.timing for g in self.gates]
            out.append(f"  gate timing spread {max(timing) - min(timing):.2f} s")
        out += self._vehicle_lines()
        if len(self.vehicles) > 1:
            out.append(f"  max coherence spread {self.max_coherence_spread:.2f} m")
        out += self.safety
        out += ["  " + line for line in self.decisions]
        out += ["  " + line for line in self.radar_view.lines()]
        if self.wind:
            out.append("  " + self.wind)
        out.append(f"  setpoints sent {self.setpoints_sent}; commands sent "
                   f"{self.commands_sent}, acknowledged {self.commands_acked}; "
                   f"malformed {self.malformed}, bad signature {self.bad_signature}"
                   + (f"; {self.unknown} of message ids outside the dialect ("
                      + ", ".join(map(str, self.unknown_ids)) + ")" if self.unknown else ""))
        out += ["  " + r for r in self.refusals]
        out += ["  " + r for r in self.impostors]
        if self.rate_kept is not None:
            slow = (f" (NOT KEPT: under {100 * MIN_RATE_KEPT:.0f} %)"
                    if self.rate_kept < MIN_RATE_KEPT else "")
            out.append(f"  setpoint rate kept {100 * min(self.rate_kept, 1.0):.0f} % of "
                       f"{self.rate_hz:g} Hz{slow}")
        if self.log_dropped:
            out.append(f"  log: {self.log_dropped} link-traffic records dropped (the writer "
                       "fell behind; states and setpoints are all there)")
        return out
