"""Hostile datagrams for `sitl bench abuse fuzz` and tests/test_abuse.py, from one seeded generator.

Structure-aware (docs/abuse.md §1): most datagrams are MAVLink 2 or 1 frames with a valid
CRC (crc_extra of the common dialect) around payloads whose fields are hostile, NaN, inf,
extremes, out-of-enum values, wrong or broadcast target ids, truncated, zero-trimmed or
over-long; the rest are raw garbage, bit-flipped and partial frames, many frames per
datagram, empty and 65,507-byte (the largest UDP/IPv4) datagrams. The frames are packed
here by hand on purpose (a hostile client is not bound to pymavlink's encoder); pymavlink
gives the message layouts, the CRC and crc_extra.

What is not sent (EXCLUDED, docs/abuse.md §2): what legitimately changes whether or how the
vehicle flies when addressed to it (arming, modes, flight commands, termination, reboot,
failure injection, motor tests, signing setup, in-range sets of real parameters).
"""

from __future__ import annotations

import random
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.param_defs import SITL_DEFAULTS, SetStatus, check_value, load_definitions

MAX_UDP_PAYLOAD = 65507  # IPv4: 65,535 - 20 (IP) - 8 (UDP)
VEHICLE_SYSID = 1

_C = mavlink
# commands that change the flight when addressed to the vehicle (target 0 or ours): not fuzzed
EXCLUDED_COMMANDS: dict[int, str] = {
    _C.MAV_CMD_COMPONENT_ARM_DISARM: "arms, disarms (also in flight with the force magic)",
    _C.MAV_CMD_DO_SET_MODE: "switches the flight mode",
    _C.MAV_CMD_NAV_TAKEOFF: "takes off",
    _C.MAV_CMD_NAV_LAND: "lands",
    _C.MAV_CMD_NAV_RETURN_TO_LAUNCH: "returns and lands",
    _C.MAV_CMD_DO_REPOSITION: "flies somewhere",
    _C.MAV_CMD_DO_ORBIT: "orbits",
    _C.MAV_CMD_MISSION_START: "starts the mission",
    _C.MAV_CMD_DO_MOTOR_TEST: "spins motors",
    _C.MAV_CMD_DO_FLIGHTTERMINATION: "stops the motors for good",
    _C.MAV_CMD_INJECT_FAILURE: "fails sensors and motors",
    _C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: "reboots or shuts down",
}
# messages not fuzzed when addressed to the vehicle, and why
EXCLUDED_MESSAGES: dict[str, str] = {
    "SET_MODE": "switches the flight mode",
    "SETUP_SIGNING": "sets a signing key: everything unsigned after it is dropped",
}
EXCLUDED_PARAMS = "PARAM_SET/PARAM_EXT_SET of a real parameter to a valid, in-range value of its type (it is obeyed)"

# message types the vehicle handles (docs/architecture.md): half the hostile frames are of these
HANDLED = (
    "HEARTBEAT",
    "PING",
    "COMMAND_LONG",
    "COMMAND_INT",
    "MANUAL_CONTROL",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
    "SET_ATTITUDE_TARGET",
    "SET_ACTUATOR_CONTROL_TARGET",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_ACK",
    "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT",
    "REQUEST_DATA_STREAM",
)

_FLOATS = (
    float("nan"),
    float("inf"),
    float("-inf"),
    3.4e38,
    -3.4e38,
    1e9,
    -1e9,
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1.4e-45,
    2.0**31,
    -(2.0**31),
    65535.0,
)
_SNAN_F = b"\x01\x00\x80\x7f"  # a signalling NaN, bit pattern
_INT_RANGES = {
    "b": (-128, 127),
    "B": (0, 255),
    "h": (-(2**15), 2**15 - 1),
    "H": (0, 2**16 - 1),
    "i": (-(2**31), 2**31 - 1),
    "I": (0, 2**32 - 1),
    "q": (-(2**63), 2**63 - 1),
    "Q": (0, 2**64 - 1),
}
_TARGETS = (0, VEHICLE_SYSID, VEHICLE_SYSID, VEHICLE_SYSID, 2, 255)


