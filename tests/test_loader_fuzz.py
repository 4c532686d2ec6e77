"""Property: whatever a mission file holds, the loader gives a Mission or one line of
MissionError, never another exception (hypothesis, a fixed budget of mutated files of the
built-in scenarios; ``bench/fuzz_loader.py`` runs the long campaign)."""

from __future__ import annotations

import json
import math
import re

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission import scenarios
from mission.errors import MissionError
from mission.loader import parse

ASSIGNMENT = re.compile(r"^(\s*[A-Za-z_][A-Za-z0-9_]*\s*=\s*)(.*)$", re.M)
BASES = {name: scenarios.text(name) for name in scenarios.names()}


def _float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


scalar = st.one_of(
    st.integers().map(str),
    st.integers(min_value=-(10**400), max_value=10**400).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(_float),
    st.text(max_size=40).map(json.dumps),
    st.booleans().map(lambda b: "true" if b else "false"),
    st.sampled_from(["0", "-1", "1e-9", "1e308", '"R1"', '"U1"', '"ground"', "[]", "{}",
                     "[" * 500 + "]" * 500, "9" * 5000]),
)
value = st.recursive(scalar, lambda inner: st.lists(inner, max_size=3).map(
    lambda xs: "[" + ", ".join(xs) + "]"), max_leaves=6)


@settings(max_examples=400, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(BASES)), st.lists(st.tuples(st.integers(0, 10**6), value,
                                                          st.booleans()),
                                                min_size=1, max_size=4))
def test_any_mutated_mission_is_a_mission_or_one_line_of_mission_error(name, edits):
    text = BASES[name]
    for where, new, rename in edits:
        spots = list(ASSIGNMENT.finditer(text))
        m = spots[where % len(spots)]
        # rename: a misspelt key, with a value it cannot have
        line = (m[1].replace("=", "_x =", 1) if rename else m[1]) + new
        text = text[:m.start()] + line + text[m.end():]
    try:
        parse(text, "fuzz.toml")
    except MissionError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 2000, str(exc)
