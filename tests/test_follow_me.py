"""Follow Me (docs/follow_me.md): the target estimate, the follow geometry, FOLLOW_TARGET input
checks, the mode and parameters, and one lockstep flight behind a moving target."""

from __future__ import annotations

import logging
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot_harness import fly, takeoff
from command_bench import GCS, on_wire
from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.follow_target import (
    ALT_2D,
    ALT_3D,
    MIN_SAFETY_ALT_M,
    STALE_AFTER_S,
    TargetEstimate,
    TargetFix,
    filter_gains,
    follow_down,
    follow_point,
    step_bearing,
)
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.follow_target import FollowTargetService, target_fix
from firmware_bridge.param_defs import load_definitions
from sitl.airframe import Airframe
from sitl.geodesy import Home

NAN3 = [math.nan] * 3


def test_gains_follow_responsiveness_and_clamp_it():
    g_fast, g_slow = filter_gains(0.1), filter_gains(0.9)
    assert g_fast[0] > g_slow[0] and g_fast[1] > g_slow[1]  # lower FLW_TGT_RS follows faster
    assert filter_gains(0.02) == g_fast  # below PX4's 0.1 floor (MAVSDK's example sends 0.02)
    assert filter_gains(1.0)[0] == pytest.approx(0.0)  # 1: the estimate ignores new positions
    assert all(0.0 <= g <= 1.0 for g in g_fast)


def test_estimate_learns_a_constant_velocity_and_freezes_when_stale():
    est = TargetEstimate()
    t_us, dt = 0, 0.1
    for i in range(200):  # 20 s of a target going east at 2 m/s, fixes at 1 Hz without velocity
        est.predict(dt)
        t_us += 100_000
        if i % 10 == 0:
            est.fuse(t_us, (5.0, 2.0 * t_us * 1e-6, 0.0), (math.nan,) * 3, 0.1)
    assert est.velocity[1] == pytest.approx(2.0, abs=0.2) and abs(est.velocity[0]) < 0.2
    assert est.position is not None and est.position[1] == pytest.approx(2.0 * t_us * 1e-6, abs=1.0)
    last = est.last_fix_us
    est.fuse(last, (99.0, 99.0, 0.0), (0.0, 0.0, 0.0), 0.1)  # a repeat of the same arrival is skipped
    assert est.position[0] == pytest.approx(5.0, abs=0.5)
    assert not est.stale(last + 2_000_000) and est.stale(last + round(STALE_AFTER_S * 1e6))
    est.freeze()
    p = est.position
    est.predict(1.0)
    assert est.position == p and est.velocity == (0.0, 0.0, 0.0)


def test_follow_geometry():
    # PX4's convention: bearing = course + FLW_TGT_FA, 0 in front, clockwise; 180 behind
    course_east = math.pi / 2
    n, e = follow_point((10.0, 20.0), course_east + math.pi, 8.0)
    assert (n, e) == pytest.approx((10.0, 12.0))
    n, e = follow_point((0.0, 0.0), course_east + math.pi / 2, 5.0)  # 90: right of an eastbound target
    assert (n, e) == pytest.approx((-5.0, 0.0))
    assert follow_down(ALT_2D, -1.0, -30.0, 8.0) == pytest.approx(-9.0)  # 2D: above home
    assert follow_down(ALT_3D, 0.0, -4.0, 8.0) == pytest.approx(-12.0)  # 3D: above the target
    assert follow_down(ALT_3D, 0.0, 8.0, 8.0) == pytest.approx(-MIN_SAFETY_ALT_M)  # a target below home
    assert follow_down(ALT_3D, 0.0, math.nan, 8.0) == pytest.approx(-8.0)
    assert step_bearing(0.0, math.pi / 2, 0.5, 1.0) == pytest.approx(0.5)  # FLW_TGT_MAX_VEL / dist
    assert step_bearing(3.0, -3.0, 0.1, 1.0) == pytest.approx(3.1)  # the short way, across +-180 deg


def _follow_target(lat, lon, alt=500.0, vel=(1.0, 2.0, 0.0), caps=1):
    m = mavlink.MAVLink_follow_target_message(0, caps, lat, lon, alt, list(vel), NAN3, [1.0] + NAN3, NAN3, NAN3, 0)
    return mavlink.MAVLink(None).decode(bytearray(m.pack(mavlink.MAVLink(None))))


def test_follow_target_input_checks():
    fix = target_fix(_follow_target(473977420, 85455940))
    assert isinstance(fix, TargetFix) and fix.lat_deg == pytest.approx(47.397742) and fix.velocity_ned == (1, 2, 0)
    assert isinstance(target_fix(_follow_target(473977420, 85455940, vel=(math.nan, 0, 0))), TargetFix)
    assert all(math.isnan(v) for v in target_fix(_follow_target(1, 1, vel=(math.nan, 0, 0))).velocity_ned)
    assert "position" in target_fix(_follow_target(1, 1, caps=2))
    assert "out of range" in target_fix(_follow_target(910000000, 0))
    assert "out of range" in target_fix(_follow_target(0, -1810000000))
    assert "altitude" in target_fix(_follow_target(1, 1, alt=math.nan))


