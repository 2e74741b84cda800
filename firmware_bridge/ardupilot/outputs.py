"""ArduCopter's servo outputs as our motor commands, and the check that it drives our frame.

PWM (microseconds) -> normalized command u = (pwm - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US)
for PWM_MIN_US < pwm <= PWM_MAX_US (MOT_PWM_MIN/MAX of ardupilot_x500.parm). Anything
else is a stopped motor (NaN, sitl/airframe.py): 0 is what ArduPilot sends on channels
nothing drives, and exactly PWM_MIN_US is what it sends to disarmed motors
(AP_MotorsMulticopter::output_to_pwm in SHUT_DOWN). We depart from a plain linear map
at that one value on purpose: our motor idles at speed_min for any u >= 0, so reading
1000 us as u = 0 would spin a disarmed vehicle's rotors; a real ESC, and ArduPilot's own
SITL motor model, stops at its minimum. Armed, ArduPilot never sends PWM_MIN_US: it
idles at MOT_SPIN_ARM and flies above MOT_SPIN_MIN (both > 0 in our .parm).

SERVO1..n are ArduCopter's motors 1..n of its frame (FRAME_CLASS / FRAME_TYPE), matched to
our rotors by bearing and spin (frames.match_frame).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from firmware_bridge.external import commands_from_outputs

if TYPE_CHECKING:
    from .frames import Frame

log = logging.getLogger(__name__)

PWM_MIN_US = 1000
PWM_MAX_US = 2000
SPOOL_WINDOW_US = 10_000  # motors that start within this much simulated time start together


def is_spinning(pwm_us: int) -> bool:
    """Whether a motor on this output turns (as normalized() is not NaN)."""
    return PWM_MIN_US < pwm_us <= PWM_MAX_US


def normalized(pwm_us: int) -> float:
    """One motor output in [0, 1], NaN = stopped (see the module docstring)."""
    if PWM_MIN_US < pwm_us <= PWM_MAX_US:
        return (pwm_us - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US)
    return math.nan


def motor_commands(pwm_us: Sequence[int], mapping: Sequence[int]) -> list[float]:
    """Our rotor commands (rotor order, [0, 1], NaN = stopped) from SERVO1..n; mapping[k] is
    the rotor that ArduPilot's motor k + 1 drives (frames.match_frame). SERVOn+1.. are ignored."""
    return commands_from_outputs([normalized(p) for p in pwm_us[: len(mapping)]], mapping)


class MotorCheck:
    """Tells the user, once, when ArduPilot flies a frame with more or fewer motors than ours.

    Rule: ArduPilot spools up all motors of its frame in the same output frame (from
    PWM_MIN_US or 0 to MOT_SPIN_ARM and above). When motors start spinning, every
    channel that starts within SPOOL_WINDOW_US of the first is one of its motors. Any
    channel beyond our n motors among them means a frame with more motors than ours (its
    FRAME_CLASS is not ours); two to n - 1 of SERVO1..n mean fewer (or SERVOn_FUNCTION moved
    a motor). A single motor starting alone is ArduPilot's motor test and is not judged.
    Channels that never spin (0, or a servo sitting at its trim) are never counted. The
    error names the FRAME_CLASS / FRAME_TYPE our airframe is (frames.match_frame).
    """

    def __init__(self, name: str, airframe_name: str, frame: Frame):
        self.name = name
        self.airframe_name = airframe_name
        self.frame = frame
        self.motors = len(frame.motors)
        self.reported: set[str] = set()  # once per process, across ArduPilot restarts
        self.restart()

    def restart(self) -> None:
        """Forget the outputs seen (ArduPilot restarted); what was reported stays reported."""
        self._prev: tuple[int, ...] | None = None
        self._window_end_us: int | None = None
        self._started: set[int] = set()

    def observe(self, t_us: int, pwm_us: Sequence[int]) -> None:
        prev, pwm_us = self._prev, tuple(pwm_us)
        if pwm_us == prev and self._window_end_us is None:  # the common case: nothing changed
            return
        self._prev = pwm_us
        if prev is None or len(prev) != len(pwm_us):
            return
        started = {k for k, (a, b) in enumerate(zip(prev, pwm_us)) if is_spinning(b) and not is_spinning(a)}
        if self._window_end_us is None:
            if not started & set(range(self.motors)):
                return
            self._window_end_us = t_us + SPOOL_WINDOW_US
        self._started |= started
        if t_us >= self._window_end_us:
            self._judge(pwm_us)
            self._window_end_us, self._started = None, set()

    def _judge(self, pwm_us: Sequence[int]) -> None:
        n, f = self.motors, self.frame
        extra = sorted(k for k in self._started if k >= n)
        ours = sorted(k for k in self._started if k < n)
        setting = (
            f"set FRAME_CLASS {f.frame_class} and FRAME_TYPE {f.frame_type} ({f.name}; `sitl airframe "
            f"export {self.airframe_name} --ardupilot` writes the .parm)"
        )
        if extra and "more" not in self.reported:
            self.reported.add("more")
            log.error(
                "%s: ArduPilot spun up %d motors (SERVO%s), but airframe %s has %d: %s; only SERVO1-%d are flown",
                self.name,
                len(ours) + len(extra),
                ",".join(str(k + 1) for k in ours + extra),
                self.airframe_name,
                n,
                setting,
                n,
            )
        elif not extra and 2 <= len(ours) < n and "fewer" not in self.reported:
            self.reported.add("fewer")
            idle = [k + 1 for k in range(n) if not is_spinning(pwm_us[k])]
            log.error(
                "%s: ArduPilot spun up only motors %s of airframe %s's %d (%s): %s, and SERVO1-%d_FUNCTION "
                "%d-%d (Motor1-%d)",
                self.name,
                ",".join(str(k + 1) for k in ours),
                self.airframe_name,
                n,
                ", ".join(f"SERVO{k} at {pwm_us[k - 1]} us" for k in idle),
                setting,
                n,
                33,
                32 + n,
                n,
            )
