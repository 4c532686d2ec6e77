"""Shared helpers: missions as text, the CLI in a real subprocess."""

from __future__ import annotations

import fcntl
import os
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import settings

from mission import scenarios
from mission.loader import load
from tests.flightkit import phantom

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class CliResult:
    code: int
    out: str
    err: str


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> CliResult:
    """``phantom ARGS`` as a user runs it, in its own process (:func:`flightkit.phantom`)."""
    proc = phantom(*args, cwd=cwd, timeout=timeout)
    return CliResult(proc.returncode, proc.stdout, proc.stderr)


def _shared_dir(tmp_path_factory) -> Path:
    """A folder every worker of this run (pytest-xdist) shares: the parent of its own."""
    return tmp_path_factory.getbasetemp().parent


# fixtures of a module that stand for a whole flight or simulator: their tests run in one
# worker (pytest-xdist's loadgroup), so each is set up once
_SHARED_FIXTURES = ("flight_log", "plan_log", "gcs")


def pytest_collection_modifyitems(items):
    for item in items:
        for name in _SHARED_FIXTURES:
            if name in getattr(item, "fixturenames", ()):
                item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}.{name}"))
    # the tests that run alone, last: every worker is busy until then, and they wait for
    # one another only (the order of the rest is kept)
    items.sort(key=lambda item: item.get_closest_marker("realtime") is not None)


@pytest.fixture(scope="session", autouse=True)
def _bytecode_cache(tmp_path_factory):
    """The tests start a few hundred processes: let them keep their compiled bytecode, in
    the test runs' temporary folder (never in the checkout), even where the environment
    says not to write it (PYTHONDONTWRITEBYTECODE): a fifth of each start-up."""
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    os.environ["PYTHONPYCACHEPREFIX"] = str(_shared_dir(tmp_path_factory) / "pycache")


@pytest.fixture(autouse=True)
def _machine(request, tmp_path_factory):
    """Tests marked ``realtime`` measure wall time (a link's loss and delay, a vehicle gone
    silent, a ground station's time-outs): each runs with the machine to itself, while
    the rest (lockstep flights, pure computation) share it between the workers. A
    readers-writer lock over the workers, fair: a test waiting to run alone stops new
    ones from starting (the turnstile) until the running ones are done."""
    shared = _shared_dir(tmp_path_factory)
    alone = request.node.get_closest_marker("realtime") is not None
    with open(shared / "machine.turnstile", "a") as turnstile, \
            open(shared / "machine.lock", "a") as lock:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        finally:
            fcntl.flock(turnstile, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@pytest.fixture(scope="session")
def paper_plan():
    import planner

    return planner.plan(load("paper").problem())


@pytest.fixture(scope="session")
def parallel_plan():
    import planner

    return planner.plan(load("parallel").problem())


def paper_text() -> str:
    return scenarios.text("paper")


# Property tests run a fixed set of examples, so that a green run is reproducible (a fresh
# machine, CI); PHANTOM_HYPOTHESIS=explore draws new ones at random, to look for bugs.
settings.register_profile("fixed", derandomize=True, deadline=None)
settings.register_profile("explore", deadline=None)
settings.load_profile("explore" if os.environ.get("PHANTOM_HYPOTHESIS") == "explore"
                      else "fixed")
