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
   rate controller can stop its integrators winding up in a saturated direction.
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

logger = logging.getLogger(__name__)

MAX_ROTORS = 8  # sitl.airframe allows 3..8 rotors (PX4's CA_ROTOR_COUNT goes to 12)
UP_FRD = (0.0, 0.0, -1.0)  # an upright rotor's thrust axis (PX4's CA_ROTORn_AX/AY/AZ default)
FLT_EPSILON = 1.1920929e-07
MIN_DESATURATION_ENTRY = 0.2  # PX4: weak actuators are not used to desaturate
MINIMUM_YAW_MARGIN = 0.15  # PX4 mixYaw: yaw may push motors 15 % above full before thrust drops
TORQUE_ACHIEVED_TOL_SQ = 1e-6  # PX4 torque_setpoint_achieved: |unallocated torque|^2 below this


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
        # the four controlled axes in plain floats: roll, pitch, yaw, thrust z
        self._mr = tuple(float(x) for x in mix[:, 0])
        self._mp = tuple(float(x) for x in mix[:, 1])
        self._my = tuple(float(x) for x in mix[:, 2])
        self._mt = tuple(float(x) for x in mix[:, 5])
        # normalized effectiveness: allocated control = scale * (B @ u); Python floats, as numpy
        # scalars would make every step's arithmetic (and the flags derived from it) numpy's
        b = self.effectiveness  # the failed rotors' columns are zero: they make nothing
        self._br = tuple(float(x) * float(scale[0]) for x in b[0])
        self._bp = tuple(float(x) * float(scale[1]) for x in b[1])
        self._by = tuple(float(x) * float(scale[2]) for x in b[2])
        self._bt = tuple(float(x) * float(scale[5]) for x in b[5])
        self.motor_thrust: tuple[float, ...] = (0.0,) * n
        self.allocated_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.allocated_thrust = 0.0
        self.unallocated_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.saturation_positive: tuple[bool, bool, bool] = (False, False, False)
        self.saturation_negative: tuple[bool, bool, bool] = (False, False, False)
        self.torque_achieved = True
        self.motor_saturated = False
        self._warned_nonfinite = False

    # ---- the desaturation steps of PX4 ----
    @staticmethod
    def _gain(vec, u, lo, hi) -> float:
        """PX4 computeDesaturationGain: the scale of vec that best brings u inside [lo, hi]."""
        k_min = 0.0
        k_max = 0.0
        for vi, ui in zip(vec, u):
            if -MIN_DESATURATION_ENTRY < vi < MIN_DESATURATION_ENTRY:
                continue
            if ui < lo:
                k = (lo - ui) / vi
            elif ui > hi:
                k = (hi - ui) / vi
            else:
                continue
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
        return k_min + k_max

    def _desaturate(self, u: list, vec, increase_only: bool = False, hi: float = 1.0) -> None:
        """PX4 desaturateActuators: move u along vec by the gain, then by half the residual gain."""
        if not u or (min(u) >= 0.0 and max(u) <= hi):
            return  # nothing saturated: the gain would be 0
        g = self._gain(vec, u, 0.0, hi)
        if g == 0.0 or (increase_only and g < 0.0):
            return
        for i in range(len(u)):
            u[i] += g * vec[i]
        g = 0.5 * self._gain(vec, u, 0.0, hi)
        if g != 0.0:
            for i in range(len(u)):
                u[i] += g * vec[i]

    def _mix_yaw(self, u: list, yaw: float) -> None:
        my = self._my
        u[:] = [ui + m * yaw for ui, m in zip(u, my)]
        if u and not (min(u) >= 0.0 and max(u) <= 1.0):  # else neither step below has work
            self._desaturate(u, my, hi=1.0 + MINIMUM_YAW_MARGIN)
            self._desaturate(u, self._mt, increase_only=True)

    def allocate(self, torque: tuple[float, float, float], thrust: float) -> tuple[float, ...]:
        """Per-motor thrust fractions [0, 1] for normalized torque (FRD) and collective thrust [0, 1]."""
        r, p, y = torque
        s = r + p + y + thrust
        if s - s != 0.0:  # a NaN or an infinity somewhere
            if not self._warned_nonfinite:
                logger.warning("allocator got a non-finite control (%r, %r); using 0 for it", torque, thrust)
                self._warned_nonfinite = True
            r, p, y, thrust = (v if math.isfinite(v) else 0.0 for v in (r, p, y, thrust))
        tz = -thrust
        n = self.num_rotors
        mr, mp, mt = self._mr, self._mp, self._mt
        airmode = self.config.airmode
        if n == 4 and airmode == 0 and not self.failed:  # the quadrotor's fast path
            fast = self._allocate_unsaturated(r, p, y, tz)
            if fast is not None:
                return fast
        if airmode == 2:
            u = [a * r + b * p + c * y + d * tz for a, b, c, d in zip(mr, mp, self._my, mt)]
            self._desaturate(u, mt)
            self._desaturate(u, self._my)
        else:
            u = [a * r + b * p + d * tz for a, b, d in zip(mr, mp, mt)]
            if airmode == 1:
                self._desaturate(u, mt)
            elif u and not (min(u) >= 0.0 and max(u) <= 1.0):  # else nothing to desaturate
                self._desaturate(u, mt, increase_only=True)  # only reduce thrust
                self._desaturate(u, mr)
                self._desaturate(u, mp)
            self._mix_yaw(u, y)
        # clip to [0, 1], and the control the clipped outputs make
        sat = False
        out = []
        ar = ap = ay = at = 0.0
        for ui, a, b, c, d, alive in zip(u, self._br, self._bp, self._by, self._bt, self._alive):
            if not alive:  # a failed motor: stopped (its column is zero, so it makes nothing)
                out.append(math.nan)
                continue
            if ui <= FLT_EPSILON:
                if ui < 0.0:
                    ui = 0.0
                sat = True
            elif ui >= 1.0 - FLT_EPSILON:
                if ui > 1.0:
                    ui = 1.0
                sat = True
            out.append(ui)
            ar += a * ui
            ap += b * ui
            ay += c * ui
            at += d * ui
        return self._report(r, p, y, tuple(out), sat, ar, ap, ay, at)

    def _allocate_unsaturated(self, r: float, p: float, y: float, tz: float) -> tuple[float, ...] | None:
        """allocate() for four rotors in airmode 0 while no motor reaches 0 or 1 (the usual case),
        as straight-line code; None (nothing changed) as soon as one would: then allocate() runs
        the desaturation steps. Same arithmetic in the same order as the general path."""
        mr0, mr1, mr2, mr3 = self._mr
        mp0, mp1, mp2, mp3 = self._mp
        mt0, mt1, mt2, mt3 = self._mt
        u0 = mr0 * r + mp0 * p + mt0 * tz
        u1 = mr1 * r + mp1 * p + mt1 * tz
        u2 = mr2 * r + mp2 * p + mt2 * tz
        u3 = mr3 * r + mp3 * p + mt3 * tz
        if not (min(u0, u1, u2, u3) >= 0.0 and max(u0, u1, u2, u3) <= 1.0):
            return None  # roll / pitch / thrust desaturation needed
        my0, my1, my2, my3 = self._my
        u0, u1, u2, u3 = u0 + my0 * y, u1 + my1 * y, u2 + my2 * y, u3 + my3 * y
        if not (min(u0, u1, u2, u3) > FLT_EPSILON and max(u0, u1, u2, u3) < 1.0 - FLT_EPSILON):
            return None  # yaw desaturation, or an output at a limit
        b0, b1, b2, b3 = self._br
        ar = 0.0 + b0 * u0 + b1 * u1 + b2 * u2 + b3 * u3
        b0, b1, b2, b3 = self._bp
        ap = 0.0 + b0 * u0 + b1 * u1 + b2 * u2 + b3 * u3
        b0, b1, b2, b3 = self._by
        ay = 0.0 + b0 * u0 + b1 * u1 + b2 * u2 + b3 * u3
        b0, b1, b2, b3 = self._bt
        at = 0.0 + b0 * u0 + b1 * u1 + b2 * u2 + b3 * u3
        return self._report(r, p, y, (u0, u1, u2, u3), False, ar, ap, ay, at)

    def _report(
        self, r: float, p: float, y: float, out: tuple, sat: bool, ar: float, ap: float, ay: float, at: float
    ) -> tuple[float, ...]:
        """Record the outputs and the control they make (allocated, unallocated, saturation)."""
        self.motor_saturated = sat
        self.allocated_torque = (ar, ap, ay)
        self.allocated_thrust = -at
        dr, dp, dy = r - ar, p - ap, y - ay
        self.unallocated_torque = (dr, dp, dy)
        achieved = dr * dr + dp * dp + dy * dy < TORQUE_ACHIEVED_TOL_SQ
        self.torque_achieved = achieved
        if achieved:
            self.saturation_positive = self.saturation_negative = (False, False, False)
        else:
            self.saturation_positive = (dr > FLT_EPSILON, dp > FLT_EPSILON, dy > FLT_EPSILON)
            self.saturation_negative = (dr < -FLT_EPSILON, dp < -FLT_EPSILON, dy < -FLT_EPSILON)
        self.motor_thrust = out
        return out  # type: ignore[return-value]

    def reset(self) -> None:
        """Forget the last allocation (saturation flags cleared)."""
        self.saturation_positive = self.saturation_negative = (False, False, False)
        self.torque_achieved = True
        self.motor_saturated = False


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
