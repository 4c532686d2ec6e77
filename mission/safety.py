"""The mission's safety envelope checked on its plan, and given to the autopilots.

The least separation between any two UAVs, and the least margin to the fence and the
altitude band, each with who and when, as `phantom check` and `plan` report them; the one
line that refuses a plan breaking one; and the fence and band uploaded to every autopilot
(:func:`give_fence`).

The run is checked on the plan's samples (every UAV's reference). A ground start's phases
before the gates (take-off, climb-out, join-up and its holding orbits) are checked on
their prediction (:func:`mission.joinplan.predicted`); in flight the join-up is planned
again from where the vehicles are and checked before it is flown, and the conductor
watches everything live (:mod:`mission.flight.safety`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavlink_bridge import fence
from mavlink_bridge.bridge import Bridge
from mission import joinplan
from mission.errors import MissionError
from mission.joinplan import Predicted
from mission.model import Mission
from planner import joinup
from planner.geodesy import Geodetic
from planner.plan import ALT, Plan
from planner.safety import Closest, Envelope, Margin, closest_pair, least_margin


@dataclass(frozen=True)
class Planned:
    """What the plan does with the envelope: the least separation and margin (None: not
    bounded, or fewer than two UAVs), with the UAV ids they name."""

    env: Envelope
    ids: tuple[str, ...]
    closest: Closest | None
    margin: Margin | None
    phase: str = "run"
    before: Predicted | None = None  # a ground start's phases before the gates, predicted

    def lines(self, note: bool = True) -> list[str]:
        """The report's lines: the run's, then a ground start's phases before the gates
        (``note``: with a line on how those were predicted)."""
        out = self._lines(self.closest, self.margin, lambda t: self.phase)
        p = self.before
        if p is not None:
            out += self._lines(p.closest, p.margin, lambda t: f"{p.phase(t)}, predicted")
            if note and out:
                out.append(f"take-off predicted: a straight climb on the runway heading at "
                           f"{joinplan.TAKEOFF_CLIMB:g} m/s, {joinplan.ROLL_OUT:g} s on, "
                           f"then the join-up ({p.join.t:.0f} s); in flight it is planned "
                           "again from where the vehicles are, checked before it is flown, "
                           "and watched live")
        return out

    def _lines(self, c: Closest | None, m: Margin | None, phase) -> list[str]:
        out = []
        if c is not None:
            a, b = self.ids[c.pair[0]], self.ids[c.pair[1]]
            bound = (f" (separation_min {self.env.separation_min:g} m)"
                     if self.env.separation_min > 0 else " (no separation_min)")
            out.append(f"separation: least {c.distance:.1f} m, {a} and {b} at "
                       f"t={c.t:.1f} s ({phase(c.t)}){bound}")
        if m is not None:
            out.append(f"fence and altitude band: least margin {m.margin:.1f} m, "
                       f"{self.ids[m.index]} to {m.edge} at t={m.t:.1f} s ({phase(m.t)})")
        return out

    def breach(self) -> str | None:
        """The one line that refuses the plan, or None: the run's, else the phases
        before its gates'."""
        found = self._breach(self.closest, self.margin, lambda t: self.phase)
        p = self.before
        if found is None and p is not None:
            found = self._breach(p.closest, p.margin, lambda t: f"{p.phase(t)}, predicted")
        return found

    def _breach(self, c: Closest | None, m: Margin | None, phase) -> str | None:
        env = self.env
        if c is not None and c.distance < env.separation_min:
            return (f"{self.ids[c.pair[0]]} and {self.ids[c.pair[1]]} {c.distance:.1f} m "
                    f"apart (separation_min {env.separation_min:g} m) at t={c.t:.1f} s "
                    f"({phase(c.t)})")
        if m is not None and m.margin < 0.0:
            return f"{self.ids[m.index]} {breach_words(env, m)} at t={m.t:.1f} s ({phase(m.t)})"
        return None


def breach_words(env: Envelope, m: Margin) -> str:
    """``U1 ...``'s rest: how far out, of what."""
    if m.edge == "alt_min":
        return f"{-m.margin:.1f} m below alt_min ({env.alt_min:g} m)"
    if m.edge == "alt_max":
        return f"{-m.margin:.1f} m above alt_max ({env.alt_max:g} m)"
    if m.edge.startswith("fence"):
        return f"{-m.margin:.1f} m outside the fence ({m.edge})"
    return f"{-m.margin:.1f} m inside {m.edge.replace('exclusion', 'exclusion area')}"


def positions(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Every sample time (S,) and each UAV's planned position there (S, N, 3)."""
    t, _, uavs = plan.samples()
    return t, np.stack([uavs[..., 0], uavs[..., 1], uavs[..., ALT]], axis=-1)


def planned(m: Mission, plan: Plan, before: bool = True) -> Planned:
    """The envelope over the plan's run and, for a ground start (``before``), over its
    predicted take-off, roll-out and join-up (:func:`mission.joinplan.predicted`)."""
    ids = tuple(u.id for u in m.uavs)
    early = None
    if before and m.launch.start == "ground":
        try:
            early = joinplan.predicted(m)
        except joinup.JoinUpError as exc:
            raise MissionError(m.source, "launch", f"no join-up from the homes: {exc} "
                               "(predicted)") from None
    if not plan.horizons:
        return Planned(m.safety, ids, None, None, before=early)
    t, pos = positions(plan)
    return Planned(m.safety, ids, closest_pair(t, pos), least_margin(m.safety, t, pos),
                   before=early)


def give_fence(bridge: Bridge, m: Mission, say: Callable[[str], None]) -> None:
    """The envelope to every autopilot, before arming (or, in the air, before the
    setpoints) (:func:`mavlink_bridge.fence.give`). A ground start's floor is left to the
    conductor: an autopilot on its runway is below it."""
    env = m.safety
    if not (env.fenced or env.banded):
        return
    geo = Geodetic(m.origin.lat, m.origin.lon, m.origin.alt)
    said = fence.give(bridge, env, geo, floor=m.launch.start == "air")
    say(f"safety: fence given to every autopilot ({', '.join(said)}), breach action "
        f"{bridge.profile.fence.action[0]} {bridge.profile.fence.action[1]:g}")
