"""Sensor calibration (docs/calibration.md): the state machine on synthetic sensors with known
errors, PX4's [cal] protocol lines, and the CAL_* values applied ahead of the estimator."""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot_harness import fly
from command_bench import new_bench
from firmware_bridge.autopilot.calibration import SIDES, Calibration, accel_fit, classify, sphere_centre
from firmware_bridge.autopilot.calibration_apply import IDENTITY, Correction
from firmware_bridge.autopilot.status import Ack
from firmware_bridge.param_defs import load_definitions
from firmware_bridge.params import ParamStore
from sitl.airframe import Airframe
from sitl.magnetic import MagneticField, field_ned_tesla
from sitl.sensors import BaroReading, GpsReading, ImuReading, MagReading

G = 9.80665
GYRO_BIAS = (0.01, -0.02, 0.005)
ACC_BIAS = (0.1, -0.05, 0.2)


class Bench:
    """A Calibration on a level, resting IMU with constant biases and white noise."""

    def __init__(self, tilt_roll_deg: float = 0.0, state_file=None, tilt_pitch_deg: float = 0.0):
        self.events: list = []
        self.store = ParamStore(load_definitions({}), state_file)
        self.cal = Calibration(self.store, self.events.append)
        self.rnd = random.Random(7)
        r, p = math.radians(tilt_roll_deg), math.radians(tilt_pitch_deg)
        # what a rolled and pitched board reads at rest
        self.gravity = (G * math.sin(p), G * math.sin(r) * math.cos(p), -G * math.cos(r) * math.cos(p))
        self.t_us = 0

    def readings(self, t: int) -> list:
        n = self.rnd.gauss
        acc = tuple(self.gravity[i] + ACC_BIAS[i] + n(0, 0.05) for i in range(3))
        gyr = tuple(GYRO_BIAS[i] + n(0, 0.003) for i in range(3))
        out: list = [ImuReading(t, acc, gyr, 20.0)]
        if t % 20_000 == 0:
            out.append(MagReading(t, (2.17e-5 + 3e-7, 1.1e-6, 4.33e-5)))
            out.append(BaroReading(t, 95_500.0, 20.0, 0.0))
        if t % 200_000 == 0:
            out.append(GpsReading(t, 47.4, 8.5, 488.0, (0.0, 0.0, 0.0), 3, 10, 1.0, 1.0, t))
        return out

    def run(self, sensor: str, limit_s: float = 60.0) -> list[str]:
        start = len(self.events)
        assert self.cal.start(sensor, armed=False).ok
        end = self.t_us + round(limit_s * 1e6)
        while self.cal.busy and self.t_us < end:
            self.t_us += 4000
            self.cal.tick(self.t_us, self.readings(self.t_us), None)
        assert not self.cal.busy
        return [e.text for e in self.events[start:]]

    def corrected_accel(self) -> tuple[float, ...]:
        """The mean of 100 corrected accelerometer samples."""
        samples = [self.cal.correction.correct(self.readings(4000 * k + 4000))[0].accel_frd_m_s2 for k in range(100)]
        return tuple(sum(s[i] for s in samples) / len(samples) for i in range(3))

    def p(self, name: str) -> float:
        return float(self.store.get(name))


