"""Physics for any rotor count (3..8) and tilted rotors: invariants and hand-computed wrenches.

The seeds (001) have 4 rotors; these tests pin the n-rotor generalisation of 001 eqs 37 and 49-52
(the moment of rotor i is k_f w_i^2 (r_i x a_i - spin_i k_m a_i), its force k_f w_i^2 a_i).
"""

import math

import numpy as np
import pytest

from sitl import rotation as rot
from sitl.airframe import Airframe
from sitl.battery import Battery, BatteryConfig, rotor_power_w
from sitl.dynamics import Inputs, make_derivative
from sitl.environment import Environment
from sitl.sensors import SensorConfig
from sitl.simulation import Simulation
from sitl.vehicle import Vehicle
from sitl.wind import Gust, WindConfig

G = 9.80665
KF, KM, ARM = 8.54858e-6, 0.016, 0.275
LEVEL = (0.0, 0.0, -10.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # at rest, level, 10 m up

# A hexacopter X in PX4's motor order (as PX4's hexa-X geometry: angle from the nose, spin).
HEXA_X = [(90, "cw"), (-90, "ccw"), (-30, "cw"), (150, "ccw"), (30, "ccw"), (-150, "cw")]
OCTO_X = [(22.5 + 45 * i, "ccw" if i % 2 == 0 else "cw") for i in range(8)]


def airframe(
    rotors, inertia=(0.03, 0.03, 0.055), mass_kg=2.5, com_offset_frd=(0.0, 0.0, 0.0), tilt_rad=0.0, **motors
) -> Airframe:
    """A frame with rotors at (angle deg from the nose, spin) on arms of ARM m. tilt_rad leans each
    rotor's axis about its arm, CCW rotors one way and CW ones the other (the tangential tilt of
    tilted hexas: the lean adds to each rotor's yaw moment, and alternate leans cancel sideways)."""
    rows = []
    for deg, spin in rotors:
        th = math.radians(deg)
        row = {
            "position_frd_m": [
                ARM * math.cos(th) - com_offset_frd[0],
                ARM * math.sin(th) - com_offset_frd[1],
                -com_offset_frd[2],
            ],
            "spin": spin,
        }
        if tilt_rad:
            s = 1 if spin == "ccw" else -1
            e_t = (-math.sin(th), math.cos(th), 0.0)  # tangential (counter-clockwise seen from above)
            row["axis_frd"] = [s * math.sin(tilt_rad) * e_t[0], s * math.sin(tilt_rad) * e_t[1], -math.cos(tilt_rad)]
        rows.append(row)
    m = {
        "thrust_coefficient_n_s2_rad2": KF,
        "moment_per_thrust_m": KM,
        "speed_min_rad_s": 100.0,
        "speed_max_rad_s": 1000.0,
        "time_constant_up_s": 0.0125,
        "time_constant_down_s": 0.025,
        **motors,
    }
    body = {"mass_kg": mass_kg, "inertia_kg_m2": list(inertia)}
    return Airframe.from_dict({"name": f"test{len(rotors)}", "body": body, "motors": m, "rotors": rows})


def wrench_from_derivative(af: Airframe, w) -> tuple[np.ndarray, np.ndarray]:
    """(body force N, body moment N m) the dynamics apply at level, at rest, rotor speeds w:
    F = m (dv/dt - g e_down) with R = identity, tau = I dw/dt with w = 0 (no gyroscopic term)."""
    d = make_derivative(af, G)(LEVEL, tuple(w), Inputs())
    force = af.mass_kg * (np.array(d[3:6]) - (0.0, 0.0, G))
    return force, np.array(af.inertia_kg_m2) @ np.array(d[10:13])


def test_hexa_torque_free_tumble_conserves_momentum_and_energy():
    """Rotors stopped, no gravity: the world-frame angular momentum R I w and the energy w.I w / 2
    are invariants of Euler's equations; a rotated (non-diagonal) asymmetric inertia tumbles."""
    principal = np.array(rot.euler_to_matrix(0.3, -0.2, 0.4))
    inertia = principal @ np.diag([0.03, 0.045, 0.07]) @ principal.T
    af = airframe(HEXA_X, inertia=inertia.tolist())
    assert af.num_rotors == 6 and abs(inertia[0, 1]) > 1e-3
    v = Vehicle(af, Environment(gravity_m_s2=0.0), position_ned=(0, 0, -100), rate_frd=[2.0, -1.0, 0.5])
    assert len(v.packed_state) == 19

    def invariants():
        s = v.state
        w = np.array(s.rate_frd)
        return np.array(rot.quat_to_matrix(s.quaternion)) @ inertia @ w, 0.5 * w @ inertia @ w, w

    l0, e0, w0 = invariants()
    off = [math.nan] * 6
    swing = 0.0
    for k in range(8000):  # 8 s
        v.step(0.001, off)
        if k % 100 == 0:
            h, e, w = invariants()
            assert np.linalg.norm(h - l0) / np.linalg.norm(l0) < 1e-9
            assert abs(e - e0) / e0 < 1e-9
            swing = max(swing, np.linalg.norm(w - w0) / np.linalg.norm(w0))
    assert swing > 0.5  # the body rates did change a lot: it tumbled, it did not just spin
    assert v.state.rotor_speeds == (0.0,) * 6


def hover(af, steps: int):
    """The vehicle's state after `steps` 1 ms steps at its hover speeds, started at rest 10 m up."""
    speeds = af.hover_speeds_rad_s
    v = Vehicle(af, Environment(), position_ned=(0, 0, -10), rotor_speeds=speeds)
    cmds = [af.command_for_speed(w) for w in speeds]
    for _ in range(steps):
        v.step(0.001, cmds)
    return v.state


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.03, -0.02, 0.0)], ids=["centred", "mass-off-centre"])
def test_hexa_at_its_hover_speeds_holds_position(offset):
    """At Airframe.hover_speeds_rad_s (equal when centred, unequal when the mass is off-centre)
    the rotors carry the weight with no torque: position and attitude hold for 5 s."""
    af = airframe(HEXA_X, com_offset_frd=offset)
    speeds = af.hover_speeds_rad_s
    assert (max(speeds) - min(speeds) > 10.0) == (offset != (0.0, 0.0, 0.0))
    s = hover(af, 5000)
    assert max(abs(a - b) for a, b in zip(s.position_ned, (0, 0, -10))) < 1e-6
    assert max(map(abs, s.rate_frd)) < 1e-9 and max(map(abs, s.euler)) < 1e-9


