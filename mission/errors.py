"""Errors of mission files: where (file, key path), what (value) and why, in one line."""

from __future__ import annotations

SHOWN_CHARS = 60  # a value longer than this is cut short in the message
PATH_CHARS = 80  # a file or key path longer than this keeps its ends


def shown(value: object) -> str:
    """``repr(value)``, at most :data:`SHOWN_CHARS` long."""
    try:
        text = repr(value)
    except ValueError:  # an integer too long to print
        return "<an integer of thousands of digits>"
    return text if len(text) <= SHOWN_CHARS else text[:SHOWN_CHARS - 3] + "..."


def short_path(path: str, sep: str) -> str:
    """``path`` (a file's, or a key's dotted path) at most about :data:`PATH_CHARS` long:
    its first and last parts, and how many were left out between them."""
    if len(path) <= PATH_CHARS:
        return path
    parts = path.split(sep)
    head, tail = parts[:2], parts[-2:]
    if len(parts) <= 4 or len(sep.join(head + tail)) > PATH_CHARS:
        half = PATH_CHARS // 2 - 2
        return f"{path[:half]}...{path[-half:]}"
    return sep.join([*head, f"...({len(parts) - 4} more)...", *tail])


class MissionError(Exception):
    """A mission file that cannot be flown as written."""

    def __init__(self, file: str, key: str | None, reason: str, value: object = None,
                 has_value: bool = False) -> None:
        self.file, self.key, self.reason, self.value = file, key, reason, value
        where = short_path(file, "/") if key is None else \
            f"{short_path(file, '/')}: {short_path(key, '.')}"
        value_text = f" = {shown(value)}" if has_value else ""
        message = f"{where}{value_text}: {reason}"
        # one line, whatever the file's keys and names hold
        super().__init__(message.replace("\r", "\\r").replace("\n", "\\n"))
