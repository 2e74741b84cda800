"""Fly scenarios one after another or N at once in worker processes, in file order.

`fly_all(scenarios, jobs=N, ...) -> [Outcome]`: each scenario is flown (and flown again for
--check-determinism) by `fly_one`, in this process for one job, else in a worker process
(each flight binds its own ephemeral loopback ports, so they never collide). The workers are
forked from this process with the runner loaded (on Linux, when no other thread runs here),
so none pays the imports and the compiled hot path's loading again; else spawned, each a fresh
interpreter that imports them (about a second each, docs/speed.md §8).
Progress comes back as events, relayed from the workers by a multiprocessing queue:
("start", i), ("time", i, sim_s[, mode]) once per simulated second, ("again", i) when the
determinism flight starts. With a report dir, the plots are drawn in the worker.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import queue as queue_mod
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

Event = tuple
Emit = Callable[[Event], None]


@dataclass
class Outcome:
    result: Any  # scenarios.runner.ScenarioResult
    determinism: tuple[bool, str] | None = None  # (identical, detail) with --check-determinism
    notes: tuple[str, ...] = ()  # reporting problems (a plot that could not be drawn), not failures


def fly_one(
    index: int, scenario, report: Path | None, speed: float | None, check_determinism: bool, emit: Emit | None = None
) -> Outcome:
    """Fly one scenario (twice with check_determinism) and draw its plots into the report."""
    from scenarios import runner

    emit = emit or (lambda event: None)
    emit(("start", index))
    progress = lambda t, mode: emit(("time", index, t, mode))  # noqa: E731
    r = runner.run_scenario(scenario, report, speed=speed, progress=progress)
    notes = []
    if report is not None:
        try:
            from scenarios.plots import write_plots

            r.files = sorted(set(r.files) | set(write_plots(r, Path(report) / runner.report_name(r.name))))
        except Exception as e:  # a broken plot is a note in the report, never a failed flight
            notes.append(f"plots: {type(e).__name__}: {e}")
    det = None
    if check_determinism:
        emit(("again", index))
        again = runner.run_scenario(scenario, progress=progress)
        det = (
            (True, f"{len(r.trace)} samples identical")
            if again.trace == r.trace
            else (False, first_difference(r.trace, again.trace))
        )
    return Outcome(r, det, tuple(notes))


def first_difference(a: list, b: list) -> str:
    for ra, rb in zip(a, b):
        if ra != rb:
            return f"traces differ first at t={ra[0]:.2f} s"
    return f"traces differ in length: {len(a)} vs {len(b)}"


def fly_all(
    scenarios: Sequence,
    *,
    jobs: int = 1,
    report: Path | None = None,
    speed: float | None = None,
    check_determinism: bool = False,
    on_event: Emit | None = None,
    on_done: Callable[[int, Outcome], None] | None = None,
) -> list[Outcome]:
    """Outcomes in the order of `scenarios`; on_event/on_done are called here, in this process."""
    on_event = on_event or (lambda event: None)
    on_done = on_done or (lambda i, o: None)
    jobs = max(1, min(jobs, len(scenarios)))
    outcomes: list[Outcome | None] = [None] * len(scenarios)
    if jobs == 1:
        for i, sc in enumerate(scenarios):
            outcome = fly_one(i, sc, report, speed, check_determinism, on_event)
            outcomes[i] = outcome
            on_done(i, outcome)
        return outcomes  # type: ignore[return-value]
    ctx = _context()
    events = ctx.Queue()
    with cf.ProcessPoolExecutor(
        jobs, mp_context=ctx, initializer=_init_worker, initargs=(events, logging.getLogger().getEffectiveLevel())
    ) as pool:
        futures = {pool.submit(_work, i, sc, report, speed, check_determinism): i for i, sc in enumerate(scenarios)}
        pending = set(futures)
        try:
            while pending:
                _drain(events, on_event, wait_s=0.1)
                done, pending = cf.wait(pending, timeout=0)
                if done:
                    _drain(events, on_event, wait_s=0)
                for f in sorted(done, key=futures.__getitem__):
                    i = futures[f]
                    finished = _outcome(f, scenarios[i])
                    outcomes[i] = finished
                    on_done(i, finished)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    events.close()
    return outcomes  # type: ignore[return-value]


def _context() -> Any:
    """fork where it is safe (Linux, no other thread in this process to leave a lock held), with the
    runner imported first so the workers start with it; else spawn (nothing inherited but the arguments)."""
    if sys.platform == "linux" and threading.active_count() == 1:
        from scenarios import runner  # noqa: F401 (loaded once, here, for every worker)

        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _drain(events, on_event: Emit, wait_s: float) -> None:
    try:
        on_event(events.get(timeout=wait_s) if wait_s > 0 else events.get_nowait())
        while True:
            on_event(events.get_nowait())
    except queue_mod.Empty:
        pass


def _outcome(future: cf.Future, scenario) -> Outcome:
    try:
        return future.result()
    except Exception as e:  # the worker died or could not send the result: a failed scenario
        from scenarios.runner import ScenarioResult

        return Outcome(
            ScenarioResult(
                scenario.name, scenario.source, False, reason=f"error: worker process: {type(e).__name__}: {e}"
            )
        )


_EVENTS = None


def _init_worker(events, level: int) -> None:
    global _EVENTS
    _EVENTS = events
    # the parent's level and format (a spawned worker has no handler: Python's last resort drops the format)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger().setLevel(level)


def _work(index: int, scenario, report, speed, check_determinism) -> Outcome:
    assert _EVENTS is not None, "_init_worker ran first"
    return fly_one(index, scenario, report, speed, check_determinism, _EVENTS.put)
