"""Failures injected into the simulated world: a sensor off or stuck, motors failed off.

One mechanism for every way in: `--inject WHAT:FAULT@S` on the command line (a schedule on
the simulated clock, for the firmware bridges), a scenario's failure steps and
MAV_CMD_INJECT_FAILURE on the built-in autopilot (firmware_bridge/inject_failure.py) all
end in set_sensor_fault / set_motors_failed. Motors are numbered 0-based here, in our rotor
order.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .airframe import MAX_ROTORS

if TYPE_CHECKING:
    from .simulation import Simulation  # a type only: importing it loads the compiled physics

log = logging.getLogger(__name__)

INJECT_SENSORS = ("gyro", "accel", "imu", "mag", "baro", "gps")
INJECT_FAULTS = {"ok": None, "off": "off", "stuck": "stuck"}


def set_sensor_fault(sim: Simulation, sensor: str, fault: str | None) -> None:
    """Sensor `sensor` (gyro, accel, imu, mag, baro, gps) healthy (None), "off" or "stuck"."""
    sim.sensors.set_fault(sensor, fault)


def set_motors_failed(sim: Simulation, motors: Sequence[int], failed: bool) -> None:
    """Motors (0-based, our rotor order) failed off (their thrust gone) or restored."""
    for i in motors:
        sim.vehicle.motor_failed[i] = failed


@dataclass(frozen=True)
class Injection:
    """A failure at t_us of simulated time: a sensor ok/off/stuck, or motors (0-based) failed off / ok.

    The same effects as MAV_CMD_INJECT_FAILURE on the built-in autopilot.
    """

    t_us: int
    target: str  # a sensor of INJECT_SENSORS, or "motor"
    fault: str | None  # None (healthy again), "off", "stuck"
    motors: tuple[int, ...] = ()

    def apply(self, sim: Simulation) -> None:
        if self.target == "motor":
            set_motors_failed(sim, self.motors, self.fault == "off")
            log.info(
                "t = %.3f s: motor(s) %s %s",
                sim.t_us * 1e-6,
                ",".join(str(i + 1) for i in self.motors),
                "failed" if self.fault == "off" else "restored",
            )
        else:
            set_sensor_fault(sim, self.target, self.fault)


def parse_injection(text: str, motor_count: int = MAX_ROTORS) -> Injection:
    """`WHAT:FAULT[@SECONDS]`, e.g. `gps:off@30`, `mag:stuck@10`, `motor2:off@20`, `gps:ok@40`.

    WHAT is gyro, accel, imu (both), mag, baro, gps, motor (all) or motorN (1-based, up to
    motor_count: the airframe's rotors; the default, the most any airframe has, checks only the
    syntax before an airframe is loaded);
    FAULT is off, stuck (sensors only) or ok; SECONDS (default 0) is simulated time since
    the vehicle (re)started. Raises ValueError with the reason.
    """
    spec = text.strip()
    head, _, when = spec.partition("@")
    what, sep, fault = head.partition(":")
    what, fault = what.strip().lower(), fault.strip().lower()
    if not sep or fault not in INJECT_FAULTS:
        raise ValueError(f"--inject {text!r}: expected WHAT:FAULT[@SECONDS] with FAULT off, stuck or ok")
    try:
        t_s = float(when) if when.strip() else 0.0
    except ValueError:
        t_s = math.nan
    if not (math.isfinite(t_s) and t_s >= 0):
        raise ValueError(f"--inject {text!r}: the time after @ must be seconds >= 0")
    t_us = round(t_s * 1e6)
    if what in INJECT_SENSORS:
        return Injection(t_us, what, INJECT_FAULTS[fault])
    if what.startswith("motor"):
        if fault == "stuck":
            raise ValueError(f"--inject {text!r}: motors can only be off or ok")
        number = what[5:]
        if not number:
            motors = tuple(range(motor_count))
        elif number.isdigit() and 1 <= int(number) <= motor_count:
            motors = (int(number) - 1,)
        else:
            raise ValueError(f"--inject {text!r}: no motor {number!r} (1..{motor_count})")
        return Injection(t_us, "motor", INJECT_FAULTS[fault], motors)
    raise ValueError(
        f"--inject {text!r}: unknown {what!r}; expected one of {', '.join(INJECT_SENSORS)}, "
        f"motor, motor1..motor{motor_count}"
    )


class FaultSchedule:
    """Injections applied when the simulated clock reaches them; restart() rewinds it for a new world."""

    def __init__(self, injections: Sequence[Injection] = ()):
        self.injections = sorted(injections, key=lambda j: j.t_us)
        self._next = 0

    def restart(self) -> None:
        self._next = 0

    def apply_due(self, sim: Simulation) -> None:
        """Apply every injection due at or before sim.t_us (call it once per step)."""
        inj = self.injections
        while self._next < len(inj) and inj[self._next].t_us <= sim.t_us:
            inj[self._next].apply(sim)
            self._next += 1