@dataclass(frozen=True)
class _Layout:
    """One message type's wire layout: (name, struct code, count) per field, in wire order."""

    msg_id: int
    name: str
    crc_extra: int
    fields: tuple[tuple[str, str, int], ...]
    size: int


def _layouts() -> dict[str, _Layout]:
    out = {}
    for msg_id, cls in mavlink.mavlink_map.items():
        codes = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format)
        fields = []
        for name, (count, code) in zip(cls.ordered_fieldnames, codes, strict=True):
            fields.append((name, code, int(count) if count else 1))
        out[cls.msgname] = _Layout(msg_id, cls.msgname, cls.crc_extra, tuple(fields), cls.unpacker.size)
    return out


@dataclass
class Counts:
    """What the generator produced, by kind (printed by the bench)."""

    kinds: dict[str, int]
    frames_by_type: dict[str, int]


class HostileDatagrams:
    """Datagrams from one random.Random(seed): the same seed gives the same bytes."""

    def __init__(self, seed: int = 1):
        self.rng = random.Random(seed)
        self.layouts = _layouts()
        self.names = sorted(self.layouts)
        self.handled = [n for n in HANDLED if n in self.layouts]
        self.commands = sorted(mavlink.enums["MAV_CMD"])  # the excluded ones too: _defuse aims them elsewhere
        self.params = load_definitions(SITL_DEFAULTS)
        self.param_by_name = {d.name: d for d in self.params}
        self.counts = Counts({}, {})
        self._seq = 0

    # ------------------------------------------------------------------ fields
    def _number(self, code: str) -> bytes:
        r = self.rng
        if code == "f":
            if r.random() < 0.05:
                return _SNAN_F
            v = r.choice(_FLOATS) if r.random() < 0.8 else r.uniform(-1e4, 1e4)
            return struct.pack("<f", v)
        if code == "d":
            v = r.choice(_FLOATS + (1e300, -1e300)) if r.random() < 0.8 else r.uniform(-1e6, 1e6)
            return struct.pack("<d", v)
        lo, hi = _INT_RANGES.get(code, (0, 255))
        x = r.random()
        if x < 0.2:
            v = lo
        elif x < 0.4:
            v = hi
        elif x < 0.55:
            v = 0
        elif x < 0.65:
            v = min(hi, 1)
        else:
            v = r.randint(lo, hi)
        return struct.pack("<" + code, v)

    def _text(self, n: int) -> bytes:
        r = self.rng
        x = r.random()
        if x < 0.4:
            name = r.choice(self.params).name.encode()
        elif x < 0.6:
            name = bytes(r.randint(0x21, 0x7E) for _ in range(r.randint(1, n)))  # printable, maybe no terminator
        else:
            name = r.randbytes(r.randint(0, n))  # anything, invalid UTF-8 included
        return name[:n].ljust(n, b"\0")

    def _payload(self, layout: _Layout) -> bytes:
        parts = []
        for name, code, count in layout.fields:
            if code == "s" or (code == "c"):
                parts.append(self._text(count))
            elif name in ("target_system",) and count == 1:
                parts.append(bytes([self.rng.choice(_TARGETS)]))
            elif name == "target_component" and count == 1:
                parts.append(bytes([self.rng.choice((0, 1, 1, 190, 255))]))
            elif name == "command" and count == 1 and layout.name in ("COMMAND_LONG", "COMMAND_INT"):
                cmd = self.rng.choice(self.commands) if self.rng.random() < 0.9 else self.rng.randint(0, 65535)
                parts.append(struct.pack("<H", cmd))
            else:
                parts.append(b"".join(self._number(code) for _ in range(count)))
        payload = bytearray(b"".join(parts))
        if layout.name == "PARAM_SET":
            offsets, off = {}, 0
            for name, code, count in layout.fields:
                offsets[name] = off
                off += struct.calcsize("<" + code) * count
            self._hostile_param_value(payload, offsets)
        return bytes(payload)

    def _defuse(self, layout: _Layout, payload: bytes) -> bytes:
        """An excluded message made harmless, judged on the payload as the vehicle reads it
        (zero-padded to its size): aimed at another system (target 2), or a real-parameter
        set that would be obeyed given the wrong param_type."""
        offsets, off = {}, 0
        for name, code, count in layout.fields:
            offsets[name] = off
            off += struct.calcsize("<" + code) * count
        padded = bytearray(payload.ljust(layout.size, b"\0"))
        target = offsets.get("target_system")
        aimed_here = target is not None and padded[target] in (0, VEHICLE_SYSID)
        fix: int | None = None
        if layout.name in ("COMMAND_LONG", "COMMAND_INT"):
            if aimed_here and struct.unpack_from("<H", padded, offsets["command"])[0] in EXCLUDED_COMMANDS:
                fix = target
        elif layout.name in EXCLUDED_MESSAGES:
            fix = target if aimed_here else None
        elif layout.name == "PARAM_SET" and aimed_here and self._obeyed(padded, offsets):
            padded[offsets["param_type"]] = 0  # no such type: refused
            return bytes(padded[: max(len(payload), offsets["param_type"] + 1)])
        if fix is None:
            return payload
        padded[fix] = 2
        return bytes(padded[: max(len(payload), fix + 1)])

    def _obeyed(self, padded: bytearray, offsets: dict[str, int]) -> bool:
        name = bytes(padded[offsets["param_id"] : offsets["param_id"] + 16]).split(b"\0", 1)[0]
        d = self.param_by_name.get(name.decode("ascii", "replace"))
        if d is None:
            return False
        own = mavlink.MAV_PARAM_TYPE_INT32 if d.type == "INT32" else mavlink.MAV_PARAM_TYPE_REAL32
        if padded[offsets["param_type"]] != own:
            return False
        raw = bytes(padded[offsets["param_value"] : offsets["param_value"] + 4])
        value = struct.unpack("<i" if d.type == "INT32" else "<f", raw)[0]
        return check_value(d, value)[0] == SetStatus.OK

    def _hostile_param_value(self, payload: bytearray, offsets: dict[str, int]) -> None:
        """A real parameter's name gets NaN, inf or a value far outside its range (of its own
        type, mostly); _defuse catches what would still be obeyed."""
        raw = bytes(payload[offsets["param_id"] : offsets["param_id"] + 16]).split(b"\0", 1)[0]
        d = self.param_by_name.get(raw.decode("ascii", "replace"))
        if d is None:
            return  # an unknown name: any value
        r = self.rng
        own = mavlink.MAV_PARAM_TYPE_INT32 if d.type == "INT32" else mavlink.MAV_PARAM_TYPE_REAL32
        payload[offsets["param_type"]] = own if r.random() < 0.8 else r.randint(0, 11)
        if d.type == "INT32":
            value = struct.pack("<i", r.choice((-(2**31), 2**31 - 1, (d.max or 0) + 1, (d.min or 0) - 1)))
        else:
            far = (d.max or 0.0) * 10 + 1e6
            value = struct.pack("<f", r.choice((float("nan"), float("inf"), float("-inf"), far, -far)))
        payload[offsets["param_value"] : offsets["param_value"] + 4] = value

    # ------------------------------------------------------------------ frames
    def _frame(self, v1: bool = False) -> bytes:
        r = self.rng
        if v1:
            name = r.choice([n for n in self.handled if self.layouts[n].msg_id < 256] or self.names)
        else:
            name = r.choice(self.handled) if r.random() < 0.5 else r.choice(self.names)
        layout = self.layouts[name]
        if v1 and layout.msg_id > 255:
            layout = self.layouts["COMMAND_LONG"]
        self.counts.frames_by_type[layout.name] = self.counts.frames_by_type.get(layout.name, 0) + 1
        payload = self._payload(layout)
        x = r.random()
        if x < 0.55 and not v1:
            payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 trims trailing zeros (one byte stays)
        elif x < 0.7:
            payload = payload[: r.randint(0, len(payload))]  # truncated anywhere
        elif x < 0.8:
            payload = (payload + r.randbytes(255))[: r.randint(len(payload), 255)]  # longer than the message
        elif x < 0.85:
            payload = r.randbytes(len(payload))  # right length, any bytes
        payload = self._defuse(layout, payload)
        sysid = r.choice((255, 245, 1, 2, 0, r.randint(0, 255)))
        compid = r.choice((190, 1, 0, r.randint(0, 255)))
        self._seq = (self._seq + 1) & 0xFF
        n = len(payload)
        if v1:
            header = struct.pack("<BBBBBB", 0xFE, n, self._seq, sysid, compid, layout.msg_id & 0xFF)
            crc = mavlink.x25crc(header[1:] + payload)
            crc.accumulate(bytes([layout.crc_extra]))
            return header + payload + struct.pack("<H", crc.crc)
        signed = r.random() < 0.05
        incompat = mavlink.MAVLINK_IFLAG_SIGNED if signed else (0 if r.random() < 0.97 else r.randint(0, 255))
        compat = 0 if r.random() < 0.97 else r.randint(0, 255)
        mid = layout.msg_id
        header = struct.pack("<BBBBBBBHB", 0xFD, n, incompat, compat, self._seq, sysid, compid, mid & 0xFFFF, mid >> 16)
        crc = mavlink.x25crc(header[1:] + payload)
        crc.accumulate(bytes([layout.crc_extra]))
        frame = header + payload + struct.pack("<H", crc.crc)
        if incompat & mavlink.MAVLINK_IFLAG_SIGNED:
            frame += r.randbytes(13)  # link id, timestamp, signature: all made up
        return frame

    def datagram(self) -> bytes:
        """The next hostile datagram."""
        r = self.rng
        x = r.random()
        if x < 0.40:
            kind, data = "hostile MAVLink 2 frame", self._frame()
        elif x < 0.50:
            kind, data = "hostile MAVLink 1 frame", self._frame(v1=True)
        elif x < 0.58:
            kind = "many frames in one datagram"
            data = b"".join(self._frame(v1=r.random() < 0.2) for _ in range(r.randint(2, 20)))
        elif x < 0.68:
            kind, data = "bit-flipped frame", self._flip(self._frame(v1=r.random() < 0.2))
        elif x < 0.75:
            kind, frame = "partial frame or trailing garbage", self._frame()
            cut = r.randint(0, len(frame) - 1)
            data = frame[:cut] if r.random() < 0.5 else frame + r.randbytes(r.randint(1, 40))
        elif x < 0.90:
            kind, data = "raw garbage", r.randbytes(r.randint(1, 300))
            if r.random() < 0.5:
                data = bytes([r.choice((0xFD, 0xFE))]) + data  # looks like the start of a frame
        elif x < 0.99:
            kind, data = (
                "garbage between frames",
                b"".join(self._frame() + r.randbytes(r.randint(0, 20)) for _ in range(r.randint(1, 5))),
            )
        elif x < 0.997:
            kind, data = "empty", b""
        elif x < 0.9995:
            kind = "large datagram of frames (1-8 KB)"
            data = b"".join(self._frame() for _ in range(r.randint(30, 200)))[:8192]
        else:
            kind, data = "65,507-byte datagram", r.randbytes(MAX_UDP_PAYLOAD)
            if r.random() < 0.5:
                frames = b"".join(self._frame() for _ in range(40))
                data = (frames * (MAX_UDP_PAYLOAD // max(1, len(frames)) + 1))[:MAX_UDP_PAYLOAD]
        self.counts.kinds[kind] = self.counts.kinds.get(kind, 0) + 1
        return data

    def _flip(self, frame: bytes) -> bytes:
        b = bytearray(frame)
        for _ in range(self.rng.randint(1, 3)):
            i = self.rng.randrange(len(b))
            b[i] ^= 1 << self.rng.randrange(8)
        return bytes(b)

    def batch(self, n: int) -> list[bytes]:
        return [self.datagram() for _ in range(n)]

    def __iter__(self) -> Iterator[bytes]:
        while True:
            yield self.datagram()


def exclusions_text() -> list[str]:
    """The printed list of what is not fuzzed (docs/abuse.md §2)."""
    lines = [
        f"COMMAND_LONG/COMMAND_INT {mavlink.enums['MAV_CMD'][c].name} to us: {why} (sent to system 2 instead)"
        for c, why in EXCLUDED_COMMANDS.items()
    ]
    lines += [f"{name} to us: {why} (sent to system 2 instead)" for name, why in EXCLUDED_MESSAGES.items()]
    lines.append(EXCLUDED_PARAMS + " (made NaN, out of range or of the wrong type instead)")
    return lines
