"""The seeds' 12-state Euler-angle model, kept as an independent cross-check.

State (001 eq 54, corrected): [x, y, z, roll, pitch, yaw, vx, vy, vz, p, q, r] in NED.
001 eq 54 lists the Euler-angle rates as states 10-12 because 001 section 4.2.2
equates them with p, q, r; that is a slip, so this model carries the body rates
p, q, r and maps them to Euler rates with T^-1 (001 eq 33 / eq 46). Inputs are the
squared rotor speeds U_i = w_i^2 (001 eq 55).

    translation: 001 eq 39 with T = sum(K_a w_i^2) >= 0 (eqs 47/52 print it negative
                 and eq 39 subtracts it again: the thrust pulls along body -Z)
    rotation:    001 eq 44/45 with the corrected gyroscopic terms:
                 Ixx p' = tau_x - (Izz - Iyy) q r
                 Iyy q' = tau_y - (Ixx - Izz) r p   (001 prints (Iyy - Izz) and, in eq 45,
                                                    a row that cancels itself)
                 Izz r' = tau_z - (Iyy - Ixx) p q
    moments:     tau = sum over rotors of r_i x (0, 0, -K_a w_i^2) + spin_i K_m w_i^2 e_z,
                 which for the '+' layout is 001 eqs 49-51.
No drag, wind or motor lag: it is the seeds' model, valid for |pitch| < pi/2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .airframe import Airframe
from .rotation import euler_rates_from_body_rates


def euler_model_derivative(X: Sequence[float], U: Sequence[float], af: Airframe, g: float) -> tuple[float, ...]:
    """dX/dt for the 12-state model; U = (w1^2, ..., wn^2); diagonal inertia, upright rotors only.

    The seeds have 4 rotors; the sums below run over all n (the same rows for any count)."""
    inertia = af.inertia_kg_m2
    if any(inertia[i][j] != 0.0 for i in range(3) for j in range(3) if i != j):
        raise ValueError("the seeds' Euler model assumes a diagonal inertia (001 eq 41)")
    if not af.upright:
        raise ValueError("the seeds' Euler model has every rotor thrusting along body -Z (no tilt)")
    ixx, iyy, izz = inertia[0][0], inertia[1][1], inertia[2][2]
    ka = af.thrust_coefficient_n_s2_rad2
    km = af.moment_per_thrust_m * ka
    _, _, _, roll, pitch, yaw, vx, vy, vz, p, q, r = X
    thrust = ka * sum(U)
    m = af.mass_kg
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    ax = -thrust / m * (cf * st * cp + sf * sp)
    ay = -thrust / m * (cf * st * sp - sf * cp)
    az = g - thrust / m * (cf * ct)
    tau_x = sum(-rot.position_frd_m[1] * ka * u for rot, u in zip(af.rotors, U))
    tau_y = sum(rot.position_frd_m[0] * ka * u for rot, u in zip(af.rotors, U))
    tau_z = sum(rot.spin * km * u for rot, u in zip(af.rotors, U))
    dp = (tau_x - (izz - iyy) * q * r) / ixx
    dq = (tau_y - (ixx - izz) * r * p) / iyy
    dr = (tau_z - (iyy - ixx) * p * q) / izz
    droll, dpitch, dyaw = euler_rates_from_body_rates(roll, pitch, (p, q, r))
    return (vx, vy, vz, droll, dpitch, dyaw, ax, ay, az, dp, dq, dr)


def euler_model_rk4(X: Sequence[float], U: Sequence[float], af: Airframe, g: float, dt: float) -> tuple[float, ...]:
    """One RK4 step of the reference model with U held over the step."""

    def f(s: Sequence[float]) -> tuple[float, ...]:
        return euler_model_derivative(s, U, af, g)

    k1 = f(X)
    k2 = f([a + 0.5 * dt * b for a, b in zip(X, k1)])
    k3 = f([a + 0.5 * dt * b for a, b in zip(X, k2)])
    k4 = f([a + dt * b for a, b in zip(X, k3)])
    return tuple(a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(X, k1, k2, k3, k4))
