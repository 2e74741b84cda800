"""sitl_runtime.processes: `--instances` picks its processes by the measured cost of a vehicle."""

from __future__ import annotations

import pytest

from sitl_runtime.calibrate import vehicle_cost
from sitl_runtime.options import RunOptions
from sitl_runtime.processes import PROCESS_LOAD, process_count, processes_needed


def test_processes_follow_the_cost_and_stop_at_the_cores():
    cost = 0.01  # 1 % of a core per simulated second
    per_process = round(PROCESS_LOAD / cost)  # 60 vehicles at 1x
    assert processes_needed(per_process, 1.0, cost, cores=8) == 1
    assert processes_needed(per_process + 1, 1.0, cost, cores=8) == 2
    assert processes_needed(per_process, 2.0, cost, cores=8) == 2  # twice the speed, twice the work
    assert processes_needed(1000, 1.0, cost, cores=2) == 2  # at most one per core
    assert processes_needed(3, 100.0, cost, cores=8) == 3  # at most one per vehicle
    assert processes_needed(5, 1.0, 0.0, cores=8) == 1


def test_process_count_asks_the_measure_only_when_it_must():
    asked = []

    def measure(opts):
        asked.append(opts.instances)
        return 0.3

    assert process_count(RunOptions(instances=4, processes=3), measure) == 3
    assert process_count(RunOptions(instances=4, speed=None), measure) == 1  # one clock
    assert process_count(RunOptions(instances=1), measure) == 1
    assert asked == []
    cores = __import__("os").cpu_count() or 1
    assert process_count(RunOptions(instances=4), measure) == min(cores, 2)  # 4 x 0.3 = 1.2 cores
    assert asked == ([4] if cores > 1 else [])


@pytest.mark.timeout(60)
def test_a_vehicle_costs_cpu_time():
    """The real calibration: a vehicle flown on ephemeral ports costs something, far below a core."""
    cost = vehicle_cost(RunOptions(), warmup_s=0.1, measure_s=0.2)
    assert 0.0 < cost < 1.0
