"""Errors of the MAVLink bridge: each names the vehicle and the address."""

from __future__ import annotations

URL_CHARS = 80  # an address longer than this keeps its ends in a message


def short(text: str, limit: int = URL_CHARS) -> str:
    """``text`` at most ``limit`` characters long: its start and its end."""
    if len(text) <= limit:
        return text
    half = (limit - 3) // 2
    return f"{text[:half]}...{text[-half:]}"


class BridgeError(Exception):
    """A link or vehicle problem, with the vehicle and its address when known."""

    def __init__(self, reason: str, vehicle: str | None = None, url: str | None = None) -> None:
        self.reason, self.vehicle, self.url = reason, vehicle, url
        where = " ".join(x for x in (f"vehicle {vehicle}" if vehicle else "",
                                     f"at {short(url)}" if url else "") if x)
        super().__init__(f"{where}: {reason}" if where else reason)


class BadUrl(BridgeError):
    """A connection URL no transport accepts."""


class NoHeartbeat(BridgeError):
    """A vehicle that never answered."""


class CommandRejected(BridgeError):
    """A command the vehicle refused or never acknowledged."""
