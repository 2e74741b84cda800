"""UDP links as PX4 SITL opens them: bound locally, sending to a configured remote port,
and answering every peer heard from.

PX4 SITL binds 18570+i for the ground station and sends to 14550 (QGroundControl listens
there and learns the vehicle); it binds 14580+i for the API link and sends to 14540+i
(MAVSDK's udpin). A client that talks to us from another address is remembered and
answered too, and forgotten after PEER_TIMEOUT_S of silence (the configured remote
never is). Bytes only: the node does the MAVLink.

Nobody listening (docs/speed.md §6): on Linux the socket asks for ICMP errors (IP_RECVERR), so a
peer whose port is closed (ICMP port unreachable: on this machine, at once) is known as
`refused`. live_peers() leaves it out, so the node sends it only its HEARTBEATs, each a probe:
probe() forgets the refusals, and a closed port refuses again before the next tick, while a
client that has bound the port meanwhile gets the full streams from then on. Hearing from a peer
clears its refusal too.
"""

from __future__ import annotations

import errno
import logging
import socket
import sys
import time
from collections.abc import Sequence

log = logging.getLogger(__name__)
PEER_TIMEOUT_S = 10.0  # as MAVSDK's remote expiry
PEER_RECHECK_S = 0.1  # the peer list is rebuilt at most this often (and whenever a new peer is heard)
MAX_DATAGRAM = 65535
# Linux's IP_RECVERR (not in Python's socket module): ICMP errors of sends are queued for the sender
IP_RECVERR = getattr(socket, "IP_RECVERR", 11) if sys.platform.startswith("linux") else None
MAX_ERRORS_DRAINED = 256  # ICMP errors read from the error queue per receive


class PortInUse(OSError):
    """A local port that cannot be bound because something else holds it (EADDRINUSE).

    A second vehicle on the same port would not be reachable and would still send from another
    port to the same ground station, so this is an error, never a fallback (docs/running.md §2).
    `purpose` says what the port is for and `hint` how to choose others (the composition root
    fills them in: it knows the options)."""

    def __init__(self, link: str, host: str, port: int, protocol: str = "UDP", purpose: str = "", hint: str = ""):
        self.link, self.host, self.port, self.protocol = link, host, port, protocol
        self.purpose, self.hint = purpose, hint
        super().__init__(errno.EADDRINUSE, str(self))

    def __str__(self) -> str:
        what = self.purpose or self.link
        text = f"{self.protocol} port {self.host}:{self.port} ({what}) is already in use"
        return f"{text}; {self.hint}" if self.hint else text

    def __reduce__(self) -> tuple[object, ...]:  # picklable with its fields (worker processes)
        return (PortInUse, (self.link, self.host, self.port, self.protocol, self.purpose, self.hint))


class UdpLink:
    def __init__(self, name: str, bind: tuple[str, int], remote: tuple[str, int] | None):
        self.name = name
        self.remote = remote
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            self.sock.bind(bind)
        except OSError as e:
            self.sock.close()
            if e.errno == errno.EADDRINUSE:
                raise PortInUse(name, bind[0], bind[1]) from None
            raise
        self.local = self.sock.getsockname()
        self._errors = False  # whether ICMP errors of our sends are queued for us (IP_RECVERR)
        if IP_RECVERR is not None:
            try:
                self.sock.setsockopt(socket.IPPROTO_IP, IP_RECVERR, 1)
                self._errors = True
            except OSError:
                pass
        self.refused: set[tuple[str, int]] = set()  # peers whose port was closed at the last probe
        self._refusals = 0  # changes of `refused` so far (live_peers' list is kept until the next one)
        self._live: tuple[list[tuple[str, int]] | None, int, list[tuple[str, int]]] = (None, -1, [])
        self._peers: dict[tuple[str, int], float] = {}  # learned peer -> last heard (monotonic s)
        self._peer_list: list[tuple[str, int]] | None = None  # peers() until _peer_list_until
        self._peer_list_until = 0.0
        self._peer_remote = remote

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self, limit: int | None = None) -> list[tuple[bytes, tuple[str, int]]]:
        """Every datagram waiting now, or the first `limit` of them (never blocks)."""
        out: list[tuple[bytes, tuple[str, int]]] = []
        refused = False
        while limit is None or len(out) < limit:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP error for an earlier send: which peer, below
                refused = True
                continue
            except OSError as e:
                log.warning("%s: receive failed: %s", self.name, e)
                break
            if addr not in self._peers:
                self._peer_list = None
            self._peers[addr] = time.monotonic()
            if addr in self.refused:
                self.refused.discard(addr)
                self._refusals += 1
            out.append((data, addr))
        if self._errors and (refused or not out):  # woken with no datagram: an error, most likely
            self._drain_errors()
        return out

    def _drain_errors(self) -> None:
        """Note the peers the queued ICMP errors name (the address each failed send went to)."""
        for _ in range(MAX_ERRORS_DRAINED):
            try:
                _, _, _, addr = self.sock.recvmsg(1, 512, socket.MSG_ERRQUEUE)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if isinstance(addr, tuple) and len(addr) >= 2:
                self.refused.add((addr[0], addr[1]))
                self._refusals += 1

    def live_peers(self) -> list[tuple[str, int]]:
        """peers() but those whose port was closed at the last probe (do not modify): the same
        list until the peers or the refusals change (asked once per flush, ~100 times a second)."""
        peers = self.peers()
        if not self.refused:
            return peers
        base, refusals, live = self._live
        if base is not peers or refusals != self._refusals:
            live = [p for p in peers if p not in self.refused]
            self._live = (peers, self._refusals, live)
        return live

    def probe(self) -> None:
        """Forget the refusals: the datagram just sent to every peer finds out again."""
        if self.refused:
            self.refused.clear()
            self._refusals += 1

    def peers(self) -> list[tuple[str, int]]:
        """Every peer heard from within PEER_TIMEOUT_S, and the configured remote (do not modify)."""
        now = time.monotonic()
        if self._peer_list is not None and now < self._peer_list_until and self._peer_remote == self.remote:
            return self._peer_list  # per message otherwise: the list is rebuilt at most every PEER_RECHECK_S
        for addr, seen in list(self._peers.items()):
            if now - seen > PEER_TIMEOUT_S:
                del self._peers[addr]
        peers = list(self._peers)
        if self.remote is not None and self.remote not in self._peers:
            peers.append(self.remote)
        self._peer_list, self._peer_list_until, self._peer_remote = peers, now + PEER_RECHECK_S, self.remote
        return peers

    def send(self, data: bytes, to: tuple[str, int] | None = None) -> None:
        """To one peer, or to every peer of this link."""
        self.send_to(data, (to,) if to is not None else self.peers())

    def send_to(self, data: bytes, peers: Sequence[tuple[str, int]]) -> None:
        """To each of `peers` (a list from peers(), taken once for many datagrams)."""
        sendto = self.sock.sendto
        for addr in peers:
            try:
                sendto(data, addr)
            except (BlockingIOError, ConnectionRefusedError):
                pass  # nobody listening yet, or a full buffer: UDP may drop
            except OSError as e:
                log.debug("%s: send to %s failed: %s", self.name, addr, e)

    def close(self) -> None:
        self.sock.close()
