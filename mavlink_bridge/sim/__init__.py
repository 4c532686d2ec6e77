"""Built-in simulated fixed-wing autopilots, one MAVLink endpoint per vehicle."""
