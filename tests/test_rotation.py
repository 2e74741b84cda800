"""Frames: 000 eq 3-4 closed form, Euler extraction of 001 section 3, quaternions, T^-1."""

import math
import random

import numpy as np
import pytest

from sitl import rotation as rot


def elemental(roll, pitch, yaw):
    """R3(psi) R2(theta) R1(phi) multiplied out from 000 eq 2."""
    c, s = math.cos, math.sin
    r3 = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    r2 = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    r1 = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    return r3 @ r2 @ r1


def random_angles(rng, n=200):
    return [(rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)) for _ in range(n)]


def test_matrix_is_closed_form_of_000_eq4():
    for a in random_angles(random.Random(1)):
        np.testing.assert_allclose(np.array(rot.euler_to_matrix(*a)), elemental(*a), atol=1e-14)


def test_quaternion_and_matrix_agree():
    for a in random_angles(random.Random(2)):
        q = rot.euler_to_quat(*a)
        assert abs(sum(v * v for v in q) - 1) < 1e-14
        np.testing.assert_allclose(np.array(rot.quat_to_matrix(q)), elemental(*a), atol=1e-14)
        q2 = rot.matrix_to_quat(rot.euler_to_matrix(*a))
        assert min(np.abs(np.array(q2) - q).max(), np.abs(np.array(q2) + q).max()) < 1e-12
        np.testing.assert_allclose(rot.quat_to_euler(q), a, atol=1e-10)


def test_euler_extraction_both_solutions_valid():
    for a in random_angles(random.Random(3)):
        m = rot.euler_to_matrix(*a)
        s1, s2 = rot.matrix_to_euler_both(m)
        np.testing.assert_allclose(s1, a, atol=1e-10)  # |pitch| < pi/2 solution first
        assert abs(s2[1]) > math.pi / 2 - 1e-9
        for s in (s1, s2):
            np.testing.assert_allclose(np.array(rot.euler_to_matrix(*s)), np.array(m), atol=1e-12)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_gimbal_lock_returns_yaw_zero(pitch):
    m = rot.euler_to_matrix(0.7, pitch, -0.4)
    m = (m[0], m[1], (-math.copysign(1.0, pitch), 0.0, 0.0))  # R31 exactly -+1
    roll, p, yaw = rot.matrix_to_euler(m)
    assert yaw == 0.0 and p == pitch
    np.testing.assert_allclose(np.array(rot.euler_to_matrix(roll, p, yaw)), np.array(m), atol=1e-12)


def test_euler_rate_map_inverts_and_refuses_singularity():
    rng = random.Random(4)
    for roll, pitch, _ in random_angles(rng, 50):
        w = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3))
        rates = rot.euler_rates_from_body_rates(roll, pitch, w)
        np.testing.assert_allclose(rot.body_rates_from_euler_rates(roll, pitch, rates), w, atol=1e-12)
    with pytest.raises(rot.GimbalLockError):
        rot.euler_rates_from_body_rates(0.1, math.pi / 2, (0.1, 0.2, 0.3))


def test_quaternion_rotates_frd_into_ned():
    q = rot.euler_to_quat(0.0, 0.0, math.pi / 2)  # nose east
    np.testing.assert_allclose(rot.quat_rotate(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(rot.quat_rotate_inverse(q, (0.0, 1.0, 0.0)), (1.0, 0.0, 0.0), atol=1e-15)
