"""Fly a campaign's flights on Dask: one task per flight, rows handed back as they finish.

A task's key is its row id (prefixed by the campaign's tag), and it has retries, so when
a worker dies the scheduler re-runs only that worker's in-flight flights, each result
arrives once, and the caller writes each row once.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .grid import Campaign, Flight
from .task import fly_flight, warm

RETRIES = 2


@dataclass
class Progress:
    total: int
    done: int = 0
    passed: int = 0
    errors: int = 0
    running: int = 0
    started: float = field(default_factory=time.monotonic)

    @property
    def failed(self) -> int:
        return self.done - self.passed

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.started

    @property
    def eta_s(self) -> float | None:
        finished = self.done + self.errors
        if not finished:
            return None
        return self.elapsed_s / finished * (self.total - finished)


@dataclass
class ClusterInfo:
    description: str
    workers: int
    startup_s: float


def quiet_dask() -> None:
    """Dask's INFO and WARNING chatter off; its errors still show."""
    import distributed  # noqa: F401  (its import sets its loggers' levels: set ours after)

    for name in ("distributed", "dask", "tornado", "bokeh"):
        logging.getLogger(name).setLevel(logging.ERROR)


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[tuple[Any, ClusterInfo]]:
    """A Client on `scheduler`, or on a LocalCluster of `workers` processes (1 thread each).
    Every worker imports the flight's modules before this yields (counted in startup_s)."""
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = None
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
            host="127.0.0.1",
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )  # ephemeral ports only
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="15s")
        except (OSError, TimeoutError) as e:
            raise OSError(f"--scheduler {scheduler}: cannot connect: {e}") from None
    try:
        if cluster is not None:  # Ctrl-C reaches the whole process group: the driver alone handles it
            client.register_plugin(_ignore_interrupt_plugin(), name="sitl-ignore-sigint")
        try:
            pids = client.run(warm)
        except Exception as e:  # e.g. a remote worker without this package
            raise OSError(f"the Dask workers cannot import the flight's modules: {type(e).__name__}: {e}") from None
        where = "LocalCluster" if cluster is not None else f"scheduler {scheduler}"
        yield client, ClusterInfo(f"{where}, {len(pids)} workers", len(pids), time.perf_counter() - t0)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _ignore_interrupt_plugin():
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreInterrupt(WorkerPlugin):
        """Local workers ignore SIGINT (also those a nanny restarts)."""

        def setup(self, worker: Any) -> None:
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreInterrupt()


def fly_campaign(
    client: Any,
    c: Campaign,
    flights: list[Flight],
    on_row: Callable[[dict], None],
    on_progress: Callable[[Progress], None] | None = None,
    keep_logs: Path | None = None,
    poll_s: float = 0.25,
) -> list[tuple[Flight, str]]:
    """Submit `flights`, call on_row(row) for each as it finishes (grid values and seed
    included; logs written first under keep_logs/<row id>/). Returns the flights that
    could not be flown, with why."""
    from distributed import as_completed

    from .rows import flight_values

    base = str(c.file.resolve().parent)
    futures = {
        client.submit(
            fly_flight,
            f.row_id,
            f.data,
            str(c.file),
            base,
            keep_logs is not None,
            key=f"flight-{c.tag}-{f.row_id}",
            retries=RETRIES,
        ): f
        for f in flights
    }
    progress = Progress(len(flights))
    errors: list[tuple[Flight, str]] = []
    ac = as_completed(list(futures))
    last_poll = 0.0
    while True:
        batch = ac.next_batch(block=False) if ac.has_ready() else []
        for fut in batch:
            flight = futures.pop(fut)
            if fut.status in ("lost", "pending"):
                # it finished, but its result died with a worker before we read it: the scheduler
                # computes it again (we still hold the future), so wait for it once more
                futures[fut] = flight
                ac.add(fut)
                continue
            if fut.status != "finished":
                exc = fut.exception() if fut.status == "error" else fut.status
                errors.append((flight, f"{type(exc).__name__}: {exc}" if isinstance(exc, BaseException) else exc))
                progress.errors += 1
                continue
            out = fut.result()
            fut.release()
            if keep_logs is not None:
                _write_logs(keep_logs / flight.row_id, out["logs"])
            row = {**out["row"], **flight_values(c, flight)}
            on_row(row)
            progress.done += 1
            progress.passed += bool(row["passed"])
        if ac.is_empty():
            break
        if on_progress is not None and (batch or time.monotonic() - last_poll > 0.5):
            progress.running = _running(client)
            last_poll = time.monotonic()
            on_progress(progress)
        if not batch:
            time.sleep(poll_s)
    progress.running = 0
    if on_progress is not None:
        on_progress(progress)
    return errors


def _running(client: Any) -> int:
    try:
        busy = sum(len(keys) for keys in client.processing().values())
        return min(busy, sum(client.nthreads().values()))
    except Exception:  # the scheduler is busy or restarting a worker: not worth failing over
        return 0


def _write_logs(folder: Path, logs: dict[str, bytes]) -> None:
    for rel, content in logs.items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
