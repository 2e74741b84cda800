"""The built-in estimator on the real, noisy sensors: at rest, in a manoeuvre, GPS loss, determinism.

Errors are measured against the simulator's truth. The flight is flown by a small
cascaded controller written here on the TRUE state (position PD -> thrust vector ->
geometric attitude PD -> allocation), so the estimator is judged on its own.
Run with -s to see the measured cost per IMU update.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from firmware_bridge.autopilot.estimator import Estimator, EstimatorConfig, TruthEstimator
from firmware_bridge.autopilot.types import EstimatedState
from sitl import Airframe, Environment, SensorConfig, Simulation
from sitl.sensors import ImuReading

G = 9.80665
TILT_MAX = math.radians(25.0)


# --------------------------------------------------------------------------- helpers


def _rot(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _yaw(q):
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def attitude_errors(q_est, q_true):
    """(total rotation angle, tilt angle between the body z axes, yaw difference), rad."""
    w1, x1, y1, z1 = q_true
    w2, x2, y2, z2 = q_est
    dot = abs(w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2)
    total = 2 * math.acos(min(1.0, dot))
    tilt = math.acos(min(1.0, float(_rot(q_est)[:, 2] @ _rot(q_true)[:, 2])))
    return total, tilt, abs(_wrap(_yaw(q_est) - _yaw(q_true)))


class TrueStateController:
    """Cascaded PD on the true state: position -> thrust vector + yaw -> attitude -> motors."""

    def __init__(self, af: Airframe):
        self.af = af
        kf = af.thrust_coefficient_n_s2_rad2
        self.alloc_inv = np.linalg.inv(np.vstack([np.full(4, kf), np.array(af.moment_matrix)]))
        self.J = np.array(af.inertia_kg_m2)

    def __call__(self, s, p_ref, v_ref, a_ref, yaw_ref):
        af = self.af
        p, v = np.array(s.position_ned), np.array(s.velocity_ned)
        a = 2.25 * (np.asarray(p_ref) - p) + 2.7 * (np.asarray(v_ref) - v) + np.asarray(a_ref)
        ah = math.hypot(a[0], a[1])
        amax = (G - a[2]) * math.tan(TILT_MAX)
        if ah > amax:
            a[:2] *= amax / ah
        f = a - np.array([0.0, 0.0, G])  # desired specific force, NED
        zb = -f / np.linalg.norm(f)
        xc = np.array([math.cos(yaw_ref), math.sin(yaw_ref), 0.0])
        yb = np.cross(zb, xc)
        yb /= np.linalg.norm(yb)
        rd = np.column_stack([np.cross(yb, zb), yb, zb])
        r = _rot(s.quaternion)
        em = 0.5 * (rd.T @ r - r.T @ rd)
        e_r = np.array([em[2, 1], em[0, 2], em[1, 0]])
        w = np.array(s.rate_frd)
        tau = self.J @ (-225.0 * e_r - 27.0 * w) + np.cross(w, self.J @ w)
        thrust = af.mass_kg * float(-f @ r[:, 2])
        w2 = np.clip(self.alloc_inv @ np.array([thrust, *tau]), af.speed_min_rad_s**2, af.speed_max_rad_s**2)
        return [af.command_for_speed(math.sqrt(x)) for x in w2]


def lissajous(t):
    """Hover 2 s, then a 3-D Lissajous (starting with a step in acceleration) with accelerations
    up to ~4 m/s^2 (tilts ~20 deg), +-1.5 m of climb and sink, and yaw swings of +-80 deg."""
    if t < 2.0:
        return (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0
    t -= 2.0
    (wx, ax), (wy, ay), (wz, az) = (0.6, 6.0), (0.9, 3.5), (0.5, 1.5)
    p = (ax * (1 - math.cos(wx * t)), ay * (1 - math.cos(wy * t)), -10.0 - az * (1 - math.cos(wz * t)))
    v = (ax * wx * math.sin(wx * t), ay * wy * math.sin(wy * t), -az * wz * math.sin(wz * t))
    a = (ax * wx * wx * math.cos(wx * t), ay * wy * wy * math.cos(wy * t), -az * wz * wz * math.cos(wz * t))
    return p, v, a, 1.4 * math.sin(0.3 * t)


def hover_ref(_t):
    return (0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.3


def make_sim(reference=None, seed: int = 0) -> Simulation:
    """The x500 with default (noisy) sensors: on the reference's start state, else at rest on the ground."""
    af = Airframe.load("x500")
    if reference is None:
        init = dict(euler=(0.0, 0.0, 0.7))
    else:
        p, v, _, yaw = reference(0.0)
        init = dict(position_ned=p, velocity_ned=v, euler=(0.0, 0.0, yaw), rotor_speeds=[af.hover_speed_rad_s] * 4)
    return Simulation(af, Environment(), SensorConfig(), seed=seed, **init)


