"""Many vehicles at a speed factor split over worker processes.

PX4 SITL runs one px4 process per vehicle; one Python process is one core. Each worker paces
its own vehicles against the wall clock, so they stay together in simulated time. As fast as
possible, all stay in one process, on one clock. The parent forwards SIGINT/SIGTERM and stops
the others when one fails.

How many processes (process_count, docs/speed.md §6): by measured cost. A calibration vehicle
(sitl_runtime.calibrate: the run's airframe and options, on ephemeral ports, sending to a sink)
flies a second of simulated time as fast as possible, and its CPU time per simulated second
says how many vehicles one core carries at the speed factor, planned at PROCESS_LOAD of a core.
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
# the share of a core one process is planned at: the calibration vehicle idles on the ground, a
# flying one costs up to about 1.5 times as much, and a pacer needs slack to make up for stalls
PROCESS_LOAD = 0.6

S = TypeVar("S")  # what fly's setup argument is; run_in_processes hands it on
# fly(opts, indices, setup, header): fly vehicles `indices` in this process until stopped
Fly = Callable[[RunOptions, Sequence[int], S, bool], None]
# measure(opts): CPU seconds one vehicle of opts costs per simulated second (sitl_runtime.calibrate)
Measure = Callable[[RunOptions], float]


def processes_needed(instances: int, speed: float, cpu_s_per_sim_s: float, cores: int) -> int:
    """Processes for `instances` vehicles at `speed` when each costs cpu_s_per_sim_s CPU seconds
    per simulated second: enough to keep each at PROCESS_LOAD of a core, at most one per core."""
    load = instances * speed * cpu_s_per_sim_s  # cores the whole fleet needs
    need = math.ceil(load / PROCESS_LOAD) if load > 0 else 1
    return max(1, min(cores, instances, need))


def process_count(opts: RunOptions, measure: Measure | None = None) -> int:
    """opts.processes, or: one process as fast as possible (one clock) or for one vehicle; else as
    many as the measured cost of a vehicle needs at opts.speed (processes_needed), at most one per
    core. measure: the cost of one vehicle (default: sitl_runtime.calibrate.vehicle_cost)."""
    n = opts.instances
    if opts.processes:
        return max(1, min(opts.processes, n))
    cores = os.cpu_count() or 1
    if opts.speed is None or n == 1 or cores == 1:
        return 1
    if measure is None:
        from .calibrate import vehicle_cost

        measure = vehicle_cost
    cost = measure(opts)
    k = processes_needed(n, opts.speed, cost, cores)
    log.info(
        "one vehicle costs %.2f %% of a core per simulated second (measured): %d vehicles at %s in %d process%s",
        cost * 100.0,
        n,
        speed_text(opts.speed),
        k,
        "es" if k > 1 else "",
    )
    return k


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
