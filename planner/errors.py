"""Errors of the planner: structured fields and one readable line."""

from __future__ import annotations


class PlannerError(Exception):
    """A planning problem the planner cannot solve as posed."""

    default = "planning failed"

    def __init__(self, message: str | None = None, **fields: object) -> None:
        self.fields = fields
        super().__init__(message or self.default)


class NoInitialHeading(PlannerError):
    """``|lam_i/k_i sin(th - phi)| >= 1``: no UAV heading keeps it on the line of sight."""

    default = "no UAV heading satisfies k_i h_i = h at t = 0"
