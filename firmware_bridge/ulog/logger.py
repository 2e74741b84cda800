"""The flight logger: one ULog file per flight, from arming until disarming (PX4's
SDLOG_MODE 0), in PX4's layout ROOT/YYYY-MM-DD/HH_MM_SS.ulg (UTC wall-clock time of arming).

Ticked once per control tick, before the MAVLink node drains the autopilot's events, so that
every StatusText becomes a LOGGING line. It only reads the autopilot (never changes what it
flies) and writes a topic's row when its interval (topics.LOGGED) has passed: disarmed it
costs one attribute read per tick, armed two comparisons on a tick with nothing due, and a
row is one precomputed struct pack and one buffered write (docs/ulog.md §3, docs/speed.md §4).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import BinaryIO, Protocol

from ..autopilot.events import StatusText
from ..mavlink.services.telemetry_messages import FLIGHT_SW_VERSION
from .topics import LOGGED, LoggedAutopilot
from .writer import UlogWriter

log = logging.getLogger(__name__)
SYS_NAME = "PX4"  # what the vehicle says it is on MAVLink too (AUTOPILOT_VERSION): Flight Review keys on it
VER_HW = "PX4_SITL"  # PX4 SITL's board name
VER_SW = "sitl-builtin"  # PX4 writes its git hash here


class ArmedAutopilot(LoggedAutopilot, Protocol):
    @property
    def armed(self) -> bool: ...


def log_file_path(root: Path, utc_s: float) -> Path:
    """ROOT/YYYY-MM-DD/HH_MM_SS.ulg for a flight armed at utc_s (a second flight in the same
    second gets _1, _2, ...)."""
    stamp = time.gmtime(utc_s)
    day = root / time.strftime("%Y-%m-%d", stamp)
    name = time.strftime("%H_%M_%S", stamp)
    path, n = day / f"{name}.ulg", 0
    while path.exists():
        n += 1
        path = day / f"{name}_{n}.ulg"
    return path


class FlightLogger:
    """Writes the flights of one autopilot (one boot) under `root`.

    now: the wall clock (s since the epoch) that names the files; it never reaches the flight.
    """

    def __init__(self, root: Path, autopilot: ArmedAutopilot, *, now: Callable[[], float] = time.time):
        self.root = root
        self.ap = autopilot
        self.now = now
        self.path: Path | None = None  # the file being written, None between flights
        self.files: list[Path] = []  # the files written (closed) so far
        self._file: BinaryIO | None = None
        self._writer: UlogWriter | None = None
        self._rows: list[Callable[[Sequence[object]], None]] = []  # per LOGGED topic: writes one row
        self._due = [0] * len(LOGGED)
        self._next_due = 0  # the earliest of _due: most ticks have no row due

    def tick(self, t_us: int) -> None:
        armed = self.ap.armed
        if self._writer is None:
            if not armed:
                return
            self._start(t_us)
            if self._writer is None:
                return
        if self.ap.events:
            self._write_events(t_us)
        if t_us >= self._next_due:
            self._write_due(t_us)
        if not armed:
            self.stop()

    def _start(self, t_us: int) -> None:
        path = log_file_path(self.root, self.now())
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "wb")
        except OSError as e:
            log.warning("cannot write the flight log %s: %s", path, e)
            return
        w = self._writer = UlogWriter(self._file)
        self.path = path
        w.header(t_us)
        for logged in LOGGED:
            w.format(logged.topic)
        w.info("sys_name", SYS_NAME)
        w.info("ver_hw", VER_HW)
        w.info("ver_sw", VER_SW)
        w.info("ver_sw_release", FLIGHT_SW_VERSION, "uint32_t")
        w.info("time_ref_utc", 0)
        params = self.ap.params
        for name, value in params.items():
            is_int = params.definition(name).type == "INT32"
            w.param(name, int(value) if is_int else float(value), is_int)
        self._rows = [w.row_writer(w.add_logged_msg(logged.topic), logged.topic) for logged in LOGGED]
        self._due = [0] * len(LOGGED)
        self._next_due = 0
        log.info("flight log %s started", path)

    def _write_events(self, t_us: int) -> None:
        w = self._writer
        assert w is not None
        for event in self.ap.events:  # the node drains them after this tick: each is seen once
            if isinstance(event, StatusText):
                w.logging(event.severity, t_us, event.text)

    def _write_due(self, t_us: int) -> None:
        """The rows whose interval has passed (the caller checked that one has)."""
        due = self._due
        ap = self.ap
        rows = self._rows
        for i, logged in enumerate(LOGGED):
            if t_us < due[i]:
                continue
            interval = logged.interval_us
            due[i] = t_us - t_us % interval + interval
            row = logged.build(ap, t_us)
            if row is not None:
                rows[i](row)
        self._next_due = min(due)

    def stop(self) -> None:
        """Close the file being written (a disarm, a reboot or the end of the run)."""
        if self._file is not None:
            self._file.close()
            log.info("flight log %s written (%d bytes)", self.path, self._writer.bytes_written if self._writer else 0)
            if self.path is not None:
                self.files.append(self.path)
        self._file = self._writer = None
        self.path = None
