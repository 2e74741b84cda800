"""The .tlog: every MAVLink frame in or out, as pymavlink's tools and QGroundControl's replay read it."""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO


class Tlog:
    """A .tlog: each MAVLink frame after its 8-byte big-endian Unix time in microseconds
    (the format of pymavlink's tools and QGroundControl's replay, as VehicleNode writes)."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: BinaryIO | None = open(path, "ab")
        self._flushed = time.monotonic()

    def write(self, frame: bytes) -> None:
        if self._file is None:
            return
        self._file.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(frame))
        if time.monotonic() - self._flushed >= 1.0:
            self._file.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
