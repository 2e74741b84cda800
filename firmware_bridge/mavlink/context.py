"""What every sans-I/O MAVLink service gets: the encoder, the autopilot, an outbox.

A service never touches a socket or the wall clock. It registers handlers keyed by
message type name (``msg.get_type()``, e.g. "PARAM_SET"); each handler is called as
``handler(msg, peer, t_us)`` with the decoded pymavlink message, the address it came
from and the simulated time in integer microseconds. It answers by building messages
with ``ctx.mav.<name>_encode(...)`` and calling ``ctx.send(msg, to=peer)`` (``to=None``:
every connected peer, as PX4 sends streams and broadcasts). ``tick(t_us)`` is called
between control ticks for periodic output and protocol timeouts, and ``on_event(event,
t_us)`` receives the autopilot's events (firmware_bridge/autopilot/events.py).

A service may say when its tick next has work (``next_tick_us(t_us)``, asked after each of its
ticks: the simulated time of its next due message or timeout, IDLE_US for none): the node then
skips its ticks until then, or until a message comes in, an event comes, or something else
hands it work and calls ``ctx.wake()`` (docs/speed.md §6). One without it is ticked every tick. The autopilot
is seen only through its narrow interface (autopilot/api.py: status records and commands).
Bad input is answered with the protocol's own refusal and logged; a handler never raises.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from ..autopilot.api import AutopilotApi
from ..autopilot.events import Event

Peer = tuple[str, int]  # (host, port) of the UDP peer a message came from
IDLE_US = 1 << 62  # next_tick_us of a service with nothing to do until it is handed work


class FaultInjector(Protocol):
    """Applies MAV_CMD_INJECT_FAILURE to the simulated world; returns (ok, reason)."""

    def __call__(self, unit: int, failure_type: int, instance: int) -> tuple[bool, str]: ...


@dataclass
class NodeContext:
    mav: mavlink.MAVLink  # encoder only: srcSystem = sysid, srcComponent = 1
    autopilot: AutopilotApi
    sysid: int = 1
    compid: int = 1
    faults: FaultInjector | None = None
    outbox: list[tuple[Any, Peer | None]] = field(default_factory=list)
    woken: bool = False  # a service was handed work outside a message or an event: tick them all

    def send(self, msg: Any, to: Peer | None = None) -> None:
        self.outbox.append((msg, to))

    def wake(self) -> None:
        """Have every service ticked at the next tick (one was handed work from outside the node)."""
        self.woken = True


class Service(Protocol):
    handlers: dict[str, Callable[[Any, Peer, int], None]]

    def tick(self, t_us: int) -> None: ...

    def on_event(self, event: Event, t_us: int) -> None: ...


def new_encoder(sysid: int, compid: int = 1) -> mavlink.MAVLink:
    """A pymavlink MAVLink 2 codec that only encodes (its file is unused)."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav
