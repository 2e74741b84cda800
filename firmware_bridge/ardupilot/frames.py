"""ArduCopter's motor tables, and which of them an airframe is (FRAME_CLASS, FRAME_TYPE).

ArduCopter numbers the motors of each frame itself (libraries/AP_Motors/AP_MotorsMatrix.cpp,
setup_quad_matrix / setup_hexa_matrix / setup_octa_matrix): motor k sits at a fixed angle
from the nose, positive toward the right (clockwise seen from above, as our FRD bearing
atan2(y, x)), and spins one way (AP_MOTORS_MATRIX_YAW_FACTOR_CCW = +1 is our spin +1).
Motor k is SERVOk with SERVOk_FUNCTION 32 + k (Motor1 = 33), so the k-th PWM of the JSON
servo frame drives the rotor at that bearing. We support the frames a regular multirotor
is: FRAME_CLASS 1/2/3 (quad, hexa, octa) with FRAME_TYPE 0 (plus: a motor on the nose) or
1 (X: the nose between two motors). Other FRAME_TYPEs (V, H, Y6, DJI X, ...) and
FRAME_CLASS 7 (tri, with its yaw servo) have no table here: such an airframe is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from firmware_bridge.external import MotorSlot, airframe_path, describe_rotors, motor_map
from sitl import Airframe

CCW, CW = +1, -1
MOTOR1_FUNCTION = 33  # SERVOn_FUNCTION of ArduPilot's Motor1; MotorK is 32 + K


@dataclass(frozen=True)
class Frame:
    frame_class: int  # FRAME_CLASS
    frame_type: int  # FRAME_TYPE
    name: str
    motors: tuple[MotorSlot, ...]  # motors[k] is ArduPilot's motor k + 1 (SERVOk+1)

    @property
    def label(self) -> str:
        return f"FRAME_CLASS {self.frame_class}, FRAME_TYPE {self.frame_type} ({self.name})"


def _frame(frame_class: int, frame_type: int, name: str, *motors: tuple[float, int]) -> Frame:
    return Frame(
        frame_class, frame_type, name, tuple(MotorSlot(k, bearing, spin) for k, (bearing, spin) in enumerate(motors))
    )


# (angle from the nose in degrees, spin) of motors 1..n, as AP_MotorsMatrix.cpp lists them.
FRAMES: tuple[Frame, ...] = (
    _frame(1, 0, "quad plus", (90, CCW), (-90, CCW), (0, CW), (180, CW)),
    _frame(1, 1, "quad X", (45, CCW), (-135, CCW), (-45, CW), (135, CW)),
    _frame(2, 0, "hexa plus", (0, CW), (180, CCW), (-120, CW), (60, CCW), (-60, CCW), (120, CW)),
    _frame(2, 1, "hexa X", (90, CW), (-90, CCW), (-30, CW), (150, CCW), (30, CCW), (-150, CW)),
    _frame(3, 0, "octa plus", (0, CW), (180, CW), (45, CCW), (135, CCW), (-45, CCW), (-135, CCW), (-90, CW), (90, CW)),
    _frame(
        3,
        1,
        "octa X",
        (22.5, CW),
        (-157.5, CW),
        (67.5, CCW),
        (157.5, CCW),
        (-22.5, CCW),
        (-112.5, CCW),
        (-67.5, CW),
        (112.5, CW),
    ),
)


def match_frame(airframe: Airframe) -> tuple[Frame, tuple[int, ...]]:
    """The ArduCopter frame the airframe's rotors are, and mapping[k]: our rotor driven by motor k + 1.

    FRAME_CLASS / FRAME_TYPE in the airframe's [ardupilot] table narrow the choice. Raises
    ValueError naming the airframe and the frames tried when none fits: ArduCopter's mixer
    would fly other rotors than ours, so nothing may start.
    """
    overrides = dict(airframe.ardupilot_params)
    tried = [
        f
        for f in FRAMES
        if len(f.motors) == airframe.num_rotors
        and overrides.get("FRAME_CLASS", f.frame_class) == f.frame_class
        and overrides.get("FRAME_TYPE", f.frame_type) == f.frame_type
    ]
    reasons = []
    for frame in tried:
        try:
            return frame, motor_map(airframe, frame.motors, f"ArduCopter's {frame.name}")
        except ValueError as e:
            reasons.append(f"not {frame.label}: {str(e).split(': ', 1)[-1]}")
    mirrored = replace(airframe, rotors=tuple(replace(r, spin=-r.spin) for r in airframe.rotors))
    for frame in tried:
        try:
            motor_map(mirrored, frame.motors)
            reasons.append(
                f"every rotor spins the other way from {frame.label}, and ArduCopter has no mirrored table for it"
            )
        except ValueError:
            pass
    pinned = {k: v for k, v in overrides.items() if k in ("FRAME_CLASS", "FRAME_TYPE")}
    raise ValueError(
        f"airframe {airframe.name} ({airframe_path(airframe)}) matches no ArduCopter frame the bridge "
        f"supports, so ArduPilot would fly other rotors than ours. Its rotors (spin, bearing from the nose, "
        f"right positive): {describe_rotors(airframe)}"
        + (f"; [ardupilot] sets {pinned}" if pinned else "")
        + ". "
        + ("; ".join(reasons) + ". " if reasons else "")
        + "Supported, as AP_MotorsMatrix.cpp numbers them: "
        + "; ".join(f.label for f in FRAMES)
    )
