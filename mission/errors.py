"""Errors of mission files: where (file, key path), what (value) and why, in one line."""

from __future__ import annotations


class MissionError(Exception):
    """A mission file that cannot be flown as written."""

    def __init__(self, file: str, key: str | None, reason: str, value: object = None,
                 has_value: bool = False) -> None:
        self.file, self.key, self.reason, self.value = file, key, reason, value
        where = file if key is None else f"{file}: {key}"
        shown = f" = {value!r}" if has_value else ""
        super().__init__(f"{where}{shown}: {reason}")