def test_mode_and_parameters_are_px4s():
    assert Mode.decode(4, 8) is Mode.AUTO_FOLLOW_TARGET and Mode.AUTO_FOLLOW_TARGET.custom_mode == 134479872
    assert Mode.from_name("FOLLOW_ME") is Mode.AUTO_FOLLOW_TARGET and Mode.AUTO_FOLLOW_TARGET.needs_position
    defs = {d.name: d for d in load_definitions({})}
    expect = {"FLW_TGT_HT": 8.0, "FLW_TGT_DST": 8.0, "FLW_TGT_FA": 180.0, "FLW_TGT_RS": 0.1, "FLW_TGT_MAX_VEL": 5.0}
    for name, default in expect.items():
        assert defs[name].type == "REAL32" and defs[name].default == default, name
    assert defs["FLW_TGT_ALT_M"].type == "INT32" and defs["FLW_TGT_ALT_M"].default == 0


def test_flies_behind_a_moving_target_nose_on_it_and_holds_when_it_is_lost():
    f = fly(estimator="truth", noise=False, params={"FLW_TGT_DST": 6.0})
    takeoff(f, 5.0)
    assert f.ap.set_mode(Mode.AUTO_FOLLOW_TARGET).ok
    f.run(1.0)
    assert f.ap.mode is Mode.AUTO_FOLLOW_TARGET
    start = f.truth.position_ned
    f.run(2.0)  # no target yet: hovers where it was
    assert math.dist(f.truth.position_ned, start) < 0.3
    t0, errs = f.t, []
    for i in range(200):  # 20 s: the target walks east at 3 m/s on north = 10 m, fixes at 2 Hz
        n, e = 10.0, 3.0 * (f.t - t0)
        if i % 5 == 0:
            f.ap.follow_target(TargetFix(*f.geodetic(n, e, 0.0), (0.0, 3.0, 0.0)))
        f.run(0.1)
        if f.t - t0 > 10.0:
            p = f.truth.position_ned
            errs.append(math.dist(p[:2], (n, e - 6.0)))  # FLW_TGT_FA 180: 6 m behind (west of) it
    assert max(errs) < 1.0, max(errs)
    assert f.alt == pytest.approx(8.0, abs=0.3)  # FLW_TGT_HT above home (FLW_TGT_ALT_M 0)
    yaw = f.ap.est.yaw_rad
    assert abs(math.remainder(yaw - math.pi / 2, 2 * math.pi)) < math.radians(10)  # nose on the target, east
    f.run(STALE_AFTER_S + 3.0)  # the target is lost: the estimate stops, the vehicle holds in Follow Me
    p = f.truth.position_ned
    f.run(3.0)
    assert f.ap.mode is Mode.AUTO_FOLLOW_TARGET and math.dist(f.truth.position_ned, p) < 0.3


def test_service_drops_bad_follow_target_logs_and_never_raises(caplog):
    ctx = NodeContext(new_encoder(1), Autopilot(Airframe.load("x500"), Home()))
    svc = FollowTargetService(ctx)
    gcs = new_encoder(255, 190)
    handler = svc.handlers["FOLLOW_TARGET"]
    nan3, q = [math.nan] * 3, [1.0, math.nan, math.nan, math.nan]
    bad = [
        (0, 473977420, 85455940, 500.0),  # no position bit
        (1, 2**31 - 1, 85455940, 500.0),  # latitude 214 deg
        (1, 473977420, -(2**31), 500.0),  # longitude -214 deg
        (1, 473977420, 85455940, math.inf),
        (1, 473977420, 85455940, math.nan),
    ]
    with caplog.at_level(logging.WARNING):
        for caps, lat, lon, alt in bad:
            msg = gcs.follow_target_encode(0, caps, lat, lon, alt, nan3, nan3, q, nan3, nan3, 0)
            handler(on_wire(msg, gcs), GCS, 0)
        handler(object(), GCS, 0)  # not even a message
        handler(on_wire(gcs.heartbeat_encode(6, 8, 0, 0, 4), gcs), GCS, 0)
    assert ctx.autopilot.follow_inbox.latest is None and svc.dropped == len(bad) + 2 and not ctx.outbox
    assert "FOLLOW_TARGET" in caplog.text and "out of range" in caplog.text
    good = gcs.follow_target_encode(0, 1, 473977420, 85455940, 500.0, [0.0, 1.0, math.inf], nan3, q, nan3, nan3, 0)
    handler(on_wire(good, gcs), GCS, 0)
    fix = ctx.autopilot.follow_inbox.latest
    assert fix is not None and fix.alt_amsl_m == 500.0 and all(math.isnan(v) for v in fix.velocity_ned)
