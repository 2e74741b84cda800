"""HIL_ACTUATOR_CONTROLS -> our motor commands, and the checks that PX4 drives our motors.

PX4 sends controls[16]: motors scaled to [0, 1] from PWM_MAIN_MIN..MAX, servos to
[-1, 1], and all zeros while disarmed (docs/px4_bridge.md §8). Our mapping:

* disarmed (mode without MAV_MODE_FLAG_SAFETY_ARMED): every motor stopped (NaN), as
  gazebo-classic's zero_position_disarmed;
* armed: controls[k] -> our rotor mapping[k] (the identity: the exported CA_ROTORn_* are
  our rotors in our order, so PX4's motor k + 1 is our rotor k for any geometry),
  u = 0 is idle, not stopped: speed_min of the airframe (150 rad/s on the x500, PX4's
  SIM_GZ_EC_MIN), as gazebo-classic's zero_position_armed. Values are clamped to [0, 1];
  NaN stops that motor.

A firmware set up for another airframe gets one clear error each (logged once per
connection): nonzero outputs beyond our motor count (e.g. a hexa's PWM_MAIN_FUNC5, 6 on a quad),
motor outputs outside [0, 1] (a servo or reversible function on a motor output), or,
armed and flying, fewer motors driven than we have (one output held at exactly 0 for
MISSING_MOTOR_S while another is above MISSING_MOTOR_OTHER).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

from sitl import Airframe

log = logging.getLogger(__name__)
MAV_MODE_FLAG_SAFETY_ARMED = 128
EXTRA_OUTPUT_EPS = 1e-6  # |control| above this on an output we have no motor for
MISSING_MOTOR_S = 1.0  # of simulated time
MISSING_MOTOR_OTHER = 0.1  # normalized command that shows the motors are really spinning


def px4_motor_map(airframe: Airframe) -> tuple[int, ...]:
    """Our rotor driven by PX4's motor k + 1 (controls[k]): rotor k, for any geometry. The exported
    CA_ROTORn_* (`sitl airframe export NAME --px4`) are our rotors in our order, and PWM_MAIN_FUNCk
    is motor k; --inject motorN means PX4's motor N as well."""
    return tuple(range(airframe.num_rotors))


class ActuatorMapper:
    """Turns each HIL_ACTUATOR_CONTROLS into motor commands and checks the motor count."""

    def __init__(self, mapping: Sequence[int], airframe_name: str):
        self.mapping = tuple(mapping)
        self.airframe_name = airframe_name
        self.errors: list[str] = []  # each distinct error once (tests read it)
        self._missing_since_us: int | None = None
        self._kinds: set[str] = set()

    def commands(self, controls: Sequence[float], mode: int, t_us: int) -> list[float]:
        """Our motor commands (our rotor order, NaN = stopped) for one message received at t_us."""
        n = len(self.mapping)
        if not mode & MAV_MODE_FLAG_SAFETY_ARMED:
            self._missing_since_us = None
            return [math.nan] * n
        motors = [float(c) for c in controls[:n]]
        self._check(controls, motors, t_us)
        cmd = [math.nan] * n
        for i, u in zip(self.mapping, motors):
            cmd[i] = u if u != u else (0.0 if u < 0.0 else 1.0 if u > 1.0 else u)
        return cmd

    def _check(self, controls: Sequence[float], motors: list[float], t_us: int) -> None:
        """One pass over the motors and one C-level pass over the other outputs per message (PX4
        sends 250 a second); the lists that name the culprits are built only for an error."""
        n = len(self.mapping)
        rest = controls[n:]
        # any(): all exactly 0.0, PX4's usual, in one C-level pass; else the real test (NaN counts as driven)
        if any(rest) and not all(map(EXTRA_OUTPUT_EPS.__ge__, map(abs, rest))):
            extra = [k + 1 for k in range(n, len(controls)) if not abs(controls[k]) <= EXTRA_OUTPUT_EPS]
            self._error(
                "extra",
                f"PX4 drives output(s) {', '.join(map(str, extra))} but airframe {self.airframe_name} "
                f"has {n} motors on outputs 1..{n}: set CA_ROTOR_COUNT {n} and PWM_MAIN_FUNC{n + 1}.. 0 "
                f"(`sitl airframe export {self.airframe_name} --px4` writes them); those outputs are ignored",
            )
        in_range, some_zero, top = True, False, 0.0
        for u in motors:
            if not 0.0 <= u <= 1.0:
                in_range = False
            if u == 0.0:
                some_zero = True
            elif u > top:  # NaN never is
                top = u
        if not in_range:
            bad = [k + 1 for k, u in enumerate(motors) if not 0.0 <= u <= 1.0]
            self._error(
                "range",
                f"PX4 motor output(s) {', '.join(map(str, bad))} outside [0, 1] "
                f"(e.g. {motors[bad[0] - 1]:g}): a servo or reversible function on a motor output? "
                f"Clamped (NaN stops the motor)",
            )
        if some_zero and top > MISSING_MOTOR_OTHER:
            if self._missing_since_us is None:
                self._missing_since_us = t_us
            elif t_us - self._missing_since_us >= MISSING_MOTOR_S * 1e6:
                idle = [k + 1 for k, u in enumerate(motors) if u == 0.0]
                self._error(
                    "fewer",
                    f"PX4 drives fewer motors than airframe {self.airframe_name} has: output(s) "
                    f"{', '.join(map(str, idle))} stayed at 0 for {MISSING_MOTOR_S:g} s while the others "
                    f"fly; check CA_ROTOR_COUNT {n} and PWM_MAIN_FUNC1..{n} = 101..{100 + n} "
                    f"(`sitl airframe export {self.airframe_name} --px4` writes them)",
                )
        else:
            self._missing_since_us = None

    def _error(self, kind: str, text: str) -> None:
        if kind in self._kinds:
            return
        self._kinds.add(kind)
        self.errors.append(text)
        log.error("%s", text)
