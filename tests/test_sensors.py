"""Sensor suite: scheduling, noise-free truth, noise statistics, determinism, faults."""

import math

import numpy as np
import pytest

from sitl.atmosphere import isa
from sitl.geodesy import Home, geodetic_to_ned
from sitl.magnetic import MagneticField, field_ned_tesla
from sitl.noise import RunRandom
from sitl.rotation import euler_to_quat, quat_rotate_inverse
from sitl.sensors import (
    BaroConfig,
    BaroReading,
    GpsConfig,
    GpsReading,
    ImuConfig,
    ImuReading,
    MagConfig,
    MagReading,
    SensorConfig,
    SensorSuite,
    Truth,
)

G = 9.80665
HOME = Home()
MAG = MagneticField()


def level_at_rest(t_us=0, position=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0)):
    return Truth(t_us, position, (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), (0.0, 0.0, -G))


def make_suite(config=None, seed=1, dt_us=1000):
    return SensorSuite(config or SensorConfig(), HOME, MAG, RunRandom(seed), dt_us)


def run(suite, t_end_us, truth=level_at_rest, dt_us=None, inclusive=True):
    """Drive the suite like the physics loop; returns all readings."""
    dt_us = dt_us or suite.physics_dt_us
    out = []
    for t in range(0, t_end_us + (1 if inclusive else 0), dt_us):
        if t >= suite.next_due_us:
            out += suite.sample(t, lambda t=t: truth(t))
    return out


def of(readings, cls):
    return [r for r in readings if isinstance(r, cls)]


# ------------------------------------------------------------------ magnetic field


def test_field_ned():
    n, e, d = field_ned_tesla(MagneticField(math.radians(90.0), math.radians(60.0), 50e-6))
    assert (n, e, d) == pytest.approx((0.0, 25e-6, 50e-6 * math.sqrt(3) / 2), abs=1e-15)
    n, e, d = field_ned_tesla(MAG)
    assert math.hypot(n, e, d) == pytest.approx(48.5e-6)
    assert n > 0 and 0 < e < n and d > 0
    assert math.degrees(math.atan2(d, math.hypot(n, e))) == pytest.approx(63.3)
    assert field_ned_tesla(MagneticField(0.0, math.radians(-30.0), 40e-6))[2] < 0  # southern hemisphere
    with pytest.raises(ValueError):
        MagneticField(inclination_rad=2.0)


# ------------------------------------------------------------------ configs


def test_noise_free_zeros_noise_keeps_rates():
    nf = SensorConfig.noise_free()
    d = SensorConfig()
    assert nf.imu == ImuConfig(
        rate_hz=d.imu.rate_hz,
        accel_noise_m_s2=0,
        accel_bias_rw_m_s2_sqrt_s=0,
        gyro_noise_rad_s=0,
        gyro_bias_rw_rad_s_sqrt_s=0,
    )
    assert nf.mag == MagConfig(rate_hz=50, noise_tesla=0, bias_rw_tesla_sqrt_s=0)
    assert nf.baro == BaroConfig(rate_hz=50, noise_pa=0, bias_rw_pa_sqrt_s=0, drift_pa_s=0)
    g = nf.gps
    assert (g.rate_hz, g.latency_s, g.fix_type, g.satellites, g.eph_m, g.epv_m) == (10, 0.1, 3, 10, 0.8, 1.0)
    assert (
        g.horizontal_noise_m,
        g.horizontal_bias_m,
        g.vertical_noise_m,
        g.vertical_bias_m,
        g.velocity_horizontal_noise_m_s,
        g.velocity_vertical_noise_m_s,
    ) == (0, 0, 0, 0, 0, 0)


def test_config_validation():
    with pytest.raises(ValueError):
        ImuConfig(rate_hz=0)
    with pytest.raises(ValueError):
        ImuConfig(accel_noise_m_s2=-1)
    with pytest.raises(ValueError):
        GpsConfig(latency_s=math.nan)
    BaroConfig(drift_pa_s=-0.01)  # drift may have either sign


