"""MAVLink bridge and simulated autopilots (see the bridge issue)."""
