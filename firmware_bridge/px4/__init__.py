"""Real PX4 SITL over its simulator MAVLink API (TCP 4560 + i, HIL_* messages, lockstep):
`bridge.Px4Bridge` is one vehicle, a part of the one loop (sitl.loop); the composition root
(sitl_runtime/bridges.py) builds them for `sitl run --firmware px4`."""
