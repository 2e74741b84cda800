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
(at t, t + h/2, t + h) rather than four, reuses the last step's end-of-step wrench as the
next one's start, and reuses it outright when the speeds did not change. The wrench and the
motor lag come in a general n-rotor form and, for the common upright quadrotor, unrolled
(measured faster: see FAST_QUAD); both give the same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from .airframe import Airframe

N_RIGID = 13  # rigid-body floats ahead of the rotor speeds in the packed state
SEA_LEVEL_DENSITY_KG_M3 = 1.225

Floats = tuple[float, ...]  # a packed state, its derivative, or n rotor speeds (rad/s)
Wrench = tuple[float, float, float, float, float, float, float]  # (fx, fy, fz N, tx, ty, tz N m, rd N s/m), FRD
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


class Dynamics(NamedTuple):
    """The pure functions of one airframe's dynamics (make_dynamics binds its constants).

    wrench(w, inp) -> (fx, fy, fz, tx, ty, tz, rd): body force (FRD, N) and moment (FRD, N m)
        of the rotors at speeds w (rad/s) plus the external force and moment of inp, and
        rd = k_rd sum(w_i) (N s/m), the rotor-drag coefficient at those speeds.
    body(x, wrench, inp, k=None, h=0.0) -> the 13 rigid-body derivatives at x + h k.
    lag(cmd, w, decay) -> (w at t + h/2, w at t + h): the exact motor lag over a step.
    step(x, speed_cmd, inp, dt, decay, cache=None) -> the packed state at t + dt (_stepper).
    """

    num_rotors: int
    wrench: WrenchFn
    body: BodyFn
    lag: LagFn
    step: StepFn


class WrenchFn(Protocol):
    def __call__(self, w: Floats, inp: Inputs, /) -> Wrench: ...


class BodyFn(Protocol):
    def __call__(self, x: Floats, wr: Wrench, inp: Inputs, k: Floats | None = None, h: float = 0.0, /) -> Floats: ...


class DerivativeFn(Protocol):
    def __call__(self, x: Floats, w: Floats, inp: Inputs, k: Floats | None = None, h: float = 0.0, /) -> Floats: ...


LagFn = Callable[[Floats, Floats, Decay], tuple[Floats, Floats]]


class StepFn(Protocol):
    def __call__(
        self, x: Floats, speed_cmd: Floats, inp: Inputs, dt: float, decay: Decay, cache: list[Any] | None = None, /
    ) -> Floats: ...


def make_dynamics(af: Airframe, gravity_m_s2: float) -> Dynamics:
    """The dynamics of af in gravity_m_s2 (the unrolled quadrotor code where FAST_QUAD allows)."""
    quad = FAST_QUAD and af.num_rotors == 4
    wrench = _quad_wrench(af) if quad and af.upright else _rotor_wrench(af)
    body, lag = _rigid_body(af, gravity_m_s2), _quad_lag if quad else _lag
    return Dynamics(af.num_rotors, wrench, body, lag, _stepper(wrench, body, lag))


def make_derivative(af: Airframe, gravity_m_s2: float, dyn: Dynamics | None = None) -> DerivativeFn:
    """Return f(x, w, inputs, k=None, h=0.0) -> dx/dt of the 13 rigid-body states at rotor speeds w
    (of `dyn`, when the caller has already made af's dynamics).

    The closures bind the airframe's constants once, keeping the hot path free of
    attribute look-ups; it is still a pure function of its arguments.
    """
    if dyn is None:
        dyn = make_dynamics(af, gravity_m_s2)
    wrench, body = dyn.wrench, dyn.body

    def derivative(x: Floats, w: Floats, inp: Inputs, k: Floats | None = None, h: float = 0.0) -> Floats:
        return body(x, wrench(w, inp), inp, k, h)

    return derivative


# Whether the unrolled quadrotor wrench and lag are used. Measured (x500, Vehicle.step, CPU time,
# best of 25 interleaved runs of 3000 steps): with the motors lagging behind commands that change
# every 4 steps (a 250 Hz controller) 15.4 vs 17.0 us per step, unrolled vs general, about 10 %;
# holding hover (motors at their targets, the wrench reused) 12.1 vs 12.4 us. So it stays.
FAST_QUAD = True


