"""The one interface between the world and whatever flies the vehicle.

The simulator calls `tick` every control period (250 Hz by default, an integer number
of physics steps) with the sensor readings taken since the previous tick. The firmware
returns one normalized command per motor (PX4 motor order, [0, 1], NaN = stopped; see
airframe.py for the mapping), or None to keep the previous ones. `truth` returns the
true state for firmware that wants ground truth (a test setting, or a bridge that
forwards it, like PX4's HIL_STATE_QUATERNION); flight code must fly on the readings.
The built-in autopilot and the bridges to real PX4 and ArduPilot all implement this.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

from .sensors import Reading, Truth


class Firmware(Protocol):
    def tick(self, t_us: int, readings: Sequence[Reading], truth: Callable[[], Truth]) -> Sequence[float] | None: ...