def test_gyro_then_accel_then_level_write_px4_parameters_and_speak_its_protocol(tmp_path):
    b = Bench(tilt_roll_deg=3.0, state_file=tmp_path / "parameters.tsv")
    gyro = b.run("gyro")
    assert gyro[0] == "[cal] calibration started: 2 gyro" and gyro[-1] == "[cal] calibration done: gyro"
    assert [t for t in gyro if "progress" in t][-1] == "[cal] progress <100>"
    for axis, bias in zip("XYZ", GYRO_BIAS, strict=True):
        assert b.p(f"CAL_GYRO0_{axis}OFF") == pytest.approx(bias, abs=1e-3)
    assert b.p("CAL_GYRO0_ID") > 0 and b.p("CAL_GYRO0_PRIO") == 50

    accel = b.run("accel")
    assert accel[:3] == [
        "[cal] calibration started: 2 accel",
        "[cal] pending: back front left right up down",
        "[cal] hold vehicle still on a pending side",
    ]
    for side in SIDES:  # each side once, in the order QGC's state machine expects
        i = accel.index(f"[cal] {side} orientation detected")
        assert accel[i + 1] == accel[i]  # PX4 sends it twice
        assert accel[i + 2] == f"[cal] Hold still, measuring {side} side"
        assert f"[cal] {side} side done, rotate to a different side" in accel[i:]
    assert (
        "[cal] progress <85>" in accel
        and "[cal] progress <100>" in accel
        and accel[-1] == "[cal] calibration done: accel"
    )
    # the board is rolled 3 degrees: what the six sides cannot tell from an offset lands in
    # the y/z offsets; the x offset and the scales are the sensor's own
    assert b.p("CAL_ACC0_XOFF") == pytest.approx(ACC_BIAS[0], abs=0.01)
    assert b.p("CAL_ACC0_XSCALE") == pytest.approx(1.0, abs=0.002)

    level = b.run("level")
    assert level[0] == "[cal] calibration started: 2 level" and level[-1] == "[cal] calibration done: level"
    after = b.corrected_accel()
    assert abs(after[0]) < 0.02 and abs(after[1]) < 0.02  # the corrected vehicle reads level
    saved = (tmp_path / "parameters.tsv").read_text()
    assert "CAL_GYRO0_XOFF" in saved and "CAL_ACC0_XSCALE" in saved and "SENS_BOARD_X_OFF" in saved


def test_mag_and_baro():
    b = Bench()
    mag = b.run("mag")
    assert mag[0] == "[cal] calibration started: 2 mag" and mag[-1] == "[cal] calibration done: mag"
    assert "[cal] Rotate vehicle" in mag and "[cal] up side calibration: progress <100>" in mag
    # with no estimate the expected field is that of a level vehicle facing north
    error_t = [m - e for m, e in zip((2.17e-5 + 3e-7, 1.1e-6, 4.33e-5), field_ned_tesla(MagneticField()), strict=True)]
    for axis, e in zip("XYZ", error_t, strict=True):
        assert b.p(f"CAL_MAG0_{axis}OFF") == pytest.approx(e / 1e-4, abs=2e-4)  # gauss
    baro = b.run("baro")
    assert baro[-1] == "[cal] calibration done: baro"
    assert b.p("CAL_BARO0_OFF") < 0  # 95 500 Pa is below ISA pressure at 488 m


def test_refusals_and_cancel():
    b = Bench()
    armed = b.cal.start("gyro", armed=True)
    assert armed.ack is Ack.TEMPORARILY_REJECTED and not b.cal.busy
    assert b.cal.start("accel", armed=False).ok
    busy = b.cal.start("gyro", armed=False)
    assert busy.ack is Ack.TEMPORARILY_REJECTED and b.cal.kind == "accel"
    assert b.cal.cancel().ok and not b.cal.busy
    assert b.events[-1].text == "[cal] calibration cancelled"
    assert b.p("CAL_ACC0_ID") == 0  # nothing written
    assert b.cal.start("esc", armed=False).ack is Ack.UNSUPPORTED


def test_pure_fits():
    assert classify((0.3, -0.2, -G)) == "down" and classify((G, 0, 0)) == "back" and classify((5, 5, 5)) is None
    off, scale = (0.2, -0.1, 0.3), (1.02, 0.98, 1.0)
    refs = {}
    for side, g in {
        "back": (G, 0, 0),
        "front": (-G, 0, 0),
        "left": (0, G, 0),
        "right": (0, -G, 0),
        "up": (0, 0, G),
        "down": (0, 0, -G),
    }.items():
        refs[side] = tuple(g[i] / scale[i] + off[i] for i in range(3))
    got_off, got_scale = accel_fit(refs)
    assert got_off == pytest.approx(off) and got_scale == pytest.approx(scale)
    pts = [(1 + 5 * math.cos(a) * math.cos(e), -2 + 5 * math.sin(a) * math.cos(e), 3 + 5 * math.sin(e))
           for a in (0, 1, 2, 3, 4, 5) for e in (-1, 0, 1)]  # fmt: skip
    assert sphere_centre(pts) == pytest.approx((1, -2, 3))


