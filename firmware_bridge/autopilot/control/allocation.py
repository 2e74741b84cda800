"""Control allocation: normalized torque and thrust -> per-motor thrust -> motor command.

As PX4's control_allocator with ActuatorEffectivenessMultirotor (ActuatorEffectivenessRotors)
and the sequential-desaturation allocator, for CA_ROTOR_COUNT rotors (up to MAX_ROTORS = 8,
the airframe's limit; PX4 defines 12). Controls are (roll, pitch, yaw) torque in body FRD,
normalized to [-1, 1], and the collective thrust as a fraction of full thrust (1.0 = all
motors at full speed).

1. Effectiveness. Rotor i at p_i = (CA_ROTORi_PX, _PY, _PZ) m (FRD), thrust axis
   a = (CA_ROTORi_AX, _AY, _AZ) normalized (default (0, 0, -1), up), thrust coefficient
   ct = CA_ROTORi_CT and moment ratio km = CA_ROTORi_KM gives the column
   moment = ct p_i x a - ct km a (= ct (-py, px, km) for an upright rotor), thrust = ct a,
   exactly as PX4 computes it.
   The parameter values are used, not the airframe's true geometry (PX4 cannot know it either);
   airframe_params derives them from the airframe file, and a saved or set value wins.
2. Pseudo-inverse and PX4's normalization (ControlAllocationPseudoInverse): roll and pitch
   columns share one scale, yaw is scaled by its largest entry, thrust by the mean row norm,
   so thrust 1 puts every motor at 1 and entries below 1e-3 are zeroed.
3. Sequential desaturation (ControlAllocationSequentialDesaturation) by MC_AIRMODE; 0 (the
   default, airmode off) never raises thrust to unsaturate, trades roll/pitch only if lowering
   thrust is not enough, then mixes yaw last with a 15 % headroom above full and gives yaw up
   first. Outputs are clipped to [0, 1]; the torque actually allocated is reported, so the
   rate controller can stop its integrators winding up in a saturated direction. The step is
   allocation_kernel.py's compiled `allocate` (docs/speed.md §4).
4. Thrust curve. The simulated motor turns command u into speed w = w_min + u (w_max - w_min)
   and thrust k_f w^2, so a motor thrust fraction t (of k_f w_max^2) needs
   u = (w_max sqrt(t) - w_min) / (w_max - w_min), inverted exactly from the Airframe. This
   replaces PX4's THR_MDL_FAC (which only approximates t = (1 - f) u + f u^2 and cannot model
   the idle speed w_min); THR_MDL_FAC is therefore not read. Below t = (w_min / w_max)^2 the
   motor idles at u = 0.
5. Motor failure (PX4 ControlAllocator::check_for_motor_failures with CA_FAILURE_MODE = 1,
   "remove first failed motor"): `ControlAllocator(config, failed=(i,))` zeroes rotor i's column
   of the effectiveness, takes the pseudo-inverse of that reduced matrix and keeps the
   normalization scale of the full one (PX4 recomputes the scale only on a configuration
   change, not on a motor-activation update), so the same normalized torque asks the same of
   the remaining rotors; the failed motor's output is NaN (stopped), as PX4 publishes it.
   Roll, pitch and thrust are inverted without the yaw row (failure_mix: a departure from
   PX4 that a hexa X needs to keep roll margin), yaw mixed last as always.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from sitl.airframe import Airframe

from ...params import ParamStore
from . import allocation_kernel as ak
from .vectors import vec3, vector

logger = logging.getLogger(__name__)

MAX_ROTORS = ak.MAX_ROTORS  # sitl.airframe allows 3..8 rotors (PX4's CA_ROTOR_COUNT goes to 12)
UP_FRD = (0.0, 0.0, -1.0)  # an upright rotor's thrust axis (PX4's CA_ROTORn_AX/AY/AZ default)
FLT_EPSILON = ak.FLT_EPSILON


@dataclass(frozen=True)
class RotorGeometry:
    """One rotor as PX4's CA_ROTORi_* parameters give it (position FRD in m, ct, km, thrust axis FRD)."""

    position_frd_m: tuple[float, float, float]
    thrust_coef: float
    moment_ratio: float  # + for a CCW rotor: its reaction moment is +Z (FRD)
    axis_frd: tuple[float, float, float] = UP_FRD  # thrust direction, normalized when used


