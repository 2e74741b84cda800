"""Pacing the simulated clock against the wall clock: real time, a speed factor, or
as fast as possible. The only place that reads wall time for the simulation.

The simulated time is integer microseconds and advances only by physics steps; the
pacer decides when the next tick may run. A stall shorter than BEHIND_LIMIT_S (a busy or
virtual machine descheduling the process for tens of milliseconds) is made up by running
the late ticks back to back. When the machine cannot keep up, further behind than that,
it says so once and lets the simulated clock fall behind (rebasing its origin) instead
of skipping physics or bursting further to catch up.
"""

from __future__ import annotations

import logging
import select
import time
from collections.abc import Callable, Sequence
from typing import Any

log = logging.getLogger(__name__)
# further behind than this: stop trying to catch up. Above the 50-150 ms stalls a shared
# 2-core VM gives an idle process (which at 0.05 s cost 1 to 10 vehicles 4-5 % of real time)
BEHIND_LIMIT_S = 0.25


class Pacer:
    def __init__(self, speed: float | None, behind_limit_s: float = BEHIND_LIMIT_S):
        """speed: times real time (1.0 = real time); None or 0 = as fast as possible."""
        self.speed = speed if speed else None
        self.behind_limit_s = behind_limit_s
        self._origin_wall: float | None = None
        self._origin_sim_us = 0
        self.warned = False
        self.lateness_s: list[float] = []  # how late each tick started (kept for benchmarks)
        self.keep_lateness = False

    def deadline(self, sim_t_us: int) -> float:
        """Wall time (monotonic s) at which simulated time sim_t_us is due."""
        if self._origin_wall is None:
            self._origin_wall, self._origin_sim_us = time.monotonic(), sim_t_us
        assert self.speed is not None, "deadline() of an unpaced clock"
        return self._origin_wall + (sim_t_us - self._origin_sim_us) * 1e-6 / self.speed

    def wait_until(
        self, sim_t_us: int, sockets: Sequence[Any] = (), poll: Callable[[float], list[Any]] | None = None
    ) -> list[Any]:
        """Block until sim_t_us is due, returning early with the sockets that are readable.

        `poll(timeout_s)`, if given, waits instead of a select() on `sockets` and returns the
        readable ones (sitl.loop's selector: its cost does not grow with the number of sockets).
        Returns an empty list (false) once the tick is due. With no speed limit it never waits.
        """
        if self.speed is None:
            return []
        due = self.deadline(sim_t_us)
        while True:
            now = time.monotonic()
            wait = due - now
            if wait <= 0:
                late = -wait
                if self.keep_lateness:
                    self.lateness_s.append(late)
                if late > self.behind_limit_s:
                    if not self.warned:
                        log.warning("cannot keep up with %gx real time: slowing the simulated clock", self.speed)
                        self.warned = True
                    self._origin_wall, self._origin_sim_us = now, sim_t_us  # fall behind, do not burst
                return []
            if poll is not None:
                readable = poll(wait)
                if readable:
                    return readable
            elif sockets:
                readable, _, _ = select.select(sockets, [], [], wait)
                if readable:
                    return readable
            else:
                time.sleep(wait)
