"""Many vehicles at a speed factor split over worker processes.

PX4 SITL runs one px4 process per vehicle; one Python process is one core. Each worker paces
its own vehicles against the wall clock, so they stay together in simulated time. As fast as
possible, all stay in one process, on one clock. The parent forwards SIGINT/SIGTERM and stops
the others when one fails.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import TypeVar

from .options import RunOptions

log = logging.getLogger("sitl.run")
VEHICLES_PER_PROCESS = 16  # at 1x (fewer at a higher speed factor): each costs a few % of a core

S = TypeVar("S")  # what fly's setup argument is; run_in_processes hands it on
# fly(opts, indices, setup, header): fly vehicles `indices` in this process until stopped
Fly = Callable[[RunOptions, Sequence[int], S, bool], None]


def process_count(opts: RunOptions) -> int:
    """opts.processes, or: one process as fast as possible (one clock) or for one vehicle; else
    enough for VEHICLES_PER_PROCESS vehicles at 1x each (fewer at a higher speed), at most one per core."""
    n = opts.instances
    if opts.processes:
        return max(1, min(opts.processes, n))
    if opts.speed is None or n == 1:
        return 1
    need = math.ceil(n * max(opts.speed, 1.0) / VEHICLES_PER_PROCESS)
    return max(1, min(os.cpu_count() or 1, n, need))


def speed_text(speed: float | None) -> str:
    return "as fast as possible" if speed is None else f"{speed:g}x real time"


def _worker(fly: Fly[S], opts: RunOptions, indices: Sequence[int], setup: S) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's forwarding handler
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        fly(opts, indices, setup, False)
    except KeyboardInterrupt:
        sys.exit(130)
    except (ValueError, OSError) as e:
        print(f"sitl: error: {e}", file=sys.stderr, flush=True)
        sys.exit(2)


def run_in_processes(opts: RunOptions, k: int, fly: Fly[S], setup: S) -> None:
    """Fly opts.instances vehicles in k worker processes (contiguous ranges of indices); raises
    SystemExit with the first failed worker's code."""
    n = opts.instances
    parts = [range(i * n // k, (i + 1) * n // k) for i in range(k)]
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork") if "fork" in methods else multiprocessing.get_context("spawn")
    print(
        f"{n} vehicles in {k} processes ("
        + ", ".join(f"{p.start + 1}..{p.stop}" for p in parts)
        + f"), running at {speed_text(opts.speed)}; Ctrl-C to stop",
        flush=True,
    )
    procs = [
        ctx.Process(target=_worker, args=(fly, opts, part, setup), name=f"sitl-vehicles-{part.start + 1}-{part.stop}")
        for part in parts
    ]

    def stop_all(*_: object) -> None:
        for p in procs:
            if p.pid is not None and p.exitcode is None:
                try:
                    os.kill(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass

    signal.signal(signal.SIGTERM, stop_all)
    signal.signal(signal.SIGINT, stop_all)
    code = 0
    try:
        for p in procs:
            p.start()
        pending = list(procs)
        while pending:
            ready = multiprocessing.connection.wait([p.sentinel for p in pending])
            for p in [p for p in pending if p.sentinel in ready]:
                p.join()
                pending.remove(p)
                if p.exitcode and not code:  # one failed: stop the others
                    code = p.exitcode if p.exitcode > 0 else 1
                    log.error("%s exited with %s; stopping the others", p.name, p.exitcode)
                    stop_all()
    finally:
        stop_all()
        for p in procs:
            if p.pid is not None:
                p.join()
    if code:
        raise SystemExit(code)