@pytest.mark.parametrize(
    "config, name",
    [
        (SensorConfig(imu=ImuConfig(rate_hz=300)), "imu"),  # 3333.3 us
        (SensorConfig(mag=MagConfig(rate_hz=400)), "mag"),  # 2500 us, not a multiple of 1000
        (SensorConfig(baro=BaroConfig(rate_hz=30)), "baro"),
        (SensorConfig(gps=GpsConfig(rate_hz=7)), "gps"),
        (SensorConfig(gps=GpsConfig(latency_s=0.1205)), "gps: latency"),
    ],
)
def test_period_must_be_whole_physics_steps(config, name):
    with pytest.raises(ValueError, match=name):
        make_suite(config)


def test_physics_dt_validation():
    with pytest.raises(ValueError):
        make_suite(dt_us=0)
    make_suite(dt_us=4000)  # 250 Hz physics: every default period is still whole steps


# ------------------------------------------------------------------ noise-free truth


def test_noise_free_level_at_rest():
    readings = run(make_suite(SensorConfig.noise_free()), 300_000)
    imu = of(readings, ImuReading)
    assert imu and all(r.accel_frd_m_s2 == (0.0, 0.0, -G) and r.gyro_frd_rad_s == (0.0, 0.0, 0.0) for r in imu)
    assert imu[0].temperature_c == pytest.approx(isa(HOME.alt_m)[1] - 273.15)
    baro = of(readings, BaroReading)
    p0, t0, _ = isa(HOME.alt_m)
    assert baro and all(r.pressure_pa == p0 for r in baro)
    assert baro[0].temperature_c == pytest.approx(t0 - 273.15)
    assert baro[0].pressure_alt_m == pytest.approx(HOME.alt_m, abs=1e-9)
    gps = of(readings, GpsReading)
    assert gps and all((r.lat_deg, r.lon_deg, r.alt_m) == (HOME.lat_deg, HOME.lon_deg, HOME.alt_m) for r in gps)
    assert all(r.velocity_ned_m_s == (0.0, 0.0, 0.0) for r in gps)
    assert (gps[0].fix_type, gps[0].satellites, gps[0].eph_m, gps[0].epv_m) == (3, 10, 0.8, 1.0)
    mag = of(readings, MagReading)
    assert mag and all(r.field_frd_tesla == pytest.approx(field_ned_tesla(MAG), abs=1e-18) for r in mag)


def test_noise_free_moving_vehicle():
    q = euler_to_quat(0.1, -0.2, 2.5)
    pos, vel = (120.0, -340.0, -55.0), (3.0, -1.0, 0.5)
    truth = Truth(0, pos, vel, q, (0.1, 0.2, -0.3), (0.5, -0.2, -9.0))
    suite = make_suite(SensorConfig.noise_free())
    readings = run(suite, 200_000, lambda t: truth)
    imu = of(readings, ImuReading)[0]
    assert imu.accel_frd_m_s2 == truth.specific_force_frd and imu.gyro_frd_rad_s == truth.rate_frd
    mag = of(readings, MagReading)[0]
    assert mag.field_frd_tesla == pytest.approx(quat_rotate_inverse(q, field_ned_tesla(MAG)), abs=1e-18)
    baro = of(readings, BaroReading)[0]
    assert baro.pressure_pa == isa(HOME.alt_m + 55.0)[0]
    assert baro.pressure_alt_m == pytest.approx(HOME.alt_m + 55.0, abs=1e-8)
    gps = of(readings, GpsReading)[0]
    assert geodetic_to_ned(HOME, gps.lat_deg, gps.lon_deg, gps.alt_m) == pytest.approx(pos, abs=1e-6)
    assert gps.velocity_ned_m_s == vel


# ------------------------------------------------------------------ scheduling


def test_rates_over_one_second():
    """1 kHz physics, t = 0 .. 1 s inclusive (1001 steps): ticks at 0, P, 2P, ..., 1 s."""
    suite = make_suite(SensorConfig.noise_free())
    calls = []
    readings = []
    for t in range(0, 1_000_001, 1000):
        if t >= suite.next_due_us:
            readings += suite.sample(t, lambda t=t: calls.append(t) or level_at_rest(t))
    imu, mag, baro, gps = (of(readings, c) for c in (ImuReading, MagReading, BaroReading, GpsReading))
    assert len(imu) == 251 and [r.t_us for r in imu] == list(range(0, 1_000_001, 4000))
    assert len(mag) == 51 and [r.t_us for r in mag] == list(range(0, 1_000_001, 20_000))
    assert len(baro) == 51
    # measured at 0, 0.1, ..., 1.0 s; delivered 0.1 s later: 10 delivered by t = 1 s
    assert [r.measured_t_us for r in gps] == list(range(0, 900_001, 100_000))
    assert all(r.t_us - r.measured_t_us == 100_000 for r in gps)
    assert len(calls) == 251 == len(set(calls))  # truth only at IMU ticks (the others coincide), once each
    assert suite.next_due_us == 1_004_000


