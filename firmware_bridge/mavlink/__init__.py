"""MAVLink for the built-in autopilot: sans-I/O services, one node per vehicle, UDP links."""
