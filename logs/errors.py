"""Errors of the recorder and the log readers."""

from __future__ import annotations


class LogError(Exception):
    """A log that cannot be written or read: the message names the file."""

    def __init__(self, path: str, reason: str) -> None:
        self.path, self.reason = path, reason
        super().__init__(f"{path}: {reason}")