def test_default_calibration_leaves_readings_alone_and_offsets_reach_the_estimator():
    f = fly(noise=False, settle_s=1.0)
    ap = f.ap
    assert ap.calibration.correction is IDENTITY
    readings = [ImuReading(0, (0.0, 0.0, -G), (0.0, 0.0, 0.0), 20.0)]
    assert ap.calibration.correction.correct(readings) is readings  # flights stay bit-identical
    rate_before = ap.est.rate_frd[2]
    assert ap.params.set("CAL_GYRO0_ZOFF", 0.05).ok and ap.params.set("CAL_ACC0_XOFF", 0.5).ok
    assert ap.calibration.correction == Correction(gyro_off=(0.0, 0.0, 0.05), acc_off=(0.5, 0.0, 0.0))
    f.run(0.5)
    imu = ap.reading(ImuReading)  # what telemetry and the estimator get
    assert imu.gyro_frd_rad_s[2] == pytest.approx(-0.05, abs=1e-6)
    assert imu.accel_frd_m_s2[0] == pytest.approx(-0.5, abs=0.02)
    assert ap.est.rate_frd[2] - rate_before == pytest.approx(-0.05, abs=0.005)


def test_calibration_in_the_simulation_blocks_arming_and_finds_the_level():
    f = fly(settle_s=1.0)
    assert f.ap.calibrate("level").ok
    assert not f.ap.arm().ok  # "Arming denied: calibration in progress"
    f.run_until(lambda: not f.ap.calibration.busy, timeout_s=5)
    texts = [e.text for e in f.ap.events if e.kind == "statustext"]
    assert "[cal] calibration done: level" in texts
    assert abs(f.ap.param("SENS_BOARD_X_OFF")) < 0.5 and abs(f.ap.param("SENS_BOARD_Y_OFF")) < 0.5


def test_level_on_a_rolled_board_sets_the_board_offset():
    b = Bench(tilt_roll_deg=4.0, tilt_pitch_deg=-3.0)
    assert b.run("level")[-1] == "[cal] calibration done: level"
    assert abs(b.p("SENS_BOARD_X_OFF")) == pytest.approx(4.0, abs=1.0)  # and the uncalibrated bias
    assert abs(b.p("SENS_BOARD_Y_OFF")) == pytest.approx(3.0, abs=1.0)
    after = b.corrected_accel()
    assert abs(after[0]) < 0.05 and abs(after[1]) < 0.05 and after[2] < -9.5


def test_the_command_over_mavlink_decodes_px4s_parameters_and_answers_once():

    _, ctx, gcs = new_bench(Airframe.load("x500"))
    ap = ctx.autopilot
    cal = mavlink.MAV_CMD_PREFLIGHT_CALIBRATION
    assert gcs.long(cal, 0, 0, 0, 1, 0, 0, 0) == mavlink.MAV_RESULT_UNSUPPORTED  # RC
    assert gcs.long(cal, 0, 0, 0, 0, 4, 0, 0) == mavlink.MAV_RESULT_UNSUPPORTED  # quick accel
    assert not ap.calibration.busy
    assert gcs.long(cal, 0, 0, 0, 0, 2, 0, 0) == mavlink.MAV_RESULT_ACCEPTED and ap.calibration.kind == "level"
    assert gcs.long(cal, 1, 0, 0, 0, 0, 0, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # busy
    assert gcs.long(cal, 0, 0, 0, 0, 0, 0, 0) == mavlink.MAV_RESULT_ACCEPTED and not ap.calibration.busy  # cancel
    texts = [e.text for e in ap.events if e.kind == "statustext"]
    assert "[cal] calibration started: 2 level" in texts and texts[-1] == "[cal] calibration cancelled"
    assert gcs.long(cal, 0, 0, 0, 0, 1, float("nan"), float("nan")) == mavlink.MAV_RESULT_ACCEPTED
    assert ap.calibration.kind == "accel"