def _rotor_wrench(af: Airframe) -> WrenchFn:
    """The general n-rotor wrench: the moment columns of Airframe.moment_matrix and, only for a
    frame with tilted rotors, the force columns of Airframe.force_matrix. One loop over the
    rotors, summing left to right from 0.0 (as the unrolled quadrotor sums: the same numbers)."""
    kf, krd = af.thrust_coefficient_n_s2_rad2, af.rotor_drag_n_s_m_rad
    moments = tuple(zip(*af.moment_matrix))  # per rotor: (tx, ty, tz) per w^2
    forces = tuple(zip(*af.force_matrix))  # per rotor: (fx, fy, fz) per w^2

    if af.upright:

        def wrench(w: Floats, inp: Inputs) -> Wrench:
            tx = ty = tz = s_sum = w_sum = 0.0
            for (a, b, c), v in zip(moments, w):
                s = v * v
                s_sum += s
                w_sum += v
                tx += a * s
                ty += b * s
                tz += c * s
            fx, fy, fz = inp.force_ext_frd_n
            mx, my, mz = inp.moment_ext_frd_nm
            return fx, fy, fz - kf * s_sum, tx + mx, ty + my, tz + mz, krd * w_sum
    else:

        def wrench(w: Floats, inp: Inputs) -> Wrench:
            tx = ty = tz = gx = gy = gz = w_sum = 0.0
            for (a, b, c), (d, e, f), v in zip(moments, forces, w):
                s = v * v
                w_sum += v
                tx += a * s
                ty += b * s
                tz += c * s
                gx += d * s
                gy += e * s
                gz += f * s
            fx, fy, fz = inp.force_ext_frd_n
            mx, my, mz = inp.moment_ext_frd_nm
            return fx + gx, fy + gy, fz + gz, tx + mx, ty + my, tz + mz, krd * w_sum

    return wrench


def _quad_wrench(af: Airframe) -> WrenchFn:
    """The wrench of an upright quadrotor, unrolled: the same sums in the same order as
    _rotor_wrench (so the same numbers), without the loop."""
    kf, krd = af.thrust_coefficient_n_s2_rad2, af.rotor_drag_n_s_m_rad
    (ax0, ax1, ax2, ax3), (ay0, ay1, ay2, ay3), (az0, az1, az2, az3) = af.moment_matrix

    def wrench(w: Floats, inp: Inputs) -> Wrench:
        w0, w1, w2, w3 = w
        s0, s1, s2, s3 = w0 * w0, w1 * w1, w2 * w2, w3 * w3
        fx, fy, fz = inp.force_ext_frd_n
        mx, my, mz = inp.moment_ext_frd_nm
        return (
            fx,
            fy,
            fz - kf * (s0 + s1 + s2 + s3),
            ax0 * s0 + ax1 * s1 + ax2 * s2 + ax3 * s3 + mx,
            ay0 * s0 + ay1 * s1 + ay2 * s2 + ay3 * s3 + my,
            az0 * s0 + az1 * s1 + az2 * s2 + az3 * s3 + mz,
            krd * (w0 + w1 + w2 + w3),
        )

    return wrench


