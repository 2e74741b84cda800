"""Our physics as ArduPilot SITL's JSON backend (`arducopter --model JSON:127.0.0.1`).

protocol: servo frames and JSON state lines on the wire; outputs: PWM -> motor commands
and the motor-count check; params: ArduCopter motor parameters from an airframe;
frames: ArduCopter's motor tables matched to our rotors; instance: one vehicle lockstepped
with one ArduPilot, a part of the one loop (sitl.loop), with its port and the failures it
takes. The composition root (sitl_runtime/bridges.py) builds them for `sitl run --firmware
ardupilot`. Spec: docs/ardupilot_bridge.md.
"""
