"""The one loop that runs simulated time: every entry point (`sitl run`, the scenario runner,
the campaign workers, the PX4 and ArduPilot bridges) drives its parts with `run_loop`.

A part is anything that advances in simulated time and may listen on sockets: a vehicle
with its built-in autopilot and MAVLink links, a vehicle lockstepped with real PX4 or
ArduPilot, or a client that lives in simulated time (the scenario runner's ground
station). Each pass of the loop:

1. the part to act next is the one whose `due_us()` comes first on the wall clock (its
   `pacer`: real time, a speed factor, or at once as fast as possible; parts on one clock
   share one pacer); due_us() None means the part waits only for input (ArduPilot's next
   servo frame);
2. datagrams that arrive before that time are handed to their parts at once (`take_in`),
   so answers go out at once rather than at the next tick, and the pass starts again
   (input may change what is due first);
3. once it is due, what came meanwhile is taken in, then every part on that clock due at
   that time advances, in the order given (`advance`): a client given before the vehicle
   it talks to acts first and sees the vehicle's replies at the next pass.

The loop stops when `should_stop()` is true or every part is `finished`. Lockstep with an
external firmware is a part whose `advance` waits (bounded) for the firmware's answer.
Nothing here speaks a protocol: sockets are only file objects to select on.
"""

from __future__ import annotations

import selectors
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal, Protocol

from .clock import Pacer

IDLE_POLL_S = 0.05  # no part is due: how long one wait lasts before the stop flag is looked at again


class Part(Protocol):
    """What the loop drives. `sockets` may change between passes (a new connection)."""

    pacer: Pacer  # the clock this part's simulated time is paced by (parts on one clock share one)

    @property
    def sockets(self) -> Sequence[Any]: ...

    @property
    def finished(self) -> bool: ...

    def due_us(self) -> int | None:
        """The simulated time (us) of the part's next advance; None: nothing until input comes."""
        ...

    def take_in(self, readable: Sequence[Any]) -> None:
        """Handle the part's readable sockets among `readable` (answers may go out at once)."""
        ...

    def advance(self) -> None:
        """Act at due_us(): step the physics a period, tick the firmware, send what is due."""
        ...


def _next(parts: Sequence[Part]) -> tuple[Part, int] | None | Literal[False]:
    """The part to act next and its due time: the earliest wall-clock deadline (the earliest
    due time as fast as possible); ties go to the part given first. None: every part that is
    not finished waits for input; False: every part is finished."""
    best: tuple[Part, int] | None = None
    best_key = 0.0
    live = False
    for p in parts:
        if p.finished:
            continue
        live = True
        d = p.due_us()
        if d is None:
            continue
        key = float(d) if p.pacer.speed is None else p.pacer.deadline(d)
        if best is None or key < best_key:
            best, best_key = (p, d), key
    return best if live else False


class _Poller:
    """Every part's sockets in one OS selector (epoll on Linux), registered once each time the set
    changes: a wait then costs the same for 2 sockets or 400, where select() over 400 sockets takes
    about 170 us per call on a 2-core VM, twice per tick (docs/speed.md §6)."""

    def __init__(self) -> None:
        self._selector: selectors.BaseSelector | None = None

    def update(self, sockets: Sequence[Any]) -> None:
        """A new set: a new selector (closed sockets and reused descriptors need no bookkeeping)."""
        self.close()
        if sockets:
            self._selector = selectors.DefaultSelector()
            for s in sockets:
                self._selector.register(s, selectors.EVENT_READ)

    def poll(self, timeout_s: float) -> list[Any]:
        """The readable sockets, waiting at most timeout_s (0: just look)."""
        if self._selector is None:
            if timeout_s > 0:
                time.sleep(timeout_s)
            return []
        return [key.fileobj for key, _ in self._selector.select(timeout_s)]

    def close(self) -> None:
        if self._selector is not None:
            self._selector.close()
            self._selector = None


def run_loop(
    parts: Sequence[Part], should_stop: Callable[[], bool] = lambda: False, idle_poll_s: float = IDLE_POLL_S
) -> None:
    """Drive `parts` until should_stop() or every part is finished (see the module docstring)."""
    poller = _Poller()
    try:
        _drive(parts, should_stop, idle_poll_s, poller)
    finally:
        poller.close()


def _drive(parts: Sequence[Part], should_stop: Callable[[], bool], idle_poll_s: float, poller: _Poller) -> None:
    owner: dict[Any, Part] = {}
    known: list[Sequence[Any] | None] = [None] * len(parts)  # each part's sockets when last registered
    sockets: list[Any] = []

    def dispatch(readable: Sequence[Any]) -> None:
        by_part: dict[int, tuple[Part, list[Any]]] = {}
        for s in readable:
            p = owner[s]
            by_part.setdefault(id(p), (p, []))[1].append(s)
        for p, socks in by_part.values():
            p.take_in(socks)

    while not should_stop():
        for p, k in zip(parts, known):  # a part's set of sockets changed (a new connection)?
            if p.sockets is not k:
                known = [p.sockets for p in parts]
                owner = {s: p for p, socks in zip(parts, known) if socks is not None for s in socks}
                sockets = list(owner)
                poller.update(sockets)
                break
        chosen = _next(parts)
        if chosen is False:  # every part is finished
            return
        if chosen is None:  # every part waits for input
            readable = poller.poll(idle_poll_s)
            if readable:
                dispatch(readable)
            continue
        first, t = chosen
        readable = first.pacer.wait_until(t, poll=poller.poll)
        if readable:  # input before t is due: it may change what is due first
            dispatch(readable)
            continue
        if sockets:
            readable = poller.poll(0)  # what came during the last pass
            if readable:
                dispatch(readable)
        clock = first.pacer
        for p in parts:  # every part on the same clock due at t, in order
            if p.pacer is clock and not p.finished and p.due_us() == t:
                p.advance()
