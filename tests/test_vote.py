"""Vote properties: order-independent, any infeasible vote forces feasibility, the graded
vote applies a level every UAV can fly."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner import vote

votes = arrays(bool, st.integers(1, 64))
ladders = st.integers(2, 8).flatmap(lambda levels: arrays(
    bool, st.tuples(st.just(levels), st.integers(1, 32))))


@given(votes, st.randoms())
def test_binary_is_order_independent(v, rnd):
    perm = np.array(rnd.sample(range(len(v)), len(v)))
    assert vote.binary(v) == vote.binary(v[perm])


@given(votes)
def test_binary_any_infeasible_vote_forces_feasibility(v):
    assert vote.binary(v) == bool(v.all())
    if not v.all():
        assert vote.binary(v) is False


@given(ladders, st.randoms())
def test_graded_is_order_independent(ok, rnd):
    perm = np.array(rnd.sample(range(ok.shape[1]), ok.shape[1]))
    assert vote.graded(ok) == vote.graded(ok[:, perm])


@given(ladders)
def test_graded_applies_a_level_everyone_can_fly(ok):
    level = vote.graded(ok)
    rep = vote.reports(ok)
    if level is None:
        # nothing to apply: some UAV has no feasible level, or no level suits all below the
        # smallest report
        assert (rep < 0).any() or not ok[rep.max():].all(axis=1).any()
    else:
        assert ok[level].all()
        assert level >= rep.max()  # never better than the smallest report
        assert not ok[rep.max():level].all(axis=1).any()  # the best such level


@given(ladders)
def test_graded_infeasible_at_every_level_but_zero_forces_feasibility(ok):
    ok = ok.copy()
    ok[:, 0] = False
    ok[-1, 0] = True  # UAV 0 can only fly the feasibility controls (alpha = 0)
    assert vote.graded(ok) in (ok.shape[0] - 1, None)
    if ok[-1].all():
        assert vote.graded(ok) == ok.shape[0] - 1
