"""Rigid-body physics invariants, each with its tolerance (issue 2, section 8)."""

import dataclasses
import math

import numpy as np
import pytest

from conftest import without_drag
from sitl import rotation as rot
from sitl.airframe import Airframe
from sitl.dynamics import Inputs, make_derivative
from sitl.environment import Environment
from sitl.reference import euler_model_rk4
from sitl.vehicle import Vehicle
from sitl.wind import Gust, WindConfig

G = 9.80665


def test_hover_holds_position(x500):
    v = Vehicle(x500, Environment(), position_ned=(0, 0, -10), rotor_speeds=[x500.hover_speed_rad_s] * 4)
    for _ in range(10_000):
        v.step(0.001, [x500.hover_command] * 4)
    s = v.state
    assert s.t_us == 10_000_000
    assert max(abs(a - b) for a, b in zip(s.position_ned, (0, 0, -10))) < 1e-6


def test_free_fall_follows_g_t2_over_2(x500):
    v = Vehicle(without_drag(x500), Environment(), position_ned=(0, 0, -100))
    off = [math.nan] * 4
    worst = 0.0
    for k in range(1, 4001):
        v.step(0.001, off)
        t = k * 1e-3
        worst = max(worst, abs(v.state.position_ned[2] - (-100 + 0.5 * G * t * t)))
    assert worst < 1e-6


def tumbling_airframe() -> Airframe:
    q = np.array(rot.euler_to_matrix(0.3, 0.2, 0.1))
    inertia = q @ np.diag([0.02, 0.03, 0.045]) @ q.T
    base = dataclasses.asdict(Airframe.load("x500"))
    data = {
        "name": "tumbler",
        "body": {"mass_kg": 1.0, "inertia_kg_m2": inertia.tolist()},
        "motors": {
            k: base[k]
            for k in (
                "thrust_coefficient_n_s2_rad2",
                "moment_per_thrust_m",
                "speed_min_rad_s",
                "speed_max_rad_s",
                "time_constant_up_s",
                "time_constant_down_s",
            )
        },
        "rotors": [
            {"position_frd_m": list(r["position_frd_m"]), "spin": "ccw" if r["spin"] > 0 else "cw"}
            for r in base["rotors"]
        ],
    }
    return Airframe.from_dict(data), q


def test_torque_free_tumble_conserves_momentum_and_energy():
    af, principal = tumbling_airframe()
    inertia = np.array(af.inertia_kg_m2)
    w0 = principal @ np.array([0.01, 3.0, 0.01])  # about the intermediate axis, slightly off
    v = Vehicle(af, Environment(gravity_m_s2=0.0), position_ned=(0, 0, -100), rate_frd=w0.tolist())

    def invariants():
        s = v.state
        w = np.array(s.rate_frd)
        return np.array(rot.quat_to_matrix(s.quaternion)) @ inertia @ w, 0.5 * w @ inertia @ w, w

    l0, e0, _ = invariants()
    intermediate = []
    off = [math.nan] * 4
    for k in range(20_000):
        v.step(0.001, off)
        if k % 50 == 0:
            h, e, w = invariants()
            assert np.linalg.norm(h - l0) / np.linalg.norm(l0) < 1e-8
            assert abs(e - e0) / e0 < 1e-8
            intermediate.append((principal.T @ w)[1])
    assert min(intermediate) < -2.5 and max(intermediate) > 2.5  # the intermediate-axis flip happened


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_quaternion_model_matches_seed_euler_model():
    af = dataclasses.replace(Airframe.load("seed_plus"), time_constant_up_s=0.0, time_constant_down_s=0.0)
    v = Vehicle(af, Environment(), position_ned=(0, 0, -100), rotor_speeds=[af.hover_speed_rad_s] * 4)
    X = (0.0, 0.0, -100.0) + (0.0,) * 9
    h = af.hover_command
    worst, max_pitch, max_roll = 0.0, 0.0, 0.0
    for k in range(5000):
        t = k * 1e-3
        # cosine torques keep the angles bounded (a sine would integrate to a steady rate)
        u = [
            h + 0.004 * math.cos(2.1 * t) + 0.02 * math.cos(1.3 * t),
            h - 0.010 * math.cos(3.3 * t) - 0.02 * math.cos(1.3 * t),
            h - 0.004 * math.cos(2.1 * t) + 0.02 * math.cos(1.3 * t),
            h + 0.010 * math.cos(3.3 * t) - 0.02 * math.cos(1.3 * t),
        ]
        v.step(0.001, u)
        X = euler_model_rk4(X, [af.speed_for_command(c) ** 2 for c in u], af, G, 0.001)
        s = v.state
        roll, pitch, yaw = s.euler
        worst = max(
            worst,
            max(abs(a - b) for a, b in zip(s.position_ned, X[:3])),
            *(abs(wrap(a - b)) for a, b in zip((roll, pitch, yaw), X[3:6])),
            max(abs(a - b) for a, b in zip(s.rate_frd, X[9:12])),
        )
        max_pitch, max_roll = max(max_pitch, abs(pitch)), max(max_roll, abs(roll))
    assert max_pitch < math.radians(60)
    assert max_pitch > math.radians(25) and max_roll > math.radians(25)  # aggressive enough to matter
    assert worst < 1e-6


