"""Configuration of the built-in estimator: gains (1/s), noises (SI, 1-sigma), gates and timeouts (s)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

GPS_3D_FIX = 3  # GPS_FIX_TYPE_3D_FIX: the least fix the estimator fuses


@dataclass(frozen=True)
class EstimatorConfig:
    """Gains (1/s), noises (SI, 1-sigma), gates and timeouts (s) of Estimator."""

    gravity_m_s2: float = 9.80665
    # attitude (Mahony)
    tilt_gain: float = 0.5  # 1/s, tilt correction from accel (GPS-aided or gravity)
    heading_gain: float = 0.5  # 1/s, yaw correction from the magnetometer
    bias_gain: float = 0.05  # 1/s^2, gyro-bias integral gain
    tilt_baseline_s: float = 1.0  # GPS-aided tilt: velocity change compared over this long
    align_s: float = 1.0  # after initialisation: gains x align_gain, no bias learning
    align_gain: float = 5.0
    bias_limit_rad_s: float = 0.1  # |gyro bias| clamp per axis
    accel_gate_full: float = 0.05  # gravity reference at full weight while ||f| - g| < this * g
    accel_gate_zero: float = 0.15  # ... fading to zero weight at this * g
    mag_wait_s: float = 0.5  # initialise with heading 0 if no magnetometer by then
    # position / velocity Kalman filters
    accel_noise_m_s2_sqrt_hz: float = 0.05  # process noise on the NED acceleration
    baro_offset_noise_m_sqrt_s: float = 0.01  # random walk of the baro offset
    baro_offset_init_m: float = 1.0  # initial 1-sigma of the baro offset
    baro_noise_m: float = 0.15
    gps_pos_noise_min_m: float = 0.3  # floor under the fix's eph / epv
    gps_vel_noise_m_s: float = 0.1  # horizontal
    gps_vel_down_noise_m_s: float = 0.15
    gps_alt_correlation_s: float = 60.0  # correlation time of the GPS altitude error
    init_vel_noise_m_s: float = 0.5  # vertical velocity 1-sigma when baro initialises it
    innovation_gate: float = 5.0  # reject a measurement beyond this many sigma
    # validity
    gps_timeout_s: float = 1.0
    alt_timeout_s: float = 0.5
    gyro_timeout_s: float = 0.1
    max_dt_s: float = 0.02  # longest IMU interval integrated in one step
    history_len: int = 256  # IMU samples kept for delayed fusion (~1 s at 250 Hz)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"EstimatorConfig.{f.name} must be a finite number >= 0, got {v!r}")
        if not 0.0 <= self.accel_gate_full < self.accel_gate_zero:
            raise ValueError("EstimatorConfig: need 0 <= accel_gate_full < accel_gate_zero")
        if not isinstance(self.history_len, int) or self.history_len < 2:
            raise ValueError("EstimatorConfig.history_len must be an int >= 2")
        for name in (
            "gravity_m_s2",
            "gps_timeout_s",
            "alt_timeout_s",
            "gyro_timeout_s",
            "max_dt_s",
            "innovation_gate",
            "baro_noise_m",
            "gps_pos_noise_min_m",
            "gps_vel_noise_m_s",
            "gps_vel_down_noise_m_s",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"EstimatorConfig.{name} must be > 0")
