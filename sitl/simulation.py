"""One vehicle, its sensors and the simulated clock: the fixed pipeline of a physics tick.

Per tick (1 kHz by default): sensors sample the state at t (when due) -> the motors
take the held commands -> RK4 to t + dt -> ground contact. Sensor and control rates
must be an integer number of physics ticks, so a 250 Hz IMU on a 1 kHz loop is exact.
Nothing here reads wall time: real time, speed factors and lockstep are drivers of
this same step (the run loop).
"""

from __future__ import annotations

import math
from typing import Sequence

from .airframe import Airframe
from .environment import Environment
from .noise import RunRandom
from .sensors import Reading, SensorConfig, SensorSuite, Truth
from .vehicle import Vehicle


def ticks_per(rate_hz: float, physics_dt_us: int, what: str = "rate") -> int:
    """Physics ticks per period of rate_hz; raise unless it is a whole number."""
    period_us = 1e6 / rate_hz
    n = round(period_us / physics_dt_us)
    if n < 1 or abs(n * physics_dt_us - period_us) > 1e-6:
        raise ValueError(f"{what} {rate_hz} Hz is not a whole number of {physics_dt_us} us physics steps")
    return n


class Simulation:
    """A vehicle and its sensors stepped on one integer-microsecond clock."""

    def __init__(
        self,
        airframe: Airframe,
        environment: Environment | None = None,
        sensors: SensorConfig | None = None,
        *,
        seed: int = 0,
        physics_rate_hz: float = 1000.0,
        **initial_state,
    ):
        self.environment = environment if environment is not None else Environment()
        self.random = RunRandom(seed)
        self.physics_dt_us = round(1e6 / physics_rate_hz)
        if self.physics_dt_us <= 0 or abs(self.physics_dt_us * physics_rate_hz - 1e6) > 1e-3:
            raise ValueError(f"physics_rate_hz {physics_rate_hz} must divide one second into whole microseconds")
        self.physics_dt_s = self.physics_dt_us * 1e-6
        self.vehicle = Vehicle(airframe, self.environment, random=self.random, **initial_state)
        self.sensors = SensorSuite(sensors if sensors is not None else SensorConfig(),
                                   self.environment.home, self.environment.magnetic,
                                   self.random, self.physics_dt_us)
        self.commands: list[float] = [math.nan] * 4

    @property
    def t_us(self) -> int:
        return self.vehicle.t_us

    def truth(self) -> Truth:
        v = self.vehicle
        s = v.state
        return Truth(s.t_us, s.position_ned, s.velocity_ned, s.quaternion, s.rate_frd, v.specific_force_frd())

    def step(self, commands: Sequence[float] | None = None) -> list[Reading]:
        """One physics tick. Returns the sensor readings taken at its start (often none)."""
        if commands is not None:
            self.commands = list(commands)
        t = self.vehicle.t_us
        readings = self.sensors.sample(t, self.truth) if t >= self.sensors.next_due_us else []
        self.vehicle.step(self.physics_dt_s, self.commands)
        return readings
