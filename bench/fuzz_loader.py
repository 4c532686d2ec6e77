"""Mutation fuzzing of the mission loader: every mutated file must give a Mission or a
MissionError, nothing else.

    python bench/fuzz_loader.py [N] [SEED] [PLANS]

prints how many files were accepted, rejected with MissionError, and crashed (with the
first crashes' exception and mutation); then plans the first PLANS accepted files (default
100), as ``phantom plan`` does, and counts the plans that raise anything but a
PlannerError. Mutations: lines deleted, duplicated or swapped;
values replaced with extremes (0, negatives, huge and tiny numbers, 5000-digit integers,
inf/nan, strings, arrays, deep nesting); keys renamed; tables emptied.
"""

from __future__ import annotations

import random
import re
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mission import scenarios
from mission.errors import MissionError
from mission.loader import parse
from planner import plan
from planner.errors import PlannerError

VALUES = ["0", "-1", "0.0", "-0.0", "1e308", "-1e308", "1e-308", "1e-9", "inf", "-inf",
          "nan", "9" * 5000, "-" + "9" * 400, "18446744073709551617", '"x"', '""', "true",
          "[]", "[1, 2]", "{}", '"' + "A" * 10000 + '"', '"U1\\nU2"', "1979-05-27",
          "[" * 400 + "]" * 400, "{a = {b = {c = 1}}}", "3.0", "100000.0", "-100000.0",
          "1e6", "1e-3", "10000", "99999999", '"R1"', '"U1"', '"ground"', '"px4"']
LINE = re.compile(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*)(\s*=\s*)(.*)$")


def _geometry(text: str, rng: random.Random) -> tuple[str, str]:
    """A radar or a UAV moved onto the phantom's start, a radar, or another UAV."""
    m = re.search(r"\[phantom\]\n(?:.*\n)*?x = (\S+)\ny = (\S+)", text)
    radar = re.search(r"\[\[radars\]\]\nid = \S+\nx = (\S+)\ny = (\S+)", text)
    if not m or not radar:
        return text, "geometry: none"
    px, py = m[1], m[2]
    rx, ry = radar[1], radar[2]
    choice = rng.randrange(3)
    if choice == 0:  # the first radar on the phantom's start
        return text.replace(radar[0], radar[0].replace(f"x = {rx}\ny = {ry}",
                                                       f"x = {px}\ny = {py}")), "radar@phantom"
    target = (px, py) if choice == 1 else (rx, ry)
    return re.sub(r"los_fraction = \S+", f"x = {target[0]}\ny = {target[1]}", text,
                  count=1), f"uav@{'phantom' if choice == 1 else 'radar'}"


def mutate(text: str, rng: random.Random) -> tuple[str, str]:
    if rng.random() < 0.05:
        return _geometry(text, rng)
    lines = text.splitlines()
    what = []
    for _ in range(rng.randint(1, 4)):
        k = rng.randrange(len(lines))
        op = rng.choice(("value", "value", "value", "delete", "dup", "swap", "key",
                         "numeric"))
        m = LINE.match(lines[k])
        if op in ("value", "numeric", "key") and not m:
            op = "delete"
        if op == "value":
            v = rng.choice(VALUES)
            lines[k] = f"{m[1]}{m[2]}{m[3]}{v}"
            what.append(f"{m[2]}={v[:20]}")
        elif op == "numeric":
            try:
                x = float(m[4].split("#")[0])
            except ValueError:
                continue
            v = repr(x * rng.choice((0.0, -1.0, 1e-6, 1e6, 1.0001, 0.5, 2.0)))
            lines[k] = f"{m[1]}{m[2]}{m[3]}{v}"
            what.append(f"{m[2]}~{v}")
        elif op == "key":
            lines[k] = f"{m[1]}{m[2]}x{m[3]}{m[4]}"
            what.append(f"key {m[2]}x")
        elif op == "delete":
            what.append(f"del {lines[k][:20]}")
            del lines[k]
        elif op == "dup":
            lines.insert(k, lines[k])
            what.append(f"dup {lines[k][:20]}")
        else:
            j = rng.randrange(len(lines))
            lines[k], lines[j] = lines[j], lines[k]
            what.append(f"swap {k},{j}")
        if not lines:
            break
    return "\n".join(lines) + "\n", "; ".join(what)


def _kind(exc: Exception) -> str:
    return f"{type(exc).__name__}: {str(exc)[:80]}"


def _show(crashes: dict[str, str]) -> None:
    """The first kinds of crash, each with the mutation that made it."""
    for exc, what in list(crashes.items())[:15]:
        print(f"  {exc}  <- {what}")


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 12000
    rng = random.Random(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
    bases = [scenarios.text(name) for name in scenarios.names()]
    counts: Counter[str] = Counter()
    crashes: dict[str, str] = {}
    n_plans = int(sys.argv[3]) if len(sys.argv) > 3 else 100
    accepted = []
    t0 = time.perf_counter()
    for _ in range(n):
        text, what = mutate(rng.choice(bases), rng)
        try:
            m = parse(text, "fuzz.toml")
            counts["accepted"] += 1
            if len(accepted) < n_plans:
                accepted.append((m, what))
        except MissionError as exc:
            counts["rejected"] += 1
            if "\n" in str(exc):
                counts["multi-line"] += 1
                crashes.setdefault("multi-line error", what)
        except Exception as exc:
            counts["crashed"] += 1
            crashes.setdefault(_kind(exc), what)
    dt = time.perf_counter() - t0
    print(f"files={n} accepted={counts['accepted']} rejected={counts['rejected']} "
          f"crashed={counts['crashed']} multi_line={counts['multi-line']} "
          f"ms_per_file={1000 * dt / n:.2f}")
    _show(crashes)
    plan_crashes: dict[str, str] = {}
    t0 = time.perf_counter()
    for m, what in accepted:
        try:
            plan(m.problem())
            counts["planned"] += 1
        except PlannerError:
            counts["plan_refused"] += 1
        except Exception as exc:
            counts["plan_crashed"] += 1
            plan_crashes.setdefault(_kind(exc), what)
    dt = time.perf_counter() - t0
    print(f"plans={len(accepted)} planned={counts['planned']} "
          f"refused={counts['plan_refused']} crashed={counts['plan_crashed']} "
          f"s_per_plan={dt / max(len(accepted), 1):.2f}")
    _show(plan_crashes)
    return 1 if counts["crashed"] or counts["multi-line"] or counts["plan_crashed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
