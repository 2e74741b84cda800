"""Real PX4 SITL over its simulator MAVLink API (TCP 4560 + i, HIL_* messages, lockstep):
`serve.run_px4` for `sitl run --firmware px4`, `bridge.Px4Bridge` for one vehicle."""
