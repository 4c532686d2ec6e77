"""Shared helpers: missions as text, the CLI in a real subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import settings

from mission import scenarios
from mission.loader import load

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class CliResult:
    code: int
    out: str
    err: str


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> CliResult:
    """``phantom ARGS`` as a user runs it, in its own process."""
    proc = subprocess.run([sys.executable, "-m", "mission.cli", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT, timeout=timeout)
    return CliResult(proc.returncode, proc.stdout, proc.stderr)


@pytest.fixture(scope="session", autouse=True)
def _bytecode_cache(tmp_path_factory):
    """The tests start a few hundred processes: let them keep their compiled bytecode, in
    the session's temporary folder (never in the checkout), even where the environment
    says not to write it (PYTHONDONTWRITEBYTECODE): a fifth of each start-up."""
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    os.environ["PYTHONPYCACHEPREFIX"] = str(tmp_path_factory.getbasetemp() / "pycache")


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
