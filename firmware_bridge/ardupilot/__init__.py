"""Our physics as ArduPilot SITL's JSON backend (`arducopter --model JSON:127.0.0.1`).

protocol: servo frames and JSON state lines on the wire; outputs: PWM -> motor commands
and the motor-count check; params: ArduCopter motor parameters from an airframe;
instance: one vehicle lockstepped with one ArduPilot; serve: the UDP loop and pacing
behind `sitl run --firmware ardupilot`. Spec: /work/shared/specs/firmware_bridge.md B.
"""
