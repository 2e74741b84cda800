"""Sensor calibration as PX4's commander runs it (MAV_CMD_PREFLIGHT_CALIBRATION), ticked by
the autopilot with each control tick's raw readings (docs/calibration.md).

Each calibration is a generator that receives (t_us, readings, estimate) once per tick and
reports with PX4's `[cal] ...` STATUSTEXT lines, the protocol QGroundControl and MAVSDK
parse (docs/calibration.md §2). Results go to the CAL_* / SENS_BOARD_*_OFF parameters
(saved with the store), which calibration_apply.py applies to every reading from then on.

Nobody turns a simulated vehicle by hand, so the accelerometer's and magnetometer's six
sides are taken by a scripted "user" (docs/calibration.md §3): while the vehicle rests on
its wheels, each live sample is re-expressed as the sample the same sensor would give on
the side being calibrated (its gravity / earth field in that pose, plus the sample's own
error: bias and noise stay those of the simulated sensor), and PX4's rest and orientation
detection runs on those. Nothing in the simulation is moved: flights are unaffected.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Generator, Sequence
from typing import Any

from sitl.atmosphere import isa
from sitl.magnetic import MagneticField, field_ned_tesla
from sitl.rotation import Quat, Vec3, euler_to_quat, quat_multiply, quat_rotate_inverse
from sitl.sensors import BaroReading, GpsReading, ImuReading, MagReading

from ..params import ParamStore
from .calibration_apply import (
    ACC_OFF,
    ACC_SCALE,
    BARO_OFF,
    BOARD_OFF,
    GAUSS_T,
    GYRO_OFF,
    IDENTITY,
    MAG_OFF,
    MAG_SCALE,
    NAMES,
    Correction,
)
from .events import Event, StatusText
from .status import OK, Ack, Result
from .types import EstimatedState

log = logging.getLogger(__name__)

GYRO, MAG, BARO, ACCEL, LEVEL = "gyro", "mag", "baro", "accel", "level"
KINDS = (GYRO, MAG, BARO, ACCEL, LEVEL)
G = 9.80665
INFO, CRITICAL = 6, 2
SIDES = ("back", "front", "left", "right", "up", "down")  # PX4's detect_orientation order
RIG_ORDER = ("down", "back", "front", "left", "right", "up")  # down first: it already rests so
SIDE_QUAT: dict[str, Quat] = {  # the vehicle's attitude (FRD -> NED) lying on each side
    "back": euler_to_quat(0.0, math.pi / 2, 0.0),  # tail down: reads +g on x
    "front": euler_to_quat(0.0, -math.pi / 2, 0.0),
    "left": euler_to_quat(-math.pi / 2, 0.0, 0.0),  # reads +g on y
    "right": euler_to_quat(math.pi / 2, 0.0, 0.0),
    "up": euler_to_quat(math.pi, 0.0, 0.0),  # upside down: reads +g on z
    "down": (1.0, 0.0, 0.0, 0.0),
}
# samples and times (simulated), shorter than PX4's where only the wait would grow
GYRO_SAMPLES = 250  # 1 s at 250 Hz
ACCEL_SAMPLES = 250  # per side (PX4: 750 at 1 kHz)
LEVEL_SAMPLES = 250
BARO_SAMPLES = 20
TURN_US = 500_000  # the scripted user turning the vehicle to the next side
STILL_US = 1_300_000  # PX4's still time before the orientation is detected
MAG_SIDE_US = 2_000_000  # one full turn about the vertical on each side (PX4: until enough points)
ORIENT_ERR_M_S2 = 5.0  # PX4 accel_err_thr
STILL_STD_M_S2 = 0.25  # PX4 normal_still_thr
MAX_GYRO_STD_RAD_S = 0.02
MAX_LEVEL_DEG = 20.0
MAX_ORIENT_FAILURES = 4
DEVICE_ID = {GYRO: 1310988, ACCEL: 1310988, MAG: 197388, BARO: 6620172}  # PX4 SITL's simulated sensors
DEFAULT_PRIO = 50

Tick = tuple[int, Sequence[Any], EstimatedState | None]
Job = Generator[None, Tick, None]


class _Failed(Exception):
    """Ends a calibration with `[cal] calibration failed: <reason>`."""


class Calibration:
    """The running calibration (at most one) and the correction in force."""

    def __init__(self, params: ParamStore, emit: Callable[[Event], None], magnetic: MagneticField | None = None):
        self.params = params
        self._emit = emit
        self._field_ned = field_ned_tesla(magnetic or MagneticField())
        self.kind: str | None = None
        self._job: Job | None = None
        self._gps: GpsReading | None = None
        self.correction = Correction.from_params(self._param)
        params.subscribe(self._on_param)

    # ------------------------------------------------------------------ autopilot side
    @property
    def busy(self) -> bool:
        return self._job is not None

    def tick(self, t_us: int, readings: Sequence[Any], est: EstimatedState | None) -> Sequence[Any]:
        """Advance a running calibration on the raw readings; return them corrected."""
        job = self._job
        if job is not None:
            try:
                job.send((t_us, readings, est))
            except StopIteration:
                self._end()
            except _Failed as e:
                self._text(f"[cal] calibration failed: {e}", CRITICAL)
                self._end()
        correction = self.correction
        return readings if correction is IDENTITY else correction.correct(readings)

    def start(self, kind: str, armed: bool) -> Result:
        """MAV_CMD_PREFLIGHT_CALIBRATION for one sensor: refused while armed or busy (PX4:
        TEMPORARILY_REJECTED), else ACCEPTED and run from the next tick."""
        if kind not in KINDS:
            return Result(Ack.UNSUPPORTED, f"{kind} calibration not supported")
        if armed:
            return self._refuse("Calibration denied: vehicle armed")
        if self._job is not None:
            return self._refuse(f"Calibration denied: {self.kind} calibration running")
        jobs: dict[str, Callable[[], Job]] = {
            GYRO: self._gyro,
            ACCEL: self._accel,
            MAG: self._mag,
            LEVEL: self._level,
            BARO: self._baro,
        }
        self.kind = kind
        self._job = jobs[kind]()
        next(self._job)  # run to its first wait: the "started" line goes out now
        return OK

    def cancel(self) -> Result:
        """All parameters zero: cancel a running calibration (PX4 calibrate_cancel_check)."""
        if self._job is not None:
            self._job.close()
            self._end()
            self._text("[cal] calibration cancelled", CRITICAL)
        return OK

    # ------------------------------------------------------------------ the calibrations
    def _gyro(self) -> Job:
        self._started(GYRO)
        samples: list[Vec3] = []
        last = 0
        while len(samples) < GYRO_SAMPLES:
            tick = yield
            samples.extend(self._imu(tick[1], gyro=True))
            pct = min(100, 100 * len(samples) // GYRO_SAMPLES) // 10 * 10
            if pct > last:
                last = pct
                self._text(f"[cal] progress <{pct}>")
        mean, std = _mean_std(samples[:GYRO_SAMPLES])
        if max(std) > MAX_GYRO_STD_RAD_S:
            raise _Failed("motion, hold still")
        self._save(GYRO, dict(zip(GYRO_OFF, mean, strict=True)))

    def _accel(self) -> Job:
        self._started(ACCEL)
        refs: dict[str, Vec3] = {}

        def measure(side: str) -> Job:
            self._text(f"[cal] Hold still, measuring {side} side")
            samples: list[Vec3] = []
            while len(samples) < ACCEL_SAMPLES:
                tick = yield
                samples.extend(self._on_side(side, a) for a in self._imu(tick[1], gyro=False))
            mean = _mean_std(samples[:ACCEL_SAMPLES])[0]
            refs[side] = mean
            self._text(f"[cal] {side} side result: [{mean[0]:.3f} {mean[1]:.3f} {mean[2]:.3f}]")
            # PX4 sends 17 per side (102 after six); MAVSDK drops a value above 100, so cap it
            self._text(f"[cal] progress <{min(100, 17 * len(refs))}>")

        yield from self._sides(measure)
        offsets, scales = accel_fit(refs)
        self._save(ACCEL, {**dict(zip(ACC_OFF, offsets, strict=True)), **dict(zip(ACC_SCALE, scales, strict=True))})

    def _mag(self) -> Job:
        self._started(MAG)
        points: list[Vec3] = []
        done = [0]

        def rotate(side: str) -> Job:
            self._text("[cal] Rotate vehicle")
            t0: int | None = None
            reported = 0
            while True:
                t_us, readings, est = yield
                t0 = t_us if t0 is None else t0
                for r in readings:
                    if type(r) is MagReading:
                        heading = 2 * math.pi * (r.t_us - t0) / MAG_SIDE_US
                        points.append(self._mag_on_side(side, heading, r.field_frd_tesla, est))
                pct = min(100, 100 * (t_us - t0) // MAG_SIDE_US)
                if pct >= reported + 25:
                    reported = pct // 25 * 25
                    total = (100 * done[0] + pct) // 6
                    self._text(f"[cal] {side} side calibration: progress <{total}>")
                if t_us - t0 >= MAG_SIDE_US:
                    done[0] += 1
                    return

        yield from self._sides(rotate)
        centre = sphere_centre(points)
        if centre is None:
            raise _Failed("mag sphere fit")
        off_gauss = tuple(c / GAUSS_T for c in centre)
        self._save(MAG, {**dict(zip(MAG_OFF, off_gauss, strict=True)), **{n: 1.0 for n in MAG_SCALE}})

    def _level(self) -> Job:
        """Board level: the accelerometer's mean tilt (offsets/scales applied, board offsets
        not) becomes SENS_BOARD_X_OFF / _Y_OFF in degrees, so the corrected vehicle reads level."""
        self._started(LEVEL)
        unboarded = Correction.from_params(self._param, board=False)
        samples: list[Vec3] = []
        last = 0
        while len(samples) < LEVEL_SAMPLES:
            tick = yield
            samples.extend(self._imu(unboarded.correct(tick[1]), gyro=False))
            pct = min(100, 100 * len(samples) // LEVEL_SAMPLES) // 20 * 20
            if pct > last:
                last = pct
                self._text(f"[cal] progress <{pct}>")
        fx, fy, fz = _mean_std(samples[:LEVEL_SAMPLES])[0]
        roll = math.degrees(math.atan2(-fy, -fz))
        pitch = math.degrees(math.atan2(fx, math.hypot(fy, fz)))
        if abs(roll) > MAX_LEVEL_DEG or abs(pitch) > MAX_LEVEL_DEG:
            raise _Failed("level: vehicle tilted too much")
        self._save(LEVEL, {BOARD_OFF[0]: roll, BOARD_OFF[1]: pitch})

    def _baro(self) -> Job:
        """Ground pressure against the GPS altitude (PX4 >= 1.14 calibrates the baro offset
        from GPS): CAL_BARO0_OFF is what the sensor reads above ISA pressure at that altitude."""
        self._started(BARO)
        pressures: list[float] = []
        while len(pressures) < BARO_SAMPLES:
            t_us, readings, est = yield
            self._imu(readings, gyro=False)  # for the GPS fix
            pressures.extend(r.pressure_pa for r in readings if type(r) is BaroReading)
        gps = self._gps
        if gps is None or gps.fix_type < 3:
            raise _Failed("no GPS altitude")
        self._text("[cal] progress <100>")
        offset = sum(pressures) / len(pressures) - isa(gps.alt_m)[0]
        self._save(BARO, {BARO_OFF: offset})

    # ------------------------------------------------------------------ the six sides
    def _sides(self, worker: Callable[[str], Job]) -> Job:
        """PX4's calibrate_from_orientation with the scripted user of docs/calibration.md §3."""
        done: set[str] = set()
        failures = 0
        while len(done) < len(SIDES):
            if failures > MAX_ORIENT_FAILURES:
                raise _Failed("timeout: no motion")
            self._text("[cal] pending: " + " ".join(s for s in SIDES if s not in done))
            self._text("[cal] hold vehicle still on a pending side")
            side = next(s for s in RIG_ORDER if s not in done)
            yield from self._wait(TURN_US)
            self._text("[cal] detected rest position, hold still...")
            orient = yield from self._detect(side)
            if orient is None:
                failures += 1
                self._text("[cal] detected motion, hold still...")
                continue
            if orient in done:
                failures += 1
                self._text(f"[cal] {orient} side already completed")
                continue
            failures = 0
            for _ in range(2):  # PX4 sends both of these twice
                self._text(f"[cal] {orient} orientation detected")
            yield from worker(orient)
            for _ in range(2):
                self._text(f"[cal] {orient} side done, rotate to a different side")
            done.add(orient)

    def _detect(self, side: str) -> Generator[None, Tick, str | None]:
        """The side the (synthesised) accelerometer says the vehicle rests on after STILL_US
        of rest; None if it moved."""
        samples: list[Vec3] = []
        t0: int | None = None
        while True:
            t_us, readings, est = yield
            t0 = t_us if t0 is None else t0
            samples.extend(self._on_side(side, a) for a in self._imu(readings, gyro=False))
            if t_us - t0 >= STILL_US:
                break
        if not samples:
            return None
        mean, std = _mean_std(samples)
        if max(std) > STILL_STD_M_S2:
            return None
        return classify(mean)

    # ------------------------------------------------------------------ helpers
    def _wait(self, duration_us: int) -> Job:
        t0: int | None = None
        while True:
            t_us = (yield)[0]
            t0 = t_us if t0 is None else t0
            if t_us - t0 >= duration_us:
                return

    def _imu(self, readings: Sequence[Any], gyro: bool) -> list[Vec3]:
        """The accelerometer (or gyro) samples among a tick's readings; remembers the GPS fix."""
        out = []
        for r in readings:
            kind = type(r)
            if kind is ImuReading:
                v = r.gyro_frd_rad_s if gyro else r.accel_frd_m_s2
                if v is not None:
                    out.append(v)
            elif kind is GpsReading:
                self._gps = r
        return out

    @staticmethod
    def _on_side(side: str, accel: Vec3) -> Vec3:
        """The resting vehicle's sample re-expressed on `side`: that side's gravity plus this
        sample's own error (its difference from a level vehicle's -g on z)."""
        g = quat_rotate_inverse(SIDE_QUAT[side], (0.0, 0.0, -G))
        return (g[0] + accel[0], g[1] + accel[1], g[2] + accel[2] + G)

    def _mag_on_side(self, side: str, heading: float, raw: Vec3, est: EstimatedState | None) -> Vec3:
        """As _on_side for the field: the earth field in the pose (side, turned to heading)
        plus the sample's difference from the field expected at the estimated attitude."""
        f = self._field_ned
        q_now = est.quaternion if est is not None else (1.0, 0.0, 0.0, 0.0)
        expected = quat_rotate_inverse(q_now, f)
        pose = quat_multiply(euler_to_quat(0.0, 0.0, heading), SIDE_QUAT[side])
        b = quat_rotate_inverse(pose, f)
        return (b[0] + raw[0] - expected[0], b[1] + raw[1] - expected[1], b[2] + raw[2] - expected[2])

    def _save(self, kind: str, values: dict[str, float]) -> None:
        if kind in DEVICE_ID:
            name = {GYRO: "GYRO", ACCEL: "ACC", MAG: "MAG", BARO: "BARO"}[kind]
            values = {**values, f"CAL_{name}0_ID": DEVICE_ID[kind]}
            if self._param(f"CAL_{name}0_PRIO") < 0:
                values[f"CAL_{name}0_PRIO"] = DEFAULT_PRIO
        for name, v in values.items():
            r = self.params.set(name, v)
            if not r.ok:
                raise _Failed("to set parameters")
        self._text(f"[cal] calibration done: {kind}")

    def _started(self, kind: str) -> None:
        self._text(f"[cal] calibration started: 2 {kind}")

    def _text(self, text: str, severity: int = INFO) -> None:
        self._emit(StatusText(severity, text))

    def _refuse(self, reason: str) -> Result:
        self._text(reason, 4)
        return Result(Ack.TEMPORARILY_REJECTED, reason)

    def _end(self) -> None:
        self._job = None
        self.kind = None

    def _param(self, name: str) -> float:
        return float(self.params.get(name))

    def _on_param(self, name: str, value: object) -> None:
        if name in NAMES:
            self.correction = Correction.from_params(self._param)