def test_half_open_second_and_cheap_check():
    suite = make_suite()
    readings = run(suite, 1_000_000, inclusive=False)
    assert len(of(readings, ImuReading)) == 250 and len(of(readings, GpsReading)) == 9


def test_next_due_includes_pending_gps():
    cfg = SensorConfig(
        imu=ImuConfig(rate_hz=10),
        mag=MagConfig(rate_hz=10),
        baro=BaroConfig(rate_hz=10),
        gps=GpsConfig(rate_hz=1, latency_s=0.05),
    )
    suite = make_suite(cfg.without_noise())
    calls = []
    assert len(suite.sample(0, lambda: calls.append(0) or level_at_rest())) == 3
    assert suite.next_due_us == 50_000  # the GPS reading in flight
    assert suite.sample(10_000, lambda: calls.append(1)) == []  # before next_due: nothing, no truth
    (gps,) = suite.sample(50_000, lambda: calls.append(2))  # delivery only: no truth needed
    assert isinstance(gps, GpsReading) and (gps.t_us, gps.measured_t_us) == (50_000, 0)
    assert calls == [0] and suite.next_due_us == 100_000


def test_late_call_resumes_on_grid():
    suite = make_suite(SensorConfig.noise_free())
    suite.sample(0, level_at_rest)
    readings = suite.sample(9000, lambda: level_at_rest(9000))  # IMU ticks 4000 and 8000 missed
    assert [r.t_us for r in of(readings, ImuReading)] == [9000]
    assert suite.next_due_us == 12_000


def test_zero_latency_gps_delivered_at_once():
    suite = make_suite(SensorConfig(gps=GpsConfig(latency_s=0.0)))
    (gps,) = of(suite.sample(0, level_at_rest), GpsReading)
    assert gps.t_us == gps.measured_t_us == 0


# ------------------------------------------------------------------ noise


def test_accel_and_gyro_noise_statistics():
    cfg = SensorConfig()
    suite = make_suite(cfg, seed=5, dt_us=4000)
    imu = of(run(suite, 4000 * 4999), ImuReading)
    assert len(imu) == 5000
    acc = np.array([r.accel_frd_m_s2 for r in imu]) - (0.0, 0.0, -G)
    gyr = np.array([r.gyro_frd_rad_s for r in imu])
    for axis in range(3):
        assert acc[:, axis].std() == pytest.approx(cfg.imu.accel_noise_m_s2, rel=0.10)
        assert gyr[:, axis].std() == pytest.approx(cfg.imu.gyro_noise_rad_s, rel=0.10)
    # axes are independent
    assert abs(np.corrcoef(acc[:, 0], acc[:, 1])[0, 1]) < 0.1


def test_bias_random_walk_grows_as_sqrt_time():
    """White noise off: the accel error is the bias random walk alone, var = rw^2 t."""
    rw = 0.01
    cfg = SensorConfig.noise_free()
    cfg = SensorConfig(
        imu=ImuConfig(
            accel_noise_m_s2=0.0, accel_bias_rw_m_s2_sqrt_s=rw, gyro_noise_rad_s=0.0, gyro_bias_rw_rad_s_sqrt_s=0.0
        ),
        mag=cfg.mag,
        baro=cfg.baro,
        gps=cfg.gps,
    )
    finals = []
    for seed in range(300):
        suite = make_suite(cfg, seed=seed, dt_us=4000)
        for t in range(0, 1_000_001, 4000):
            readings = suite.sample(t, level_at_rest)
        finals.append(of(readings, ImuReading)[0].accel_frd_m_s2[0])
    assert np.std(finals) == pytest.approx(rw * math.sqrt(1.0), rel=0.15)


