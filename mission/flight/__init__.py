"""A flight against live vehicles: the conductor (:mod:`mission.flight.conductor`) and
its rooms (the live plan, the metrics, the wind loop, the log feed, the report)."""

from mission.flight.conductor import Flight, FlightOptions
from mission.flight.report import FlightReport, RadarView, VehicleReport

__all__ = ["Flight", "FlightOptions", "FlightReport", "RadarView", "VehicleReport"]