# ---------------------------------------------------------------------- pure maths
def classify(mean: Vec3) -> str | None:
    """PX4's detect_orientation: the side whose gravity is within 5 m/s^2 on every axis."""
    for side in SIDES:
        g = quat_rotate_inverse(SIDE_QUAT[side], (0.0, 0.0, -G))
        if all(abs(m - e) < ORIENT_ERR_M_S2 for m, e in zip(mean, g, strict=True)):
            return side
    return None


def accel_fit(refs: dict[str, Vec3]) -> tuple[Vec3, Vec3]:
    """PX4's six-side solution: offsets = midpoints of each axis' +g / -g readings; T =
    g * inverse of the offset-free +g readings; the scales are T's diagonal."""
    plus = (refs["back"], refs["left"], refs["up"])
    minus = (refs["front"], refs["right"], refs["down"])
    off = tuple((plus[i][i] + minus[i][i]) / 2 for i in range(3))
    a = [[plus[i][j] - off[j] for j in range(3)] for i in range(3)]
    inv = _inverse3(a)
    scales = (G * inv[0][0], G * inv[1][1], G * inv[2][2])
    return (off[0], off[1], off[2]), scales


def sphere_centre(points: Sequence[Vec3]) -> Vec3 | None:
    """Least-squares sphere centre: |p|^2 = 2 c.p + d, solved by its normal equations (on the
    points scaled to about unit size: a field in tesla would make them ill-conditioned)."""
    k = max((math.sqrt(x * x + y * y + z * z) for x, y, z in points), default=0.0)
    if not k > 0.0:
        return None
    n = [[0.0] * 5 for _ in range(4)]
    for px, py, pz in points:
        x, y, z = px / k, py / k, pz / k
        row = (2 * x, 2 * y, 2 * z, 1.0)
        rhs = x * x + y * y + z * z
        for i in range(4):
            for j in range(4):
                n[i][j] += row[i] * row[j]
            n[i][4] += row[i] * rhs
    sol = _solve(n)
    return None if sol is None else (sol[0] * k, sol[1] * k, sol[2] * k)