def _rigid_body(af: Airframe, gravity_m_s2: float) -> BodyFn:
    """body(x, wrench, inp, k, h): the 13 rigid-body derivatives (independent of the rotor count)."""
    inv_m = 1.0 / af.mass_kg
    g = gravity_m_s2
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = af.inertia_kg_m2
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = af.inertia_inverse
    cl0, cl1, cl2 = af.drag_linear_n_s_m
    cq0, cq1, cq2 = af.drag_quadratic_n_s2_m2
    has_drag = any(af.drag_linear_n_s_m) or any(af.drag_quadratic_n_s2_m2) or af.rotor_drag_n_s_m_rad > 0
    # A diagonal inertia (and so a diagonal inverse) skips the off-diagonal products: they are
    # exact zeros, and adding a zero changes no sum (bar the sign of a sum that is itself zero).
    diagonal = not any((i01, i02, i10, i12, i20, i21, j01, j02, j10, j12, j20, j21))

    def body(x: Floats, wr: Wrench, inp: Inputs, k: Floats | None = None, h: float = 0.0) -> Floats:
        """dx/dt at the state x + h k (the RK4 stage point, formed here to save a pass)."""
        _, _, _, vn, ve, vd, qw, qx, qy, qz, p, q, r = x
        if k is not None:
            _, _, _, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12 = k
            vn, ve, vd = vn + h * a3, ve + h * a4, vd + h * a5
            qw, qx, qy, qz = qw + h * a6, qx + h * a7, qy + h * a8, qz + h * a9
            p, q, r = p + h * a10, q + h * a11, r + h * a12
        fx, fy, fz, tx, ty, tz, rd = wr
        # rotation matrix FRD -> NED
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx, wy, wz = qw * qx, qw * qy, qw * qz
        r00, r01, r02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
        r10, r11, r12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
        r20, r21, r22 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
        if has_drag:
            wn, we, wd = inp.wind_ned_m_s
            an, ae, ad = vn - wn, ve - we, vd - wd
            bu = r00 * an + r10 * ae + r20 * ad  # air velocity in FRD = R^T v_air
            bv = r01 * an + r11 * ae + r21 * ad
            bw = r02 * an + r12 * ae + r22 * ad
            rho = inp.density_ratio
            fx -= (cl0 + rd) * bu + rho * cq0 * abs(bu) * bu
            fy -= (cl1 + rd) * bv + rho * cq1 * abs(bv) * bv
            fz -= cl2 * bw + rho * cq2 * abs(bw) * bw
        # I w, then tau - w x (I w), then I^-1 (...)
        if diagonal:
            hx, hy, hz = i00 * p, i11 * q, i22 * r
        else:
            hx = i00 * p + i01 * q + i02 * r
            hy = i10 * p + i11 * q + i12 * r
            hz = i20 * p + i21 * q + i22 * r
        ex = tx - (q * hz - r * hy)
        ey = ty - (r * hx - p * hz)
        ez = tz - (p * hy - q * hx)
        if diagonal:
            dp, dq, dr = j00 * ex, j11 * ey, j22 * ez
        else:
            dp = j00 * ex + j01 * ey + j02 * ez
            dq = j10 * ex + j11 * ey + j12 * ez
            dr = j20 * ex + j21 * ey + j22 * ez
        return (
            vn,
            ve,
            vd,
            (r00 * fx + r01 * fy + r02 * fz) * inv_m,
            (r10 * fx + r11 * fy + r12 * fz) * inv_m,
            (r20 * fx + r21 * fy + r22 * fz) * inv_m + g,
            0.5 * (-qx * p - qy * q - qz * r),
            0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p),
            0.5 * (qw * r + qx * q - qy * p),
            dp,
            dq,
            dr,
        )

    return body


def motor_decay(af: Airframe, dt_s: float) -> tuple[float, float, float, float]:
    """exp(-h/tau) for h = dt/2 and dt, up and down: (up_half, up_full, down_half, down_full).

    A time constant of 0 is an ideal motor (the speed jumps to the command): factor 0.
    """

    def f(tau: float, h: float) -> float:
        return math.exp(-h / tau) if tau > 0 else 0.0

    up, dn = af.time_constant_up_s, af.time_constant_down_s
    return f(up, dt_s / 2), f(up, dt_s), f(dn, dt_s / 2), f(dn, dt_s)


def _lag(cmd: Floats, w: Floats, decay: Decay) -> tuple[Floats, Floats]:
    """Rotor speeds at t + dt/2 and t + dt (tuples) from speeds w toward the targets cmd: each
    motor's lag factor is the up or the down time constant's, as its target is above or not."""
    uh, uf, dh, df = decay
    mid, end = [], []
    for t, v in zip(cmd, w):
        if t > v:
            mid.append(t + (v - t) * uh)
            end.append(t + (v - t) * uf)
        else:
            mid.append(t + (v - t) * dh)
            end.append(t + (v - t) * df)
    return tuple(mid), tuple(end)