def plus_torques_001(ka, km, arm, w):
    s = [x * x for x in w]
    return (ka * arm * (s[3] - s[1]), ka * arm * (s[0] - s[2]), km * (s[0] - s[1] + s[2] - s[3])), -ka * sum(s)


def test_plus_layout_torques_are_001_eqs_49_to_52():
    af = Airframe.load("seed_plus")
    m = np.array(af.moment_matrix)
    rng = np.random.default_rng(0)
    ka, km = af.thrust_coefficient_n_s2_rad2, af.moment_per_thrust_m * af.thrust_coefficient_n_s2_rad2
    for _ in range(100):
        w = rng.uniform(0, 1000, 4)
        expected, thrust_signed = plus_torques_001(ka, km, 0.25, w)
        np.testing.assert_allclose(m @ (w * w), expected, rtol=0, atol=1e-12)
        f = make_derivative(without_drag(af), G)
        d = f((0, 0, -10, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0), tuple(w), Inputs())
        # eq 52's T is negative-signed; the force along body z is that T: dvd = g + T/m at level
        assert abs(d[5] - (G + thrust_signed / af.mass_kg)) < 1e-12


def test_x500_torques_follow_its_geometry(x500):
    kf, km = x500.thrust_coefficient_n_s2_rad2, x500.moment_per_thrust_m
    m = np.array(x500.moment_matrix)
    for i, r in enumerate(x500.rotors):
        thrust = kf * 700.0**2
        expected = np.cross(r.position_frd_m, (0, 0, -thrust)) + (0, 0, r.spin * km * thrust)
        w2 = np.zeros(4)
        w2[i] = 700.0**2
        np.testing.assert_allclose(m @ w2, expected, rtol=1e-12, atol=1e-15)
    # PX4 quad-x: motor 1 (front right) rolls left, pitches up and yaws right
    t1 = m[:, 0]
    assert t1[0] < 0 and t1[1] > 0 and t1[2] > 0


