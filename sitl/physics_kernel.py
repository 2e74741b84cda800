"""The compiled rigid body, motors and ground of one vehicle: k physics steps per call.

The equations are sitl/dynamics.py's (its docstring names the seed equations each follows and
where it departs); ground contact is sitl/ground.py's. Here they are written once, as loops over
the n rotors on float64 arrays, and compiled with sitl.jit (docs/speed.md §3): a call advances the
packed state by up to k steps with the commands and inputs held, so Python pays one call per
batch of quiet ticks rather than one per step. Every sum runs left to right in the order the
unrolled Python it replaced did, so a flight is bit-identical to that code's; SITL_JIT=0 runs these
same functions uncompiled (docs/speed.md §2).

One float64 buffer per vehicle (owned by sitl.vehicle.Vehicle, which keeps views of its parts;
one array is one argument to unbox per call), in the order of layout(n):
    x       the packed state, 13 + n (dynamics.py's layout); advanced in place
    xp      the state before the last step (the accelerometer's velocity difference)
    cmd     n rotor speed targets (rad/s)
    inp     the inputs held over a step, I_* below (wind, external wrench, density, dt, decay)
    st      status, S_* below: contact flags, the last touchdown, the idle fixed point
    wk      scratch
    par     the airframe's constants, P_* below (pack_params)
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .airframe import Airframe
from .jit import jit

# One assignment per line, not `a, b = c, d`, in the compiled functions: numba's front end types a
# tuple built and unpacked at every such line, which nearly doubled their compile time.

# inputs held over a step (inp)
# in this order: Vehicle._renew_inputs writes them so
I_WIND, I_FORCE, I_MOMENT, I_RHO, I_DT, I_DECAY = 0, 3, 6, 9, 10, 11  # decay: up_half, up_full, down_half, down_full
N_INPUTS = 15
# airframe constants (par)
P_INV_M, P_G, P_I, P_J, P_CL, P_CQ = 0, 1, 2, 11, 20, 23  # 1/m, g, inertia and its inverse (row-major), drag
P_KF, P_KRD, P_HAS_DRAG, P_DIAGONAL, P_UPRIGHT, P_IDEAL, P_FRICTION = 26, 27, 28, 29, 30, 31, 32
P_MOMENTS = 33  # then 3 per rotor: (tx, ty, tz) per w^2; then 3 per rotor (fx, fy, fz) per w^2
# status (st)
S_ON_GROUND, S_SUPPORTED, S_FIXED, S_TOUCHDOWN, S_IMPACT = 0, 1, 2, 3, 4
S_TOUCH_AT = 5  # the free step's state at a touchdown, before the contact: north, east, qx, qy
N_STATUS = 9

Arr = npt.NDArray[np.float64]
SETTLE_TIME_S = 0.05  # time constant of a tilted vehicle settling onto its gear (ground.py)
SETTLED_RAD = 1e-4  # below this tilt it is level
DBL_MIN = 2.2250738585072014e-308


def pack_params(af: Airframe, gravity_m_s2: float, friction: float) -> Arr:
    """The airframe's constants as the kernel's `par` array."""
    n = af.num_rotors
    i, j = af.inertia_kg_m2, af.inertia_inverse
    has_drag = any(af.drag_linear_n_s_m) or any(af.drag_quadratic_n_s2_m2) or af.rotor_drag_n_s_m_rad > 0
    # A diagonal inertia skips the off-diagonal products: they are exact zeros, and adding a
    # zero changes no sum (bar the sign of a sum that is itself zero).
    off = (i[0][1], i[0][2], i[1][0], i[1][2], i[2][0], i[2][1], j[0][1], j[0][2], j[1][0], j[1][2], j[2][0], j[2][1])
    ideal = af.time_constant_up_s == 0 or af.time_constant_down_s == 0
    head = [1.0 / af.mass_kg, gravity_m_s2, *(v for row in i for v in row), *(v for row in j for v in row)]
    head += [*af.drag_linear_n_s_m, *af.drag_quadratic_n_s2_m2]
    head += [af.thrust_coefficient_n_s2_rad2, af.rotor_drag_n_s_m_rad, float(has_drag), float(not any(off))]
    head += [float(af.upright), float(ideal), float(friction)]
    assert len(head) == P_MOMENTS
    moments = [af.moment_matrix[r][c] for c in range(n) for r in range(3)]
    forces = [af.force_matrix[r][c] for c in range(n) for r in range(3)]
    return np.array(head + moments + forces, dtype=np.float64)


@jit("void(float64[::1], float64[::1], float64[::1], float64[::1])")
def wrench(w: Arr, inp: Arr, par: Arr, out: Arr) -> None:
    """out = (fx, fy, fz N, tx, ty, tz N m, rd N s/m) FRD: the rotors' force and moment at speeds w
    plus the external ones, and rd = k_rd sum(w_i) for rotor drag (dynamics.py's F_rotor and
    tau = M w^2 + tau_ext, M = Airframe.moment_matrix; a tilted frame adds F = force_matrix w^2)."""
    n = w.shape[0]
    s = w[0] * w[0]
    s_sum = s
    w_sum = w[0]
    m = P_MOMENTS
    tx = par[m] * s
    ty = par[m + 1] * s
    tz = par[m + 2] * s
    f = P_MOMENTS + 3 * n
    gx = par[f] * s
    gy = par[f + 1] * s
    gz = par[f + 2] * s
    for i in range(1, n):  # summed left to right from rotor 0, as the unrolled quadrotor summed
        s = w[i] * w[i]
        s_sum += s
        w_sum += w[i]
        tx += par[m + 3 * i] * s
        ty += par[m + 3 * i + 1] * s
        tz += par[m + 3 * i + 2] * s
        gx += par[f + 3 * i] * s
        gy += par[f + 3 * i + 1] * s
        gz += par[f + 3 * i + 2] * s
    if par[P_UPRIGHT] != 0.0:  # F_rotor = (0, 0, -k_f sum w_i^2), along body -Z (001 eq 37)
        out[0] = inp[I_FORCE]
        out[1] = inp[I_FORCE + 1]
        out[2] = inp[I_FORCE + 2] - par[P_KF] * s_sum
    else:  # tilted rotors: F_rotor = F w^2 (not in the seeds)
        out[0] = inp[I_FORCE] + gx
        out[1] = inp[I_FORCE + 1] + gy
        out[2] = inp[I_FORCE + 2] + gz
    out[3] = tx + inp[I_MOMENT]
    out[4] = ty + inp[I_MOMENT + 1]
    out[5] = tz + inp[I_MOMENT + 2]
    out[6] = par[P_KRD] * w_sum


@jit("void(float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], float64, boolean, float64[::1])")
def body(x: Arr, wr: Arr, inp: Arr, par: Arr, k: Arr, h: float, staged: bool, out: Arr) -> None:
    """out = the 13 rigid-body derivatives (dynamics.py's layout) at the state x + h k (when staged:
    the RK4 stage point, formed here to save a pass) under the wrench wr."""
    vn = x[3]
    ve = x[4]
    vd = x[5]
    qw = x[6]
    qx = x[7]
    qy = x[8]
    qz = x[9]
    p = x[10]
    q = x[11]
    r = x[12]
    if staged:
        vn = vn + h * k[3]
        ve = ve + h * k[4]
        vd = vd + h * k[5]
        qw = qw + h * k[6]
        qx = qx + h * k[7]
        qy = qy + h * k[8]
        qz = qz + h * k[9]
        p = p + h * k[10]
        q = q + h * k[11]
        r = r + h * k[12]
    fx = wr[0]
    fy = wr[1]
    fz = wr[2]
    tx = wr[3]
    ty = wr[4]
    tz = wr[5]
    rd = wr[6]
    # rotation matrix FRD -> NED
    xx = qx * qx
    yy = qy * qy
    zz = qz * qz
    xy = qx * qy
    xz = qx * qz
    yz = qy * qz
    wx = qw * qx
    wy = qw * qy
    wz = qw * qz
    r00 = 1.0 - 2.0 * (yy + zz)
    r01 = 2.0 * (xy - wz)
    r02 = 2.0 * (xz + wy)
    r10 = 2.0 * (xy + wz)
    r11 = 1.0 - 2.0 * (xx + zz)
    r12 = 2.0 * (yz - wx)
    r20 = 2.0 * (xz - wy)
    r21 = 2.0 * (yz + wx)
    r22 = 1.0 - 2.0 * (xx + yy)
    if par[P_HAS_DRAG] != 0.0:
        # drag on the air-relative velocity, per FRD axis: -(c1 v + rho/rho0 c2 |v| v), plus rotor
        # drag -k_rd sum(w_i) v on body x/y (dynamics.py's docstring; not in the seeds)
        an = vn - inp[I_WIND]
        ae = ve - inp[I_WIND + 1]
        ad = vd - inp[I_WIND + 2]
        bu = r00 * an + r10 * ae + r20 * ad  # air velocity in FRD = R^T v_air
        bv = r01 * an + r11 * ae + r21 * ad
        bw = r02 * an + r12 * ae + r22 * ad
        rho = inp[I_RHO]
        fx -= (par[P_CL] + rd) * bu + rho * par[P_CQ] * abs(bu) * bu
        fy -= (par[P_CL + 1] + rd) * bv + rho * par[P_CQ + 1] * abs(bv) * bv
        fz -= par[P_CL + 2] * bw + rho * par[P_CQ + 2] * abs(bw) * bw
    # I dw/dt = tau - w x (I w) (000 eq 6b / 11d, full 3x3 inertia; the cross product is
    # computed, so 001 eqs 43/45's slips do not arise): I w, then tau - w x (I w), then I^-1 (...)
    i = P_I
    j = P_J
    if par[P_DIAGONAL] != 0.0:
        hx = par[i] * p
        hy = par[i + 4] * q
        hz = par[i + 8] * r
    else:
        hx = par[i] * p + par[i + 1] * q + par[i + 2] * r
        hy = par[i + 3] * p + par[i + 4] * q + par[i + 5] * r
        hz = par[i + 6] * p + par[i + 7] * q + par[i + 8] * r
    ex = tx - (q * hz - r * hy)
    ey = ty - (r * hx - p * hz)
    ez = tz - (p * hy - q * hx)
    if par[P_DIAGONAL] != 0.0:
        dp = par[j] * ex
        dq = par[j + 4] * ey
        dr = par[j + 8] * ez
    else:
        dp = par[j] * ex + par[j + 1] * ey + par[j + 2] * ez
        dq = par[j + 3] * ex + par[j + 4] * ey + par[j + 5] * ez
        dr = par[j + 6] * ex + par[j + 7] * ey + par[j + 8] * ez
    inv_m = par[P_INV_M]
    out[0] = vn
    out[1] = ve
    out[2] = vd
    # m dv/dt = m g e_down + R (F_rotor + F_drag + F_ext) (001 eq 37, thrust along -Z)
    out[3] = (r00 * fx + r01 * fy + r02 * fz) * inv_m
    out[4] = (r10 * fx + r11 * fy + r12 * fz) * inv_m
    out[5] = (r20 * fx + r21 * fy + r22 * fz) * inv_m + par[P_G]
    # dq/dt = 1/2 q (x) (0, p, q, r): body rates (001 section 4.2.2 calls them Euler rates, a slip)
    out[6] = 0.5 * (-qx * p - qy * q - qz * r)
    out[7] = 0.5 * (qw * p + qy * r - qz * q)
    out[8] = 0.5 * (qw * q - qx * r + qz * p)
    out[9] = 0.5 * (qw * r + qx * q - qy * p)
    out[10] = dp
    out[11] = dq
    out[12] = dr


@jit("float64(float64, float64)")
def hypot(a: float, b: float) -> float:
    """CPython's math.hypot(a, b) (Modules/mathmodule.c vector_norm: exact scaled squares, a
    compensated sum, one differential correction), so the compiled ground friction rounds as the
    Python did; the C library's hypot, which numba would call, differs in the last bit at times.
    The exact products use Dekker's split, which gives the same error terms as CPython's fma.
    Measured equal to Python 3.11's math.hypot on 1.5 million normal pairs from 1e-300 to 1e300;
    subnormal speeds (below 1e-307 m/s) may differ in the last bit, and always meet static friction."""
    fa = abs(a)
    fb = abs(b)
    if math.isinf(fa) or math.isinf(fb):
        return math.inf
    if math.isnan(fa) or math.isnan(fb):
        return math.nan
    big = fa if fa > fb else fb
    if big == 0.0:
        return big
    outer = 1.0
    _, max_e = math.frexp(big)
    if max_e < -1023:  # ldexp(1.0, -max_e) would overflow: lift the subnormals to normals
        fa = fa / DBL_MIN
        fb = fb / DBL_MIN
        big = big / DBL_MIN
        outer = DBL_MIN
        _, max_e = math.frexp(big)
    scale = math.ldexp(1.0, -max_e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    h = 0.0
    for i in range(3):  # the two scaled squares, then -h h for the correction
        if i < 2:
            u = (fa if i == 0 else fb) * scale
            v = u
        else:
            h = math.sqrt(csum - 1.0 + (frac1 + frac2))
            u = -h
            v = h
        p = u * v  # Dekker's exact product with Veltkamp's split: p + lo == u v exactly
        t = u * 134217729.0
        uh = t - (t - u)
        ul = u - uh
        t = v * 134217729.0
        vh = t - (t - v)
        vl = v - vh
        lo = ((uh * vh - p) + uh * vl + ul * vh) + ul * vl
        t = csum + p  # compensated sum
        frac2 += (csum - t) + p
        csum = t
        frac1 += lo
    e = csum - 1.0 + (frac1 + frac2)
    h += e / (2.0 * h)
    return outer * (h / scale)


@jit("void(float64[::1], float64[::1], float64[::1], float64[::1], float64[::1])")
def contact(xp: Arr, x: Arr, inp: Arr, par: Arr, st: Arr) -> None:
    """ground.py's resolve_ground on x in place (x came from xp by a free step and is at or below
    the ground, down >= 0): lift-off, or an inelastic touchdown with Coulomb friction and the
    settling onto the gear. Sets S_SUPPORTED and S_IMPACT (the vertical speed absorbed)."""
    vn = x[3]
    ve = x[4]
    vd = x[5]
    st[S_IMPACT] = vd if vd > 0.0 else 0.0
    if vd < 0.0:  # lifting off out of the ground plane: free apart from the height
        x[2] = 0.0
        st[S_SUPPORTED] = 0.0
        return
    pn = x[0]
    pe = x[1]
    speed = hypot(vn, ve)
    slowdown = par[P_FRICTION] * par[P_G] * inp[I_DT]
    if speed <= slowdown:  # static friction holds it where it stood
        pn = xp[0]
        pe = xp[1]
        vn = 0.0
        ve = 0.0
    else:
        k = (speed - slowdown) / speed
        vn = vn * k
        ve = ve * k
    x[0] = pn
    x[1] = pe
    x[2] = 0.0
    x[3] = vn
    x[4] = ve
    x[5] = 0.0
    st[S_SUPPORTED] = 1.0
    # ground.py's settling: rotate the attitude toward level on the gear keeping the heading, with
    # the body rates of that rotation (a gyro sees it settle, an estimator follows it); the tilt
    # decays with SETTLE_TIME_S rather than vanishing in one step.
    dt_s = inp[I_DT]
    qw = x[6]
    qx = x[7]
    qy = x[8]
    qz = x[9]
    if qx == 0.0 and qy == 0.0:
        x[10] = 0.0
        x[11] = 0.0
        x[12] = 0.0
        return
    n = math.sqrt(qw * qw + qz * qz)
    lx = 0.0
    ly = 0.0
    if n > 1e-9:
        lw = qw / n
        lz = qz / n
    else:
        lw = 1.0
        lz = 0.0
    # err = conj(q) * level (rotation.quat_multiply, every term kept), so level = q * err
    aw = qw
    ax = -qx
    ay = -qy
    az = -qz
    ew = aw * lw - ax * lx - ay * ly - az * lz
    ex = aw * lx + ax * lw + ay * lz - az * ly
    ey = aw * ly - ax * lz + ay * lw + az * lx
    ez = aw * lz + ax * ly - ay * lx + az * lw
    if ew < 0.0:
        ew = -ew
        ex = -ex
        ey = -ey
        ez = -ez
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    angle = 2.0 * math.atan2(s, ew)
    if angle < SETTLED_RAD:
        x[6] = lw
        x[7] = lx
        x[8] = ly
        x[9] = lz
        x[10] = 0.0
        x[11] = 0.0
        x[12] = 0.0
        return
    turn = angle * min(1.0, dt_s / SETTLE_TIME_S)
    ux = ex / s
    uy = ey / s
    uz = ez / s
    h = math.sin(0.5 * turn)
    bw = math.cos(0.5 * turn)
    bx = ux * h
    by = uy * h
    bz = uz * h
    cw = qw * bw - qx * bx - qy * by - qz * bz  # q * (cos, axis sin): rotation.quat_multiply
    cx = qw * bx + qx * bw + qy * bz - qz * by
    cy = qw * by - qx * bz + qy * bw + qz * bx
    cz = qw * bz + qx * by - qy * bx + qz * bw
    m = math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)  # rotation.quat_normalize
    x[6] = cw / m
    x[7] = cx / m
    x[8] = cy / m
    x[9] = cz / m
    w = turn / dt_s
    x[10] = ux * w
    x[11] = uy * w
    x[12] = uz * w


def layout(num_rotors: int) -> tuple[int, int, int, int, int, int, int]:
    """Offsets in the one buffer an n-rotor vehicle's kernel works on, of x, xp, cmd, inp, st, wk
    and par (par runs to the end; advance computes the same offsets)."""
    n = num_rotors
    x0 = 0
    xp0 = x0 + 13 + n
    cmd0 = xp0 + 13 + n
    inp0 = cmd0 + n
    st0 = inp0 + N_INPUTS
    wk0 = st0 + N_STATUS
    par0 = wk0 + 86 + 2 * n  # wk: 3 wrenches, 4 RK4 stages, the mid-step speeds, a state
    return x0, xp0, cmd0, inp0, st0, wk0, par0


@jit("int64(float64[::1], int64, int64)")
def advance(buf: Arr, n: int, k: int) -> int:
    """Advance the state of an n-rotor vehicle, held in buf (layout(n)), by up to k steps with the
    commands and inputs held; returns the steps taken (k, or fewer when a step touched down: the
    caller books the touchdown, S_TOUCHDOWN, and calls again).

    Each step: ideal motors jump to their targets; the rotor speeds follow their first-order lag
    exactly, dw_i/dt = (w_cmd_i - w_i) / tau_up|down, whose solution w_cmd + (w - w_cmd) exp(-h/tau)
    holds while w_cmd - w keeps its sign; the 13 rigid-body states take one classical RK4 step
    fed the exact rotor speeds at t, t + dt/2 and t + dt (the two mid stages share one wrench);
    the quaternion is renormalised; at or below the ground, the contact (ground.py).

    Idle fast path: a step that left the state bit for bit as it was (a vehicle resting on the
    ground, motors stopped) sets S_FIXED, and while the caller leaves the inputs and commands
    alone (it clears S_FIXED when it changes them) every further step would do the same, so
    they are skipped: exact, not an approximation."""
    xp0 = 13 + n  # layout(n), written out
    cmd0 = xp0 + 13 + n
    inp0 = cmd0 + n
    st0 = inp0 + N_INPUTS
    wk0 = st0 + N_STATUS
    par0 = wk0 + 86 + 2 * n
    x = buf[0:xp0]
    xp = buf[xp0:cmd0]
    cmd = buf[cmd0:inp0]
    inp = buf[inp0:st0]
    st = buf[st0:wk0]
    wk = buf[wk0:par0]
    par = buf[par0:]
    st[S_TOUCHDOWN] = 0.0
    if st[S_FIXED] != 0.0:
        return k
    wr_a = wk[0:7]
    wr_m = wk[7:14]
    wr_b = wk[14:21]
    k1 = wk[21:34]
    k2 = wk[34:47]
    k3 = wk[47:60]
    k4 = wk[60:73]
    wm = wk[73 : 73 + n]
    x_new = wk[73 + n : 86 + 2 * n]
    wa = x[13:]
    wb = x_new[13:]
    dt = inp[I_DT]
    h2 = 0.5 * dt
    h6 = dt / 6.0
    uh = inp[I_DECAY]
    uf = inp[I_DECAY + 1]
    dh = inp[I_DECAY + 2]
    df = inp[I_DECAY + 3]
    for step in range(k):
        if par[P_IDEAL] != 0.0:
            for i in range(n):
                x[13 + i] = cmd[i]
        for i in range(13 + n):
            xp[i] = x[i]
        for i in range(n):  # each motor lags with its up or its down time constant
            t = cmd[i]
            v = wa[i]
            if t > v:
                wm[i] = t + (v - t) * uh
                wb[i] = t + (v - t) * uf
            else:
                wm[i] = t + (v - t) * dh
                wb[i] = t + (v - t) * df
        wrench(wa, inp, par, wr_a)
        wrench(wm, inp, par, wr_m)
        wrench(wb, inp, par, wr_b)
        body(x, wr_a, inp, par, k1, 0.0, False, k1)
        body(x, wr_m, inp, par, k1, h2, True, k2)
        body(x, wr_m, inp, par, k2, h2, True, k3)
        body(x, wr_b, inp, par, k3, dt, True, k4)
        for i in range(13):
            x_new[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        qw = x_new[6]
        qx = x_new[7]
        qy = x_new[8]
        qz = x_new[9]
        nq = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)  # renormalise the quaternion
        x_new[6] = qw * nq
        x_new[7] = qx * nq
        x_new[8] = qy * nq
        x_new[9] = qz * nq
        for i in range(13 + n):
            x[i] = x_new[i]
        if x[2] >= 0.0:  # at or below the ground (down >= 0)
            was_on_ground = st[S_ON_GROUND] != 0.0
            contact(xp, x, inp, par, st)
            st[S_ON_GROUND] = 1.0
            if not was_on_ground:  # touchdown: the caller counts it and judges a crash
                st[S_TOUCHDOWN] = 1.0
                st[S_TOUCH_AT] = x_new[0]
                st[S_TOUCH_AT + 1] = x_new[1]
                st[S_TOUCH_AT + 2] = x_new[7]
                st[S_TOUCH_AT + 3] = x_new[8]
                return step + 1
        else:
            st[S_ON_GROUND] = 0.0
            st[S_SUPPORTED] = 0.0
        same = True
        for i in range(13 + n):
            a = x[i]
            b = xp[i]
            if a != b or math.copysign(1.0, a) != math.copysign(1.0, b):
                same = False
                break
        if same:
            st[S_FIXED] = 1.0
            return k
    return k
