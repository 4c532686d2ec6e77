"""``phantom sweep``: many variants of one mission, validated and planned in parallel on
Dask, one result row per case, streamed to Parquet as batches complete.

A variation is ``KEY=SPEC``: KEY a mission key path (``phantom.heading``,
``phantom.waypoints[0].x``, ``uavs[1].los_fraction``, ``wind.east``); SPEC a grid
``start:stop:step`` (stop excluded, as numpy's arange), a list ``a,b,c``, or a distribution
for a random design, ``uniform(a,b)`` or ``normal(m,s)``. Grid keys combine as a cartesian
product; random keys are drawn together, ``samples`` points of a Latin hypercube or a
scrambled Sobol sequence (scipy.stats.qmc, seeded), and every grid point takes every draw.

Every case is a row: the varied values, its outcome (``reached``, ``max_time``,
``infeasible``, or ``invalid`` with the mission error), the stop time, the tightest margin
per vehicle and the limit it belongs to (``margin:U1``, ``limit:U1``), the least margin of
every limit of every vehicle (``margin:U1:turn_rate``), the least separation between two
UAVs (``separation``, m) and, with a ``[safety]`` fence or band, the least margin to it
(``fence_margin``, m), and the first limit failure; with
``fly``, each plan flown in-process against the simulator's vehicle model
(:mod:`mission.simflight`) adds every UAV's largest tracking error and the largest
coherence spread. A killed sweep keeps
the batches it finished (``part-*.parquet``); ``resume`` skips their cases.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mission.errors import MissionError

BATCH = 144  # cases per Dask task (one kernel batch of paper-size missions): the task
# overhead is amortised, the kernel loaded once
_PART = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\[(\d+)\])*")
_INDEX = re.compile(r"\[(\d+)\]")
_DIST = re.compile(r"(uniform|normal)\(\s*([^,()]+)\s*,\s*([^,()]+)\s*\)")


class SweepError(ValueError):
    """A --vary that cannot be used: its key or spec, and why (one line)."""


@dataclass(frozen=True)
class Variation:
    key: str
    path: tuple[str | int, ...]
    values: tuple | None = None  # a grid or a list
    dist: tuple[str, float, float] | None = None  # (uniform|normal, a, b)


def key_path(key: str) -> tuple[str | int, ...]:
    """``uavs[1].los_fraction`` -> ("uavs", 1, "los_fraction")."""
    out: list[str | int] = []
    for part in key.split("."):
        if not _PART.fullmatch(part):
            raise SweepError(f"--vary {key}: {part!r} is not a key (name or name[index])")
        out.append(part.split("[", 1)[0])
        out += [int(i) for i in _INDEX.findall(part)]
    return tuple(out)


def _number(text: str, key: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        if not text:
            raise SweepError(f"--vary {key}: an empty value") from None
        return text  # a string value (``planner.vote=binary,graded``)


def variation(arg: str) -> Variation:
    """``KEY=SPEC`` to a :class:`Variation`."""
    key, eq, spec = arg.partition("=")
    key, spec = key.strip(), spec.strip()
    if not eq or not key or not spec:
        raise SweepError(f"--vary {arg!r}: expected KEY=SPEC")
    path = key_path(key)
    dist = _DIST.fullmatch(spec)
    if dist:
        kind, a, b = dist.group(1), _number(dist.group(2), key), _number(dist.group(3), key)
        if not isinstance(a, float) or not isinstance(b, float):
            raise SweepError(f"--vary {key}: {spec}: numbers expected")
        if (kind == "uniform" and not a < b) or (kind == "normal" and not b > 0):
            raise SweepError(f"--vary {key}: {spec}: " + (
                "needs a < b" if kind == "uniform" else "needs a positive sigma"))
        return Variation(key, path, dist=(kind, a, b))
    if spec.count(":") == 2:
        start, stop, step = (_number(p, key) for p in spec.split(":"))
        if not all(isinstance(v, float) for v in (start, stop, step)) or not step:
            raise SweepError(f"--vary {key}: {spec}: start:stop:step of numbers, step != 0")
        values = np.arange(start, stop, step)  # type: ignore[arg-type]
        if not 0 < len(values) <= 100_000:
            raise SweepError(f"--vary {key}: {spec}: {len(values)} values")
        return Variation(key, path, values=tuple(float(v) for v in values))
    return Variation(key, path, values=tuple(_number(p.strip(), key) for p in spec.split(",")))


def design(variations: list[Variation], samples: int, method: str = "lhs",
           seed: int = 0) -> list[dict]:
    """Every case: a dict from key to value, in a reproducible order."""
    from scipy.stats import norm, qmc

    grid = [v for v in variations if v.values is not None]
    rand = [v for v in variations if v.dist is not None]
    draws: list[dict] = [{}]
    if rand:
        d = len(rand)
        engine = (qmc.Sobol(d, scramble=True, seed=seed) if method == "sobol"
                  else qmc.LatinHypercube(d, seed=seed))
        unit = engine.random(samples)
        draws = []
        for row in unit:
            case = {}
            for v, u in zip(rand, row, strict=True):
                kind, a, b = v.dist  # type: ignore[misc]
                case[v.key] = float(a + (b - a) * u if kind == "uniform" else norm.ppf(u, a, b))
            draws.append(case)
    cases: list[dict] = []
    for point in itertools.product(*(v.values for v in grid)):  # type: ignore[misc]
        base = {v.key: x for v, x in zip(grid, point, strict=True)}
        cases.extend({**base, **d} for d in draws)
    return cases


def apply(data: dict, path: tuple[str | int, ...], value: object, key: str) -> dict:
    """``data`` (the mission's TOML data) with ``value`` at ``path`` (tables on the way
    created): a new root, the tables and arrays along the path copied, the rest shared (the
    loader only reads it), so a case costs no deep copy of its mission."""
    root = dict(data)
    node: dict | list = root
    for k, part in enumerate(path):
        last = k == len(path) - 1
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise MissionError("--vary", key, f"no item [{part}] there")
        elif not isinstance(node, dict):
            raise MissionError("--vary", key, f"{part!r} is not in a table")
        if last:
            node[part] = value  # type: ignore[index]
            break
        if isinstance(node, dict):
            child = node.get(part, [] if isinstance(path[k + 1], int) else {})
        else:
            child = node[part]  # type: ignore[index]
        child = list(child) if isinstance(child, list) else (
            dict(child) if isinstance(child, dict) else child)
        node[part] = child  # type: ignore[index]
        node = child
    return root


def variant(base: dict, file: str, values: dict):
    """The mission ``base`` (TOML data of ``file``) with ``values`` at their key paths,
    validated as the loader validates a file (its start states too): a
    :class:`mission.model.Mission`, or :class:`MissionError`."""
    from mission.loader import parse_data

    data = base
    for key, value in values.items():
        data = apply(data, key_path(key), value, key)
    return parse_data(data, file)


_WARM = False


def plan_batch(text: str, file: str, cases: list[tuple[int, dict]], fly: bool = False,
               noise: float = 0.0, seed: int = 0) -> list[dict]:
    """Validate each ``(case id, values)`` variant of the mission ``text``, then plan the
    valid ones together (:func:`planner.batch.plan_many`: the missions of one team size
    are the lanes of one kernel call); with ``fly``, plan each alone (its trajectories are
    flown) and fly them together against the simulator's vehicle model
    (:func:`mission.simflight.fly`, reported-position noise ``noise`` m). The task each
    Dask worker runs (a module function, so workers import it)."""
    global _WARM
    import planner
    from planner import PlannerError, batch, kernel

    if not _WARM:
        kernel.warm()
        _WARM = True
    base = tomllib.loads(text)
    rows, missions, planned = [], [], []
    for case_id, values in cases:
        row: dict = {"case": case_id, **{f"vary:{k}": v for k, v in values.items()}}
        rows.append(row)
        try:
            m = variant(base, file, values)
        except (MissionError, PlannerError) as exc:
            row.update(outcome="invalid", reason=str(exc), t_stop=math.nan)
            continue
        missions.append(m)
        planned.append(row)
    problems = [m.problem() for m in missions]
    if fly:
        plans = [planner.plan(p) for p in problems]
        results = [batch.summarise(p, m.safety) for p, m in zip(plans, missions, strict=True)]
    else:
        results = batch.plan_many(problems, [m.safety for m in missions])
    for row, result in zip(planned, results, strict=True):
        stop, tight = result.stop, result.tightest
        row.update(outcome=stop.kind, reason=stop.message, t_stop=stop.t)
        for who, (limit, margin) in tight.items():
            row[f"margin:{who}"] = float(margin)
            row[f"limit:{who}"] = limit
        for who, per in result.by_limit().items():
            for limit, margin in per.items():
                row[f"margin:{who}:{limit}"] = margin
        row["margin"] = min((v for _, v in tight.values()), default=math.nan)
        if math.isfinite(result.separation):
            row["separation"] = result.separation  # m: the closest two UAVs came, planned
        if math.isfinite(result.fence_margin):
            row["fence_margin"] = result.fence_margin  # m to the fence and band (< 0: out)
        first = result.first_failure
        row["first_failure"] = first.describe() if first else ""
        row["failure_class"] = f"{first.vehicle} {first.limit}" if first else ""
    if fly:
        from mission import simflight

        flyable = [k for k, p in enumerate(plans) if p.horizons]
        flown = simflight.fly([missions[k] for k in flyable], [plans[k] for k in flyable],
                              noise, seed + (cases[0][0] if cases else 0))
        for k, f in zip(flyable, flown, strict=True):
            row = planned[k]
            for uid, err in f.tracking.items():
                row[f"tracking:{uid}"] = err
            row["tracking"] = max(f.tracking.values())
            row["coherence"] = f.coherence
    return rows


def done_cases(out: Path) -> set[int]:
    """The case ids already written in ``out`` (a resumed sweep skips them)."""
    import pyarrow.parquet as pq

    seen: set[int] = set()
    for part in sorted(out.glob("part-*.parquet")):
        seen.update(pq.read_table(part, columns=["case"]).column("case").to_pylist())
    return seen


def batches(cases: list[tuple[int, dict]], size: int = BATCH) -> Iterator[list]:
    for k in range(0, len(cases), size):
        yield cases[k:k + size]


def run(text: str, file: str, cases: list[tuple[int, dict]], out: Path,
        workers: int | None = None, scheduler: str | None = None,
        on_batch: Callable[[int], None] | None = None, fly: bool = False,
        noise: float = 0.0, seed: int = 0) -> int:
    """Plan ``cases`` (and with ``fly`` fly them: :func:`plan_batch`) on Dask (a local
    cluster of ``workers`` processes on 127.0.0.1, or the cluster at ``scheduler``),
    writing each finished batch to ``out`` as it completes; returns the rows written."""
    import dask
    import pyarrow as pa
    import pyarrow.parquet as pq
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout=10)
    else:
        # Dask's workers set MALLOC_TRIM_THRESHOLD_ (for dataframes that must hand memory
        # back): it pins glibc's mmap threshold, and planning, which allocates and frees the
        # same arrays each horizon, ran a fifth slower in them. Not in ours.
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_":
                              None}):
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                   threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None)
        client = Client(cluster)
    written = 0
    first = max((int(p.stem.split("-")[1]) + 1 for p in out.glob("part-*.parquet")),
                default=0)
    try:
        futures = [client.submit(plan_batch, text, file, b, fly, noise, seed, pure=False)
                   for b in batches(cases)]
        for k, fut in enumerate(as_completed(futures)):
            rows = fut.result()
            # every row with every column of the batch (pyarrow takes the columns from the
            # first row alone, and an invalid case has no margins)
            keys = dict.fromkeys(key for row in rows for key in row)
            table = pa.Table.from_pylist([{key: row.get(key) for key in keys} for row in rows])
            pq.write_table(table, out / f"part-{first + k:05d}.parquet")
            written += len(rows)
            if on_batch is not None:
                on_batch(len(rows))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return written


def read(out: Path):
    """Every row written to ``out``, as one pyarrow table sorted by case."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = [pq.read_table(p) for p in sorted(out.glob("part-*.parquet"))]
    if not parts:
        return None
    table = pa.concat_tables(parts, promote_options="permissive")
    return table.sort_by("case")
