"""The CAL_* and SENS_BOARD_*_OFF parameters applied to the raw sensor readings, as PX4's
sensors module applies them before its estimator sees a sample (docs/calibration.md §4).

Body FRD, SI units: gyro rad/s, accel m/s^2, mag tesla (CAL_MAG0_*OFF are gauss, PX4's
unit: 1 G = 1e-4 T), baro Pa. Corrected = scale * (raw - offset), then rotated by the board
offsets (roll x, pitch y, yaw z, degrees) into the vehicle's body frame. With PX4's defaults
(offsets 0, scales 1) nothing is touched: `correct` hands back the very same readings, so a
flight without a calibration is bit-identical to one from before calibration existed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from sitl.atmosphere import pressure_altitude_m
from sitl.rotation import Mat3, Vec3, euler_to_matrix, mat_vec
from sitl.sensors import BaroReading, ImuReading, MagReading

GAUSS_T = 1e-4  # tesla per gauss

AXES = ("X", "Y", "Z")
GYRO_OFF = tuple(f"CAL_GYRO0_{a}OFF" for a in AXES)
ACC_OFF = tuple(f"CAL_ACC0_{a}OFF" for a in AXES)
ACC_SCALE = tuple(f"CAL_ACC0_{a}SCALE" for a in AXES)
MAG_OFF = tuple(f"CAL_MAG0_{a}OFF" for a in AXES)
MAG_SCALE = tuple(f"CAL_MAG0_{a}SCALE" for a in AXES)
BOARD_OFF = ("SENS_BOARD_X_OFF", "SENS_BOARD_Y_OFF", "SENS_BOARD_Z_OFF")
BARO_OFF = "CAL_BARO0_OFF"
NAMES = frozenset((*GYRO_OFF, *ACC_OFF, *ACC_SCALE, *MAG_OFF, *MAG_SCALE, *BOARD_OFF, BARO_OFF))


@dataclass(frozen=True, slots=True)
class Correction:
    """One consistent set of calibration values (SI units; board rotation body <- sensor)."""

    gyro_off: Vec3 = (0.0, 0.0, 0.0)
    acc_off: Vec3 = (0.0, 0.0, 0.0)
    acc_scale: Vec3 = (1.0, 1.0, 1.0)
    mag_off_t: Vec3 = (0.0, 0.0, 0.0)
    mag_scale: Vec3 = (1.0, 1.0, 1.0)
    board_deg: Vec3 = (0.0, 0.0, 0.0)
    baro_off_pa: float = 0.0

    @classmethod
    def from_params(cls, param: Callable[[str], float], board: bool = True) -> Correction:
        """From the parameters (names missing from the store count as PX4's defaults);
        board=False leaves the board rotation out (what the level calibration measures)."""

        def get(name: str, default: float) -> float:
            try:
                return float(param(name))
            except KeyError:
                return default

        def vec(names: tuple[str, ...], default: float, k: float = 1.0) -> Vec3:
            return (get(names[0], default) * k, get(names[1], default) * k, get(names[2], default) * k)

        c = cls(
            vec(GYRO_OFF, 0.0),
            vec(ACC_OFF, 0.0),
            vec(ACC_SCALE, 1.0),
            vec(MAG_OFF, 0.0, GAUSS_T),
            vec(MAG_SCALE, 1.0),
            vec(BOARD_OFF, 0.0) if board else (0.0, 0.0, 0.0),
            get(BARO_OFF, 0.0),
        )
        return IDENTITY if c == IDENTITY else c

    @property
    def identity(self) -> bool:
        return self is IDENTITY

    def board_matrix(self) -> Mat3 | None:
        x, y, z = self.board_deg
        if x == 0.0 and y == 0.0 and z == 0.0:
            return None
        return euler_to_matrix(math.radians(x), math.radians(y), math.radians(z))

    def correct(self, readings: Sequence[Any]) -> Sequence[Any]:
        """The readings with this calibration applied (the same object when it is PX4's default)."""
        if self.identity or not readings:
            return readings
        board = self.board_matrix()
        return [self._one(r, board) for r in readings]

    def _one(self, r: Any, board: Mat3 | None) -> Any:
        kind = type(r)
        if kind is ImuReading:
            acc, gyr = r.accel_frd_m_s2, r.gyro_frd_rad_s
            if acc is not None:
                acc = _scaled(acc, self.acc_off, self.acc_scale)
                acc = mat_vec(board, acc) if board is not None else acc
            if gyr is not None:
                gyr = _scaled(gyr, self.gyro_off, (1.0, 1.0, 1.0))
                gyr = mat_vec(board, gyr) if board is not None else gyr
            return replace(r, accel_frd_m_s2=acc, gyro_frd_rad_s=gyr)
        if kind is MagReading:
            m = _scaled(r.field_frd_tesla, self.mag_off_t, self.mag_scale)
            return replace(r, field_frd_tesla=mat_vec(board, m) if board is not None else m)
        if kind is BaroReading and self.baro_off_pa != 0.0:
            p = r.pressure_pa - self.baro_off_pa
            try:
                alt = pressure_altitude_m(p)
            except ValueError:
                return r
            return replace(r, pressure_pa=p, pressure_alt_m=alt)
        return r


IDENTITY = Correction()


def _scaled(v: Vec3, off: Vec3, scale: Vec3) -> Vec3:
    return ((v[0] - off[0]) * scale[0], (v[1] - off[1]) * scale[1], (v[2] - off[2]) * scale[2])
