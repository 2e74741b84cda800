"""The frames of the lockstep step, packed and unpacked with pymavlink's own pieces but no
message object per frame (docs/speed.md §7).

Each 4 ms step carries one HIL_SENSOR and (at 200 Hz) one HIL_STATE_QUATERNION out and one
HIL_ACTUATOR_CONTROLS in. pymavlink's encode + pack builds a message object and a header
object and its parse_buffer runs its byte-stream state machine for each: 2-3x the time of the
bytes themselves. Here the payload is packed and unpacked by the message class's own struct
(its `unpacker`, wire order, arrays flattened) and checked by pymavlink's CRC (x25crc, or the
fastcrc function behind it) with the class's CRC extra; the frame around it is MAVLink 2
exactly as MAVLink_message._pack writes it (trailing zeros dropped down to one byte, no
signing). The same bytes as pymavlink's pack and the same values as its decode
(tests/test_px4_frames.py); every other message, and anything unusual (MAVLink 1, signed, a
bad CRC, a frame cut by a read), is left to pymavlink.
"""

from __future__ import annotations

import struct
from functools import partial

from pymavlink.dialects.v20 import common as mavlink

MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2  # 253
HEADER_LEN = 10  # MAVLink 2, unsigned
_HEADER = struct.Struct("<BBBBBBBHB")  # as MAVLink_header.pack: magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")


def _x25crc_of(data: bytes) -> int:
    """pymavlink's X.25 CRC (CRC-16/MCRF4XX) of data, as its x25crc class computes it."""
    return mavlink.x25crc(data).crc


# pymavlink's x25crc is fastcrc's mcrf4xx from 0xFFFF when fastcrc is installed (its dependency on
# every platform with wheels): called directly, without the class's two Python calls (3.5 -> 0.7 us)
_crc16 = partial(mavlink.mcrf4xx, initial=0xFFFF) if getattr(mavlink, "mcrf4xx", None) else _x25crc_of


class FrameWriter:
    """MAVLink 2 frames of one message class from `mav` (its system, component and seq, read at
    each frame as pack(mav) does); frame() takes the payload's values in the order of the class's
    struct (ordered_fieldnames, arrays flattened)."""

    def __init__(self, cls: type[mavlink.MAVLink_message], mav: mavlink.MAVLink):
        if mav.signing.sign_outgoing:
            raise ValueError("FrameWriter writes unsigned frames only")
        self._pack = cls.unpacker.pack
        self._extra = bytes((cls.crc_extra,))
        self._id_low, self._id_high = cls.id & 0xFFFF, cls.id >> 16
        self._mav = mav

    def frame(self, *values: float) -> bytes:
        raw = self._pack(*values)
        payload = raw.rstrip(b"\0") or raw[:1]  # MAVLink 2 truncation; at least one byte, as _pack
        mav = self._mav
        body = (
            _HEADER.pack(
                MAGIC_V2, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, self._id_low, self._id_high
            )
            + payload
        )
        return body + _CRC.pack(_crc16(body[1:] + self._extra))


class HilActuatorControls:
    """HIL_ACTUATOR_CONTROLS as pymavlink's struct unpacked it: the fields, names and get_* the
    bridge reads of a pymavlink message (controls a tuple, not a list)."""

    __slots__ = ("time_usec", "controls", "mode", "flags", "_frame")

    def __init__(self, time_usec: int, controls: tuple[float, ...], mode: int, flags: int, frame: bytes):
        self.time_usec, self.controls, self.mode, self.flags, self._frame = time_usec, controls, mode, flags, frame

    def get_type(self) -> str:
        return "HIL_ACTUATOR_CONTROLS"

    def get_msgbuf(self) -> bytes:
        return self._frame

    def get_srcSystem(self) -> int:
        return self._frame[5]

    def get_srcComponent(self) -> int:
        return self._frame[6]


_ACTUATORS = mavlink.MAVLink_hil_actuator_controls_message
_ACT_ID = _ACTUATORS.id  # 93: fits in the id's low byte
_ACT_EXTRA = bytes((_ACTUATORS.crc_extra,))
_ACT_SIZE = _ACTUATORS.unpacker.size
_ACT_PAD = bytes(_ACT_SIZE)
_ACT_UNPACK = _ACTUATORS.unpacker.unpack
assert _ACTUATORS.ordered_fieldnames == ["time_usec", "flags", "controls", "mode"]  # the struct: <QQ16fB


def split_actuator_frames(data: bytes) -> tuple[list[HilActuatorControls], int]:
    """The whole, unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frames with a good CRC at the start of
    data, and the offset of the first byte that is not one of them (pymavlink's parser takes the
    rest). Call it only on bytes that start a frame (the parser holds nothing)."""
    out: list[HilActuatorControls] = []
    pos, n = 0, len(data)
    while (
        n - pos >= HEADER_LEN + 2
        and data[pos] == MAGIC_V2
        and data[pos + 2] == 0  # incompat_flags: not signed
        and data[pos + 7] == _ACT_ID
        and data[pos + 8] == 0
        and data[pos + 9] == 0
    ):
        plen = data[pos + 1]
        end = pos + HEADER_LEN + plen + 2
        if end > n or plen > _ACT_SIZE:
            break
        if _crc16(data[pos + 1 : end - 2] + _ACT_EXTRA) != data[end - 2] | data[end - 1] << 8:
            break  # pymavlink tells it as bad data
        t = _ACT_UNPACK(data[pos + HEADER_LEN : end - 2] + _ACT_PAD[plen:])
        out.append(HilActuatorControls(t[0], t[2:18], t[18], t[1], data[pos:end]))
        pos = end
    return out, pos
