"""Errors of mission files: where (file, key path), what (value) and why, in one line."""

from __future__ import annotations

SHOWN_CHARS = 60  # a value longer than this is cut short in the message


def shown(value: object) -> str:
    """``repr(value)``, at most :data:`SHOWN_CHARS` long."""
    try:
        text = repr(value)
    except ValueError:  # an integer too long to print
        return "<an integer of thousands of digits>"
    return text if len(text) <= SHOWN_CHARS else text[:SHOWN_CHARS - 3] + "..."


class MissionError(Exception):
    """A mission file that cannot be flown as written."""

    def __init__(self, file: str, key: str | None, reason: str, value: object = None,
                 has_value: bool = False) -> None:
        self.file, self.key, self.reason, self.value = file, key, reason, value
        where = file if key is None else f"{file}: {key}"
        value_text = f" = {shown(value)}" if has_value else ""
        message = f"{where}{value_text}: {reason}"
        # one line, whatever the file's keys and names hold
        super().__init__(message.replace("\r", "\\r").replace("\n", "\\n"))
