"""`sitl bench campaign`: 40 short hover flights in-process, then on 1 and 2 local Dask
workers: flights per minute, the speed-up, cluster start-up, and the overhead per flight
(the cluster's wall time per flight and worker minus the flight's own in-process time)."""

from __future__ import annotations

import copy
import logging
import os
import statistics
import tempfile
import time
from pathlib import Path

import psutil

SHORT_HOVER = """
[metadata]
name = "bench_hover"
seed = 1
time_limit_s = 40

[environment.wind]
from_deg = 270.0

[[steps]]
action = "wait_ready"

[[steps]]
action = "arm"

[[steps]]
action = "takeoff"
alt_m = 3.0

[[steps]]
action = "wait_until"
condition = "altitude > 2.7"
timeout_s = 15

[[steps]]
action = "wait"
s = 6

[[expect]]
type = "max_tilt_deg"
value = 10
"""


def _busy_cpu_s() -> float:
    """CPU seconds the whole machine has spent busy."""
    t = psutil.cpu_times()
    return sum(t) - t.idle - getattr(t, "iowait", 0.0)


def _tree_cpu_s() -> float:
    """CPU seconds of this process and its children (the cluster's workers)."""
    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.Error:
            pass
    return total


def bench_campaign(flights: int = 40, workers: tuple[int, ...] = (1, 2)) -> dict:
    """Figures of the in-process flights and of each cluster size; 'others' is the CPUs
    other processes kept busy meanwhile (the noise on a shared machine)."""
    from scenarios.campaign import build_campaign
    from scenarios.campaign.engine import dask_client, fly_campaign, quiet_dask
    from scenarios.runner import run_scenario
    from scenarios.schema import scenario_from_data

    quiet_dask()
    logging.getLogger().setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "bench_hover.toml"
        file.write_text(SHORT_HOVER)
        runs = max(1, flights // 4)
        c = build_campaign(file, ["environment.wind.steady_m_s=0:3:1"], runs)
        out: dict = {"flights": len(c.flights), "load": os.getloadavg()[0]}
        t0, busy0, mine0 = time.perf_counter(), _busy_cpu_s(), _tree_cpu_s()
        own = []
        for f in c.flights:
            own.append(run_scenario(scenario_from_data(copy.deepcopy(f.data), str(file), file.parent)).wall_time_s)
        wall = time.perf_counter() - t0
        out["in_process"] = {
            "wall_s": wall,
            "flight_s": statistics.mean(own),
            "others": max(0.0, _busy_cpu_s() - busy0 - (_tree_cpu_s() - mine0)) / wall,
        }
        for n in workers:
            with dask_client(None, n) as (client, info):
                rows: list[dict] = []
                t1, busy0, mine0 = time.perf_counter(), _busy_cpu_s(), _tree_cpu_s()
                fly_campaign(client, c, c.flights, rows.append)
                wall = time.perf_counter() - t1
                others = max(0.0, _busy_cpu_s() - busy0 - (_tree_cpu_s() - mine0)) / wall  # >= 0: sampling jitter
            out[n] = {
                "startup_s": info.startup_s,
                "wall_s": wall,
                "rows": len(rows),
                "others": others,
                "worker_flight_s": statistics.mean(r["wall_time_s"] for r in rows),
            }
    return out


def print_campaign(flights: int = 40) -> None:
    r = bench_campaign(flights)
    n = r["flights"]
    own = r["in_process"]["flight_s"]
    print(f"campaign: {n} short hover flights (10 s simulated each), lockstep through the MAVLink path;")
    print(
        f"  {os.cpu_count()} CPUs, load average {r['load']:.2f} at the start; 'others' is how many CPUs other "
        f"processes kept busy meanwhile (the noise of a shared machine)"
    )
    print(
        f"  in-process, one by one: {60 * n / r['in_process']['wall_s']:6.1f} flights/min, "
        f"{own:.3f} s per flight (others {r['in_process']['others']:.2f} CPUs)"
    )
    fpm = {}
    for w in (1, 2):
        x = r[w]
        fpm[w] = 60 * n / x["wall_s"]
        per = x["wall_s"] * w / n
        print(
            f"  LocalCluster {w} worker{'s' if w > 1 else ' '}: {fpm[w]:6.1f} flights/min ({x['wall_s']:.2f} s for "
            f"{x['rows']} rows, others {x['others']:.2f} CPUs); cluster start-up {x['startup_s']:.2f} s"
        )
        print(
            f"      per flight and worker {per:.3f} s: overhead {per - own:+.3f} s over in-process, of which "
            f"scheduling {per - x['worker_flight_s']:+.3f} s (the flight took {x['worker_flight_s']:.3f} s "
            f"on its worker)"
        )
    speedup = fpm[2] / fpm[1]
    worst = max(r[w]["wall_s"] * w / n - own for w in (1, 2))
    print(
        f"  speed-up 2 workers / 1: {speedup:.2f}x (target >= 1.7x: {'met' if speedup >= 1.7 else 'NOT met'}); "
        f"overhead per flight < 0.5 s: {'met' if worst < 0.5 else 'NOT met'}"
    )
