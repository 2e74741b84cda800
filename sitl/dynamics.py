"""6-DOF rigid-body multirotor dynamics in NED: pure functions on a packed float tuple.

Packed state x (13 + n floats, SI, n = Airframe.num_rotors, 3..8):
    0-2     position_ned (m, origin at home on the ground)
    3-5     velocity_ned (m/s)
    6-9     quaternion (w, x, y, z), body FRD -> NED
    10-12   rate_frd (p, q, r) body rates (rad/s)
    13..12+n rotor speeds (rad/s), in the airframe's (PX4's) motor order

Equations (departures from the seeds are marked):
    m dv/dt = m g e_down + R (F_rotor + F_drag + F_ext)         001 eq 37, with thrust
        F_rotor = (0, 0, -sum k_f w_i^2) along body -Z. 001 eqs 47/52 make the thrust
        negative and eq 39 then subtracts it again; physically the magnitude
        sum(K_a w_i^2) >= 0 acts along -Z, so hover is sum(K_a w_i^2) = m g.
        n rotors (the seeds have 4): the sum runs over all n. A tilted rotor (thrust axis
        a_i != -Z, not in the seeds) adds its body x/y force: F_rotor = F w^2 with
        F = Airframe.force_matrix (k_f a_i per column); an upright frame skips that work.
    I dw/dt = tau - w x (I w)                                    000 eq 6b / 11d, with a
        full 3x3 inertia. 001 eq 43 prints the middle term of w x (I w) as
        (Iyy - Izz) r p; it is (Ixx - Izz) r p. 001 eq 45's pitch row cancels itself;
        it is Iyy dq/dt = tau_y - (Ixx - Izz) r p. Both are correct here because the
        cross product is computed, not transcribed.
    dq/dt = 1/2 q (x) (0, p, q, r)                               (quaternion kinematics;
        001 section 4.2.2 equates p, q, r with Euler-angle rates, a slip: they are
        body rates, mapped by 001 eq 33 in the Euler reference model.)
    dw_i/dt = (w_cmd_i - w_i) / tau_up|down                      first-order motor lag,
        integrated exactly (w_cmd - w stays one sign, so the exponential is the solution);
        RK4 then sees the exact rotor speeds at t, t + h/2 and t + h.
    tau = M w^2 + tau_ext, M = Airframe.moment_matrix from the geometry: for 001's '+'
        layout exactly 001 eqs 49-51; for n rotors the general form of those rows,
        column i = k_f (r_i x a_i - spin_i k_m a_i) (airframe.py, effectiveness).

Drag acts on the air-relative velocity v_air = v - wind, in FRD per axis:
F = -(c1 v_air + rho/rho0 c2 |v_air| v_air), plus rotor drag -k_rd sum(w_i) v_air_xy
(body x/y for every rotor, tilted or not: the tilts of real frames are a few degrees, and
the induced-drag coefficient is an empirical per-vehicle fit, not a per-rotor model).

Structure: the rotors enter the rigid body only through their wrench (body force, moment
and sum of speeds for rotor drag), a function of the rotor speeds alone. RK4's two
mid-step stages see the same rotor speeds, so one step computes the wrench three times
(at t, t + h/2, t + h) rather than four. These equations are written once, as loops over the
n rotors on float64 arrays, in sitl/physics_kernel.py, which compiles them (docs/speed.md §3);
this module keeps the layout and a tuple interface to them for tests and the first step.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from .airframe import Airframe

N_RIGID = 13  # rigid-body floats ahead of the rotor speeds in the packed state
SEA_LEVEL_DENSITY_KG_M3 = 1.225

Floats = tuple[float, ...]  # a packed state, its derivative, or n rotor speeds (rad/s)
Decay = tuple[float, float, float, float]  # motor_decay's (up_half, up_full, down_half, down_full)


def state_size(num_rotors: int) -> int:
    """Length of the packed state for num_rotors rotors: 13 rigid-body floats + one speed each."""
    return N_RIGID + num_rotors


class Inputs(NamedTuple):
    """What is held constant over one physics step (a NamedTuple: built every step, cheaply)."""

    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force_ext_frd_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment_ext_frd_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    density_ratio: float = 1.0  # air density over sea-level ISA density


class DerivativeFn(Protocol):
    def __call__(self, x: Floats, w: Floats, inp: Inputs, k: Floats | None = None, h: float = 0.0, /) -> Floats: ...


def make_derivative(af: Airframe, gravity_m_s2: float) -> DerivativeFn:
    """Return f(x, w, inputs, k=None, h=0.0) -> dx/dt of the 13 rigid-body states at rotor speeds w,
    at the state x + h k when k is given: physics_kernel's wrench and body (the compiled ones
    the vehicle steps with), on tuples. Ground friction plays no part in it."""
    from . import physics_kernel  # here, not at the top: sensors import this module, numba need not come with it

    par = physics_kernel.pack_params(af, gravity_m_s2, 0.0)
    wr = np.zeros(7)
    zero = np.zeros(13)

    def derivative(x: Floats, w: Floats, inp: Inputs, k: Floats | None = None, h: float = 0.0) -> Floats:
        held = np.zeros(physics_kernel.N_INPUTS)
        held[0:3], held[3:6], held[6:9] = inp.wind_ned_m_s, inp.force_ext_frd_n, inp.moment_ext_frd_nm
        held[physics_kernel.I_RHO] = inp.density_ratio
        physics_kernel.wrench(np.array(w, dtype=np.float64), held, par, wr)
        out = np.zeros(13)
        stage = zero if k is None else np.array(k, dtype=np.float64)
        physics_kernel.body(np.array(x[:13], dtype=np.float64), wr, held, par, stage, float(h), k is not None, out)
        return tuple(out.tolist())

    return derivative


def motor_decay(af: Airframe, dt_s: float) -> tuple[float, float, float, float]:
    """exp(-h/tau) for h = dt/2 and dt, up and down: (up_half, up_full, down_half, down_full).

    A time constant of 0 is an ideal motor (the speed jumps to the command): factor 0.
    """

    def f(tau: float, h: float) -> float:
        return math.exp(-h / tau) if tau > 0 else 0.0

    up, dn = af.time_constant_up_s, af.time_constant_down_s
    return f(up, dt_s / 2), f(up, dt_s), f(dn, dt_s / 2), f(dn, dt_s)


def ned_to_frd(q: Floats, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """An NED vector in body FRD: R(q)^T v, exactly as mat_t_vec(quat_to_matrix(q), v)."""
    w, x, y, z = q
    vn, ve, vd = v
    return (
        (1.0 - 2.0 * (y * y + z * z)) * vn + 2.0 * (x * y + w * z) * ve + 2.0 * (x * z - w * y) * vd,
        2.0 * (x * y - w * z) * vn + (1.0 - 2.0 * (x * x + z * z)) * ve + 2.0 * (y * z + w * x) * vd,
        2.0 * (x * z + w * y) * vn + 2.0 * (y * z - w * x) * ve + (1.0 - 2.0 * (x * x + y * y)) * vd,
    )


def normalize_quaternion(x: Floats) -> Floats:
    """Renormalize the attitude quaternion of a packed state (after each step)."""
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if n == 1.0:
        return x
    return x[:6] + (qw / n, qx / n, qy / n, qz / n) + x[10:]
