"""ArduPilot's JSON SITL backend on the wire (docs/ardupilot_bridge.md §2, §3): binary servo
frames in, one JSON state line out per frame. Sans-I/O: bytes in, bytes out.

Servo frame (ArduPilot SIM_JSON.h servo_packet_16/_32, little-endian, packed):
magic uint16 (18458: 16 channels, 29569: 32), frame_rate uint16 (Hz, the step the
physics should take), frame_count uint32, pwm uint16[16|32] (microseconds, 0 = undriven).

Reply: "\\n" + JSON + "\\n" with timestamp (s, absolute), imu.gyro (rad/s, body FRD),
imu.accel_body (m/s^2, body FRD specific force), position (m, NED from home),
velocity (m/s, NED) and quaternion [w, x, y, z] (body FRD -> NED).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

from sitl.sensors import Truth

MAGIC_16 = 18458
MAGIC_32 = 29569
FRAME_LAYOUTS = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}  # 40 and 72 bytes
MAX_DATAGRAM_BYTES = 2048  # far above either frame: a longer datagram is garbage anyway


@dataclass(frozen=True, slots=True)
class ServoFrame:
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]  # 16 or 32 channels, SERVO1 first


class BadFrame(ValueError):
    """A datagram that is not a servo frame; `kind` groups them for log-once reporting."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def parse_servo_frame(data: bytes) -> ServoFrame:
    """Decode one servo frame; raise BadFrame (magic, length or frame_rate) for anything else."""
    if len(data) < 2:
        raise BadFrame("length", f"{len(data)}-byte datagram is too short for a servo frame")
    magic = int.from_bytes(data[:2], "little")
    layout = FRAME_LAYOUTS.get(magic)
    if layout is None:
        raise BadFrame("magic", f"magic {magic} is neither {MAGIC_16} (16 channels) nor {MAGIC_32} (32 channels)")
    if len(data) != layout.size:
        raise BadFrame("length", f"{len(data)} bytes with magic {magic}: a servo frame of that magic has {layout.size}")
    _, rate_hz, count, *pwm = layout.unpack(data)
    if rate_hz == 0:  # the step would be 1/0 s (the upstream examples skip such frames too)
        raise BadFrame("frame_rate", "frame_rate 0 Hz: no time step to take")
    return ServoFrame(rate_hz, count, tuple(pwm))


def encode_servo_frame(frame: ServoFrame) -> bytes:
    """The datagram ArduPilot would send for `frame` (16 or 32 channels by len(pwm_us))."""
    magic = {16: MAGIC_16, 32: MAGIC_32}.get(len(frame.pwm_us))
    if magic is None:
        raise ValueError(f"a servo frame has 16 or 32 channels, got {len(frame.pwm_us)}")
    return FRAME_LAYOUTS[magic].pack(magic, frame.frame_rate_hz, frame.frame_count, *frame.pwm_us)


def state_line(timestamp_s: float, truth: Truth) -> bytes:
    """The JSON reply for the true state `truth` at `timestamp_s` (s of simulated time).

    Compact separators on purpose: ArduPilot's parser (SIM_JSON.cpp parse_sensors) skips
    exactly `key":` and then sscanf's "[%f, %f, %f]", so a space after the colon (json's
    default) would fail every vector. ArduPilot takes the last line framed by newlines.
    """
    body = {
        "timestamp": timestamp_s,
        "imu": {"gyro": list(truth.rate_frd), "accel_body": list(truth.specific_force_frd)},
        "position": list(truth.position_ned),
        "velocity": list(truth.velocity_ned),
        "quaternion": list(truth.quaternion),  # preferred by ArduPilot over "attitude"
    }
    return ("\n" + json.dumps(body, separators=(",", ":"), allow_nan=False) + "\n").encode("ascii")
