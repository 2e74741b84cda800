"""Benchmarks that print figures (never timed assertions)."""

from __future__ import annotations

import math
import time

from sitl import Airframe, Environment, Gust, SensorConfig, Simulation, Vehicle, WindConfig


def _windy() -> Environment:
    return Environment(wind=WindConfig(steady_ned_m_s=(5.0, 2.0, 0.0), turbulence="moderate",
                                       gusts=(Gust(1.0, 2.0, (3.0, 0.0, 0.0)),)))


def bench_physics(seconds: float = 20.0, airframe: str = "x500") -> dict[str, float]:
    """Physics steps per second at 1 kHz, every model on (wind, turbulence, drag, sensors)."""
    af = Airframe.load(airframe)
    results = {}
    sim = Simulation(af, _windy(), SensorConfig(), seed=1, position_ned=(0, 0, -50),
                     rotor_speeds=[af.hover_speed_rad_s] * 4)
    n = round(seconds * 1000)
    cmds = [af.hover_command] * 4
    readings = 0
    t0 = time.perf_counter()
    for _ in range(n):
        readings += len(sim.step(cmds))
    wall = time.perf_counter() - t0
    results["full_steps_per_s"] = n / wall
    veh = Vehicle(af, Environment(), position_ned=(0, 0, -50), rotor_speeds=[af.hover_speed_rad_s] * 4)
    t0 = time.perf_counter()
    for _ in range(n):
        veh.step(0.001, cmds)
    results["rigid_body_only_steps_per_s"] = n / (time.perf_counter() - t0)
    results["sensor_readings"] = readings
    return results


def print_physics(seconds: float) -> None:
    r = bench_physics(seconds)
    full = r["full_steps_per_s"]
    print(f"physics 1 kHz, x500, wind 5 m/s + moderate turbulence + gust, drag, IMU/mag/baro/GPS with noise:")
    print(f"  {full:,.0f} steps/s  = {full / 1000:.1f}x real time  ({1e6 / full:.1f} us/step, "
          f"{seconds:g} s simulated, {r['sensor_readings']:.0f} sensor readings)")
    rb = r["rigid_body_only_steps_per_s"]
    print(f"  rigid body + motors only: {rb:,.0f} steps/s = {rb / 1000:.1f}x real time ({1e6 / rb:.1f} us/step)")
    target = 50_000
    print(f"  target >= {target:,} steps/s: {'met' if full >= target else 'NOT met'}")
