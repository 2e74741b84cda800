"""One vehicle on MAVLink: decode what the links bring, dispatch it through one handler
table to the sans-I/O services, and send what they answer.

Between control ticks the run loop calls `poll` (incoming) and `tick` (periodic output,
protocol timeouts, the autopilot's events). Every message in and out can be written to
a .tlog (8-byte big-endian microseconds since the epoch, then the raw frame, as
pymavlink's tools and QGroundControl's replay read it). Nothing from the network can
raise out of here: a bad datagram is logged and dropped.

Signing (docs/signing.md) lives here and in signing.py, below the services: one pymavlink
MAVLinkSigning shared by the encoder and every decoder, SETUP_SIGNING handled by the node.
MAVLink 1 peers (docs/signing.md §7): a peer heard only in MAVLink 1 gets what we send to it
packed as MAVLink 1 (messages with ids above 255 skipped) until it sends a MAVLink 2 frame.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ..autopilot.api import AutopilotApi
from .context import IDLE_US, FaultInjector, NodeContext, Peer, Service, new_encoder
from .link import UdpLink
from .services.commands import CommandService
from .services.follow_target import FollowTargetService
from .services.ftp import FtpService
from .services.log_files import LogFilesService
from .services.mission import MissionService
from .services.params import ParamService
from .services.shell import ShellService
from .services.telemetry import TelemetryService
from .signing import SIGN_CFG_PARAM, Signing, SigningDecoder
from .tlog import Tlog

log = logging.getLogger(__name__)
PACK_LOG_EVERY_S = 5.0  # a message that cannot be packed is logged at most this often (wall clock): it recurs each tick
MAX_TRACKED_PEERS = 1024  # peers whose MAVLink version is remembered, before the silent ones are forgotten
HEARTBEAT_ID = mavlink.MAVLINK_MSG_ID_HEARTBEAT


class VehicleNode:
    def __init__(
        self,
        autopilot: AutopilotApi,
        links: list[UdpLink],
        *,
        sysid: int = 1,
        faults: FaultInjector | None = None,
        tlog: Path | None = None,
        signing_key: bytes | None = None,
        state_dir: Path | None = None,
        log_root: Path | None = None,
        log_writing: Callable[[], Path | None] | None = None,
    ):
        """signing_key: the 32-byte key (--signing-key-file); state_dir: where a key set by
        SETUP_SIGNING is kept (docs/signing.md §5); log_root: the flight logs served over the log
        protocol, log_writing: the one being written (docs/ulog.md §4)."""
        self.links = links
        self.ctx = NodeContext(new_encoder(sysid), autopilot, sysid=sysid, faults=faults)
        self.signing = Signing(
            signing_key, sign_cfg=self._sign_cfg, state_dir=state_dir, sysid=sysid, compid=self.ctx.compid
        )
        self.ctx.mav.signing = self.signing.state
        self.telemetry = TelemetryService(self.ctx)
        self.commands = CommandService(self.ctx, telemetry=self.telemetry)
        self.services: list[Service] = [self.telemetry, self.commands, ParamService(self.ctx), MissionService(self.ctx)]
        self.ftp = FtpService(self.ctx, root=state_dir)  # the vehicle's tree (docs/ftp_shell.md §1)
        self.services += [self.ftp, ShellService(self.ctx), FollowTargetService(self.ctx)]
        self.log_files = LogFilesService(self.ctx, log_root, log_writing)  # docs/ulog.md §4
        self.services.append(self.log_files)
        self.handlers: dict[str, list[Callable[[Any, Peer, int], None]]] = {}
        for service in self.services:
            for name, handler in service.handlers.items():
                self.handlers.setdefault(name, []).append(handler)
        self.handlers.setdefault("SETUP_SIGNING", []).append(self.signing.on_setup_signing)
        # the services whose tick does something (a service with `periodic = False` is left out),
        # each with when it is next due (its next_tick_us; 0: at the next tick)
        self._tickers = [s for s in self.services if getattr(s, "periodic", True)]
        self._next_fns: list[Callable[[int], int] | None] = [getattr(s, "next_tick_us", None) for s in self._tickers]
        self._due_us = [0] * len(self._tickers)
        self._tick_at = 0  # the earliest of _due_us
        self._decoders = {id(link): self._decoder() for link in links}
        self._peer_link: dict[Peer, UdpLink] = {}
        self._tlog = Tlog(tlog) if tlog is not None else None
        self.pack_errors = 0  # messages that could not be packed (never sent)
        self._pack_logged_at = -PACK_LOG_EVERY_S
        self._v2_peers: set[Peer] = set()  # peers that sent a MAVLink 2 frame: v2 for good
        self._v1_peers: set[Peer] = set()  # peers heard only in MAVLink 1 so far
        self.rx_count = 0
        self.rx_errors = 0

    def _decoder(self) -> mavlink.MAVLink:
        return SigningDecoder(self.signing)

    def _sign_cfg(self) -> float:
        try:
            return self.ctx.autopilot.params.get(SIGN_CFG_PARAM)
        except KeyError:  # a parameter table without it: signing is optional
            return 0

    # ------------------------------------------------------------------ incoming
    def poll(self, t_us: int, links: list[UdpLink] | None = None, limit: int | None = None) -> None:
        """Take in the datagrams waiting on `links` (default: all of this node's): every one, or
        at most `limit` per link (the rest stay in the kernel's buffer for the next poll)."""
        for link in self.links if links is None else links:
            for data, addr in link.receive(limit):
                self._peer_link[addr] = link
                self.datagram(data, addr, t_us, link)

    def datagram(self, data: bytes, addr: Peer, t_us: int, link: UdpLink | None = None) -> None:
        """Decode one datagram and dispatch its messages (also used by tests)."""
        decoder = self._decoders.get(id(link)) if link is not None else None
        if decoder is None:
            decoder = self._decoder()
        decoder.buf, decoder.buf_index = bytearray(), 0  # a datagram is a whole: no carry-over
        decoder.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            messages = decoder.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises on some malformed frames
            self.rx_errors += 1
            log.debug("dropped a malformed datagram from %s: %s", addr, e)
            return
        for msg in messages:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.rx_errors += 1
                log.debug("bad data from %s: %s", addr, getattr(msg, "reason", ""))
                continue
            if msg.get_srcSystem() == self.ctx.sysid and msg.get_srcComponent() == self.ctx.compid:
                continue  # our own messages echoed back
            if addr not in self._v2_peers:
                self._note_version(msg, addr)
            self.rx_count += 1
            self._log(msg.get_msgbuf())
            handlers = self.handlers.get(kind)
            if not handlers:
                continue
            self._tick_at = 0  # a handler may have handed any service work: tick them all next
            for handler in handlers:
                try:
                    handler(msg, addr, t_us)
                except Exception:  # a handler bug must not take the vehicle down
                    log.exception("handler for %s failed", kind)

    def _note_version(self, msg: Any, addr: Peer) -> None:
        """Track the peer's MAVLink version (docs/signing.md §7): v1 until it sends v2, as PX4."""
        if msg.get_msgbuf()[0] == mavlink.PROTOCOL_MARKER_V1:
            if addr not in self._v1_peers:
                if len(self._v1_peers) >= MAX_TRACKED_PEERS:
                    self._v1_peers &= {p for link in self.links for p in link.peers()}
                self._v1_peers.add(addr)
                log.info("%s speaks MAVLink 1: answering it in MAVLink 1 until it sends MAVLink 2", addr)
        else:
            if len(self._v2_peers) >= MAX_TRACKED_PEERS:  # many short-lived peers: keep the live ones
                live = {p for link in self.links for p in link.peers()}
                self._v2_peers &= live
                self._v1_peers &= live
            self._v2_peers.add(addr)
            if addr in self._v1_peers:
                self._v1_peers.discard(addr)
                log.info("%s now speaks MAVLink 2: answering it in MAVLink 2", addr)

    def peer_speaks_v1(self, addr: Peer) -> bool:
        """Whether what we send to `addr` is packed as MAVLink 1."""
        return addr in self._v1_peers

    # ------------------------------------------------------------------ outgoing
    def tick(self, t_us: int) -> None:
        """The autopilot's events to every service, then the services' ticks; a service that said
        when it is next due (next_tick_us) is skipped until then unless a message, an event or a
        wake() came meanwhile (what it skips would do nothing), so an idle node costs a few tests."""
        ctx = self.ctx
        events = ctx.autopilot.events
        if events:
            self._tick_at = 0
            while events:
                event = events.popleft()
                for service in self.services:
                    try:
                        service.on_event(event, t_us)
                    except Exception:
                        log.exception("event %s failed in %s", event, type(service).__name__)
        if ctx.woken:
            ctx.woken = False
            self._tick_at = 0
        if t_us >= self._tick_at:
            self._tick_services(t_us)
        if ctx.outbox:
            self.flush()

    def _tick_services(self, t_us: int) -> None:
        due, everything = self._due_us, self._tick_at == 0
        earliest = IDLE_US
        for i, service in enumerate(self._tickers):
            if everything or t_us >= due[i]:
                next_fn = self._next_fns[i]
                try:
                    service.tick(t_us)
                    due[i] = t_us + 1 if next_fn is None else next_fn(t_us)
                except Exception:
                    due[i] = t_us + 1
                    log.exception("%s.tick failed", type(service).__name__)
            if due[i] < earliest:
                earliest = due[i]
        self._tick_at = earliest

    def flush(self) -> None:
        """Pack each message of the outbox once and send the same bytes to every peer it goes to.

        A broadcast goes to each link's live peers: one whose port was closed at the last probe
        gets only the HEARTBEATs, each a new probe (UdpLink.live_peers, docs/speed.md §6). With no
        live peer on any link and no tlog, nobody would see a broadcast: it is dropped unpacked.
        The builders have run, so what they remember is as if it had gone."""
        ctx = self.ctx
        outbox = ctx.outbox
        if not outbox:
            return
        ctx.outbox = []
        links = self.links
        # each link with live peers and its peers, once per flush (a refused set changes only as
        # datagrams are received and at a probe, after this loop)
        broadcast = [(link.send_to, peers) for link in links if (peers := link.live_peers())]
        quiet = self._tlog is None and not broadcast
        refused = any(link.refused for link in links)  # then a HEARTBEAT is a probe even when quiet
        probed = False
        for msg, to in outbox:
            heartbeat = msg.get_msgId() == HEARTBEAT_ID
            if quiet and to is None and not (heartbeat and refused):
                continue
            try:
                frame = msg.pack(ctx.mav)
            except Exception:  # a bug of ours; logged with its traceback at most every PACK_LOG_EVERY_S
                self.pack_errors += 1
                now = time.monotonic()
                if now - self._pack_logged_at >= PACK_LOG_EVERY_S:
                    self._pack_logged_at = now
                    log.exception("could not pack %s (%d messages unsent so far)", msg.get_type(), self.pack_errors)
                continue
            if self._tlog is not None:
                self._tlog.write(frame)
            if self._v1_peers:  # someone speaks MAVLink 1: per peer (else pack once for all)
                self._send_by_version(msg, frame, to)
            elif to is None and heartbeat:  # to every peer, refused or not: a probe
                probed = True
                for link in links:
                    link.send_to(frame, link.peers())
            elif to is None:
                for send_to, peers in broadcast:
                    send_to(frame, peers)
            else:
                peer_link = self._peer_link.get(to)
                if peer_link is not None:
                    peer_link.send(frame, to)
                else:
                    for link in self.links:
                        link.send(frame, to)
        if probed:  # from the next flush on, a port still closed has said so again (ICMP comes at once)
            for link in links:
                link.probe()

    def _send_by_version(self, msg: Any, frame: bytes, to: Peer | None) -> None:
        """Send `frame` (MAVLink 2) to v2 peers and a MAVLink 1 packing of `msg` to v1 peers; a
        message with an id above 255 has no MAVLink 1 form and is skipped for them."""
        v1: bytes | None = None
        v1_tried = False
        v1_peers = self._v1_peers
        if to is None:
            targets = [(link, peer) for link in self.links for peer in link.peers()]
        else:
            peer_link = self._peer_link.get(to)
            targets = [(peer_link, to)] if peer_link is not None else [(link, to) for link in self.links]
        for link, peer in targets:
            if peer not in v1_peers:
                link.send(frame, peer)
                continue
            if not v1_tried:
                v1_tried = True
                if msg.get_msgId() <= 255:
                    try:
                        v1 = msg.pack(self.ctx.mav, force_mavlink1=True)
                    except Exception:
                        log.exception("could not pack %s as MAVLink 1", msg.get_type())
            if v1 is not None:
                link.send(v1, peer)

    def _log(self, frame: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(frame)

    def close(self) -> None:
        self.signing.close()
        self.ftp.close()
        self.log_files.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        for link in self.links:
            link.close()