def fly(sim, seconds, reference=None, est=None, cost=None, events=None):
    """Step sim for `seconds`, updating est on every batch of readings and, with a reference,
    controlling on the true state at 250 Hz. Returns (est, [(estimate, truth at its t)] per IMU
    sample). events maps t_us -> callable(sim); cost, a list, collects (update() time in us,
    IMU sample alone) for every update with an IMU sample.
    """
    est = est or Estimator(sim.environment.home, sim.environment.magnetic)
    ctl = TrueStateController(sim.vehicle.airframe) if reference is not None else None
    steps = round(seconds * 1e6 / sim.physics_dt_us)
    out = []
    events = dict(events or {})
    for _ in range(steps):
        t = sim.t_us
        if t in events:
            events.pop(t)(sim)
        due = t >= sim.sensors.next_due_us
        truth = sim.truth() if due else None
        readings = sim.step()
        if not readings:
            continue
        imu = any(type(r) is ImuReading for r in readings)
        if cost is not None and imu:
            t0 = time.perf_counter_ns()
            e = est.update(t, readings)
            cost.append(((time.perf_counter_ns() - t0) * 1e-3, len(readings) == 1))
        else:
            e = est.update(t, readings)
        if imu:
            out.append((e, truth))
            if ctl is not None:
                s = sim.vehicle.state
                sim.commands = ctl(s, *reference(sim.t_us * 1e-6))
    return est, out


def errors(samples, t_from_s=0.0):
    """Max errors over samples after t_from_s: dict of attitude/tilt/yaw (deg), pos h/v (m), vel (m/s)."""
    m = dict(att=0.0, tilt=0.0, yaw=0.0, pos_h=0.0, pos_v=0.0, vel=0.0)
    for e, tr in samples:
        if tr.t_us < t_from_s * 1e6:
            continue
        tot, tilt, yaw = attitude_errors(e.quaternion, tr.quaternion)
        dp = [a - b for a, b in zip(e.position_ned, tr.position_ned)]
        dv = [a - b for a, b in zip(e.velocity_ned, tr.velocity_ned)]
        m["att"] = max(m["att"], math.degrees(tot))
        m["tilt"] = max(m["tilt"], math.degrees(tilt))
        m["yaw"] = max(m["yaw"], math.degrees(yaw))
        m["pos_h"] = max(m["pos_h"], math.hypot(dp[0], dp[1]))
        m["pos_v"] = max(m["pos_v"], abs(dp[2]))
        m["vel"] = max(m["vel"], math.sqrt(sum(x * x for x in dv)))
    return m


def record(sim, seconds):
    """The batches of readings of `seconds` of sim (no control), as (t_us, readings)."""
    out = []
    for _ in range(round(seconds * 1e6 / sim.physics_dt_us)):
        t = sim.t_us
        readings = sim.step()
        if readings:
            out.append((t, readings))
    return out


# --------------------------------------------------------------------------- tests


def test_before_any_reading_nothing_is_valid():
    e = Estimator(Environment().home).update(0, [])
    assert not (e.attitude_valid or e.local_position_valid or e.altitude_valid or e.global_position_valid)


def test_at_rest_on_the_ground_for_20_s():
    sim = make_sim()
    est, out = fly(sim, 20.0)
    first = out[0][0]
    assert first.attitude_valid and first.altitude_valid
    tot, tilt, yaw = attitude_errors(first.quaternion, out[0][1].quaternion)
    assert math.degrees(tilt) < 1.0 and math.degrees(yaw) < 3.0  # right at once, from accel + mag
    m = errors(out, t_from_s=0.5)  # the first GPS fix arrives at 0.1 s
    print(f"\nat rest: max errors { ({k: round(v, 3) for k, v in m.items()}) }")
    assert m["tilt"] < 1.0 and m["yaw"] < 3.0
    assert m["pos_h"] < 1.0 and m["pos_v"] < 0.5 and m["vel"] < 0.1
    assert all(
        e.attitude_valid and e.local_position_valid and e.altitude_valid and e.global_position_valid
        for e, _ in out
        if e.t_us >= 200_000
    )
    assert max(abs(b) for b in est.gyro_bias) < 0.01
    st = est.status
    assert st["tilt_source"] == "gps" and st["resets"]["horizontal"] == 0


