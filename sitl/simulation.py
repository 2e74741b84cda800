"""One vehicle, its sensors and the simulated clock: the fixed pipeline of a physics tick.

Per tick (1 kHz by default): sensors sample the state at t (when due) -> the motors
take the held commands -> RK4 to t + dt -> ground contact. Sensor and control rates
must be an integer number of physics ticks, so a 250 Hz IMU on a 1 kHz loop is exact.
Nothing here reads wall time: real time, speed factors and lockstep are drivers of
this same step (the run loop).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from .airframe import Airframe
from .environment import Environment
from .firmware import Firmware
from .noise import RunRandom
from .sensors import BatteryReading, Reading, SensorConfig, SensorSuite, Truth
from .vehicle import Vehicle

BATTERY_PERIOD_US = 100_000  # battery status at 10 Hz, as PX4's battery_status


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
        **initial_state: Any,  # Vehicle's keyword arguments (position_ned, euler, ...)
    ) -> None:
        self.environment = environment if environment is not None else Environment()
        self.random = RunRandom(seed)
        self.physics_dt_us = round(1e6 / physics_rate_hz)
        if self.physics_dt_us <= 0 or abs(self.physics_dt_us * physics_rate_hz - 1e6) > 1e-3:
            raise ValueError(f"physics_rate_hz {physics_rate_hz} must divide one second into whole microseconds")
        self.physics_dt_s = self.physics_dt_us * 1e-6
        self.vehicle = Vehicle(airframe, self.environment, random=self.random, **initial_state)
        self.sensors = SensorSuite(
            sensors if sensors is not None else SensorConfig(),
            self.environment.home,
            self.environment.magnetic,
            self.random,
            self.physics_dt_us,
        )
        self.commands: list[float] = [math.nan] * airframe.num_rotors  # stopped until commanded
        self.firmware: Firmware | None = None
        self._control_period_us = 0
        self._pending: list[Reading] = []
        self._crashes_told = 0  # vehicle.crashes handed to the firmware so far

    def attach(self, firmware: Firmware, control_rate_hz: float = 250.0) -> None:
        """Let firmware fly: it is ticked every control period with the readings since the last,
        ESC telemetry (each rotor's speed, for its motor failure detector) and the world's
        crash reports (sensors.CrashReading) among them."""
        self._control_period_us = ticks_per(control_rate_hz, self.physics_dt_us, "control rate") * self.physics_dt_us
        self.firmware = firmware
        vehicle = self.vehicle
        self.sensors.attach_esc(lambda: vehicle.packed_state[13:])  # the rotor speeds, with no VehicleState built
        self._pending = []
        self._crashes_told = len(vehicle.crashes)

    @property
    def t_us(self) -> int:
        return self.vehicle.t_us

    def truth(self) -> Truth:
        v = self.vehicle
        x = v.packed_state  # the layout VehicleState slices (dynamics.py)
        # slices of the packed state have the fields' lengths
        return Truth(v.t_us, x[0:3], x[3:6], x[6:10], x[10:13], v.specific_force_frd())  # type: ignore[arg-type]

    def step(self, commands: Sequence[float] | None = None) -> list[Reading]:
        """One physics tick. Returns the sensor readings taken at its start (often none).

        With firmware attached, a control tick at time t hands it the readings up to and
        including t; the commands it returns drive the motors from t on.
        """
        if commands is not None:
            self.commands = list(commands)
        readings = self._sample_and_control(self.vehicle.t_us)
        self.vehicle.step(self.physics_dt_s, self.commands)
        return readings

    def _sample_and_control(self, t: int) -> list[Reading]:
        """What a tick at t does before its physics: the sensors due sample the state at t and,
        on a control tick, the firmware gets the readings since the last and sets the commands."""
        sensors = self.sensors
        if t >= sensors.next_due_us:  # from the packed state: no Truth record built (docs/speed.md §5)
            readings = sensors.sample_vehicle(t, self.vehicle.packed_state, self.vehicle.specific_force_frd)
        else:
            readings = []
        fw = self.firmware
        if fw is not None:
            if readings:
                self._pending.extend(readings)
            if t % self._control_period_us == 0:
                battery = self.vehicle.battery
                if battery is not None and t % BATTERY_PERIOD_US == 0:
                    self._pending.append(BatteryReading(t, battery.voltage_v, battery.current_a, battery.consumed_mah))
                crashes = self.vehicle.crashes
                if len(crashes) > self._crashes_told:  # a crash since the last tick (docs/battery.md §3)
                    self._pending.extend(crashes[self._crashes_told :])
                    self._crashes_told = len(crashes)
                out = fw.tick(t, self._pending, self.truth)
                self._pending = []
                if out is not None:
                    self.commands = list(out)
        return readings

    def advance(self, duration_s: float) -> None:
        """Run the attached firmware and the physics for duration_s of simulated time: the same
        ticks as as many step() calls, with the physics, the air and the IMU, magnetometer and
        barometer from one GPS or ESC event or control tick to the next in one compiled call
        (Vehicle.step_many with the suite's kernel array; docs/speed.md §3, §5)."""
        vehicle, sensors = self.vehicle, self.sensors
        end = vehicle.t_us + round(duration_s * 1e6)
        physics_steps, dt_us, kernel = vehicle.step_many, self.physics_dt_us, sensors.kernel
        while vehicle.t_us < end:
            t = vehicle.t_us
            period = self._control_period_us if self.firmware is not None else 0
            if t >= sensors.next_due_us or (period and t % period == 0):
                self._sample_and_control(t)
            # The ticks after t up to the next GPS or ESC event, control tick or the end run no
            # Python sensor and no control: their physics and other samples join t's in one call.
            until = min(sensors.next_python_us, end)
            if period:
                until = min(until, (t // period + 1) * period)
            physics_steps(self.physics_dt_s, self.commands, max(1, -(-(until - t) // dt_us)), kernel)
            readings = sensors.take_kernel(vehicle.t_us)
            if readings and self.firmware is not None:
                self._pending.extend(readings)
