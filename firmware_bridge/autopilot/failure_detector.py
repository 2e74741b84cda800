"""Motor failure detection from ESC telemetry, as PX4's FailureDetector::updateMotorStatus.

PX4 flags motor i when, armed, its command is above FD_ACT_MOT_THR (enough to judge) while
its ESC reports far less than that command asks for, continuously for FD_ACT_MOT_TOUT ms
(FD_ACT_EN enables the actuator check, FD_ESCS_EN the use of ESC telemetry). PX4 compares the
ESC's current with FD_ACT_MOT_C2T amps per unit of command; the simulated ESC reports rotor
speed instead, so here the response is the speed: motor i is "far below" when its measured
speed is under RESPONSE_RATIO of the speed its command asks for, w_min + u (w_max - w_min)
(the motor mapping of sitl.airframe). The ratio leaves room for battery sag (which lowers the
top speed by tens of percent at most) and for the motor lag (tens of ms, well inside the
100 ms default timeout).

Departures from PX4, on purpose: the check runs only while armed and airborne (on the ground
a motor at idle is below any useful threshold anyway), and a flagged motor stays flagged until
disarm, since the allocator then stops it (NaN) and it can no longer be judged (PX4 would clear
the flag and the allocator would take the motor back, then remove it again).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

RESPONSE_RATIO = 0.5  # measured / commanded speed below this counts as no response
MOTOR_CHECK_PARAMS = ("FD_ACT_EN", "FD_ESCS_EN", "FD_ACT_MOT_THR", "FD_ACT_MOT_TOUT")  # what MotorCheckConfig reads


@dataclass(frozen=True)
class MotorCheckConfig:
    """The FD_* parameters the motor check reads, in SI units."""

    enabled: bool  # FD_ACT_EN and FD_ESCS_EN
    command_threshold: float  # FD_ACT_MOT_THR: commands at or below this are not judged
    timeout_us: int  # FD_ACT_MOT_TOUT

    @classmethod
    def from_params(cls, param: Callable[[str], float]) -> MotorCheckConfig:
        return cls(
            int(param("FD_ACT_EN")) == 1 and int(param("FD_ESCS_EN")) == 1,
            float(param("FD_ACT_MOT_THR")),
            round(param("FD_ACT_MOT_TOUT")) * 1000,
        )


class MotorFailureDetector:
    """Commanded-versus-measured motor speed -> the motors (0-based) that have failed."""

    def __init__(self, num_motors: int, speed_min_rad_s: float, speed_max_rad_s: float):
        self.num_motors = num_motors
        self._w_min = speed_min_rad_s
        self._span = speed_max_rad_s - speed_min_rad_s
        self._since_us: list[int | None] = [None] * num_motors  # when the response was first too low
        self.failed: tuple[int, ...] = ()

    def reset(self) -> None:
        """Forget every failure and timer (at disarm)."""
        self._since_us = [None] * self.num_motors
        self.failed = ()

    def update(
        self,
        t_us: int,
        rotor_speeds_rad_s: Sequence[float],
        commands: Sequence[float],
        config: MotorCheckConfig,
        airborne: bool,
    ) -> tuple[int, ...]:
        """One ESC reading against the commands the motors were driven with; returns the motors
        newly flagged by this reading (usually none)."""
        if not config.enabled or not airborne:
            self._since_us = [None] * self.num_motors
            return ()
        new = []
        since = self._since_us
        for i in range(min(self.num_motors, len(rotor_speeds_rad_s), len(commands))):
            if i in self.failed:
                continue
            u = commands[i]
            expected = self._w_min + u * self._span if u == u else 0.0
            low = u == u and u > config.command_threshold and rotor_speeds_rad_s[i] < RESPONSE_RATIO * expected
            if not low:
                since[i] = None
                continue
            since_us = since[i]
            if since_us is None:
                since[i] = since_us = t_us
            if t_us - since_us >= config.timeout_us:
                new.append(i)
        if new:
            self.failed = tuple(sorted((*self.failed, *new)))
        return tuple(new)
