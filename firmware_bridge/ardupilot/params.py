"""ArduCopter motor parameters that follow from an airframe (firmware_bridge/airframes/*.parm).

ArduPilot linearises thrust (AP_Motors_Thrust_Linearization): for a thrust demand T in
[0, 1] it outputs actuator = MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) s, where s
solves (1 - e) s + e s^2 = T, e = MOT_THST_EXPO. Our motor (sitl/airframe.py) turns
u = actuator (PWM 1000..2000 -> 0..1, outputs.py) into rotor speed w_min + u (w_max -
w_min), thrust k_f w^2. So MOT_THST_EXPO is the least-squares e of
thrust(u(s)) / thrust(u(1)) ~ (1 - e) s + e s^2 over s in [0, 1], and MOT_THST_HOVER is the
T at which u(s) is our hover command (what ArduPilot learns with MOT_HOVER_LEARN).
With spin_min = 0 and spin_max = 1 the fit is over the command u itself.
"""

from __future__ import annotations

from sitl import Airframe

FIT_SAMPLES = 1001


def _s_of_u(u: float, spin_min: float, spin_max: float) -> float:
    return (u - spin_min) / (spin_max - spin_min)


def thrust_expo(airframe: Airframe, spin_min: float = 0.0, spin_max: float = 1.0) -> tuple[float, float]:
    """(MOT_THST_EXPO, RMS residual as a fraction of full thrust) for the airframe."""
    if not 0.0 <= spin_min < spin_max <= 1.0:
        raise ValueError(f"need 0 <= spin_min < spin_max <= 1, got {spin_min}, {spin_max}")
    top = airframe.speed_for_command(spin_max) ** 2
    num = den = 0.0
    pts = []
    for i in range(FIT_SAMPLES):
        s = i / (FIT_SAMPLES - 1)
        f = airframe.speed_for_command(spin_min + (spin_max - spin_min) * s) ** 2 / top
        g = s * s - s  # f - s = e (s^2 - s) + residual
        num += (f - s) * g
        den += g * g
        pts.append((s, f))
    e = num / den
    rms = (sum((f - ((1 - e) * s + e * s * s)) ** 2 for s, f in pts) / len(pts)) ** 0.5
    return e, rms


def hover_throttle(airframe: Airframe, expo: float, spin_min: float = 0.0, spin_max: float = 1.0) -> float:
    """MOT_THST_HOVER: ArduPilot's thrust demand at which it outputs our hover command."""
    s = _s_of_u(airframe.hover_command, spin_min, spin_max)
    return (1 - expo) * s + expo * s * s
