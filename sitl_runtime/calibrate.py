"""What one vehicle of a run costs: the figure `--instances` picks its processes by
(sitl_runtime.processes.process_count, docs/speed.md §6).

A calibration vehicle, built as the run's (airframe, estimator, noise, signing) but on ephemeral
ports, sending its telemetry to a local sink socket that is never read and writing no logs, flies
WARMUP_S of simulated time and then MEASURE_S as fast as possible on the run loop; the CPU time
of the second stretch per simulated second is the cost. It idles on the ground, as every vehicle
of a run does at its start; PROCESS_LOAD leaves room for flying.
"""

from __future__ import annotations

import dataclasses
import socket
import time

from sitl.clock import Pacer
from sitl.loop import run_loop

from .builtin import BuiltinPart, build_vehicle
from .options import RunOptions

WARMUP_S = 0.5  # simulated seconds before the measurement (the first ticks build caches)
MEASURE_S = 1.0  # simulated seconds measured


def vehicle_cost(opts: RunOptions, warmup_s: float = WARMUP_S, measure_s: float = MEASURE_S) -> float:
    """CPU seconds one vehicle of opts costs per simulated second (physics, autopilot, MAVLink)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        addr = sink.getsockname()
        calib = dataclasses.replace(
            opts,
            instances=1,
            speed=None,
            bind="127.0.0.1",
            gcs_bind_port=0,
            api_bind_port=0,
            gcs=addr,
            api=addr,
            log_dir=None,
            state_dir=None,
            ulog_dir=None,
            duration_s=None,
        )
        vehicle = build_vehicle(calib, 0)
        try:
            part = BuiltinPart([vehicle], Pacer(None))
            part.stop_at(round(warmup_s * 1e6))
            run_loop([part])
            t0_us, cpu0 = part.t_us, time.process_time()
            part.stop_at(t0_us + round(measure_s * 1e6))
            run_loop([part])
            cpu = time.process_time() - cpu0
            sim_s = (part.t_us - t0_us) * 1e-6
        finally:
            vehicle.close()
    return cpu / sim_s if sim_s > 0 else 0.0