def _quad_lag(cmd: Floats, w: Floats, decay: Decay) -> tuple[Floats, Floats]:
    """_lag for four rotors, unrolled (the same arithmetic)."""
    uh, uf, dh, df = decay
    w0, w1, w2, w3 = w
    t0, t1, t2, t3 = cmd
    m0, e0 = (uh, uf) if t0 > w0 else (dh, df)
    m1, e1 = (uh, uf) if t1 > w1 else (dh, df)
    m2, e2 = (uh, uf) if t2 > w2 else (dh, df)
    m3, e3 = (uh, uf) if t3 > w3 else (dh, df)
    return (
        (t0 + (w0 - t0) * m0, t1 + (w1 - t1) * m1, t2 + (w2 - t2) * m2, t3 + (w3 - t3) * m3),
        (t0 + (w0 - t0) * e0, t1 + (w1 - t1) * e1, t2 + (w2 - t2) * e2, t3 + (w3 - t3) * e3),
    )


def _stepper(wrench: WrenchFn, body: BodyFn, lag: LagFn) -> StepFn:
    """Dynamics.step, with the dynamics' functions bound as closure variables (no look-ups per step)."""

    def step(
        x: Floats, speed_cmd: Floats, inp: Inputs, dt: float, decay: Decay, cache: list[Any] | None = None
    ) -> Floats:
        """Advance the (13 + n)-float packed state by dt with inputs held.

        Rotor speeds follow their first-order lag exactly; the 13 rigid-body states take
        one classical RK4 step, fed the exact rotor speeds at t, t + dt/2 and t + dt.
        speed_cmd is a tuple of the n rotor speed targets (rad/s); decay is motor_decay(af, dt).

        cache (optional, a 3-list owned by the caller) keeps [w, inp, wrench(w, inp)] of the
        last step's end: the next step starts at those speeds, so its first wrench is reused
        when the speeds are equal and inp is the same object. The result is the same either way.
        """
        wa = x[13:]
        if speed_cmd == wa:  # motors at their targets (stopped, ideal or settled): no lag to apply
            wm = wb = wa
        else:
            wm, wb = lag(speed_cmd, wa, decay)
        y = x[:13]
        h2 = 0.5 * dt
        if cache is not None and cache[1] is inp and cache[0] == wa:
            wr_a = cache[2]
        else:
            wr_a = wrench(wa, inp)
        wr_m = wr_a if wm == wa else wrench(wm, inp)  # the same speeds give the same wrench
        wr_b = wr_m if wb == wm else wrench(wb, inp)
        if cache is not None:
            cache[0], cache[1], cache[2] = wb, inp, wr_b
        k1 = body(y, wr_a, inp)
        k2 = body(y, wr_m, inp, k1, h2)
        k3 = body(y, wr_m, inp, k2, h2)
        k4 = body(y, wr_b, inp, k3, dt)
        h6 = dt / 6.0
        y0, y1, y2, y3, y4, y5, y6, y7, y8, y9, y10, y11, y12 = y
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12 = k1
        b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11, b12 = k2
        c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12 = k3
        d0, d1, d2, d3, d4, d5, d6, d7, d8, d9, d10, d11, d12 = k4
        qw = y6 + h6 * (a6 + 2.0 * (b6 + c6) + d6)
        qx = y7 + h6 * (a7 + 2.0 * (b7 + c7) + d7)
        qy = y8 + h6 * (a8 + 2.0 * (b8 + c8) + d8)
        qz = y9 + h6 * (a9 + 2.0 * (b9 + c9) + d9)
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)  # renormalise the quaternion
        return (
            y0 + h6 * (a0 + 2.0 * (b0 + c0) + d0),
            y1 + h6 * (a1 + 2.0 * (b1 + c1) + d1),
            y2 + h6 * (a2 + 2.0 * (b2 + c2) + d2),
            y3 + h6 * (a3 + 2.0 * (b3 + c3) + d3),
            y4 + h6 * (a4 + 2.0 * (b4 + c4) + d4),
            y5 + h6 * (a5 + 2.0 * (b5 + c5) + d5),
            qw * n,
            qx * n,
            qy * n,
            qz * n,
            y10 + h6 * (a10 + 2.0 * (b10 + c10) + d10),
            y11 + h6 * (a11 + 2.0 * (b11 + c11) + d11),
            y12 + h6 * (a12 + 2.0 * (b12 + c12) + d12),
        ) + wb

    return step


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
