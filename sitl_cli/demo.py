"""A physics demo for `sitl run` until the autopilot lands: hover, then cut the motors."""

from __future__ import annotations

import math
import time

from sitl import Airframe, Environment, Simulation


def run_demo(airframe: str = "x500", speed: float = 1.0, hover_s: float = 3.0, print_hz: float = 4.0) -> None:
    af = Airframe.load(airframe)
    sim = Simulation(af, Environment(), position_ned=(0, 0, -10), rotor_speeds=[af.hover_speed_rad_s] * 4)
    print(f"{af.name}: {af.mass_kg} kg, hover command {af.hover_command:.3f} "
          f"({af.hover_thrust_fraction:.0%} of full thrust); hover {hover_s:g} s at 10 m, then motors off")
    every = round(1000 / print_hz)
    start = time.monotonic()
    k = 0
    while True:
        t = sim.t_us * 1e-6
        cmds = [af.hover_command] * 4 if t < hover_s else [math.nan] * 4
        sim.step(cmds)
        k += 1
        s = sim.vehicle.state
        if k % every == 0:
            r, p, y = (math.degrees(a) for a in s.euler)
            print(f"t={s.t_s:6.2f} s  pos_ned=({s.position_ned[0]:6.2f}, {s.position_ned[1]:6.2f}, "
                  f"{s.position_ned[2]:7.3f}) m  vel_d={s.velocity_ned[2]:6.2f} m/s  "
                  f"rpy=({r:5.1f}, {p:5.1f}, {y:5.1f}) deg  rotors={s.rotor_speeds[0]:6.1f} rad/s  "
                  f"{'on ground' if s.on_ground else 'airborne'}")
        if t > hover_s and s.on_ground and s.rotor_speeds[0] < 1.0:
            c = sim.vehicle.contact
            print(f"touched down at {c.last_impact_speed_m_s:.2f} m/s{' (crash)' if c.crashed else ''}; demo done")
            return
        if speed > 0:
            lag = s.t_s / speed - (time.monotonic() - start)
            if lag > 0.002:
                time.sleep(lag)