def _mean_std(samples: Sequence[Vec3]) -> tuple[Vec3, Vec3]:
    k = len(samples)
    mean = tuple(sum(s[i] for s in samples) / k for i in range(3))
    std = tuple(math.sqrt(sum((s[i] - mean[i]) ** 2 for s in samples) / k) for i in range(3))
    return (mean[0], mean[1], mean[2]), (std[0], std[1], std[2])


def _inverse3(a: list[list[float]]) -> list[list[float]]:
    aug = [row[:] + [1.0 if i == j else 0.0 for j in range(3)] for i, row in enumerate(a)]
    _eliminate(aug)
    return [row[3:] for row in aug]


def _solve(aug: list[list[float]]) -> list[float] | None:
    if not _eliminate(aug):
        return None
    return [row[-1] for row in aug]


def _eliminate(aug: list[list[float]]) -> bool:
    """Gauss-Jordan with partial pivoting, in place; False if singular."""
    n = len(aug)
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(aug[r][c]))
        scale = max((abs(aug[r][c2]) for r in range(n) for c2 in range(n)), default=1.0) or 1.0
        if abs(aug[p][c]) < 1e-12 * scale:
            return False
        aug[c], aug[p] = aug[p], aug[c]
        piv = aug[c][c]
        aug[c] = [v / piv for v in aug[c]]
        for r in range(n):
            if r != c and aug[r][c] != 0.0:
                f = aug[r][c]
                aug[r] = [v - f * w for v, w in zip(aug[r], aug[c], strict=True)]
    return True
