"""State estimator of the built-in autopilot (the role of PX4's EKF2, much simpler).

Frames and units: local NED in metres with its origin at ``home`` (PX4 SITL takes its
origin from the first GPS fix at home; we take the home the simulator was started with,
so estimate and truth share one origin), body FRD, m/s, rad, rad/s; quaternions
(w, x, y, z) rotate FRD into NED. Time is integer microseconds.

Design:

* Attitude: a Mahony complementary filter. The gyro (minus the estimated bias)
  propagates the quaternion at IMU rate. Tilt is corrected (gain ``tilt_gain``) from
  the accelerometer: while GPS is fused, the IMU's specific-force integral over the
  last ``tilt_baseline_s`` (rotated to NED by the estimate) is compared with the same
  integral measured by GPS, dv_gps - g dt (ArduPilot DCM style), which stays right in
  manoeuvres; without GPS it is compared with gravity, weighted down to zero as
  ``|f|`` leaves g (gates ``accel_gate_*``). Heading comes from the magnetometer only:
  the field rotated to NED and projected on the horizontal plane against the
  declination, corrected about the NED down axis so it cannot tilt the estimate.
  Both corrections also integrate the gyro bias (``bias_gain``). The first accel +
  mag pair sets level and heading at once; for ``align_s`` after that the gains are
  raised (``align_gain``) to average out the noise of that first pair.
* Position and velocity: one Kalman filter per NED axis, state (position m, velocity
  m/s, offset m), predicted with a_ned = R f + g e_down; the offset is used on the
  down axis only, as the baro offset (baro altitude = home.alt_m - down + offset).
  The covariance is propagated in closed form only when a measurement arrives.
* GPS latency: a history of the IMU-integrated velocity and position increments lets
  each fix be compared with the current estimate propagated back to measured_t_us;
  the fix is fused as a measurement of the current state through that propagation
  (H F^-1), so the delay costs no oscillation.
* Baro is the height reference: GPS altitude calibrates the baro offset only slowly
  (its error is correlated over ``gps_alt_correlation_s``, so each fix is fused with
  its variance inflated by correlation time / fix interval), unless baro is lost.

Validity (see EstimatorConfig): attitude once initialised while the gyro reports
(``gyro_timeout_s``); local/global position while a GPS fix was fused within
``gps_timeout_s`` (a fix after a longer gap resets horizontal position and velocity to
it); altitude while baro was fused within ``alt_timeout_s`` or GPS within
``gps_timeout_s``.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from sitl.atmosphere import pressure_altitude_m
from sitl.geodesy import Home, geodetic_to_ned
from sitl.magnetic import MagneticField
from sitl.rotation import euler_to_quat
from sitl.sensors import BaroReading, GpsReading, ImuReading, MagReading, Reading, Truth

from .estimator_config import GPS_3D_FIX, EstimatorConfig
from .estimator_kernel import imu_step
from .estimator_math import (
    History,
    HistoryEntry,
    field_ne,
    fuse,
    history_at,
    integrate_bias,
    predict,
    propagate,
    rotate_world,
    wrap_pi,
)
from .truth_estimator import TruthEstimator
from .types import EstimatedState, Quat, Vec3, estimated_state

__all__ = ["GPS_3D_FIX", "Estimator", "EstimatorConfig", "TruthEstimator"]

log = logging.getLogger(__name__)

_NEVER = -(1 << 62)
_ZERO3 = (0.0, 0.0, 0.0)
_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class Estimator:
    """Attitude (Mahony) + per-axis position/velocity Kalman filters on IMU, mag, baro, GPS.

    Local NED origin: ``home`` (the simulator's home; see the module docstring).
    ``update(t_us, readings)`` processes readings in order and returns the estimate.
    """

    def __init__(
        self, home: Home | None = None, magnetic: MagneticField | None = None, config: EstimatorConfig | None = None
    ) -> None:
        self.home = home if home is not None else Home()
        self.magnetic = magnetic if magnetic is not None else MagneticField()
        self.config = config if config is not None else EstimatorConfig()
        c = self.config
        self._g = c.gravity_m_s2
        self._qa = c.accel_noise_m_s2_sqrt_hz**2
        self._qo = c.baro_offset_noise_m_sqrt_s**2
        self._gps_timeout_us = round(c.gps_timeout_s * 1e6)
        self._alt_timeout_us = round(c.alt_timeout_s * 1e6)
        self._gyro_timeout_us = round(c.gyro_timeout_s * 1e6)
        self._mag_wait_us = round(c.mag_wait_s * 1e6)
        self._tilt_baseline_us = round(c.tilt_baseline_s * 1e6)
        self._tilt_kp = c.tilt_gain
        self._max_dt_s = c.max_dt_s
        self._ki = c.bias_gain
        self._gate_lo = c.accel_gate_full * c.gravity_m_s2
        self._gate_hi = c.accel_gate_zero * c.gravity_m_s2
        self._imu_cfg = (
            self._g,
            self._gate_lo,
            self._gate_hi,
            float(self._tilt_kp),
            float(self._ki),
            float(c.align_gain),
            float(c.bias_limit_rad_s),
        )
        # reading type -> fusion step (IMU predicts; mag, baro, GPS correct)
        self._handlers: dict[type, Callable[[Any], None]] = {
            ImuReading: self._imu,
            MagReading: self._mag,
            BaroReading: self._baro,
            GpsReading: self._gps,
        }
        self.reset()

    def reset(self) -> None:
        """Forget everything: uninitialised, no history."""
        self._t_us: int | None = None  # time of the state (last IMU sample)
        self._q: Quat = (1.0, 0.0, 0.0, 0.0)
        self._bias: Vec3 = (0.0, 0.0, 0.0)  # gyro bias, rad/s FRD
        self._rate: Vec3 = (0.0, 0.0, 0.0)
        self._corr: Vec3 = (0.0, 0.0, 0.0)  # gravity-tilt correction rate for the next step
        self._accel_weight = 0.0
        self._att_init = False
        self._align_until_us = 0
        self._first_accel_us: int | None = None
        self._accel: Vec3 | None = None
        # nav: per axis [position, velocity, offset]; covariances [pp, pv, po, vv, vo, oo]
        self._xn = [0.0, 0.0, 0.0]
        self._xe = [0.0, 0.0, 0.0]
        self._xd = [0.0, 0.0, 0.0]
        self._pn = [0.0] * 6
        self._pe = [0.0] * 6
        self._pd = [0.0] * 6
        self._t_cov_h = 0
        self._t_cov_v = 0
        self._h_init = False
        self._v_init = False
        self._baro_seen = False
        # (t_us, VN, VE, VD, PN, PE, PD): IMU-integrated velocity / position increments
        self._hist: History = deque(maxlen=self.config.history_len)
        # recent fixes for the tilt baseline: (measured t_us, VN, VE, VD at that time, v_gps)
        self._gps_fixes: deque[tuple[int, float, float, float, Vec3]] = deque()
        # timestamps of the last fusion of each kind
        self._t_gyro = _NEVER
        self._t_gps = _NEVER
        self._t_gps_alt = _NEVER
        self._t_gps_tilt = _NEVER
        self._t_gps_meas = _NEVER
        self._t_baro = _NEVER
        self._t_mag = _NEVER
        self._innov_pos: Vec3 = (0.0, 0.0, 0.0)
        self._innov_vel: Vec3 = (0.0, 0.0, 0.0)
        self._innov_baro = 0.0
        self._rejected = {"gps_pos": 0, "gps_vel": 0, "gps_alt": 0, "baro": 0}
        self._resets = {"horizontal": 0, "baro_offset": 0}

    # ------------------------------------------------------------------ public

    def update(
        self, t_us: int, readings: Sequence[Reading], truth_fn: Callable[[], Truth] | None = None
    ) -> EstimatedState:
        """Process readings in order (IMU predicts; mag, baro, GPS correct); the estimate at t_us.

        Other reading types (e.g. battery) are skipped; truth_fn is ignored (the
        signature matches TruthEstimator).
        """
        if readings:
            handlers = self._handlers
            for r in readings:
                handle = handlers.get(type(r))
                if handle is not None:
                    handle(r)
        # the estimate at t_us, position extrapolated from the state's time (by 0 s at the IMU tick)
        t0 = self._t_us
        dt = (t_us - t0) * 1e-6 if t0 is not None else 0.0
        xn, xe, xd = self._xn, self._xe, self._xd
        position_valid = self._h_init and t_us - self._t_gps <= self._gps_timeout_us
        return estimated_state(  # EstimatedState(...), built at half the cost (types.py)
            t_us,
            (xn[0] + xn[1] * dt, xe[0] + xe[1] * dt, xd[0] + xd[1] * dt),
            (xn[1], xe[1], xd[1]),
            self._q,
            self._rate,
            self._att_init and t_us - self._t_gyro <= self._gyro_timeout_us,
            position_valid,
            self._v_init
            and (t_us - self._t_baro <= self._alt_timeout_us or t_us - self._t_gps_alt <= self._gps_timeout_us),
            position_valid,
        )

    @property
    def gyro_bias(self) -> Vec3:
        """Estimated gyro bias, FRD rad/s."""
        return self._bias

    @property
    def status(self) -> dict[str, Any]:
        """A snapshot for logging: sources, ages (s), innovations, standard deviations."""
        t = self._t_us if self._t_us is not None else 0

        def age(ts: int) -> float:
            return math.inf if ts == _NEVER else (t - ts) * 1e-6

        pn, pe, pd = self._pn, self._pe, self._pd
        return {
            "t_us": t,
            "attitude_initialised": self._att_init,
            "tilt_source": (
                "gps" if t - self._t_gps_tilt <= self._gps_timeout_us else "gravity" if self._att_init else "none"
            ),
            "accel_weight": self._accel_weight,
            "gyro_bias_rad_s": self.gyro_bias,
            "baro_offset_m": self._xd[2],
            "gps_age_s": age(self._t_gps),
            "baro_age_s": age(self._t_baro),
            "mag_age_s": age(self._t_mag),
            "innovation_gps_pos_m": self._innov_pos,
            "innovation_gps_vel_m_s": self._innov_vel,
            "innovation_baro_m": self._innov_baro,
            "pos_std_m": tuple(math.sqrt(max(p[0], 0.0)) for p in (pn, pe, pd)),
            "vel_std_m_s": tuple(math.sqrt(max(p[3], 0.0)) for p in (pn, pe, pd)),
            "baro_offset_std_m": math.sqrt(max(pd[5], 0.0)),
            "rejected": dict(self._rejected),
            "resets": dict(self._resets),
        }

    # ------------------------------------------------------------------ IMU: predict

    def _imu(self, r: ImuReading) -> None:
        t = r.t_us
        last = self._t_us
        if last is None:
            dt = 0.0
        else:
            if t <= last:
                log.debug("IMU sample at %d us not after %d us: ignored", t, last)
                return
            dt = (t - last) * 1e-6
            if dt > self._max_dt_s:
                log.debug("IMU gap of %.3f s clamped", dt)
                dt = self._max_dt_s
        self._t_us = t
        f = r.accel_frd_m_s2
        gyr = r.gyro_frd_rad_s
        if not self._att_init:
            if f is not None:
                self._accel = f
                if self._first_accel_us is None:
                    self._first_accel_us = t
                elif t - self._first_accel_us >= self._mag_wait_us:
                    log.warning("no magnetometer after %.1f s: heading initialised to 0", self.config.mag_wait_s)
                    self._init_attitude(f, None)
            if gyr is not None:
                b = self._bias
                self._rate = (gyr[0] - b[0], gyr[1] - b[1], gyr[2] - b[2])
                self._t_gyro = t
            predict(self._xn, self._xe, self._xd, self._hist, t, dt, 0.0, 0.0, 0.0)
            return

        # propagate, predict, tilt from gravity: one compiled step (estimator_kernel.py), whose
        # result is nested tuples kept as they come (no tuple built or unpacked here)
        xn, xe, xd, hist = self._xn, self._xe, self._xd, self._hist
        q, rate, corr, weight, bias, nav, incr = imu_step(
            dt,
            gyr or _ZERO3,
            f or _ZERO3,
            gyr is not None,
            f is not None,
            self._q,
            self._bias,
            self._corr,
            (xn[0], xn[1], xe[0], xe[1], xd[0], xd[1]),
            hist[-1][1:] if hist else _ZERO6,
            bool(hist),
            t - self._t_gps_tilt > self._gps_timeout_us,
            t < self._align_until_us,
            self._imu_cfg,
        )
        if gyr is not None:
            self._rate = rate
            self._t_gyro = t
            if dt > 0.0:
                self._q = q
        self._corr = corr
        if f is not None:  # without one, the weight of the last is kept
            self._accel_weight = weight
        self._bias = bias
        xn[0], xn[1], xe[0], xe[1], xd[0], xd[1] = nav
        hist.append((t, *incr))  # zeros for the first

    def _init_attitude(self, f: Vec3, m: Vec3 | None) -> None:
        """Level from the specific force, heading from the field; body FRD -> NED."""
        fx, fy, fz = f
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.hypot(fy, fz))
        yaw = 0.0
        if m is not None:
            q = euler_to_quat(roll, pitch, 0.0)
            mn, me = field_ne(q, m)
            if mn * mn + me * me > 0.0:
                yaw = wrap_pi(self.magnetic.declination_rad - math.atan2(me, mn))
        self._q = euler_to_quat(roll, pitch, yaw)
        self._att_init = True
        self._corr = (0.0, 0.0, 0.0)
        self._align_until_us = (self._t_us or 0) + round(self.config.align_s * 1e6)
        log.info(
            "attitude initialised: roll %.1f pitch %.1f yaw %.1f deg",
            math.degrees(roll),
            math.degrees(pitch),
            math.degrees(yaw),
        )

    # ------------------------------------------------------------------ magnetometer: heading

    def _mag(self, r: MagReading) -> None:
        m = r.field_frd_tesla
        t = r.t_us
        strength = self.magnetic.strength_tesla
        if strength > 0.0:
            norm = math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
            if abs(norm - strength) > 0.3 * strength:
                log.debug("magnetometer norm %.3g T far from %.3g T: ignored", norm, strength)
                return
        if not self._att_init:
            if self._accel is not None:
                self._init_attitude(self._accel, m)
                self._t_mag = t
            return
        mn, me = field_ne(self._q, m)
        if mn * mn + me * me <= 0.0:
            return
        dpsi = wrap_pi(self.magnetic.declination_rad - math.atan2(me, mn))
        interval = 0.0 if self._t_mag == _NEVER else min((t - self._t_mag) * 1e-6, 0.1)
        self._t_mag = t
        if interval <= 0.0:
            return
        kp, ki = self.config.heading_gain, self._ki
        if t < self._align_until_us:
            kp, ki = kp * self.config.align_gain, 0.0
        self._q = rotate_world(self._q, 0.0, 0.0, kp * interval * dpsi)
        if ki > 0.0:  # bias: the correction about NED down expressed in FRD is dpsi * (R^T e_down)
            w, x, y, z = self._q
            self._bias = integrate_bias(
                self._bias,
                self.config.bias_limit_rad_s,
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
                ki * interval * dpsi,
            )

    # ------------------------------------------------------------------ baro: altitude

    def _baro(self, r: BaroReading) -> None:
        try:
            alt = pressure_altitude_m(r.pressure_pa)
        except ValueError:
            log.debug("baro pressure %r Pa out of range: ignored", r.pressure_pa)
            return
        c = self.config
        t = self._t_us if self._t_us is not None else r.t_us
        d_meas = self.home.alt_m - alt  # = down - offset
        xd, pd = self._xd, self._pd
        rb = c.baro_noise_m**2
        if not self._v_init:
            # the simulated baro reads ISA altitude: offset 0 +- baro_offset_init_m
            so = c.baro_offset_init_m**2
            xd[0], xd[1], xd[2] = d_meas, 0.0, 0.0
            pd[:] = [rb + so, 0.0, so, c.init_vel_noise_m_s**2, 0.0, so]
            self._v_init = self._baro_seen = True
            self._t_cov_v = self._t_baro = t
            log.info("altitude initialised from baro: %.2f m AMSL", alt)
            return
        if t > self._t_cov_v:
            propagate(pd, (t - self._t_cov_v) * 1e-6, self._qa, self._qo)
            self._t_cov_v = t
        if not self._baro_seen or t - self._t_baro > self._alt_timeout_us:
            # first baro after GPS initialised the height, or back after a gap: re-align the offset
            xd[2] = xd[0] - d_meas
            pd[2] = pd[0]
            pd[4] = pd[1]
            pd[5] = pd[0] + rb
            self._baro_seen = True
            self._t_baro = t
            self._resets["baro_offset"] += 1
            log.info("baro offset aligned to the height estimate: %.2f m", xd[2])
            return
        y = d_meas - (xd[0] - xd[2])
        self._innov_baro = y
        if fuse(pd, xd, 1.0, 0.0, -1.0, y, rb, c.innovation_gate):
            self._t_baro = t
        else:
            self._rejected["baro"] += 1

    # ------------------------------------------------------------------ GPS: position, velocity, tilt

    def _gps(self, r: GpsReading) -> None:
        if r.fix_type < GPS_3D_FIX:
            return
        hist = self._hist
        if not hist:
            return
        ent = history_at(self._hist, r.measured_t_us)
        if ent is None:
            log.debug("GPS fix measured at %d us is older than the history: ignored", r.measured_t_us)
            return
        c = self.config
        gate = c.innovation_gate
        t = self._t_us
        assert t is not None, "the IMU history is written with the state's time"
        now = hist[-1]
        lag = (now[0] - ent[0]) * 1e-6  # retro-propagation interval
        early = (r.measured_t_us - ent[0]) * 1e-6  # fix time after the entry (normally 0)
        vg = r.velocity_ned_m_s
        n, e, d = geodetic_to_ned(self.home, r.lat_deg, r.lon_deg, r.alt_m)
        z_pos = (n - vg[0] * early, e - vg[1] * early, d - vg[2] * early)
        # state at the entry time = current state minus the IMU increments since then
        dv = (now[1] - ent[1], now[2] - ent[2], now[3] - ent[3])
        dp = (now[4] - ent[4] - ent[1] * lag, now[5] - ent[5] - ent[2] * lag, now[6] - ent[6] - ent[3] * lag)
        last_meas = self._t_gps_meas
        self._t_gps_meas = r.measured_t_us
        gps_interval = 0.1 if last_meas == _NEVER else min(max((r.measured_t_us - last_meas) * 1e-6, 0.02), 1.0)
        rp = max(r.eph_m, c.gps_pos_noise_min_m) ** 2
        rv = c.gps_vel_noise_m_s**2
        qa = self._qa
        rp_eff = rp + qa * lag**3 / 3.0
        rv_eff = rv + qa * lag

        # horizontal
        xs = (self._xn, self._xe)
        ps = (self._pn, self._pe)
        if not self._h_init or t - self._t_gps > self._gps_timeout_us:
            for i in range(2):
                x, p = xs[i], ps[i]
                x[1] = vg[i] + dv[i]
                x[0] = z_pos[i] + vg[i] * lag + dp[i]
                p[:] = [rp + rv * lag * lag, rv * lag, 0.0, rv, 0.0, 0.0]
            self._t_cov_h = t
            self._t_gps = t
            if self._h_init:
                self._resets["horizontal"] += 1
            self._h_init = True
            self._gps_fixes.clear()
            log.info(
                "horizontal position %s from GPS: (%.2f, %.2f) m",
                "reset" if self._resets["horizontal"] else "initialised",
                xs[0][0],
                xs[1][0],
            )
        else:
            dt = (t - self._t_cov_h) * 1e-6
            self._t_cov_h = t
            fused = False
            ip, iv = [0.0, 0.0], [0.0, 0.0]
            for i in range(2):
                x, p = xs[i], ps[i]
                if dt > 0.0:
                    propagate(p, dt, qa, 0.0)
                y = z_pos[i] - (x[0] - (x[1] - dv[i]) * lag - dp[i])
                ip[i] = y
                if fuse(p, x, 1.0, -lag, 0.0, y, rp_eff, gate):
                    fused = True
                else:
                    self._rejected["gps_pos"] += 1
                y = vg[i] - (x[1] - dv[i])
                iv[i] = y
                if fuse(p, x, 0.0, 1.0, 0.0, y, rv_eff, gate):
                    fused = True
                else:
                    self._rejected["gps_vel"] += 1
            if fused:
                self._t_gps = t
            self._innov_pos = (ip[0], ip[1], self._innov_pos[2])
            self._innov_vel = (iv[0], iv[1], self._innov_vel[2])

        # vertical
        xd, pd = self._xd, self._pd
        rpv = max(r.epv_m, c.gps_pos_noise_min_m) ** 2
        rvd = c.gps_vel_down_noise_m_s**2
        if not self._v_init:
            xd[1] = vg[2] + dv[2]
            xd[0] = z_pos[2] + vg[2] * lag + dp[2]
            xd[2] = 0.0
            pd[:] = [rpv + rvd * lag * lag, rvd * lag, 0.0, rvd, 0.0, c.baro_offset_init_m**2]
            self._t_cov_v = self._t_gps_alt = t
            self._v_init = True
            log.info("altitude initialised from GPS: %.2f m AMSL", r.alt_m)
        else:
            if t > self._t_cov_v:
                propagate(pd, (t - self._t_cov_v) * 1e-6, qa, self._qo)
                self._t_cov_v = t
            baro_fresh = self._baro_seen and t - self._t_baro <= self._alt_timeout_us
            if baro_fresh:  # baro is the height reference: GPS altitude only calibrates its offset
                rpv *= max(1.0, c.gps_alt_correlation_s / gps_interval)
            y = z_pos[2] - (xd[0] - (xd[1] - dv[2]) * lag - dp[2])
            ok_alt = fuse(pd, xd, 1.0, -lag, 0.0, y, rpv + qa * lag**3 / 3.0, 0.0 if baro_fresh else gate)
            y_v = vg[2] - (xd[1] - dv[2])
            ok_vel = fuse(pd, xd, 0.0, 1.0, 0.0, y_v, rvd + qa * lag, gate)
            if not ok_alt:
                self._rejected["gps_alt"] += 1
            if not ok_vel:
                self._rejected["gps_vel"] += 1
            if ok_alt or ok_vel:
                self._t_gps_alt = t
            self._innov_pos = (self._innov_pos[0], self._innov_pos[1], y)
            self._innov_vel = (self._innov_vel[0], self._innov_vel[1], y_v)

        self._gps_tilt(r.measured_t_us, ent, vg)

    def _gps_tilt(self, t_m: int, ent: HistoryEntry, vg: Vec3) -> None:
        """Tilt correction: IMU specific-force integral vs GPS velocity change over a baseline.

        The baseline is the oldest fix of the last tilt_baseline_s (GPS velocity noise
        weighs less over a longer one); the correction is tilt_gain x the fix interval.
        """
        fixes = self._gps_fixes
        if fixes and t_m <= fixes[-1][0]:
            fixes.clear()  # time went back: start a new baseline
        limit = t_m - self._tilt_baseline_us
        while fixes and fixes[0][0] < limit:
            fixes.popleft()
        interval = (t_m - fixes[-1][0]) * 1e-6 if fixes else 0.0
        prev = fixes[0] if fixes else None
        fixes.append((t_m, ent[1], ent[2], ent[3], vg))
        if prev is None or not self._att_init:
            return
        span = (t_m - prev[0]) * 1e-6
        if span < 0.8 * self.config.tilt_baseline_s:
            return  # baseline still filling: the gravity reference stays in charge
        gdt = self._g * span
        # specific-force integrals in NED (m/s): estimated (IMU + attitude) and measured (GPS)
        sn, se, sd = ent[1] - prev[1], ent[2] - prev[2], ent[3] - prev[3] - gdt
        pv = prev[4]
        gn, ge, gd = vg[0] - pv[0], vg[1] - pv[1], vg[2] - pv[2] - gdt
        s2 = sn * sn + se * se + sd * sd
        if s2 < (0.3 * gdt) ** 2:
            return  # too little specific force (free fall) to see the tilt
        # tilt error (NED) = s x g / |s|^2; only its horizontal part (heading is the magnetometer's)
        en = (se * gd - sd * ge) / s2
        ee = (sd * gn - sn * gd) / s2
        lim = 0.2
        en = lim if en > lim else -lim if en < -lim else en
        ee = lim if ee > lim else -lim if ee < -lim else ee
        k = self.config.tilt_gain * interval
        self._q = rotate_world(self._q, k * en, k * ee, 0.0)
        # the same correction in FRD for the bias: R^T (en, ee, 0)
        w, x, y, z = self._q
        bx = (1.0 - 2.0 * (y * y + z * z)) * en + 2.0 * (x * y + w * z) * ee
        by = 2.0 * (x * y - w * z) * en + (1.0 - 2.0 * (x * x + z * z)) * ee
        bz = 2.0 * (x * z + w * y) * en + 2.0 * (y * z - w * x) * ee
        self._bias = integrate_bias(self._bias, self.config.bias_limit_rad_s, bx, by, bz, self._ki * interval)
        self._t_gps_tilt = self._t_us if self._t_us is not None else t_m