def test_000_z_up_model_agrees_after_frame_flip():
    """000 eq 6b / 11d: rotors 1, 2, 3, 4 on +c1, +c2, -c1, -c2 (z-up), torque sigma u_i with
    sign (+, -, +, -) about c3. The flip F = diag(1, -1, -1) takes z-up body axes to FRD."""
    arm, sigma, kf = 0.2, 0.016, 8.54858e-6
    flip = np.diag([1.0, -1.0, -1.0])
    zup_positions = [(arm, 0, 0), (0, arm, 0), (-arm, 0, 0), (0, -arm, 0)]
    zup_spin_about_c3 = [1, -1, 1, -1]
    inertia_zup = np.array([[0.02, 0.001, 0.0], [0.001, 0.025, 0.0], [0.0, 0.0, 0.04]])
    inertia_frd = flip @ inertia_zup @ flip
    data = {
        "name": "seed000",
        "body": {"mass_kg": 1.0, "inertia_kg_m2": inertia_frd.tolist()},
        "motors": {
            "thrust_coefficient_n_s2_rad2": kf,
            "moment_per_thrust_m": sigma,
            "speed_min_rad_s": 0.0,
            "speed_max_rad_s": 1000.0,
            "time_constant_up_s": 0.01,
            "time_constant_down_s": 0.01,
        },
        # a +c3 (up) reaction is -Z in FRD: clockwise seen from above
        "rotors": [
            {"position_frd_m": (flip @ p).tolist(), "spin": "cw" if s > 0 else "ccw"}
            for p, s in zip(zup_positions, zup_spin_about_c3)
        ],
    }
    af = Airframe.from_dict(data)
    f = make_derivative(af, G)
    rng = np.random.default_rng(1)
    for _ in range(50):
        w = rng.uniform(100, 1000, 4)
        u = kf * w * w
        omega_frd = rng.uniform(-3, 3, 3)
        omega_zup = flip @ omega_frd
        n = np.array([(u[1] - u[3]) * arm, (u[2] - u[0]) * arm, sigma * (u[0] - u[1] + u[2] - u[3])])
        domega_zup = np.linalg.solve(inertia_zup, n - np.cross(omega_zup, inertia_zup @ omega_zup))  # 000 eq 11d
        dv_zup = np.array([0, 0, -G]) + np.array([0, 0, u.sum()]) / af.mass_kg  # 000 eq 11c, level
        d = f((0, 0, -10, 0, 0, 0, 1, 0, 0, 0, *omega_frd), tuple(w), Inputs())
        np.testing.assert_allclose(d[10:13], flip @ domega_zup, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(d[3:6], flip @ dv_zup, rtol=0, atol=1e-12)


@pytest.mark.parametrize("up", [True, False])
def test_motor_lag_reaches_63_percent_in_one_time_constant(x500, up):
    tau = x500.time_constant_up_s if up else x500.time_constant_down_s
    start, cmd = (x500.speed_min_rad_s, 1.0) if up else (x500.speed_max_rad_s, 0.0)
    v = Vehicle(x500, Environment(), position_ned=(0, 0, -1000), rotor_speeds=[start] * 4)
    steps = 50
    for _ in range(steps):
        v.step(tau / steps, [cmd] * 4)
    target = x500.speed_for_command(cmd)
    frac = (v.state.rotor_speeds[0] - start) / (target - start)
    assert abs(frac - (1 - math.exp(-1))) < 0.01 * 0.632


def test_rk4_error_shrinks_16x_when_dt_halves(x500):
    af = without_drag(x500)
    cmds = [0.9, 0.7, 0.8, 0.75]

    def run(dt):
        v = Vehicle(
            af,
            Environment(),
            position_ned=(0, 0, -500),
            velocity_ned=(2, -1, 0),
            euler=(0.2, -0.1, 0.5),
            rate_frd=(1.0, -2.0, 0.5),
            rotor_speeds=[400.0] * 4,
        )
        for _ in range(round(0.5 / dt)):
            v.step(dt, cmds)
        return np.array(v.packed_state)

    ref = run(0.0001)
    e1 = np.abs(run(0.004) - ref).max()
    e2 = np.abs(run(0.002) - ref).max()
    e3 = np.abs(run(0.001) - ref).max()
    print(f"RK4 max errors {e1:.3g} {e2:.3g} {e3:.3g}, ratios {e1 / e2:.1f} {e2 / e3:.1f}")
    assert 12 < e1 / e2 < 20 and 12 < e2 / e3 < 20, (e1, e2, e3)


def windy_environment():
    return Environment(
        wind=WindConfig(
            steady_ned_m_s=(4.0, -2.0, 0.0), turbulence="moderate", gusts=(Gust(0.5, 1.0, (3.0, 0.0, 0.0)),)
        )
    )


def fly(seed, x500):
    v = Vehicle(
        x500, windy_environment(), position_ned=(0, 0, -20), rotor_speeds=[x500.hover_speed_rad_s] * 4, seed=seed
    )
    trace = []
    for k in range(3000):
        v.step(0.001, [x500.hover_command + 0.01 * math.sin(k * 0.01)] * 4)
        trace.append(v.packed_state)
    return np.array(trace)


def test_same_seed_same_flight_bit_for_bit(x500):
    a, b = fly(7, x500), fly(7, x500)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, fly(8, x500))  # the seed does drive the turbulence