@dataclass(frozen=True)
class AllocationConfig:
    """Rotor geometry and PX4's airmode (0 off, 1 roll/pitch, 2 roll/pitch/yaw)."""

    rotors: tuple[RotorGeometry, ...]
    airmode: int = 0


def allocation_param_names() -> tuple[str, ...]:
    """Every parameter `allocation_config` reads."""
    names = ["CA_ROTOR_COUNT", "MC_AIRMODE"]
    for i in range(MAX_ROTORS):
        names += [f"CA_ROTOR{i}_{s}" for s in ("PX", "PY", "PZ", "CT", "KM", "AX", "AY", "AZ")]
    return tuple(names)


def allocation_config(store: ParamStore) -> AllocationConfig:
    """AllocationConfig from one consistent snapshot of the store (CA_ROTOR_COUNT rotors, at most 8)."""
    v = store.snapshot(allocation_param_names())
    count = int(v["CA_ROTOR_COUNT"])
    used = min(max(count, 0), MAX_ROTORS)
    if count != used:
        logger.warning("CA_ROTOR_COUNT = %d: allocating %d rotors (at most %d)", count, used, MAX_ROTORS)
    rotors = tuple(
        RotorGeometry(
            (v[f"CA_ROTOR{i}_PX"], v[f"CA_ROTOR{i}_PY"], v[f"CA_ROTOR{i}_PZ"]),
            v[f"CA_ROTOR{i}_CT"],
            v[f"CA_ROTOR{i}_KM"],
            (v[f"CA_ROTOR{i}_AX"], v[f"CA_ROTOR{i}_AY"], v[f"CA_ROTOR{i}_AZ"]),
        )
        for i in range(used)
    )
    return AllocationConfig(rotors, int(v["MC_AIRMODE"]))


def effectiveness_matrix(rotors: tuple[RotorGeometry, ...]) -> np.ndarray:
    """PX4's 6 x n effectiveness (rows: roll, pitch, yaw torque, thrust x, y, z; FRD).

    As ActuatorEffectivenessRotors::computeEffectivenessMatrix: the axis is normalized, and a
    rotor with ct ~ 0 or a zero-length axis contributes nothing.
    """
    b = np.zeros((6, len(rotors)))
    for i, r in enumerate(rotors):
        ct, km = r.thrust_coef, r.moment_ratio
        axis = np.array(r.axis_frd, dtype=float)
        norm = float(np.linalg.norm(axis))
        if abs(ct) < FLT_EPSILON or norm < FLT_EPSILON:
            continue
        axis /= norm
        p = np.array(r.position_frd_m, dtype=float)
        b[0:3, i] = ct * np.cross(p, axis) - ct * km * axis
        b[3:6, i] = ct * axis
    return b


