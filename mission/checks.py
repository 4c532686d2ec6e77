"""The physics checks of a mission as read: what is infeasible at t = 0 (no heading keeps
a UAV on its line of sight, a turn rate or an airspeed over a limit) is rejected before
any planning, naming the key and the value.
"""

from __future__ import annotations

import numpy as np

from mission.errors import MissionError
from mission.model import Mission
from mission.toml_table import Table
from planner.controllers import uav_turn_rate_target
from planner.errors import NoInitialHeading
from planner.initial import heading_root_argument, initial_state
from planner.limits import LimitFailure, quantities


def initial_feasibility(m: Mission, tables: list[Table]) -> None:
    """Reject what is infeasible at t = 0: no heading root, or a UAV already over a limit."""
    problem = m.problem()
    p = m.phantom.start
    arg = heading_root_argument(problem.radars, problem.los_fraction, problem.speed_ratio,
                                p.x, p.y, p.heading)
    try:
        state = initial_state(problem)
    except NoInitialHeading as exc:
        i = problem.uav_ids.index(exc.fields["uav"])
        raise tables[i].fail("los_fraction", "no heading keeps the UAV on the line of sight "
                             f"(|r/R / (v_i/v) * sin(th - phi)| = {abs(arg[i]):.3g} >= 1)",
                             m.uavs[i].los_fraction) from None
    wi = uav_turn_rate_target(state, problem.radars.T)
    for i, u in enumerate(m.uavs):
        bound = float(u.limits.turn_bound(state[3, 1, i]))
        if not abs(wi[i]) <= bound:
            raise tables[i].fail("los_fraction", f"needs an initial turn rate of "
                                 f"{wi[i]:.4g} rad/s, over the UAV's bound {bound:.4g}",
                                 u.los_fraction)


def initial_airspeeds(m: Mission, where: str) -> None:
    """Reject a UAV whose start airspeed in the mission's wind is outside its band: the
    first limit the planner would report, at t = 0, named here already."""
    if m.wind == (0.0, 0.0) and not m.wind_layers:
        return
    problem = m.problem()
    state = initial_state(problem)
    ys = state[None]
    east, north = problem.wind_at(np.array([m.start_alt(i) for i in range(len(m.uavs))]))
    east, north = np.broadcast_to(east, (len(m.uavs),)), np.broadcast_to(north, (len(m.uavs),))
    q = quantities(ys, np.zeros_like(ys), (east, north))
    for i, u in enumerate(m.uavs):
        a = float(q[0, 0, 1, i])
        lo, hi = u.limits.speed_min, u.limits.speed_max
        here = (float(east[i]), float(north[i]))
        if not lo <= a <= hi:
            fail = LimitFailure(u.id, "speed", 0.0, a, 0.0, lo if a < lo else hi, here)
            raise MissionError(m.source, where, fail.describe(), here, True)
