"""One module per MAVLink microservice (heartbeat/telemetry, commands, parameters, missions)."""