def normalized_mix(b: np.ndarray, scale: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(mix n x 6, scale 6): PX4's normalized pseudo-inverse and the per-axis scale it divided out.

    scale given: divide by it instead of computing one (PX4 after a motor failure keeps the scale
    of the full configuration).
    """
    n = b.shape[1]
    mix = np.linalg.pinv(b)
    if scale is not None:
        scale = np.array(scale, dtype=float)
        for j in range(6):
            if scale[j] > FLT_EPSILON:
                mix[:, j] /= scale[j]
        mix[np.abs(mix) < 1e-3] = 0.0
        return mix, scale
    scale = np.ones(6)
    nz_roll = int(np.sum(np.abs(mix[:, 0]) > 1e-3))
    nz_pitch = int(np.sum(np.abs(mix[:, 1]) > 1e-3))
    roll_s = math.sqrt(float(mix[:, 0] @ mix[:, 0]) / (nz_roll / 2)) if nz_roll else 1.0
    pitch_s = math.sqrt(float(mix[:, 1] @ mix[:, 1]) / (nz_pitch / 2)) if nz_pitch else 1.0
    scale[0] = scale[1] = max(roll_s, pitch_s)
    scale[2] = float(mix[:, 2].max()) if n else 1.0
    norms = np.linalg.norm(mix[:, 3:6], axis=1)
    nz_thrust = int(np.sum(norms > FLT_EPSILON))
    scale[3:6] = float(norms.sum()) / nz_thrust if nz_thrust else 1.0
    for j in range(6):
        if scale[j] > FLT_EPSILON:
            mix[:, j] /= scale[j]
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix, scale


def failure_mix(b: np.ndarray, failed: tuple[int, ...], scale: np.ndarray) -> np.ndarray:
    """The normalized mix (n x 6) without the failed rotors' columns, keeping the full scale.

    Roll, pitch and thrust come from the pseudo-inverse of the reduced matrix without its yaw
    row, yaw from that of the whole reduced matrix. Departure from PX4, which inverts the four
    axes together: for a hexa X (alternating spins, PX4's 6001) the only zero-yaw hover left
    after a failure has the opposite rotor at exactly zero thrust, so that pseudo-inverse leaves
    no roll margin one way and the desaturation gives the roll up (the vehicle flips). Solved
    without yaw, roll / pitch / thrust keep every remaining rotor inside its range with margin,
    and yaw, mixed last and desaturated first as the sequential desaturation always does it,
    takes what is left: the vehicle yaws slowly but holds its attitude, as PX4's hexacopters do
    after a motor failure.
    """
    reduced = b.copy()
    reduced[:, list(failed)] = 0.0
    mix, _ = normalized_mix(reduced, scale)
    without_yaw = reduced.copy()
    without_yaw[2, :] = 0.0
    mix_rpt, _ = normalized_mix(without_yaw, scale)
    mix_rpt[:, 2] = mix[:, 2]
    return mix_rpt


class ControlAllocator:
    """Sequential-desaturation allocator for n rotors, in plain floats.

    `allocate(torque, thrust)` returns n motor thrust fractions in [0, 1] (NaN for a failed
    motor, which is stopped); `allocated_torque`, `unallocated_torque` and the saturation flags
    describe the last call. `failed`: 0-based motors removed from the allocation (CA_FAILURE_MODE 1).
    """

    def __init__(self, config: AllocationConfig, failed: tuple[int, ...] = ()):
        self.config = config
        n = len(config.rotors)
        self.num_rotors = n
        self.failed = tuple(sorted({i for i in failed if 0 <= i < n}))
        full = effectiveness_matrix(config.rotors)
        if n:
            mix, scale = normalized_mix(full)
            if self.failed:
                mix = failure_mix(full, self.failed, scale)
        else:
            mix, scale = np.zeros((0, 6)), np.ones(6)
        self.full_effectiveness = full
        self.effectiveness = full.copy()
        self.effectiveness[:, list(self.failed)] = 0.0
        self._alive = tuple(i not in self.failed for i in range(n))
        self.mix = mix
        self.scale = scale
        # the kernel's matrix vector: per rotor its mix (roll, pitch, yaw, thrust z) and its
        # normalized effectiveness (allocated control = scale * (B @ u)); the failed rotors'
        # columns of the effectiveness are zero: they make nothing
        b = self.effectiveness
        m = self.m = vector(ak.HEADER + ak.ROTOR_STRIDE * n)
        m[ak.COUNT], m[ak.AIRMODE] = float(n), float(config.airmode)
        m[ak.FAST] = 1.0 if n == 4 and config.airmode == 0 and not self.failed else 0.0
        for i in range(n):
            o = ak.HEADER + i * ak.ROTOR_STRIDE
            row = (
                mix[i, 0],
                mix[i, 1],
                mix[i, 2],
                mix[i, 5],
                float(b[0, i]) * float(scale[0]),
                float(b[1, i]) * float(scale[1]),
                float(b[2, i]) * float(scale[2]),
                float(b[5, i]) * float(scale[5]),
                1.0 if self._alive[i] else 0.0,
            )
            for j, value in enumerate(row):
                m[o + j] = float(value)
        self.s = vector(ak.STATE_SIZE)
        self.reset()

    def allocate(self, torque: tuple[float, float, float], thrust: float) -> tuple[float, ...]:
        """Per-motor thrust fractions [0, 1] for normalized torque (FRD) and collective thrust [0, 1]."""
        r, p, y = torque
        if ak.allocate(self.m, self.s, r, p, y, thrust):
            self.warn_nonfinite(torque, thrust)
        return self.motor_thrust

    @staticmethod
    def warn_nonfinite(torque: object, thrust: object) -> None:
        logger.warning("allocator got a non-finite control (%r, %r); using 0 for it", torque, thrust)

    # ---- what the last allocation did (allocation_kernel.py's state vector) ----
    @property
    def motor_thrust(self) -> tuple[float, ...]:
        """The motors' thrust fractions (NaN: a failed motor, stopped)."""
        s = self.s
        return tuple(float(s[ak.MOTORS + i]) for i in range(self.num_rotors))

    @property
    def allocated_torque(self) -> tuple[float, float, float]:
        return vec3(self.s, ak.ALLOCATED)

    @property
    def allocated_thrust(self) -> float:
        return float(self.s[ak.ALLOCATED_THRUST])

    @property
    def unallocated_torque(self) -> tuple[float, float, float]:
        """Requested minus allocated normalized torque."""
        return vec3(self.s, ak.UNALLOCATED)

    @property
    def saturation_positive(self) -> tuple[bool, bool, bool]:
        s = self.s
        return (bool(s[ak.SAT_POS]), bool(s[ak.SAT_POS + 1]), bool(s[ak.SAT_POS + 2]))

    @property
    def saturation_negative(self) -> tuple[bool, bool, bool]:
        s = self.s
        return (bool(s[ak.SAT_NEG]), bool(s[ak.SAT_NEG + 1]), bool(s[ak.SAT_NEG + 2]))

    @property
    def torque_achieved(self) -> bool:
        return bool(self.s[ak.ACHIEVED])

    @property
    def motor_saturated(self) -> bool:
        return bool(self.s[ak.MOTOR_SATURATED])

    def reset(self) -> None:
        """Forget the last allocation (saturation flags cleared)."""
        s = self.s
        for i in range(6):
            s[ak.SAT_POS + i] = 0.0
        s[ak.ACHIEVED] = 1.0
        s[ak.MOTOR_SATURATED] = 0.0


class ThrustCurve:
    """Motor thrust fraction -> normalized motor command for the simulated motor (exact inverse).

    The motor asks for speed w_min + u (w_max - w_min) and makes thrust k_f w^2, so
    u = (w_max sqrt(t) - w_min) / (w_max - w_min), clipped to [0, 1]; NaN (motor stopped) stays
    NaN. Replaces PX4's THR_MDL_FAC.
    """

    def __init__(self, airframe: Airframe):
        self.speed_min_rad_s = airframe.speed_min_rad_s
        self.speed_max_rad_s = airframe.speed_max_rad_s
        self._a = airframe.speed_max_rad_s / (airframe.speed_max_rad_s - airframe.speed_min_rad_s)
        self._b = airframe.speed_min_rad_s / (airframe.speed_max_rad_s - airframe.speed_min_rad_s)

    def command(self, thrust_fraction: float) -> float:
        """Normalized command in [0, 1] for one motor's thrust fraction of k_f w_max^2."""
        t = thrust_fraction
        if t != t:
            return t
        u = self._a * math.sqrt(t) - self._b if t > 0.0 else 0.0
        return 0.0 if u < 0.0 else 1.0 if u > 1.0 else u

    def commands(self, thrust_fractions) -> tuple[float, ...]:
        a, b = self._a, self._b
        sqrt = math.sqrt
        out = []
        for t in thrust_fractions:
            if t > 0.0:
                u = a * sqrt(t) - b
                out.append(0.0 if u < 0.0 else 1.0 if u > 1.0 else u)
            else:  # idle, or NaN (stopped) kept
                out.append(0.0 if t == t else t)
        return tuple(out)  # type: ignore[return-value]

    def thrust_fraction(self, command: float) -> float:
        """Inverse: the thrust fraction a command produces at steady speed."""
        u = 0.0 if command < 0.0 else 1.0 if command > 1.0 else command
        w = self.speed_min_rad_s + u * (self.speed_max_rad_s - self.speed_min_rad_s)
        return (w / self.speed_max_rad_s) ** 2