def test_hexa_moments_per_rotor_match_the_hand_computed_effectiveness():
    """Per unit w^2, PX4 hexa X, arm L, k_f, k_m; a = L/2, b = L sqrt(3)/2 (sin and cos of 30 deg):
    roll  -y_i k_f:  rotors at 90 and -90 deg give -L, +L; at -30/150/30/-150: +a, -a, -a, +a
    pitch  x_i k_f:  0, 0, +b, -b, +b, -b
    yaw   spin k_m k_f (CCW +): -, +, -, +, +, -;  force z: -k_f each."""
    af = airframe(HEXA_X)
    a, b = ARM / 2, ARM * math.sqrt(3) / 2
    hand = KF * np.array([[-ARM, ARM, a, -a, -a, a], [0.0, 0.0, b, -b, b, -b], [-KM, KM, -KM, KM, KM, -KM]])
    np.testing.assert_allclose(np.array(af.moment_matrix), hand, rtol=1e-12, atol=1e-15)
    w = 600.0
    for i in range(6):
        speeds = [0.0] * 6
        speeds[i] = w
        force, moment = wrench_from_derivative(af, speeds)
        np.testing.assert_allclose(moment, hand[:, i] * w * w, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(force, (0.0, 0.0, -KF * w * w), rtol=1e-12, atol=1e-12)


def test_octo_force_and_moment_match_a_hand_computation():
    """Octo X: rotor i at 22.5 + 45 i deg, CCW on even i. By hand, at speeds w:
    F = (0, 0, -k_f sum w^2), tau = k_f sum w_i^2 (-L sin th_i, L cos th_i, spin_i k_m)."""
    af = airframe(OCTO_X, inertia=[[0.05, 0.002, 0.0], [0.002, 0.05, 0.0], [0.0, 0.0, 0.09]], mass_kg=3.5)
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = rng.uniform(200.0, 900.0, 8)
        tau = np.zeros(3)
        for (deg, spin), wi in zip(OCTO_X, w):
            th = math.radians(deg)
            tau += KF * wi * wi * np.array([-ARM * math.sin(th), ARM * math.cos(th), (1 if spin == "ccw" else -1) * KM])
        force, moment = wrench_from_derivative(af, w)
        np.testing.assert_allclose(moment, tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(force, (0.0, 0.0, -KF * float(np.sum(w * w))), rtol=1e-12, atol=1e-9)


TILT = math.radians(20.0)


def test_tilted_rotor_force_and_moment_match_a_hand_computation():
    """A hexa whose rotors lean 20 deg about their arms, CCW ones one way. Rotor i at angle th, arm L,
    lean s = +1 (CCW) or -1 (CW): axis a = -cos(t) e_z + s sin(t) e_t (e_z down, e_t = (-sin th, cos th, 0)).
    By hand: r x a = L cos(t) e_t + s L sin(t) e_z (e_r x e_z = -e_t, e_r x e_t = e_z), so
    force = k_f w^2 a and moment = k_f w^2 (L cos(t) e_t + s L sin(t) e_z - spin k_m a)."""
    af = airframe(HEXA_X, tilt_rad=TILT)
    assert not af.upright
    w = 650.0
    for i, (deg, spin) in enumerate(HEXA_X):
        th, sp = math.radians(deg), (1 if spin == "ccw" else -1)
        s = sp
        e_t, e_z = np.array([-math.sin(th), math.cos(th), 0.0]), np.array([0.0, 0.0, 1.0])
        axis = -math.cos(TILT) * e_z + s * math.sin(TILT) * e_t
        speeds = [0.0] * 6
        speeds[i] = w
        force, moment = wrench_from_derivative(af, speeds)
        np.testing.assert_allclose(force, KF * w * w * axis, rtol=1e-9, atol=1e-12)
        assert math.hypot(force[0], force[1]) > 0.3 * KF * w * w  # a lean of 20 deg: sin = 0.34
        expected = KF * w * w * (ARM * math.cos(TILT) * e_t + s * ARM * math.sin(TILT) * e_z - sp * KM * axis)
        np.testing.assert_allclose(moment, expected, rtol=1e-9, atol=1e-12)


def test_tilted_hexa_hovers_in_place():
    """Equal speeds: the alternate leans cancel sideways, the vertical parts carry the weight."""
    af = airframe(HEXA_X, tilt_rad=TILT)
    speeds = af.hover_speeds_rad_s
    assert max(speeds) - min(speeds) < 1e-6
    assert speeds[0] == pytest.approx(math.sqrt(af.mass_kg * G / (6 * KF * math.cos(TILT))), rel=1e-9)
    s = hover(af, 3000)
    assert max(abs(a - b) for a, b in zip(s.position_ned, (0, 0, -10))) < 1e-6
    assert max(map(abs, s.rate_frd)) < 1e-9


def x500_flight(x500, batched=False):
    env = Environment(wind=WindConfig((4.0, -2.0, 0.0), "moderate", (Gust(0.5, 1.0, (3.0, 0.0, 0.0)),)))
    v = Vehicle(
        x500, env, position_ned=(0, 0, -20), rotor_speeds=[x500.hover_speed_rad_s] * 4, seed=5, battery=x500.battery
    )
    h, trace = x500.hover_command, []
    for k in range(0, 2000, 4):  # a 250 Hz controller: the motors lag behind every new command
        u = [h + 0.03 * math.sin(k * 0.01), h - 0.02 * math.sin(k * 0.013), h + 0.01, h - 0.015]
        if batched:
            v.step_many(0.001, u, 4)
        else:
            for _ in range(4):
                v.step(0.001, u)
        trace.append(v.packed_state)
    return np.array(trace)


def test_steps_batched_in_one_kernel_call_fly_bit_for_bit_as_single_steps(x500):
    """Vehicle.step_many (Simulation.advance's quiet ticks, one compiled call per stretch between
    wind updates) is the same flight as step() per tick."""
    single = x500_flight(x500)
    batched = x500_flight(x500, batched=True)
    assert np.array_equal(single, batched)
    assert np.abs(single[-1, :3] - single[0, :3]).max() > 0.5  # it did move


def test_motor_count_follows_the_airframe():
    af = airframe(HEXA_X)
    sim = Simulation(
        af, Environment(), SensorConfig.noise_free(), position_ned=(0, 0, -10), rotor_speeds=af.hover_speeds_rad_s
    )
    assert len(sim.commands) == 6 and all(math.isnan(u) for u in sim.commands)  # stopped until commanded
    sim.step()
    assert len(sim.truth().position_ned) == 3 and len(sim.vehicle.packed_state) == 19
    v = sim.vehicle
    assert len(v.motor_failed) == 6 and len(v.state.rotor_speeds) == 6
    with pytest.raises(ValueError, match="6 rotors: got 4 motor commands"):
        v.step(0.001, [0.5] * 4)
    with pytest.raises(ValueError, match="3\\+3\\+4\\+3\\+6"):
        Vehicle(af, rotor_speeds=[500.0] * 4)


def test_failing_the_sixth_motor_stops_it_and_upsets_the_hexa():
    af = airframe(HEXA_X)
    v = Vehicle(af, Environment(), position_ned=(0, 0, -50), rotor_speeds=af.hover_speeds_rad_s)
    cmds = [af.hover_command] * 6
    v.motor_failed[5] = True  # PX4 motor 6, rear left (-150 deg), CW
    for _ in range(300):
        v.step(0.001, cmds)
    s = v.state
    assert s.rotor_speeds[5] < 1.0 and min(s.rotor_speeds[:5]) > 500.0
    # Its lift lost behind and left of the centre, the nose pitches up (+q) and the vehicle rolls
    # left (-p); its clockwise reaction moment (-Z) gone, the others' net yaw moment is +Z (+r).
    p, q, r = s.rate_frd
    assert p < -0.1 and q > 0.1 and r > 0.01


def test_hexa_battery_drains_at_the_power_of_all_six_rotors():
    """P = c sum_i w_i^3 over every rotor (battery.py), drawn at 100 Hz at the speeds of that moment:
    a pack drawn by hand the same way ends exactly where the vehicle's does."""
    af = airframe(HEXA_X)
    cfg = BatteryConfig()
    v = Vehicle(af, Environment(), position_ned=(0, 0, -50), rotor_speeds=af.hover_speeds_rad_s, battery=cfg)
    ref = Battery(cfg)
    cmds = [af.hover_command + 0.01 * i for i in range(6)]  # unequal speeds: each rotor counts on its own
    for k in range(100):  # 1 s
        ref.draw(0.01 if k else 0.0, rotor_power_w(af, cfg, v.state.rotor_speeds))
        for _ in range(10):
            v.step(0.001, cmds)
    assert v.battery.consumed_mah == pytest.approx(ref.consumed_mah, rel=1e-12)
    four = rotor_power_w(af, cfg, v.state.rotor_speeds[:4])
    assert rotor_power_w(af, cfg, v.state.rotor_speeds) > 1.4 * four  # six rotors, not four


def test_hexa_lands_and_rests_with_its_six_rotors_idling():
    af = airframe(HEXA_X)
    v = Vehicle(af, Environment(), position_ned=(0, 0, -1.0), rotor_speeds=af.hover_speeds_rad_s)
    for _ in range(3000):
        v.step(0.001, [af.hover_command - 0.05] * 6)  # sink, touch down
    assert v.contact.on_ground and v.contact.touchdowns == 1 and not v.contact.crashed
    rest = v.packed_state
    for _ in range(1000):
        v.step(0.001, [0.0] * 6)  # idle
    s = v.packed_state
    assert s[:13] == rest[:13] and len(s) == 19
    assert all(w == pytest.approx(af.speed_min_rad_s, abs=1e-6) for w in s[13:])
