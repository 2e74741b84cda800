"""The sensors' configurations (sensors.py): rates, noise, biases, GPS latency and accuracy.

Default noise levels (1-sigma per sample, per axis) are those of PX4's Gazebo Classic
models at these rates, rounded: IMU white noise = noise density x sqrt(rate) (iris:
accel 0.00186 m/s^2/sqrt(Hz), gyro 0.000187 rad/s/sqrt(Hz) at 250 Hz -> 0.03, 0.003;
accel rounded up to 0.05 for vibration), magnetometer ~0.5 mGauss, barometer 1 Pa
(gazebo_barometer_plugin), GPS delay 0.1 s (Gazebo uses 0.12 s; 0.1 s keeps it a
multiple of common physics steps). GPS errors are kept small by default (5 cm slow error,
2 cm/s velocity noise), as quiet as PX4's own SITL GPS, so a hover holds within a few
centimetres as users of PX4 SITL expect; raise them in GpsConfig for a realistic receiver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, TypeVar


def _check_config(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{type(obj).__name__}.{f.name} must be a finite number, got {v!r}")
        if f.name == "rate_hz" or f.name.endswith("time_constant_s"):
            if v <= 0:
                raise ValueError(f"{type(obj).__name__}.{f.name} must be > 0, got {v!r}")
        elif f.name != "drift_pa_s" and v < 0:
            raise ValueError(f"{type(obj).__name__}.{f.name} must be >= 0, got {v!r}")


def _noise_fields(obj: object) -> list[str]:
    return [f.name for f in fields(obj) if f.metadata.get("noise")]  # type: ignore[arg-type]


def _noise(default: float) -> float:
    """A field that SensorConfig.noise_free() sets to zero."""
    return field(default=default, metadata={"noise": True})


@dataclass(frozen=True)
class ImuConfig:
    """Accelerometer + gyroscope: white noise per sample and bias random walk per sqrt(s)."""

    rate_hz: float = 250.0
    accel_noise_m_s2: float = _noise(0.05)
    accel_bias_rw_m_s2_sqrt_s: float = _noise(0.001)
    gyro_noise_rad_s: float = _noise(0.003)
    gyro_bias_rw_rad_s_sqrt_s: float = _noise(1e-4)

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class MagConfig:
    """Magnetometer: white noise (T) and bias random walk (T/sqrt(s); Gazebo 6.4e-6 G)."""

    rate_hz: float = 50.0
    noise_tesla: float = _noise(5e-8)
    bias_rw_tesla_sqrt_s: float = _noise(6.4e-10)

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class BaroConfig:
    """Barometer: white noise (Pa), bias random walk (Pa/sqrt(s)), linear drift (Pa/s).

    1 Pa is about 8.5 cm of altitude near sea level; 0.1 Pa/sqrt(s) wanders ~0.5 m/h.
    """

    rate_hz: float = 50.0
    noise_pa: float = _noise(1.0)
    bias_rw_pa_sqrt_s: float = _noise(0.1)
    drift_pa_s: float = _noise(0.0)

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class GpsConfig:
    """GPS: position = truth + Gauss-Markov error + white noise, velocity = truth + white noise.

    *_bias_m are the stationary 1-sigma of the slowly varying error per axis, with
    correlation time bias_time_constant_s (Gazebo gps_corellation_time 60 s).
    eph_m / epv_m are the reported accuracies (constant), about the modelled errors.
    """

    rate_hz: float = 10.0
    latency_s: float = 0.1
    horizontal_noise_m: float = _noise(0.1)
    horizontal_bias_m: float = _noise(0.05)
    vertical_noise_m: float = _noise(0.2)
    vertical_bias_m: float = _noise(0.1)
    bias_time_constant_s: float = 60.0
    velocity_horizontal_noise_m_s: float = _noise(0.02)
    velocity_vertical_noise_m_s: float = _noise(0.04)
    fix_type: int = 3  # MAVLink GPS_FIX_TYPE_3D_FIX
    satellites: int = 10
    eph_m: float = 0.8
    epv_m: float = 1.0

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class EscConfig:
    """ESC telemetry: how often every rotor's speed is reported (PX4's esc_status rate is of this order)."""

    rate_hz: float = 50.0

    def __post_init__(self) -> None:
        _check_config(self)


_C = TypeVar("_C", ImuConfig, MagConfig, BaroConfig, GpsConfig)  # a sensor config without_noise can zero


@dataclass(frozen=True)
class SensorConfig:
    imu: ImuConfig = ImuConfig()
    mag: MagConfig = MagConfig()
    baro: BaroConfig = BaroConfig()
    gps: GpsConfig = GpsConfig()
    esc: EscConfig = EscConfig()

    @classmethod
    def noise_free(cls) -> SensorConfig:
        """The default config with every noise, bias and drift term zero (rates, latency kept)."""
        return cls().without_noise()

    def without_noise(self) -> SensorConfig:
        """This config with every noise, bias and drift term zero."""

        def zero(c: _C) -> _C:
            zeros: dict[str, Any] = {name: 0.0 for name in _noise_fields(c)}
            return replace(c, **zeros)

        return SensorConfig(zero(self.imu), zero(self.mag), zero(self.baro), zero(self.gps), self.esc)
