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
    """Physics steps per second at 1 kHz, every model on (wind, turbulence, drag, sensors), and the
    steps per second of an uncompiled minimal RK4 quadrotor timed in the same run (docs/speed.md §3).

    The full figure runs Simulation.advance as a flight does with no firmware attached: the
    physics, the 100 Hz air update and the IMU, magnetometer and barometer samples run compiled,
    one call from one GPS sample to the next (flight_kernel.run); every sample still becomes its
    record (readings.py) in Python, and the GPS is Python. sim.step per tick and the rigid body
    alone are printed beside it."""
    af = Airframe.load(airframe)
    n = af.num_rotors
    results: dict[str, float] = {}
    speeds = af.hover_speeds_rad_s  # hover: each rotor at its own hover speed
    cmds = [af.command_for_speed(w) for w in speeds]
    steps = round(seconds * 1000)

    def sim() -> Simulation:
        s = Simulation(af, _windy(), SensorConfig(), seed=1, position_ned=(0, 0, -50), rotor_speeds=speeds)
        s.commands = list(cmds)
        return s

    s = sim()
    s.advance(0.1)  # warm: the first sample of every sensor
    t0 = time.perf_counter()
    s.advance(seconds)
    results["full_steps_per_s"] = steps / (time.perf_counter() - t0)
    s, readings = sim(), 0
    t0 = time.perf_counter()
    for _ in range(steps):
        readings += len(s.step(cmds))
    results["full_per_tick_steps_per_s"] = steps / (time.perf_counter() - t0)
    veh = Vehicle(af, Environment(), position_ned=(0, 0, -50), rotor_speeds=speeds)
    t0 = time.perf_counter()
    for _ in range(steps):
        veh.step(0.001, cmds)
    results["rigid_body_only_steps_per_s"] = steps / (time.perf_counter() - t0)
    veh = Vehicle(af, Environment(), position_ned=(0, 0, -50), rotor_speeds=speeds)
    t0 = time.perf_counter()
    veh.step_many(0.001, cmds, steps)
    results["rigid_body_batched_steps_per_s"] = steps / (time.perf_counter() - t0)
    minimal_steps = max(1000, steps // 4)
    t0 = time.perf_counter()
    _minimal_rk4_quad(af, minimal_steps)
    results["minimal_rk4_steps_per_s"] = minimal_steps / (time.perf_counter() - t0)
    results["rotors"] = n
    results["sensor_readings"] = readings
    return results


def _minimal_rk4_quad(af: Airframe, steps: int, dt: float = 0.001) -> list[float]:
    """The yardstick: a minimal quadrotor in plain Python (thrust, moments, rigid body, RK4; no
    motor lag, drag, wind or ground), the rotors held at af's hover speeds."""
    m, g, kf = af.mass_kg, 9.80665, af.thrust_coefficient_n_s2_rad2
    ixx, iyy, izz = (af.inertia_kg_m2[i][i] for i in range(3))
    mx, my, mz = af.moment_matrix
    w2 = [w * w for w in af.hover_speeds_rad_s]
    thrust = kf * sum(w2)
    tx, ty, tz = (sum(c * s for c, s in zip(row, w2)) for row in (mx, my, mz))

    def f(x: list[float]) -> list[float]:
        _, _, _, vn, ve, vd, qw, qx, qy, qz, p, q, r = x
        an = -2.0 * (qx * qz + qw * qy) * thrust / m  # R (0, 0, -T) / m + g
        ae = -2.0 * (qy * qz - qw * qx) * thrust / m
        ad = -(1.0 - 2.0 * (qx * qx + qy * qy)) * thrust / m + g
        return [
            vn, ve, vd, an, ae, ad,
            0.5 * (-qx * p - qy * q - qz * r),
            0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p),
            0.5 * (qw * r + qx * q - qy * p),
            (tx - (izz - iyy) * q * r) / ixx,
            (ty - (ixx - izz) * r * p) / iyy,
            (tz - (iyy - ixx) * p * q) / izz,
        ]  # fmt: skip

    x = [0.0, 0.0, -50.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for _ in range(steps):
        k1 = f(x)
        k2 = f([a + 0.5 * dt * b for a, b in zip(x, k1)])
        k3 = f([a + 0.5 * dt * b for a, b in zip(x, k2)])
        k4 = f([a + dt * b for a, b in zip(x, k3)])
        x = [a + dt / 6.0 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        nq = math.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
        x[6:10] = [v / nq for v in x[6:10]]
    return x


PHYSICS_TARGET_STEPS_PER_S = 500_000
PHYSICS_TARGET_RATIO = 5.0


def print_physics(seconds: float, airframe: str = "x500") -> None:
    r = bench_physics(seconds, airframe)
    full, minimal = r["full_steps_per_s"], r["minimal_rk4_steps_per_s"]
    from sitl import jit

    print(
        f"physics 1 kHz, {airframe} ({r['rotors']:.0f} rotors), wind 5 m/s + moderate turbulence + gust, drag, "
        "IMU/mag/baro/GPS with noise" + (":" if jit.ENABLED else " (UNCOMPILED: SITL_JIT=0):")
    )
    print(
        f"  {full:,.0f} steps/s  = {full / 1000:.1f}x real time  ({1e6 / full:.2f} us/step, {seconds:g} s simulated "
        "with Simulation.advance: physics, air, IMU, mag and baro compiled, one call per GPS sample; "
        "every reading made as its Python record)"
    )
    per_tick = r["full_per_tick_steps_per_s"]
    print(
        f"  sim.step per tick: {per_tick:,.0f} steps/s ({1e6 / per_tick:.2f} us/step, "
        f"{r['sensor_readings']:.0f} sensor readings)"
    )
    rb, rbb = r["rigid_body_only_steps_per_s"], r["rigid_body_batched_steps_per_s"]
    print(
        f"  rigid body + motors only: {rb:,.0f} steps/s per Vehicle.step ({1e6 / rb:.2f} us/step), {rbb:,.0f} batched"
    )
    print(f"  minimal uncompiled RK4 quadrotor, same run: {minimal:,.0f} steps/s ({1e6 / minimal:.1f} us/step)")
    ratio = full / minimal
    met = full >= PHYSICS_TARGET_STEPS_PER_S
    print(f"  target >= {PHYSICS_TARGET_STEPS_PER_S:,} steps/s: {'met' if met else 'NOT met'}")
    met = ratio >= PHYSICS_TARGET_RATIO
    print(
        f"  ratio to the minimal RK4: {ratio:.1f}x; target >= {PHYSICS_TARGET_RATIO:g}x: {'met' if met else 'NOT met'}"
    )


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
