"""The ground-station side of the autopilot: the MAVLink protocol handlers and the telemetry streams."""