def test_noisy_sensors_are_noisy_and_plausible():
    readings = run(make_suite(seed=9), 2_000_000)
    baro = np.array([r.pressure_pa for r in of(readings, BaroReading)])
    assert baro.std() == pytest.approx(1.0, rel=0.3)
    assert abs(baro.mean() - isa(HOME.alt_m)[0]) < 3.0
    alt = [r.pressure_alt_m for r in of(readings, BaroReading)]
    assert all(abs(a - HOME.alt_m) < 1.0 for a in alt)
    mag = np.array([r.field_frd_tesla for r in of(readings, MagReading)])
    assert mag.std(axis=0) == pytest.approx([5e-8] * 3, rel=0.3)
    for r in of(readings, GpsReading):
        n, e, d = geodetic_to_ned(HOME, r.lat_deg, r.lon_deg, r.alt_m)
        assert math.hypot(n, e) < 5.0 and abs(d) < 5.0
        assert max(map(abs, r.velocity_ned_m_s)) < 0.5


def test_same_seed_identical_readings():
    a = run(make_suite(seed=11), 1_000_000)
    b = run(make_suite(seed=11), 1_000_000)
    c = run(make_suite(seed=12), 1_000_000)
    assert a == b
    assert a != c


# ------------------------------------------------------------------ faults


def test_fault_names_validated():
    suite = make_suite()
    with pytest.raises(ValueError):
        suite.set_fault("lidar", "off")
    with pytest.raises(ValueError):
        suite.set_fault("gps", "jammed")
    suite.set_fault("imu", "off")
    assert suite.faults == {"accel": "off", "gyro": "off", "mag": None, "baro": None, "gps": None}


def test_fault_off():
    suite = make_suite()
    run(suite, 100_000)
    for s in ("imu", "mag", "baro", "gps"):
        suite.set_fault(s, "off")
    readings = []
    for t in range(101_000, 1_000_001, 1000):
        if t >= suite.next_due_us:
            readings += suite.sample(t, lambda t=t: level_at_rest(t))
    assert readings == []  # including the GPS reading that was in flight when the fault hit


def test_fault_accel_off_keeps_gyro():
    suite = make_suite()
    suite.set_fault("accel", "off")
    imu = of(suite.sample(0, level_at_rest), ImuReading)[0]
    assert imu.accel_frd_m_s2 is None and imu.gyro_frd_rad_s is not None


def test_fault_stuck_repeats_last_value_with_new_timestamps():
    suite = make_suite(seed=3)
    before = run(suite, 500_000)
    for s in ("imu", "mag", "baro", "gps"):
        suite.set_fault(s, "stuck")
    after = []

    def moving(t: int) -> Truth:
        return Truth(
            t, (5.0, 5.0, -20.0), (1.0, 0.0, 0.0), euler_to_quat(0.3, 0.0, 1.0), (0.5, 0.0, 0.0), (1.0, 0.0, -9.0)
        )

    for t in range(501_000, 1_000_001, 1000):
        if t >= suite.next_due_us:
            after += suite.sample(t, lambda t=t: moving(t))
    for cls, fields in [
        (ImuReading, ("accel_frd_m_s2", "gyro_frd_rad_s")),
        (MagReading, ("field_frd_tesla",)),
        (BaroReading, ("pressure_pa", "temperature_c", "pressure_alt_m")),
        (GpsReading, ("lat_deg", "lon_deg", "alt_m", "velocity_ned_m_s")),
    ]:
        last, stuck = of(before, cls)[-1], of(after, cls)
        assert stuck, cls
        assert all(getattr(r, f) == getattr(last, f) for r in stuck for f in fields), cls
        ts = [r.t_us for r in stuck]
        assert ts == sorted(ts) and ts[0] > last.t_us
    # clearing the fault gives exactly what a fault-free suite would: faults do not shift the noise
    for s in ("imu", "mag", "baro", "gps"):
        suite.set_fault(s, None)
    ref = make_suite(seed=3)
    run(ref, 500_000)
    for t in range(501_000, 1_000_001, 1000):
        if t >= ref.next_due_us:
            ref.sample(t, lambda t=t: moving(t))
    a = suite.sample(1_004_000, lambda: moving(1_004_000))
    b = ref.sample(1_004_000, lambda: moving(1_004_000))
    assert a == b and a


def test_stuck_before_any_reading_freezes_first_value():
    suite = make_suite()
    suite.set_fault("baro", "stuck")
    baro = of(run(suite, 100_000), BaroReading)
    assert len(baro) == 6 and len({r.pressure_pa for r in baro}) == 1
