"""One vehicle on MAVLink: decode what the links bring, dispatch it through one handler
table to the sans-I/O services, and send what they answer.

Between control ticks the run loop calls `poll` (incoming) and `tick` (periodic output,
protocol timeouts, the autopilot's events). Every message in and out can be written to
a .tlog (8-byte big-endian microseconds since the epoch, then the raw frame, as
pymavlink's tools and QGroundControl's replay read it). Nothing from the network can
raise out of here: a bad datagram is logged and dropped.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ..autopilot.api import AutopilotApi
from .context import FaultInjector, NodeContext, Peer, Service, new_encoder
from .link import UdpLink
from .services.commands import CommandService
from .services.mission import MissionService
from .services.params import ParamService
from .services.telemetry import TelemetryService
from .tlog import Tlog

log = logging.getLogger(__name__)


class VehicleNode:
    def __init__(
        self,
        autopilot: AutopilotApi,
        links: list[UdpLink],
        *,
        sysid: int = 1,
        faults: FaultInjector | None = None,
        tlog: Path | None = None,
    ):
        self.links = links
        self.ctx = NodeContext(new_encoder(sysid), autopilot, sysid=sysid, faults=faults)
        self.telemetry = TelemetryService(self.ctx)
        self.commands = CommandService(self.ctx, telemetry=self.telemetry)
        self.services: list[Service] = [self.telemetry, self.commands, ParamService(self.ctx), MissionService(self.ctx)]
        self.handlers: dict[str, list[Callable[[Any, Peer, int], None]]] = {}
        for service in self.services:
            for name, handler in service.handlers.items():
                self.handlers.setdefault(name, []).append(handler)
        self._decoders = {id(link): self._decoder() for link in links}
        self._peer_link: dict[Peer, UdpLink] = {}
        self._tlog = Tlog(tlog) if tlog is not None else None
        self.rx_count = 0
        self.rx_errors = 0

    @staticmethod
    def _decoder() -> mavlink.MAVLink:
        d = mavlink.MAVLink(None)
        d.robust_parsing = True
        return d

    # ------------------------------------------------------------------ incoming
    def poll(self, t_us: int, links: list[UdpLink] | None = None) -> None:
        """Take in every datagram waiting on `links` (default: all of this node's)."""
        for link in self.links if links is None else links:
            for data, addr in link.receive():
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
            self.rx_count += 1
            self._log(msg.get_msgbuf())
            for handler in self.handlers.get(kind, ()):
                try:
                    handler(msg, addr, t_us)
                except Exception:  # a handler bug must not take the vehicle down
                    log.exception("handler for %s failed", kind)

    # ------------------------------------------------------------------ outgoing
    def tick(self, t_us: int) -> None:
        events = self.ctx.autopilot.events
        while events:
            event = events.popleft()
            for service in self.services:
                try:
                    service.on_event(event, t_us)
                except Exception:
                    log.exception("event %s failed in %s", event, type(service).__name__)
        for service in self.services:
            try:
                service.tick(t_us)
            except Exception:
                log.exception("%s.tick failed", type(service).__name__)
        self.flush()

    def flush(self) -> None:
        ctx = self.ctx
        outbox, ctx.outbox = ctx.outbox, []
        for msg, to in outbox:
            try:
                frame = msg.pack(ctx.mav)
            except Exception:
                log.exception("could not pack %s", msg.get_type())
                continue
            self._log(frame)
            if to is None:
                for link in self.links:
                    link.send(frame)
            else:
                peer_link = self._peer_link.get(to)
                if peer_link is not None:
                    peer_link.send(frame, to)
                else:
                    for link in self.links:
                        link.send(frame, to)

    def _log(self, frame: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(frame)

    def close(self) -> None:
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        for link in self.links:
            link.close()
