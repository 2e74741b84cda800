"""ULog encoding (PX4's flight-log format, docs/ulog.md §1): header, definitions and data
messages written to a binary file object, little-endian, nothing else.

A file is the 16-byte header (magic, version 1, start timestamp in us), the flag bits, then
the definitions (FORMAT, INFO, PARAMETER), then the data section, which begins at the first
ADD_LOGGED_MSG: subscriptions, DATA rows, LOGGING lines and, later, changed PARAMETERs.
Every message is `uint16 size, uint8 type` and `size` bytes of payload.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import BinaryIO

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
# ULog base types and their struct codes (little-endian, no padding: fields follow each other)
TYPE_CODES = {
    "int8_t": "b",
    "uint8_t": "B",
    "int16_t": "h",
    "uint16_t": "H",
    "int32_t": "i",
    "uint32_t": "I",
    "int64_t": "q",
    "uint64_t": "Q",
    "float": "f",
    "double": "d",
    "bool": "?",
    "char": "c",
}
DATA = ord("D")  # the DATA message's type byte
# LOGGING levels as PX4 writes them (ASCII digits, syslog's order): MAVLink severity 0..7 maps 1:1
LOG_LEVEL_INFO = 6


def _code(ulog_type: str) -> str:
    """struct code of 'float' or 'float[3]' (an array is n of its base type)."""
    base, _, rest = ulog_type.partition("[")
    code = TYPE_CODES[base]
    return f"{int(rest[:-1])}{code}" if rest else code


@dataclass(frozen=True)
class Topic:
    """A message format: its name and (type, field) pairs in order, e.g. ("float[4]", "q").
    The first field is `uint64_t timestamp` (us), as every PX4 topic's."""

    name: str
    fields: tuple[tuple[str, str], ...]
    layout: struct.Struct = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.fields[:1] != (("uint64_t", "timestamp"),):
            raise ValueError(f"{self.name}: the first field must be uint64_t timestamp")
        object.__setattr__(self, "layout", struct.Struct("<" + "".join(_code(t) for t, _ in self.fields)))

    @property
    def format_text(self) -> str:
        """FORMAT's text: 'name:type field;type field;...'."""
        return self.name + ":" + "".join(f"{t} {n};" for t, n in self.fields)


class UlogWriter:
    """Writes ULog messages to `out` (binary, write-only use). Call header, then the
    definitions (format/info/param), then add_logged_msg and data; msg ids are given in order."""

    def __init__(self, out: BinaryIO):
        self.out = out
        self._next_id = 0
        self.bytes_written = 0

    def _message(self, kind: bytes, payload: bytes) -> None:
        self._write(struct.pack("<HB", len(payload), kind[0]) + payload)

    def _write(self, data: bytes) -> None:
        self.out.write(data)
        self.bytes_written += len(data)

    def header(self, timestamp_us: int) -> None:
        """Magic, version and the log's start time (us, the vehicle's clock), then the flag bits
        (no compatible or incompatible flags, no appended data)."""
        self._write(MAGIC + struct.pack("<BQ", VERSION, timestamp_us))
        self._message(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))

    def format(self, topic: Topic) -> None:
        self._message(b"F", topic.format_text.encode())

    def info(self, key: str, value: str | int | float, ulog_type: str | None = None) -> None:
        """INFO: a str is char[len], an int int32_t, a float float (or give ulog_type)."""
        self._message(b"I", _key_value(key, value, ulog_type))

    def param(self, name: str, value: int | float, is_int: bool) -> None:
        """PARAMETER: int32_t or float, as PX4's two parameter types."""
        self._message(b"P", _key_value(name, value, "int32_t" if is_int else "float"))

    def add_logged_msg(self, topic: Topic, multi_id: int = 0) -> int:
        """Subscribe `topic` (instance multi_id); returns the msg id its DATA rows carry."""
        msg_id = self._next_id
        self._next_id += 1
        self._message(b"A", struct.pack("<BH", multi_id, msg_id) + topic.name.encode())
        return msg_id

    def data(self, msg_id: int, topic: Topic, values: Sequence[object]) -> None:
        """One row: `values` flat, in the topic's field order (arrays element by element)."""
        self._message(b"D", struct.pack("<H", msg_id) + topic.layout.pack(*values))

    def row_writer(self, msg_id: int, topic: Topic) -> Callable[[Sequence[object]], None]:
        """data(msg_id, topic, values) as one function: the message's header, msg id and fields
        packed by one precomputed struct and written at once (the same bytes, less work per row:
        docs/speed.md §4)."""
        layout = struct.Struct("<HBH" + topic.layout.format[1:])
        size = layout.size - 3  # the payload: msg id and fields
        pack, write = layout.pack, self.out.write

        def row(values: Sequence[object]) -> None:
            write(pack(size, DATA, msg_id, *values))
            self.bytes_written += size + 3

        return row

    def logging(self, level: int, timestamp_us: int, text: str) -> None:
        """A console line (LOGGING): level 0 (emergency) .. 7 (debug), as an ASCII digit."""
        self._message(b"L", struct.pack("<BQ", ord("0") + max(0, min(7, level)), timestamp_us) + text.encode())


def _key_value(key: str, value: str | int | float, ulog_type: str | None) -> bytes:
    if ulog_type is None:
        ulog_type = "int32_t" if isinstance(value, int) else "float" if isinstance(value, float) else "char"
    if ulog_type == "char":
        raw = str(value).encode()
        ulog_type = f"char[{len(raw)}]"
    else:
        raw = struct.pack("<" + _code(ulog_type), value)
    key_bytes = f"{ulog_type} {key}".encode()
    return struct.pack("<B", len(key_bytes)) + key_bytes + raw
