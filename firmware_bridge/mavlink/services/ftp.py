"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) over the vehicle's own tree, as PX4's mavlink_ftp.

Sans-I/O towards the network (docs/architecture.md §3.2); it does touch the disk, but only
under the tree's root, every path going through ftp_paths.resolve (docs/ftp_shell.md §2). One
session at a time, as PX4 (a second open: NoSessionsAvailable). A request repeated with the same
sequence number gets the same answer again (the client's retry after a lost reply). A burst read
is paced: at most BURST_PER_TICK packets per control tick (docs/ftp_shell.md §3). Every refusal
is a NAK with its error code, logged, changing nothing.
"""

from __future__ import annotations

import logging
import os
import shutil
import stat
import struct
import tempfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..context import IDLE_US, NodeContext, Peer
from ..ftp_paths import FtpError, Refused, Resolved, is_protected, resolve

log = logging.getLogger(__name__)

HEADER = struct.Struct("<HBBBBBxI")  # seq, session, opcode, size, req_opcode, burst_complete, pad, offset
MAX_DATA = 239  # FILE_TRANSFER_PROTOCOL payload (251) - header (12)
BURST_PER_TICK = 4  # burst packets per 4 ms control tick: ~240 kB/s, leaves the link to telemetry
MAX_FILE_BYTES = 64 * 1024 * 1024  # a write or truncate may not make a file larger
Reply = tuple[int | None, bytes, int]  # (ACK/NAK, data, offset); None: no reply now (a burst)
SESSION_IDLE_US = 10_000_000  # a session nobody used for 10 s of simulated time is closed
SESSION = 0  # PX4 hands out session 0, one at a time


class Op:
    """FTP opcodes (MAVLink spec / PX4 mavlink_ftp.h)."""

    NONE, TERMINATE, RESET, LIST, OPEN_RO, READ, CREATE, WRITE, REMOVE_FILE = 0, 1, 2, 3, 4, 5, 6, 7, 8
    CREATE_DIR, REMOVE_DIR, OPEN_WO, TRUNCATE, RENAME, CRC32, BURST_READ = 9, 10, 11, 12, 13, 14, 15
    ACK, NAK = 128, 129


@dataclass(frozen=True)
class Request:
    seq: int
    session: int
    opcode: int
    size: int
    offset: int
    data: bytes

    @classmethod
    def decode(cls, payload: bytes) -> Request:
        seq, session, opcode, size, _req, _burst, offset = HEADER.unpack_from(payload.ljust(HEADER.size, b"\0"))
        return cls(seq, session, opcode, size, offset, bytes(payload[HEADER.size : HEADER.size + size]))


def crc32_px4(data: bytes, crc: int = 0) -> int:
    """PX4's crc32part (NuttX crc32.c): reflected 0xEDB88320, initial 0 and no final inversion,
    which MAVSDK's Crc32 computes too. zlib's CRC-32 with its pre- and post-inversion undone."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


@dataclass
class Session:
    fd: int
    writable: bool
    peer: Peer
    burst_offset: int | None = None  # a burst read under way: next offset
    burst_seq: int = 0
    burst_to: tuple[int, int] = (0, 0)
    used_us: int = 0  # simulated time of the last request on it


class FtpService:
    """FILE_TRANSFER_PROTOCOL for the tree at `root` (None: a per-run temporary tree)."""

    def __init__(self, ctx: NodeContext, root: Path | None = None):
        self.ctx = ctx
        self._root = root
        self._tmp: str | None = None
        self.session: Session | None = None
        self._t_us = 0
        self._src: tuple[int, int] = (0, 0)  # sysid, compid of the request being handled
        self._last: tuple[Peer, int, int, Any] | None = None  # (peer, req seq, opcode, reply)
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {"FILE_TRANSFER_PROTOCOL": self.handle}
        self._ops: dict[int, Callable[[Request, Peer], Reply]] = {
            Op.TERMINATE: self._terminate,
            Op.RESET: self._reset,
            Op.LIST: self._list,
            Op.OPEN_RO: self._open_ro,
            Op.READ: self._read,
            Op.CREATE: self._create,
            Op.WRITE: self._write,
            Op.REMOVE_FILE: self._remove_file,
            Op.CREATE_DIR: self._create_dir,
            Op.REMOVE_DIR: self._remove_dir,
            Op.OPEN_WO: self._open_wo,
            Op.TRUNCATE: self._truncate,
            Op.RENAME: self._rename,
            Op.CRC32: self._crc32,
            Op.BURST_READ: self._burst_read,
        }

    @property
    def root(self) -> Path:
        """The tree's root; without a state dir a temporary one, made on first use (docs/ftp_shell.md §1)."""
        if self._root is None:
            self._tmp = tempfile.mkdtemp(prefix=f"sitl-ftp-vehicle{self.ctx.sysid}-")
            self._root = Path(self._tmp)
            log.info("FTP tree of vehicle %d (no --state-dir): %s", self.ctx.sysid, self._root)
        return self._root

    # ------------------------------------------------------------------ wire
    def handle(self, msg: Any, peer: Peer, t_us: int) -> None:
        if msg.target_system not in (0, self.ctx.sysid) or msg.target_component not in (0, self.ctx.compid):
            return
        req = Request.decode(bytes(msg.payload))
        self._t_us = t_us
        if self.session is not None and req.session == SESSION:
            self.session.used_us = t_us
        to = (msg.get_srcSystem(), msg.get_srcComponent())
        last = self._last
        if last is not None and last[:3] == (peer, req.seq, req.opcode) and req.opcode != Op.BURST_READ:
            self.ctx.send(last[3], to=peer)  # a retry: the reply was lost
            return
        if req.size > MAX_DATA:
            reply = self._reply(req, to, Op.NAK, bytes([FtpError.INVALID_DATA_SIZE]))
        else:
            op = self._ops.get(req.opcode)
            if op is None:
                log.info("FTP from %s: unknown opcode %d", peer, req.opcode)
                reply = self._reply(req, to, Op.NAK, bytes([FtpError.UNKNOWN_COMMAND]))
            else:
                self._src = to
                try:
                    code, data, offset = op(req, peer)
                except Refused as e:
                    level = logging.WARNING if e.error is FtpError.FILE_PROTECTED else logging.INFO
                    log.log(level, "FTP opcode %d from %s refused: %s", req.opcode, peer, e.reason)
                    (code, data), offset = _nak(e.error, e.errno_code), req.offset
                except OSError as e:
                    log.info("FTP opcode %d from %s failed: %s", req.opcode, peer, e)
                    (code, data), offset = _nak_os(e), req.offset
                if code is None:
                    return  # a burst: its packets go out from tick()
                reply = self._reply(req, to, code, data, offset)
        self._last = (peer, req.seq, req.opcode, reply)
        self.ctx.send(reply, to=peer)

    def _reply(
        self, req: Request, to: tuple[int, int], code: int, data: bytes, offset: int | None = None, burst: int = 0
    ) -> Any:
        offset = req.offset if offset is None else offset
        header = HEADER.pack((req.seq + 1) & 0xFFFF, req.session, code, len(data), req.opcode, burst, offset)
        payload = (header + data).ljust(251, b"\0")
        return self.ctx.mav.file_transfer_protocol_encode(0, to[0], to[1], list(payload))

    def next_tick_us(self, t_us: int) -> int:
        """At the next tick while a session is open (bursts, the idle timeout), else never."""
        return IDLE_US if self.session is None else t_us + 1

    def tick(self, t_us: int) -> None:
        s = self.session
        if s is None:
            return
        if s.burst_offset is None:
            if t_us - s.used_us > SESSION_IDLE_US:  # a client gone without TerminateSession
                log.info("FTP session idle for %.0f s: closed", (t_us - s.used_us) / 1e6)
                self._close_session()
            return
        s.used_us = t_us
        for _ in range(BURST_PER_TICK):
            offset = s.burst_offset
            req = Request(s.burst_seq, SESSION, Op.BURST_READ, 0, offset, b"")
            try:
                chunk = os.pread(s.fd, MAX_DATA, offset)
                size = os.fstat(s.fd).st_size
            except OSError as e:  # the file went bad under us: end the burst with the error
                log.info("FTP burst read failed: %s", e)
                self.ctx.send(self._reply(req, s.burst_to, *_nak_os(e), offset, 1), to=s.peer)
                s.burst_offset = None
                return
            if not chunk:
                self.ctx.send(self._reply(req, s.burst_to, Op.NAK, bytes([FtpError.EOF]), offset, 1), to=s.peer)
                s.burst_offset = None
                return
            done = offset + len(chunk) >= size
            self.ctx.send(self._reply(req, s.burst_to, Op.ACK, chunk, offset, int(done)), to=s.peer)
            s.burst_seq = (s.burst_seq + 1) & 0xFFFF
            s.burst_offset = offset + len(chunk)
            if done:
                s.burst_offset = None
                return

    def on_event(self, event: Any, t_us: int) -> None:
        pass

    def close(self) -> None:
        self._close_session()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    # ------------------------------------------------------------------ sessions
    def _close_session(self) -> None:
        if self.session is not None:
            os.close(self.session.fd)
            self.session = None

    def _session(self, req: Request) -> Session:
        if self.session is None or req.session != SESSION:
            raise Refused(FtpError.INVALID_SESSION, f"no session {req.session}")
        return self.session

    def _readable(self, req: Request) -> Session:
        s = self._session(req)
        if s.writable:
            raise Refused(FtpError.FAIL, "session is write-only")
        return s

    def _open(self, req: Request, peer: Peer, resolved: Resolved, flags: int, writable: bool) -> Reply:
        if self.session is not None:
            raise Refused(FtpError.NO_SESSIONS_AVAILABLE, "a session is open")
        if resolved.is_root:
            raise Refused(FtpError.FAIL_ERRNO, "the tree's root is a directory", 21)  # EISDIR
        fd = os.open(resolved.path, flags | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o644)
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            os.close(fd)
            raise Refused(FtpError.FAIL, f"{resolved.display}: not a regular file")
        self.session = Session(fd, writable, peer, used_us=self._t_us)
        log.info("FTP session opened on %s (%s)", resolved.display, "write" if writable else "read")
        return Op.ACK, struct.pack("<I", st.st_size), 0

    def _terminate(self, req: Request, peer: Peer) -> Reply:
        self._session(req)
        self._close_session()
        return Op.ACK, b"", 0

    def _reset(self, req: Request, peer: Peer) -> Reply:
        self._close_session()
        return Op.ACK, b"", 0

    # ------------------------------------------------------------------ reading
    def _list(self, req: Request, peer: Peer) -> Reply:
        """Entries from index `offset` on, "F<name>\\t<size>", "D<name>", each NUL-ended, sorted
        by name; symlinks and special files are left out (PX4 lists only files and directories)."""
        resolved = resolve(self.root, req.data)
        try:
            names = sorted(os.listdir(resolved.path))
        except FileNotFoundError:
            raise Refused(FtpError.FILE_NOT_FOUND, f"{resolved.display}: no such directory") from None
        entries: list[bytes] = []
        for name in names:
            if is_protected(name):
                continue
            try:
                st = os.lstat(resolved.path / name)
            except OSError:
                continue
            if stat.S_ISDIR(st.st_mode):
                entries.append(b"D" + name.encode("utf-8", "surrogateescape"))
            elif stat.S_ISREG(st.st_mode):
                entries.append(b"F" + name.encode("utf-8", "surrogateescape") + b"\t%d" % st.st_size)
        if req.offset >= len(entries):
            return (*_nak(FtpError.EOF), req.offset)
        out = b""
        for e in entries[req.offset :]:
            if len(out) + len(e) + 1 > MAX_DATA:
                break
            out += e + b"\0"
        return Op.ACK, out, req.offset

    def _open_ro(self, req: Request, peer: Peer) -> Reply:
        return self._open(req, peer, resolve(self.root, req.data), os.O_RDONLY, False)

    def _read(self, req: Request, peer: Peer) -> Reply:
        s = self._readable(req)
        n = min(req.size or MAX_DATA, MAX_DATA)
        chunk = os.pread(s.fd, n, req.offset)
        if not chunk:
            return (*_nak(FtpError.EOF), req.offset)
        return Op.ACK, chunk, req.offset

    def _burst_read(self, req: Request, peer: Peer) -> Reply:
        s = self._readable(req)
        if req.offset >= os.fstat(s.fd).st_size:
            return (*_nak(FtpError.EOF), req.offset)
        msg_src = self._src
        s.burst_offset, s.burst_seq, s.burst_to, s.peer = req.offset, (req.seq + 1) & 0xFFFF, msg_src, peer
        return None, b"", 0

    def _crc32(self, req: Request, peer: Peer) -> Reply:
        resolved = resolve(self.root, req.data)
        fd = os.open(resolved.path, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise Refused(FtpError.FAIL, f"{resolved.display}: not a regular file")
            crc = 0
            while chunk := os.read(fd, 1 << 16):
                crc = crc32_px4(chunk, crc)
        finally:
            os.close(fd)
        return Op.ACK, struct.pack("<I", crc), 0

    # ------------------------------------------------------------------ writing
    def _create(self, req: Request, peer: Peer) -> Reply:
        resolved = resolve(self.root, req.data, follow=False)
        return self._open(req, peer, resolved, os.O_CREAT | os.O_TRUNC | os.O_WRONLY, True)

    def _open_wo(self, req: Request, peer: Peer) -> Reply:
        resolved = resolve(self.root, req.data, follow=False)
        return self._open(req, peer, resolved, os.O_CREAT | os.O_WRONLY, True)

    def _write(self, req: Request, peer: Peer) -> Reply:
        s = self._session(req)
        if not s.writable:
            raise Refused(FtpError.FAIL, "session is read-only")
        if req.offset + len(req.data) > MAX_FILE_BYTES:
            raise Refused(FtpError.FAIL_ERRNO, f"file would exceed {MAX_FILE_BYTES} bytes", 27)  # EFBIG
        n = os.pwrite(s.fd, req.data, req.offset)
        return Op.ACK, struct.pack("<I", n), req.offset

    def _truncate(self, req: Request, peer: Peer) -> Reply:
        resolved = resolve(self.root, req.data, follow=False)
        if req.offset > MAX_FILE_BYTES:
            raise Refused(FtpError.FAIL_ERRNO, f"file would exceed {MAX_FILE_BYTES} bytes", 27)
        if not resolved.path.exists():
            raise Refused(FtpError.FILE_NOT_FOUND, f"{resolved.display}: no such file")
        fd = os.open(resolved.path, os.O_WRONLY | os.O_NOFOLLOW)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise Refused(FtpError.FAIL, f"{resolved.display}: not a regular file")
            os.ftruncate(fd, req.offset)
        finally:
            os.close(fd)
        return Op.ACK, b"", 0

    def _remove_file(self, req: Request, peer: Peer) -> Reply:
        resolved = self._changeable(req.data)
        if not os.path.lexists(resolved.path):
            raise Refused(FtpError.FILE_NOT_FOUND, f"{resolved.display}: no such file")
        os.unlink(resolved.path)
        return Op.ACK, b"", 0

    def _create_dir(self, req: Request, peer: Peer) -> Reply:
        resolved = resolve(self.root, req.data, follow=False)
        if os.path.lexists(resolved.path):
            raise Refused(FtpError.FILE_EXISTS, f"{resolved.display}: exists")
        os.mkdir(resolved.path)
        return Op.ACK, b"", 0

    def _remove_dir(self, req: Request, peer: Peer) -> Reply:
        resolved = self._changeable(req.data)
        if not os.path.lexists(resolved.path):
            raise Refused(FtpError.FILE_NOT_FOUND, f"{resolved.display}: no such directory")
        os.rmdir(resolved.path)
        return Op.ACK, b"", 0

    def _rename(self, req: Request, peer: Peer) -> Reply:
        old_raw, sep, new_raw = req.data.partition(b"\0")
        if not sep or not new_raw.rstrip(b"\0"):
            raise Refused(FtpError.INVALID_DATA_SIZE, "rename needs two NUL-separated paths")
        old, new = self._changeable(old_raw), self._changeable(new_raw)
        if not os.path.lexists(old.path):
            raise Refused(FtpError.FILE_NOT_FOUND, f"{old.display}: no such file")
        os.rename(old.path, new.path)
        return Op.ACK, b"", 0

    def _changeable(self, raw: bytes) -> Resolved:
        resolved = resolve(self.root, raw, follow=False)
        if resolved.is_root:
            raise Refused(FtpError.FILE_PROTECTED, "the tree's root cannot be removed or renamed")
        return resolved


def _nak(error: FtpError, errno_code: int = 0) -> tuple[int, bytes]:
    if error is FtpError.FAIL_ERRNO:
        return Op.NAK, bytes([error, errno_code & 0xFF])
    return Op.NAK, bytes([error])


def _nak_os(e: OSError) -> tuple[int, bytes]:
    """An OS error as PX4 answers it: ENOENT FileNotFound, EEXIST FileExists, else FailErrno + errno."""
    if isinstance(e, FileNotFoundError):
        return _nak(FtpError.FILE_NOT_FOUND)
    if isinstance(e, FileExistsError):
        return _nak(FtpError.FILE_EXISTS)
    return _nak(FtpError.FAIL_ERRNO, e.errno or 0)
