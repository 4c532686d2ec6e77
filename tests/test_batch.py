"""Batch planning (:mod:`planner.batch`): missions planned as the lanes of shared kernel
calls give, mission by mission, what planning each alone gives: the stop, the tightest
margin per vehicle and the first limit failure."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import planner
from mission import loader
from planner import batch
from planner.model import PhantomStart


def _variants() -> list[planner.Problem]:
    base = loader.load("paper").problem()
    out = []
    for heading in np.linspace(0.0, 0.5, 4):
        ph = dataclasses.replace(base.phantom, heading=float(heading))
        out.append(dataclasses.replace(base, phantom=ph))
    # shorter and longer missions, a second waypoint
    wps = np.array([[58000.0, 42000.0], [70000.0, 30000.0]])
    out.append(dataclasses.replace(base, waypoints=wps, waypoint_alt=np.array([5800.0, 5800.0])
                                   if base.waypoint_alt is not None else None))
    # wind: constant, and in layers by altitude; a max-time stop
    out.append(dataclasses.replace(base, wind=(8.0, -4.0)))
    out.append(dataclasses.replace(base, wind=(0.0, 3.0),
                                   wind_layers=np.array([[4000.0, -6.0, 2.0]])))
    out.append(dataclasses.replace(base, settings=dataclasses.replace(base.settings,
                                                                      max_time=30.0)))
    # limits broken: a UAV too slow for its line of sight (an infeasible stop), and a
    # phantom whose turns break a UAV's torque under the goal controls
    slow = dataclasses.replace(base.uav_limits[1], speed_max=base.uav_limits[1].speed_max * 0.9)
    out.append(dataclasses.replace(base, uav_limits=(base.uav_limits[0], slow,
                                                     *base.uav_limits[2:])))
    tight = tuple(dataclasses.replace(u, torque_max=u.torque_max * 0.05)
                  for u in base.uav_limits)
    out.append(dataclasses.replace(base, uav_limits=tight))
    out.append(dataclasses.replace(base, phantom=PhantomStart(
        base.phantom.x, base.phantom.y, 1.2, base.phantom.speed)))
    return out


@pytest.mark.parametrize("vote", ["binary", "graded"])
def test_a_batch_plans_each_mission_as_planning_it_alone(vote):
    problems = [dataclasses.replace(p, settings=dataclasses.replace(p.settings, vote=vote))
                for p in _variants()]
    alone = []
    for p in problems:
        try:
            alone.append(batch.summarise(planner.plan(p)))
        except planner.PlannerError:
            alone.append(None)
    ok = [p for p, a in zip(problems, alone, strict=True) if a is not None]
    together = iter(batch.plan_many(ok))
    kinds = set()
    for a in alone:
        if a is None:
            continue
        b = next(together)
        kinds.add(a.stop.kind)
        assert b.stop == a.stop and b.horizons == a.horizons
        assert b.first_failure == a.first_failure
        assert b.tightest.keys() == a.tightest.keys()
        for who, (limit, margin) in a.tightest.items():
            assert b.tightest[who][0] == limit
            assert b.tightest[who][1] == pytest.approx(margin, abs=1e-12)
        assert (a.margins is None) == (b.margins is None)
        if a.margins is not None:
            np.testing.assert_allclose(b.margins, a.margins, rtol=0, atol=1e-12)
        # the least separation over the same samples (inf when nothing was flown)
        assert b.separation == pytest.approx(a.separation, rel=1e-12)
    # the variants reach every kind of stop, and some break a limit on the way
    assert kinds == {"reached", "max_time", "infeasible"}
    assert sum(a is not None and a.first_failure is not None for a in alone) >= 2


def test_missions_of_different_shapes_are_planned_apart_in_order():
    base = loader.load("paper").problem()
    three = dataclasses.replace(base, uav_ids=base.uav_ids[:3], radar_ids=base.radar_ids[:3],
                                radars=base.radars[:3], los_fraction=base.los_fraction[:3],
                                speed_ratio=base.speed_ratio[:3], uav_limits=base.uav_limits[:3],
                                radar_alt=None if base.radar_alt is None else base.radar_alt[:3],
                                uav_alt=None if base.uav_alt is None else base.uav_alt[:3])
    short = dataclasses.replace(base, settings=dataclasses.replace(base.settings, samples=5))
    problems = [base, three, short, three]
    got = batch.plan_many(problems)
    for p, b in zip(problems, got, strict=True):
        a = batch.summarise(planner.plan(p))
        assert b.stop == a.stop and set(b.tightest) == {"phantom", *p.uav_ids}
