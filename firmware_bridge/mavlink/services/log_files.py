"""MAVLink's log protocol (docs/ulog.md §4): the vehicle's .ulg flight logs listed, sent and
erased as PX4's mavlink_log_handler does, for QGroundControl's Log Download page and
MAVSDK's log_files plugin.

LOG_REQUEST_LIST scans ROOT/*/*.ulg (oldest first; ids 0 .. n-1 in that order, as PX4 numbers
them and MAVSDK expects) and answers one LOG_ENTRY per log in the asked range (none: one
LOG_ENTRY with num_logs 0). LOG_REQUEST_DATA (id, ofs, count; 0xFFFFFFFF: to the end) streams
LOG_DATA of 90 bytes, at most DATA_PER_TICK per tick so as not to flood the link; an offset at
or past the end gets one LOG_DATA with count 0, an unknown id nothing (both as PX4). A new
request replaces the one under way (how clients re-request what they missed).
LOG_REQUEST_END stops; LOG_ERASE deletes every log but the one being written.
"""

from __future__ import annotations

import calendar
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from ...autopilot.events import Event
from ..context import IDLE_US, NodeContext, Peer

log = logging.getLogger(__name__)
CHUNK = 90  # LOG_DATA.data
DATA_PER_TICK = 6  # LOG_DATA per control tick (250 Hz: 1500 a second, about 135 kB/s)
ENTRIES_PER_TICK = 20


@dataclass(frozen=True)
class LogEntry:
    path: Path
    size: int
    time_utc: int  # s since the epoch (from the file's name, else its mtime)


def _time_utc(path: Path) -> int:
    """The UTC time a log's name says (YYYY-MM-DD/HH_MM_SS[_n].ulg), else its mtime."""
    try:
        stamp = time.strptime(f"{path.parent.name} {path.stem[:8]}", "%Y-%m-%d %H_%M_%S")
        return calendar.timegm(stamp)
    except ValueError:
        return int(path.stat().st_mtime)


def scan_logs(root: Path | None) -> list[LogEntry]:
    """The .ulg files in root's day folders, oldest first (names sort as their times)."""
    if root is None or not root.is_dir():
        return []
    entries = []
    for path in sorted(root.glob("*/*.ulg"), key=lambda p: (p.parent.name, p.name)):
        try:
            if path.is_file() and not path.is_symlink():
                entries.append(LogEntry(path, path.stat().st_size, _time_utc(path)))
        except OSError:
            continue
    return entries


class LogFilesService:
    """root: the vehicle's log folder (None: no logs, every list is empty); writing: the file
    the flight logger has open now (LOG_ERASE keeps it)."""

    def __init__(self, ctx: NodeContext, root: Path | None, writing: Callable[[], Path | None] | None = None):
        self.ctx = ctx
        self.root = root
        self.writing = writing or (lambda: None)
        self.entries: list[LogEntry] | None = None  # the list as last scanned
        self._listing: tuple[Peer, int, int] | None = None  # (peer, next id, last id)
        self._sending: tuple[Peer, int, int, int] | None = None  # (peer, id, offset, bytes left)
        self._file: BinaryIO | None = None
        self._file_id = -1
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {
            "LOG_REQUEST_LIST": self.on_request_list,
            "LOG_REQUEST_DATA": self.on_request_data,
            "LOG_REQUEST_END": self.on_request_end,
            "LOG_ERASE": self.on_erase,
        }

    def _for_us(self, msg: Any) -> bool:
        return msg.target_system in (0, self.ctx.sysid) and msg.target_component in (0, self.ctx.compid)

    def on_request_list(self, msg: Any, peer: Peer, t_us: int) -> None:
        if not self._for_us(msg):
            return
        if self.entries is None or msg.start == 0:  # a new listing (a start > 0 re-asks the same list)
            self._close()
            self.entries = scan_logs(self.root)
        n = len(self.entries)
        if n == 0:
            self._listing = None
            self.ctx.send(self.ctx.mav.log_entry_encode(0, 0, 0, 0, 0), to=peer)
            return
        self._sending = None
        self._listing = (peer, min(msg.start, n - 1), min(msg.end, n - 1))

    def on_request_data(self, msg: Any, peer: Peer, t_us: int) -> None:
        if not self._for_us(msg):
            return
        if self.entries is None:
            self.entries = scan_logs(self.root)
        if msg.id >= len(self.entries):
            log.info("LOG_REQUEST_DATA for log %d from %s: there are %d logs", msg.id, peer, len(self.entries))
            return
        if self._file_id != msg.id:
            self._close()
            try:
                self._file = open(self.entries[msg.id].path, "rb")
            except OSError as e:
                log.warning("cannot read log %d (%s): %s", msg.id, self.entries[msg.id].path, e)
                return
            self._file_id = msg.id
        self._listing = None
        size = self.entries[msg.id].size
        left = min(max(size - msg.ofs, 0), msg.count)
        self._sending = (peer, msg.id, msg.ofs, left)

    def on_request_end(self, msg: Any, peer: Peer, t_us: int) -> None:
        if self._for_us(msg):
            self._listing = self._sending = None
            self._close()
            self.entries = None

    def on_erase(self, msg: Any, peer: Peer, t_us: int) -> None:
        if not self._for_us(msg):
            return
        self._listing = self._sending = None
        self._close()
        keep = self.writing()
        removed = 0
        for entry in scan_logs(self.root):
            if entry.path != keep:
                try:
                    entry.path.unlink()
                    removed += 1
                except OSError as e:
                    log.warning("LOG_ERASE: cannot delete %s: %s", entry.path, e)
        if self.root is not None:
            for day in self.root.glob("*"):
                if day.is_dir() and not day.is_symlink() and not any(day.iterdir()):
                    day.rmdir()
        self.entries = None
        log.info("LOG_ERASE from %s: %d logs deleted", peer, removed)

    def next_tick_us(self, t_us: int) -> int:
        """At the next tick while a listing or a download is being sent, else never."""
        return IDLE_US if self._listing is None and self._sending is None else t_us + 1

    def tick(self, t_us: int) -> None:
        if self._listing is not None:
            self._send_entries()
        if self._sending is not None:
            self._send_data()

    def _send_entries(self) -> None:
        assert self._listing is not None and self.entries is not None
        peer, next_id, last = self._listing
        n = len(self.entries)
        for _ in range(ENTRIES_PER_TICK):
            e = self.entries[next_id]
            self.ctx.send(self.ctx.mav.log_entry_encode(next_id, n, last, e.time_utc, e.size), to=peer)
            if next_id >= last:
                self._listing = None
                return
            next_id += 1
        self._listing = (peer, next_id, last)

    def _send_data(self) -> None:
        assert self._sending is not None
        peer, log_id, ofs, left = self._sending
        for _ in range(DATA_PER_TICK):
            data = b""
            if left > 0 and self._file is not None:
                try:
                    self._file.seek(ofs)
                    data = self._file.read(min(CHUNK, left))
                except OSError as e:
                    log.warning("reading log %d failed: %s", log_id, e)
            n = len(data)
            payload = list(data) + [0] * (CHUNK - n)
            self.ctx.send(self.ctx.mav.log_data_encode(log_id, ofs, n, payload), to=peer)
            ofs += n
            left -= n
            if n < CHUNK or left <= 0:  # the end (or a short read): the transfer is done
                self._sending = None
                return
        self._sending = (peer, log_id, ofs, left)

    def close(self) -> None:
        """Close the log being sent (the node closes)."""
        self._close()

    def _close(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file = None
        self._file_id = -1

    def on_event(self, event: Event, t_us: int) -> None:
        pass