def test_flying_a_manoeuvre_tracks_the_truth():
    sim = make_sim(lissajous)
    cost: list[float] = []
    est, out = fly(sim, 30.0, lissajous, cost=cost)
    tilts = [math.degrees(attitude_errors(tr.quaternion, (1.0, 0.0, 0.0, 0.0))[1]) for _, tr in out]
    speeds = [math.sqrt(sum(v * v for v in tr.velocity_ned)) for _, tr in out]
    yaws = [_yaw(tr.quaternion) for _, tr in out]
    assert 18.0 < max(tilts) < 30.0 and max(speeds) > 3.0 and max(yaws) - min(yaws) > math.radians(120)
    assert not sim.vehicle.contact.crashed
    m = errors(out, t_from_s=0.5)
    print(
        f"\nflying: max true tilt {max(tilts):.1f} deg, speed {max(speeds):.1f} m/s; "
        f"max errors { ({k: round(v, 3) for k, v in m.items()}) }"
    )
    assert m["att"] < 2.0 and m["vel"] < 0.3 and math.hypot(m["pos_h"], m["pos_v"]) < 1.5
    assert all(e.attitude_valid and e.local_position_valid and e.altitude_valid for e, _ in out[50:])
    every = sorted(us for us, _ in cost)
    alone = sorted(us for us, only_imu in cost if only_imu)
    print(
        f"estimator cost per update() with an IMU sample: mean {sum(every) / len(every):.1f} us, "
        f"median {every[len(every) // 2]:.1f} us, 99th percentile {every[int(len(every) * 0.99)]:.1f} us "
        f"({len(every)} updates); IMU sample alone: mean {sum(alone) / len(alone):.1f} us, "
        f"median {alone[len(alone) // 2]:.1f} us"
    )


def test_gps_loss_drops_horizontal_validity_keeps_altitude_and_recovers():
    cfg = EstimatorConfig()
    sim = make_sim(hover_ref)
    off_s, on_s = 5.0, 12.0
    events = {
        round(off_s * 1e6): lambda s: s.sensors.set_fault("gps", "off"),
        round(on_s * 1e6): lambda s: s.sensors.set_fault("gps", None),
    }
    est, out = fly(sim, 16.0, hover_ref, est=Estimator(Environment().home, config=cfg), events=events)

    def during(a_s, b_s):
        return [(e, tr) for e, tr in out if a_s * 1e6 <= e.t_us < b_s * 1e6]

    # still valid until the timeout after the last fix (delivered just before off_s)
    assert all(e.local_position_valid and e.global_position_valid for e, _ in during(off_s, off_s + 0.8))
    lost = during(off_s + cfg.gps_timeout_s + 0.1, on_s)
    assert lost and not any(e.local_position_valid or e.global_position_valid for e, _ in lost)
    assert all(e.altitude_valid and e.attitude_valid for e, _ in lost)
    assert errors(lost)["pos_v"] < 0.5 and errors(lost)["tilt"] < 1.0  # baro keeps the height
    back = during(on_s + 0.2, 16.0)
    assert all(e.local_position_valid and e.global_position_valid and e.altitude_valid for e, _ in back)
    m = errors(back)
    assert m["pos_h"] < 1.5 and m["vel"] < 0.3
    assert est.status["resets"]["horizontal"] == 1


def test_same_seed_gives_identical_estimates_and_reset_replays():
    a = [e for e, _ in fly(make_sim(lissajous, seed=5), 3.0, lissajous)[1]]
    b = [e for e, _ in fly(make_sim(lissajous, seed=5), 3.0, lissajous)[1]]
    assert a == b
    c = [e for e, _ in fly(make_sim(lissajous, seed=6), 3.0, lissajous)[1]]
    assert a != c
    batches = record(make_sim(seed=2), 2.0)
    est = Estimator(Environment().home)
    first = [est.update(t, r) for t, r in batches]
    est.reset()
    assert [est.update(t, r) for t, r in batches] == first


def test_truth_estimator_returns_the_truth_all_valid():
    sim = make_sim(hover_ref)
    truth = sim.truth()
    readings = sim.step()
    e = TruthEstimator().update(0, readings, lambda: truth)
    assert isinstance(e, EstimatedState)
    assert (e.position_ned, e.velocity_ned, e.quaternion, e.rate_frd) == (
        truth.position_ned,
        truth.velocity_ned,
        truth.quaternion,
        truth.rate_frd,
    )
    assert e.attitude_valid and e.local_position_valid and e.altitude_valid and e.global_position_valid
    with pytest.raises(ValueError):
        TruthEstimator().update(0, readings)
    # the same call works on both, so the autopilot can swap them
    for est in (Estimator(Environment().home), TruthEstimator()):
        est.update(0, readings, lambda: truth)


def test_config_is_checked():
    with pytest.raises(ValueError):
        EstimatorConfig(tilt_gain=-1.0)
    with pytest.raises(ValueError):
        EstimatorConfig(accel_gate_full=0.2, accel_gate_zero=0.1)
    with pytest.raises(ValueError):
        EstimatorConfig(gps_timeout_s=0.0)
