"""`sitl bench scenarios`: wall time to fly the scenario library with 1 and 2 jobs.

The library is the scenarios package's own *.toml (scenarios.library: found from the
package, so any cwd works). Printed: per scenario its simulated seconds and the simulated-to-wall ratio at
each job count, then each job count's total wall time and the speed-up over the first.
Figures only; nothing is asserted.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path

TARGET_JOBS2_RTF = 80  # issue 16: the library with --jobs 2 (docs/speed.md §8)


def library() -> list[Path]:
    from scenarios.library import library_files

    return library_files()


def bench_scenarios(files: Sequence[Path], jobs: Sequence[int] = (1, 2)) -> dict[int, dict]:
    """{jobs: {"wall_s": total, "results": [ScenarioResult in file order]}}, no report written."""
    from scenarios import load_scenario

    from .scenario_jobs import fly_all

    logging.getLogger().setLevel(logging.ERROR)  # the flights' warnings (an injected failure) are not figures
    loaded = [load_scenario(f) for f in files]
    out = {}
    for n in jobs:
        t0 = time.perf_counter()
        outcomes = fly_all(loaded, jobs=n)
        out[n] = {"wall_s": time.perf_counter() - t0, "results": [o.result for o in outcomes]}
    return out


def print_scenarios(jobs: Sequence[int] = (1, 2), files: Sequence[Path] | None = None) -> None:
    files = library() if files is None else list(files)
    jobs = [j for j in jobs if j >= 1] or [1]
    print(
        f"scenario library: {len(files)} files in {files[0].parent if files else '-'} "
        f"(lockstep, as fast as possible; {os.cpu_count()} CPUs)"
    )
    if not files:
        return
    runs = bench_scenarios(files, jobs)
    first = runs[jobs[0]]["results"]
    width = max(len("scenario"), *(len(r.name) for r in first))
    print(f"  {'scenario':<{width}}  result   sim s" + "".join(f"  jobs {n}: wall s  x real" for n in jobs))
    for k, r in enumerate(first):
        cells = "".join(
            f"  {runs[n]['results'][k].wall_time_s:13.2f}  {_ratio(runs[n]['results'][k]):6.1f}" for n in jobs
        )
        print(f"  {r.name:<{width}}  {'pass' if r.passed else 'FAIL':<6} {r.sim_time_s:7.1f}{cells}")
    sim_total = sum(r.sim_time_s for r in first)
    base = runs[jobs[0]]["wall_s"]
    for n in jobs:
        wall = runs[n]["wall_s"]
        print(
            f"  jobs {n}: {sim_total:.1f} s simulated in {wall:.2f} s wall = {sim_total / wall:.1f}x real time"
            + (f", speed-up {base / wall:.2f}x over jobs {jobs[0]}" if n != jobs[0] else "")
        )
    if 2 in runs:
        rtf = sim_total / runs[2]["wall_s"]
        verdict = "met" if rtf >= TARGET_JOBS2_RTF else "NOT met"
        print(f"  target >= {TARGET_JOBS2_RTF}x real time with jobs 2: {verdict}")


def _ratio(r) -> float:
    return r.sim_time_s / r.wall_time_s if r.wall_time_s > 0 else float("nan")
