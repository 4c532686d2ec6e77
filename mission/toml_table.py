"""The typed reader of one TOML table of a mission file: each getter checks type, range
and finiteness and names the key path in its :class:`~mission.errors.MissionError`;
:meth:`Table.done` rejects the keys no one asked for (a misspelling is named as such).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

from mission.errors import MissionError

MAX_COORDINATE = 1e7  # m: positions and altitudes within this of the origin
ID_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,32}")
_MISSING = object()


class Table:
    """One TOML table being read: typed getters, then :meth:`done` rejects leftovers."""

    def __init__(self, data: object, path: str, file: str) -> None:
        self.file, self.path = file, path
        if not isinstance(data, dict):
            raise MissionError(file, path or "(top level)", "must be a table", data, True)
        self.data: dict = data
        self.seen: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, reason: str, value: object = _MISSING) -> MissionError:
        return MissionError(self.file, self.key(name), reason, None if value is _MISSING
                            else value, value is not _MISSING)

    def _get(self, name: str, required: bool) -> object:
        self.seen.add(name)
        if name not in self.data:
            if required:
                raise self.fail(name, "missing")
            return _MISSING
        return self.data[name]

    def has(self, name: str) -> bool:
        return name in self.data

    def number(self, name: str, default: float | None = None, *, required: bool = True,
               check: Callable[[float], bool] | None = None, must: str = "") -> float | None:
        raw = self._get(name, required and default is None)
        if raw is _MISSING:
            return default
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise self.fail(name, "must be a number", raw)
        try:
            value = float(raw)
        except OverflowError:
            raise self.fail(name, "must be finite", raw) from None
        if not math.isfinite(value):
            raise self.fail(name, "must be finite", raw)
        if check is not None and not check(value):
            raise self.fail(name, f"must be {must}", raw)
        return value

    def coordinate(self, name: str, default: float | None = None) -> float:
        """A position or altitude (m): finite and within ``MAX_COORDINATE`` of the origin
        (a mission spans a region, not the solar system)."""
        value = self.number(name, default, check=lambda v: abs(v) <= MAX_COORDINATE,
                            must=f"within {MAX_COORDINATE:g} m of the origin")
        assert value is not None
        return value

    def integer(self, name: str, default: int, check: Callable[[int], bool], must: str) -> int:
        raw = self._get(name, False)
        if raw is _MISSING:
            return default
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise self.fail(name, "must be an integer", raw)
        if not check(raw):
            raise self.fail(name, f"must be {must}", raw)
        return raw

    def string(self, name: str, default: str | None = None,
               choices: tuple[str, ...] | None = None, max_len: int = 200) -> str:
        raw = self._get(name, default is None)
        if raw is _MISSING:
            return default  # type: ignore[return-value]
        if not isinstance(raw, str) or not raw:
            raise self.fail(name, "must be a non-empty string", raw)
        if len(raw) > max_len:
            raise self.fail(name, f"must be at most {max_len} characters", raw)
        if choices is not None and raw not in choices:
            raise self.fail(name, "must be one of " + ", ".join(choices), raw)
        return raw

    def ident(self, name: str) -> str:
        """An id: 1-32 letters, digits, ``_``, ``-`` or ``.`` (it names topics and
        lines)."""
        raw = self.string(name, max_len=32)
        if not ID_PATTERN.fullmatch(raw):
            raise self.fail(name, "must be letters, digits, '_', '-' or '.'", raw)
        return raw

    def points(self, name: str, check: Callable[[float, float], bool], must: str,
               least: int = 3, most: int = 1000) -> list[tuple[float, float]]:
        """An array of ``least``..``most`` pairs of numbers (a polygon's vertices), each
        pair passing ``check``."""
        raw = self._get(name, True)
        if not isinstance(raw, list) or not least <= len(raw) <= most:
            raise self.fail(name, f"must be an array of {least} to {most} [a, b] pairs", raw)
        out = []
        for k, p in enumerate(raw):
            if not (isinstance(p, list) and len(p) == 2 and all(
                    isinstance(v, int | float) and not isinstance(v, bool) for v in p)):
                raise self.fail(f"{name}[{k}]", "must be a pair of numbers [a, b]", p)
            try:
                a, b = float(p[0]), float(p[1])
            except OverflowError:
                raise self.fail(f"{name}[{k}]", "must be finite", p) from None
            if not (math.isfinite(a) and math.isfinite(b) and check(a, b)):
                raise self.fail(f"{name}[{k}]", f"must be {must}", p)
            out.append((a, b))
        return out

    def table(self, name: str, required: bool = True) -> Table | None:
        raw = self._get(name, required)
        return None if raw is _MISSING else Table(raw, self.key(name), self.file)

    def tables(self, name: str) -> list[Table]:
        raw = self._get(name, True)
        if not isinstance(raw, list) or not raw:
            raise self.fail(name, "must be a non-empty array of tables", raw)
        return [Table(item, f"{self.key(name)}[{i}]", self.file) for i, item in enumerate(raw)]

    def done(self) -> None:
        extra = sorted(set(self.data) - self.seen)
        if extra:
            raise self.fail(extra[0], "unknown key (expected one of: "
                            + ", ".join(sorted(self.seen)) + ")")


def positive(v: float) -> bool:
    return v > 0.0
