"""A client that lives in the simulated time of the vehicles it talks to, as a sitl.loop part
(the scenario runner's ground station and script).

Given to run_loop before the BuiltinPart it talks to (on the same pacer, that part built
with poll_each_tick), each control tick goes: the client acts at t (it reads what the
vehicles answered at the last tick, then sends), the vehicles take that in, step one control
period and send; the client reads their replies when it acts next. Loopback datagrams are
queued at once, so what the client sees depends on simulated time only: the flight is the
same as fast as possible or paced.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from .builtin import BuiltinPart


class SimClient:
    """act(t_us) is called at each of the vehicles' ticks before they advance; when it returns
    False the client is done and the vehicles stop where they are (no further tick)."""

    sockets: Sequence[Any] = ()  # it reads its sockets when it acts, never between ticks

    def __init__(self, vehicles: BuiltinPart, act: Callable[[int], bool]):
        self.vehicles = vehicles
        self.pacer = vehicles.pacer
        self.act = act
        self.finished = False

    def due_us(self) -> int:
        return self.vehicles.due_us()

    def take_in(self, readable: Sequence[Any]) -> None:  # nothing to listen on
        pass

    def advance(self) -> None:
        t = self.vehicles.due_us()
        if not self.act(t):
            self.finished = True
            self.vehicles.stop_at(t)
