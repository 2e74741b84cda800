"""Control allocation for any rotor count: PX4's effectiveness from CA_ROTORn_*, its normalized
pseudo-inverse, sequential desaturation, and the removal of a failed motor (CA_FAILURE_MODE 1).

The expected effectiveness matrices are written out by hand: for an upright rotor at (px, py)
with thrust coefficient ct and moment ratio km the column is ct (-py, px, km, 0, 0, -1)
(roll, pitch, yaw torque, thrust x, y, z; FRD), since p x (0, 0, -1) = (-py, px, 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_bridge.autopilot.control.allocation import (
    AllocationConfig,
    ControlAllocator,
    RotorGeometry,
    allocation_config,
    effectiveness_matrix,
)
from firmware_bridge.param_defs import load_definitions
from firmware_bridge.params import ParamStore

S = math.sqrt(3.0) / 2.0  # 0.866...


def rotors(*spec, ct=1.0):
    """RotorGeometry from (px, py, km) triples (upright rotors)."""
    return tuple(RotorGeometry((px, py, 0.0), ct, km) for px, py, km in spec)


# '+' quad (seed 001, seed_plus.toml): front CCW, right CW, rear CCW, left CW; arm 0.25 m, ct 2
PLUS = rotors((0.25, 0.0, 0.05), (0.0, 0.25, -0.05), (-0.25, 0.0, 0.05), (0.0, -0.25, -0.05), ct=2.0)
PLUS_B = [
    [0.0, -0.5, 0.0, 0.5],  # roll: -py ct
    [0.5, 0.0, -0.5, 0.0],  # pitch: px ct
    [0.1, -0.1, 0.1, -0.1],  # yaw: km ct
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0],
    [-2.0, -2.0, -2.0, -2.0],  # thrust z: -ct
]
# X quad in PX4's order: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW; ct 2
X = rotors((0.5, 0.5, 0.05), (-0.5, -0.5, 0.05), (0.5, -0.5, -0.05), (-0.5, 0.5, -0.05), ct=2.0)
X_B = [
    [-1.0, 1.0, 1.0, -1.0],
    [1.0, -1.0, 1.0, -1.0],
    [0.1, 0.1, -0.1, -0.1],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0],
    [-2.0, -2.0, -2.0, -2.0],
]
# Hexa X in PX4's order (airframe 6001): 1 right CW, 2 left CCW, 3 front-left CW, 4 rear-right CCW,
# 5 front-right CCW, 6 rear-left CW; arm 1 m, ct 1
HEXA = rotors(
    (0.0, 1.0, -0.05), (0.0, -1.0, 0.05), (S, -0.5, -0.05), (-S, 0.5, 0.05), (S, 0.5, 0.05), (-S, -0.5, -0.05)
)
HEXA_B = [
    [-1.0, 1.0, 0.5, -0.5, -0.5, 0.5],
    [0.0, 0.0, 0.8660254, -0.8660254, 0.8660254, -0.8660254],
    [-0.05, 0.05, -0.05, 0.05, 0.05, -0.05],
    [0.0] * 6,
    [0.0] * 6,
    [-1.0] * 6,
]
# Octo X: rotors at 22.5 + 45 k degrees from the nose, clockwise seen from above, alternating
# CCW / CW; arm 1 m, ct 1 (cos 22.5 = 0.9238795, sin 22.5 = 0.3826834)
C, D = 0.9238795, 0.3826834
OCTO = rotors(
    (C, D, 0.05),
    (D, C, -0.05),
    (-D, C, 0.05),
    (-C, D, -0.05),
    (-C, -D, 0.05),
    (-D, -C, -0.05),
    (D, -C, 0.05),
    (C, -D, -0.05),
)
OCTO_B = [
    [-D, -C, -C, -D, D, C, C, D],
    [C, D, -D, -C, -C, -D, D, C],
    [0.05, -0.05, 0.05, -0.05, 0.05, -0.05, 0.05, -0.05],
    [0.0] * 8,
    [0.0] * 8,
    [-1.0] * 8,
]


@pytest.mark.parametrize(
    "geometry, expected",
    [(PLUS, PLUS_B), (X, X_B), (HEXA, HEXA_B), (OCTO, OCTO_B)],
    ids=["plus", "x", "hexa_x", "octo_x"],
)
def test_effectiveness_matches_the_hand_computed_matrix(geometry, expected):
    b = effectiveness_matrix(geometry)
    assert b.shape == (6, len(geometry))
    assert b == pytest.approx(np.array(expected), abs=1e-6)


@pytest.mark.parametrize("geometry", [PLUS, X, HEXA, OCTO], ids=["plus", "x", "hexa_x", "octo_x"])
def test_unsaturated_allocation_is_exact_and_normalized(geometry):
    alloc = ControlAllocator(AllocationConfig(geometry))
    n = len(geometry)
    assert alloc.allocate((0.0, 0.0, 0.0), 1.0) == pytest.approx((1.0,) * n)  # full thrust: all at 1
    assert alloc.allocate((0.0, 0.0, 0.0), 0.5) == pytest.approx((0.5,) * n)
    rng = np.random.default_rng(2)
    for _ in range(100):
        torque = tuple(float(x) for x in rng.uniform(-0.1, 0.1, 3))
        thrust = float(rng.uniform(0.4, 0.6))
        u = alloc.allocate(torque, thrust)
        assert len(u) == n and all(0.0 < x < 1.0 for x in u)
        produced = (alloc.effectiveness @ np.array(u)) * alloc.scale  # back to normalized units
        assert produced[:3] == pytest.approx(torque, abs=1e-9)
        assert -produced[5] == pytest.approx(thrust, abs=1e-9)
        assert alloc.torque_achieved and not alloc.motor_saturated


def test_tilted_axis_is_normalized_and_turns_thrust():
    # a rotor at the nose leaning 45 deg to the right: thrust (0, s, -s) ct, moment p x a - km a
    s = math.sqrt(0.5)
    b = effectiveness_matrix((RotorGeometry((1.0, 0.0, 0.0), 2.0, 0.0, (0.0, 3.0, -3.0)),))
    assert b[:, 0] == pytest.approx([0.0, 2 * s, 2 * s, 0.0, 2 * s, -2 * s])


def test_hexa_saturation_keeps_roll_pitch_and_gives_up_yaw():
    alloc = ControlAllocator(AllocationConfig(HEXA))
    u = alloc.allocate((0.2, -0.2, 0.9), 0.6)
    assert len(u) == 6 and all(0.0 <= x <= 1.0 for x in u)
    r, p, y = alloc.allocated_torque
    # yaw is mixed last and given up first: pitch (carried by four motors) stays exact, roll
    # loses only what clipping motors 1 and 2 (the pure-roll pair, pushed by yaw into the 15 %
    # headroom) takes; yaw gets what is left
    assert p == pytest.approx(-0.2, abs=1e-6) and r == pytest.approx(0.2, abs=0.05)
    assert 0.0 <= y < 0.5 * 0.9
    assert alloc.saturation_positive[2] and not alloc.torque_achieved
    assert alloc.allocated_thrust <= 0.6 + 1e-9  # airmode off: thrust never raised
    # more roll than the thrust leaves room for: thrust is lowered first (airmode off)
    u = alloc.allocate((0.5, 0.0, 0.0), 0.9)  # motors 1 and 2 get -+0.41 of roll
    assert alloc.allocated_torque[0] == pytest.approx(0.5, abs=1e-6)
    assert alloc.allocated_thrust < 0.9 and max(u) <= 1.0 and min(u) >= 0.0


def test_hexa_without_one_motor_still_makes_roll_pitch_and_thrust():
    """CA_FAILURE_MODE 1: the failed motor's column is removed and the rest re-solved; it is stopped.

    Roll, pitch and thrust keep margin both ways at hover; yaw (a hexa X cannot balance it with
    one motor out unless the opposite motor stops) is what is given up.
    """
    full = ControlAllocator(AllocationConfig(HEXA))
    alloc = ControlAllocator(AllocationConfig(HEXA), failed=(0,))
    assert alloc.failed == (0,)
    assert alloc.scale == pytest.approx(full.scale)  # PX4 keeps the full configuration's scale
    assert alloc.effectiveness[:, 0] == pytest.approx([0.0] * 6)
    for torque in ((0.05, 0.0, 0.0), (-0.05, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, -0.05, 0.0), (0.03, -0.02, 0.0)):
        u = alloc.allocate(torque, 0.5)
        assert math.isnan(u[0]) and all(0.2 < x < 0.95 for x in u[1:]), (torque, u)
        produced = (full.effectiveness @ np.array([0.0, *u[1:]])) * alloc.scale  # the five remaining rotors
        assert produced[:2] == pytest.approx(torque[:2], abs=1e-6)
        assert -produced[5] == pytest.approx(0.5, abs=1e-6)
        assert produced[2] > 0.1  # the yaw the lost CW rotor leaves: not achieved, and flagged
        assert not alloc.torque_achieved and alloc.saturation_negative[2]
    # asking for the yaw back lowers the opposite motor (2, left) only down to zero, roll kept
    u = alloc.allocate((0.0, 0.0, -0.5), 0.5)
    assert min(u[1:]) == pytest.approx(0.0, abs=1e-6) and u[1] == min(u[1:])
    assert alloc.allocated_torque[0] == pytest.approx(0.0, abs=1e-6)
    assert -0.5 < alloc.allocated_torque[2] < 0.0 + 1e-9


def test_quad_without_one_motor_cannot_balance():
    """A quad that loses a motor has three left for four controls: yaw (or more) is not achieved."""
    alloc = ControlAllocator(AllocationConfig(X), failed=(0,))
    alloc.allocate((0.0, 0.0, 0.0), 0.6)
    assert not alloc.torque_achieved


def test_rotor_count_comes_from_the_parameters():
    from firmware_bridge.airframe_params import px4_defaults
    from sitl import Airframe

    store = ParamStore(load_definitions(px4_defaults(Airframe.load("x500"))))
    assert store.set("CA_ROTOR_COUNT", 6).ok
    for i, (px, py, km) in enumerate(
        [(0, 1, -1), (0, -1, 1), (S, -0.5, -1), (-S, 0.5, 1), (S, 0.5, 1), (-S, -0.5, -1)]
    ):
        for suffix, v in (("PX", px * 0.25), ("PY", py * 0.25), ("KM", km * 0.016), ("CT", 8.549)):
            assert store.set(f"CA_ROTOR{i}_{suffix}", float(v)).ok
    alloc = ControlAllocator(allocation_config(store))
    assert alloc.num_rotors == 6 and len(alloc.allocate((0.0, 0.0, 0.0), 0.5)) == 6
    assert alloc.effectiveness[0] == pytest.approx(8.549 * 0.25 * np.array([-1, 1, 0.5, -0.5, -0.5, 0.5]), rel=1e-5)
