"""Benchmarks that print figures (never timed assertions)."""

from __future__ import annotations

import math
import time

from sitl import Airframe, Environment, Gust, SensorConfig, Simulation, Vehicle, WindConfig


def _windy() -> Environment:
    return Environment(
        wind=WindConfig(steady_ned_m_s=(5.0, 2.0, 0.0), turbulence="moderate", gusts=(Gust(1.0, 2.0, (3.0, 0.0, 0.0)),))
    )


def bench_physics(seconds: float = 20.0, airframe: str = "x500") -> dict[str, float]:
    """Physics steps per second at 1 kHz, every model on (wind, turbulence, drag, sensors)."""
    af = Airframe.load(airframe)
    n = af.num_rotors
    results = {}
    speeds = af.hover_speeds_rad_s  # hover: each rotor at its own hover speed
    cmds = [af.command_for_speed(w) for w in speeds]
    sim = Simulation(af, _windy(), SensorConfig(), seed=1, position_ned=(0, 0, -50), rotor_speeds=speeds)
    steps = round(seconds * 1000)
    readings = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        readings += len(sim.step(cmds))
    wall = time.perf_counter() - t0
    results["full_steps_per_s"] = steps / wall
    veh = Vehicle(af, Environment(), position_ned=(0, 0, -50), rotor_speeds=speeds)
    t0 = time.perf_counter()
    for _ in range(steps):
        veh.step(0.001, cmds)
    results["rigid_body_only_steps_per_s"] = steps / (time.perf_counter() - t0)
    results["rotors"] = n
    results["sensor_readings"] = readings
    return results


def print_physics(seconds: float, airframe: str = "x500") -> None:
    r = bench_physics(seconds, airframe)
    full = r["full_steps_per_s"]
    print(
        f"physics 1 kHz, {airframe} ({r['rotors']:.0f} rotors), wind 5 m/s + moderate turbulence + gust, drag, "
        "IMU/mag/baro/GPS with noise:"
    )
    print(
        f"  {full:,.0f} steps/s  = {full / 1000:.1f}x real time  ({1e6 / full:.1f} us/step, "
        f"{seconds:g} s simulated, {r['sensor_readings']:.0f} sensor readings)"
    )
    rb = r["rigid_body_only_steps_per_s"]
    print(f"  rigid body + motors only: {rb:,.0f} steps/s = {rb / 1000:.1f}x real time ({1e6 / rb:.1f} us/step)")
    target = 50_000
    print(f"  target >= {target:,} steps/s: {'met' if full >= target else 'NOT met'}")


def bench_flight(seed: int = 1) -> dict[str, float]:
    """Takeoff, a 4-point mission and landing, in lockstep as fast as possible, full stack."""
    from firmware_bridge.autopilot.mission import MissionItem
    from sitl.geodesy import ned_to_geodetic
    from sitl_runtime.builtin import build_flight
    from sitl_runtime.options import RunOptions

    # the built-in vehicle of `sitl run` without its network side, on an ideal supply (as the
    # figure has always been measured: the pack's model is a few % of a step)
    sim, ap = build_flight(RunOptions(seed=seed), battery=None)
    env = sim.environment

    def item(seq: int, command: int, north: float, east: float, alt: float) -> MissionItem:
        lat, lon, _ = ned_to_geodetic(env.home, north, east, 0.0)
        return MissionItem.at(seq, command, lat, lon, alt)

    corners = [(40.0, 0.0), (40.0, 40.0), (0.0, 40.0), (0.0, 0.0)]
    items = [item(0, 22, 0.0, 0.0, 15.0)] + [item(i + 1, 16, n, e, 15.0) for i, (n, e) in enumerate(corners)]
    items.append(item(5, 21, 0.0, 0.0, 0.0))
    t0 = time.perf_counter()
    sim.advance(1.0)
    if not (ap.upload(items).ok and ap.arm().ok and ap.start_mission().ok):
        raise RuntimeError("bench flight: the vehicle refused the mission")
    while ap.armed and sim.t_us < 600_000_000:
        sim.advance(1.0)
    wall = time.perf_counter() - t0
    sim_s = sim.t_us * 1e-6
    return {
        "sim_s": sim_s,
        "wall_s": wall,
        "rtf": sim_s / wall,
        "landed": float(not ap.armed),
        "distance_home_m": math.dist(sim.vehicle.state.position_ned[:2], (0.0, 0.0)),
    }


def print_flight() -> None:
    r = bench_flight()
    print("flight: x500, takeoff to 15 m, 4-waypoint 40 m square, land; physics 1 kHz, control 250 Hz,")
    print("        sensors with noise, estimator, full PX4-style stack, lockstep as fast as possible:")
    print(
        f"  {r['sim_s']:.1f} s simulated in {r['wall_s']:.2f} s wall = {r['rtf']:.1f}x real time"
        f"  ({'landed and disarmed' if r['landed'] else 'DID NOT FINISH'}, {r['distance_home_m']:.2f} m from home)"
    )
    target = 100  # issue 16 (docs/speed.md §8)
    print(f"  target >= {target}x real time: {'met' if r['rtf'] >= target else 'NOT met'}")
