"""The simulator link as PX4 expects it: we listen on TCP 4560 + instance, PX4 connects.

As gazebo-classic's mavlink_interface: a non-blocking listening socket with SO_REUSEADDR,
TCP_NODELAY on the connection, MAVLink 2 both ways. A Px4Connection is a byte stream
decoded by pymavlink (frames may span reads); everything it reads or writes can go to a
.tlog. Nothing from the network raises out of here except PeerGone: garbage is counted,
logged and dropped. Sends never block for long: a peer that stops reading for
SEND_STALL_S is dropped (PeerGone) rather than hanging the simulation.
"""

from __future__ import annotations

import errno
import logging
import select
import socket
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.mavlink.tlog import Tlog

log = logging.getLogger(__name__)
RECV_BYTES = 65536
SEND_STALL_S = 5.0  # a peer that reads nothing for this long is gone
MAX_UNSENT_BYTES = 4 << 20  # ... and so is one that lets this much pile up


class PeerGone(Exception):
    """The connection closed, broke or stalled."""


class Px4Listener:
    """The TCP server socket PX4's simulator_mavlink connects to (`-c 4560+i`)."""

    def __init__(self, bind: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((bind, port))
        except OSError as e:
            self.sock.close()
            raise OSError(e.errno, f"cannot listen for PX4 on TCP {bind}:{port}: {e.strerror}") from None
        self.sock.listen(4)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def accept(self) -> tuple[socket.socket, tuple[str, int]] | None:
        """A waiting connection, or None (never blocks)."""
        try:
            conn, addr = self.sock.accept()
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as e:  # e.g. the peer reset before we accepted
            log.warning("accepting a connection failed: %s", e)
            return None
        return conn, addr

    def close(self) -> None:
        self.sock.close()


class Px4Connection:
    """One PX4 on the other end of a TCP stream: decoded messages in, encoded messages out."""

    def __init__(self, sock: socket.socket, peer: tuple[str, int], mav: mavlink.MAVLink, tlog: Tlog | None = None):
        self.sock = sock
        self.peer = peer
        self.mav = mav  # our encoder (system 1 + instance, component 200)
        self.tlog = tlog
        sock.setblocking(False)
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # as PX4 and gazebo set it
        except OSError:
            pass
        self._decoder = self._new_decoder()
        self._out = bytearray()
        self._stalled_since: float | None = None
        self.rx_messages = 0
        self.eof = False  # the peer closed after the messages receive() returned last
        self.rx_bad = 0  # bad frames and garbage bytes, as pymavlink reports them
        self._bad_logged = 0.0

    @staticmethod
    def _new_decoder() -> mavlink.MAVLink:
        d = mavlink.MAVLink(None)
        d.robust_parsing = True  # garbage becomes BAD_DATA messages instead of exceptions
        return d

    def fileno(self) -> int:
        return self.sock.fileno()

    # ------------------------------------------------------------------ in
    def receive(self) -> list[Any]:
        """Every whole message readable now (never blocks). Raises PeerGone on EOF or error."""
        out: list[Any] = []
        while True:
            try:
                data = self.sock.recv(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError as e:
                raise PeerGone(f"receive failed: {e}") from None
            if not data:
                if out:
                    self.eof = True  # hand these over first; the caller checks eof
                    return out
                raise PeerGone("PX4 closed the connection")
            out.extend(self._decode(data))
            if len(data) < RECV_BYTES:
                return out

    def _decode(self, data: bytes) -> list[Any]:
        try:
            msgs = self._decoder.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises on some malformed frames: drop its buffer
            self._bad(f"{len(data)} bytes that pymavlink refused ({e})")
            self._decoder = self._new_decoder()
            return []
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self._bad(getattr(m, "reason", "bad data"))
                continue
            self.rx_messages += 1
            if self.tlog is not None:
                self.tlog.write(m.get_msgbuf())
            good.append(m)
        return good

    def _bad(self, reason: str) -> None:
        self.rx_bad += 1
        now = time.monotonic()
        if now - self._bad_logged >= 5.0:  # at most one line per 5 s, with the running count
            self._bad_logged = now
            log.warning("ignored bad data from PX4 at %s:%d (%d so far): %s", *self.peer, self.rx_bad, reason)

    # ------------------------------------------------------------------ out
    def queue(self, msg: Any) -> None:
        """Pack one message behind those queued; nothing is written until flush(). A step's
        messages go out in one write: each write to a waiting PX4 wakes it (docs/speed.md §7)."""
        frame = msg.pack(self.mav)
        if self.tlog is not None:
            self.tlog.write(frame)
        self._out += frame

    def send(self, msg: Any) -> None:
        """Queue one message and write what the socket takes now. Raises PeerGone."""
        self.queue(msg)
        self.flush()

    def flush(self, wait_s: float = 0.0) -> bool:
        """Write queued bytes, waiting up to wait_s for room; True when all are out. Raises PeerGone."""
        out = self._out
        if not out:
            return True
        try:  # the usual case: the socket takes all of it at once
            n = self.sock.send(out)
        except OSError:
            n = 0  # full, interrupted or broken: the slow path below tries again and tells
        if n == len(out):
            out.clear()
            self._stalled_since = None
            return True
        del out[:n]
        return self._flush_slowly(wait_s)

    def _flush_slowly(self, wait_s: float) -> bool:
        deadline = time.monotonic() + wait_s
        while self._out:
            try:
                n = self.sock.send(self._out)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as e:
                if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    n = 0
                else:
                    raise PeerGone(f"send failed: {e}") from None
            if n:
                del self._out[:n]
                self._stalled_since = None
                continue
            now = time.monotonic()
            if self._stalled_since is None:
                self._stalled_since = now
            if now - self._stalled_since > SEND_STALL_S or len(self._out) > MAX_UNSENT_BYTES:
                raise PeerGone(
                    f"PX4 stopped reading ({len(self._out)} bytes unsent for {now - self._stalled_since:.1f} s)"
                )
            if now >= deadline:
                return False
            select.select([], [self.sock], [], min(deadline - now, 0.05))
        return True

    @property
    def unsent_bytes(self) -> int:
        return len(self._out)

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
