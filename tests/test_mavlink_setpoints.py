"""Sticks and offboard setpoints through the command service, sans-I/O (command_bench.py):
MANUAL_CONTROL, SET_POSITION_TARGET_*, SET_ATTITUDE_TARGET, SET_ACTUATOR_CONTROL_TARGET, the
GCS heartbeat and PING (docs/mavsdk.md §8; docs/qgc.md §8)."""

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from command_bench import (
    GCS,
    MASK_ACCELERATION,
    MASK_POS_VEL,
    MASK_POS_VEL_ACC,
    MASK_POSITION,
    MASK_VELOCITY,
    MASK_VELOCITY_BODY,
    NAN,
    Gcs,
    in_flight,
    level_estimate,
    new_bench,
    stream,
    take_off,
)
from firmware_bridge.autopilot.manual import Sticks
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.autopilot.types import ActuatorSetpoint, AttitudeSetpoint, RateSetpoint, TrajectorySetpoint
from sitl.airframe import Airframe
from sitl.geodesy import ned_to_geodetic
from sitl.rotation import euler_to_quat


@pytest.fixture(scope="module")
def airframe():
    return Airframe.load("x500")


@pytest.fixture
def bench(airframe):
    return new_bench(airframe)


# ---------------------------------------------------------------------- offboard
def test_offboard_velocity_ned_flies_then_hold():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 5.0)
    stream(f, gcs, 0.3, lambda: gcs.velocity_ned(0, 0, 0))
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0  # MAVSDK offboard.start()
    stream(f, gcs, 6.0, lambda: gcs.velocity_ned(2.0, 0.0, 0.0, 0.0))
    assert f.ap.mode is Mode.OFFBOARD
    vn, ve, vd = f.truth.velocity_ned
    assert abs(vn - 2.0) < 0.2 and abs(ve) < 0.2 and abs(vd) < 0.2
    assert f.truth.position_ned[0] > 8.0
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == 0  # offboard.stop(): Hold
    f.run(0.1)
    assert f.ap.mode is Mode.AUTO_LOITER


def test_offboard_position_and_body_velocity_masks_fly():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 5.0)

    def pos():
        return gcs.send(
            gcs.mav.set_position_target_local_ned_encode(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, MASK_POSITION, 0.0, 5.0, -7.0, 0, 0, 0, 0, 0, 0, 0.0, 0
            )
        )

    stream(f, gcs, 0.3, pos)
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0
    stream(f, gcs, 10.0, pos)
    assert math.dist(f.truth.position_ned, (0.0, 5.0, -7.0)) < 0.5

    # velocity_body: forward 1.5 m/s with a yaw rate of 0, from a north heading: flies north
    def body():
        return gcs.send(
            gcs.mav.set_position_target_local_ned_encode(
                0, 1, 1, mavlink.MAV_FRAME_BODY_NED, MASK_VELOCITY_BODY, 0, 0, 0, 1.5, 0.0, 0.0, 0, 0, 0, 0, 0.0
            )
        )

    north0 = f.truth.position_ned[0]
    stream(f, gcs, 5.0, body)
    assert f.ap.mode is Mode.OFFBOARD
    assert abs(f.truth.velocity_ned[0] - 1.5) < 0.25 and f.truth.position_ned[0] - north0 > 4.0


def test_every_mavsdk_local_mask_maps_to_a_trajectory_setpoint(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    ap.est = level_estimate()
    cases = {
        MASK_POSITION: ((1, 2, 3), (NAN,) * 3, (NAN,) * 3, 0.5, NAN),
        MASK_VELOCITY: ((NAN,) * 3, (4, 5, 6), (NAN,) * 3, 0.5, NAN),
        MASK_POS_VEL: ((1, 2, 3), (4, 5, 6), (NAN,) * 3, 0.5, NAN),
        MASK_POS_VEL_ACC: ((1, 2, 3), (4, 5, 6), (7, 8, 9), 0.5, NAN),
        MASK_ACCELERATION: ((NAN,) * 3, (NAN,) * 3, (7, 8, 9), NAN, NAN),
    }
    for mask, (p, v, a, yaw, rate) in cases.items():
        gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, mask, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0.5, 0.25))
        sp = ap.health.offboard_sp
        assert isinstance(sp, TrajectorySetpoint), mask
        for got, want in (
            (sp.position_ned, p),
            (sp.velocity_ned, v),
            (sp.acceleration_ned, a),
            ((sp.yaw_rad, sp.yaw_rate_rad_s), (yaw, rate)),
        ):
            assert all((g != g and w != w) or g == pytest.approx(w) for g, w in zip(got, want)), (mask, got, want)


def test_body_ned_rotates_velocity_by_the_current_yaw(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    ap.est = level_estimate(yaw=math.pi / 2)  # facing east
    gcs.send(
        gcs.mav.set_position_target_local_ned_encode(
            0, 1, 1, mavlink.MAV_FRAME_BODY_NED, MASK_VELOCITY_BODY, 0, 0, 0, 2.0, 1.0, -0.5, 0, 0, 0, 0, 0.3
        )
    )
    sp = ap.health.offboard_sp
    assert sp.velocity_ned == pytest.approx((-1.0, 2.0, -0.5), abs=1e-6)  # forward = east, right = south
    assert all(v != v for v in sp.position_ned) and sp.yaw_rad != sp.yaw_rad
    assert sp.yaw_rate_rad_s == pytest.approx(0.3)


def test_global_int_setpoint_frames_convert_to_local_ned(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    home = ap.origin
    ap.health.offboard_sp = None
    gcs.send(
        gcs.mav.set_position_target_global_int_encode(
            0, 1, 1, 6, MASK_POSITION, 473977420, 85455940, 5.0, 0, 0, 0, 0, 0, 0, 1.0, 0
        )
    )
    assert ap.health.offboard_sp is None  # relative altitude, but no home yet
    assert ap.set_home(home.lat_deg, home.lon_deg, home.alt_m).ok
    lat, lon, _ = ned_to_geodetic(home, 30.0, -20.0, 0.0)
    x, y = round(lat * 1e7), round(lon * 1e7)
    for frame, alt, down in (
        (mavlink.MAV_FRAME_GLOBAL_INT, home.alt_m + 12.0, -12.0),
        (0, home.alt_m + 12.0, -12.0),
        (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 12.0, -12.0),
        (3, 12.0, -12.0),
    ):
        ap.health.offboard_sp = None
        gcs.send(
            gcs.mav.set_position_target_global_int_encode(
                0, 1, 1, frame, MASK_POSITION, x, y, alt, 0, 0, 0, 0, 0, 0, 1.0, 0
            )
        )
        sp = ap.health.offboard_sp
        assert sp.position_ned == pytest.approx((30.0, -20.0, down), abs=0.02), frame
        assert sp.yaw_rad == pytest.approx(1.0)


def test_nan_or_infinite_setpoints_are_ignored(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    ap.est = level_estimate()
    gcs.velocity_ned(1.0, 0.0, 0.0)
    good = ap.health.offboard_sp
    gcs.velocity_ned(NAN, 0.0, 0.0)
    gcs.velocity_ned(math.inf, 0.0, 0.0)
    gcs.velocity_ned(1.0, 0.0, 0.0, yaw=math.inf)
    gcs.send(
        gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, MASK_POSITION, NAN, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0xFFF, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 7, MASK_VELOCITY, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0))
    gcs.send(gcs.mav.set_position_target_global_int_encode(0, 1, 1, 5, MASK_POSITION, 950000000, 0, 500, *[0] * 8))
    gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [NAN, 0, 0, 0], 0, 0, 0, 0.5))
    gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.5))
    gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], NAN, 0, 0, 0.5))
    gcs.send(gcs.mav.set_actuator_control_target_encode(0, 0, 1, 1, [NAN, 0, 0, 0, 0, 0, 0, 0]))
    assert ap.health.offboard_sp is good  # the last good one, untouched


def test_attitude_rate_and_actuator_targets(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    q = euler_to_quat(0.1, -0.2, 0.3)
    gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 7, list(q), 0, 0, 0, 0.6))  # MAVSDK set_attitude
    sp = ap.health.offboard_sp
    assert isinstance(sp, AttitudeSetpoint) and sp.thrust == pytest.approx(0.6)
    assert sp.quaternion == pytest.approx(q, abs=1e-6) and sp.yaw_rate_ff_rad_s == 0.0
    gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0.1, -0.2, 0.3, 0.55))  # set_attitude_rate
    sp = ap.health.offboard_sp
    assert isinstance(sp, RateSetpoint)
    assert sp.rate_frd == pytest.approx((0.1, -0.2, 0.3)) and sp.thrust == pytest.approx(0.55)
    gcs.send(gcs.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.1, 0.2, -0.3, 1.0, 0, 0, 0, 0]))
    sp = ap.health.offboard_sp
    assert isinstance(sp, ActuatorSetpoint)
    assert sp.motors == pytest.approx((0.1, 0.2, 0.0, 1.0))


# ---------------------------------------------------------------------- sticks, link
def test_manual_control_scaling(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    gcs.send(gcs.mav.manual_control_encode(1, 500, -250, 750, 1000, 0))
    assert ap.health.sticks == Sticks(x=0.5, y=-0.25, z=0.75, r=1.0)
    gcs.send(gcs.mav.manual_control_encode(1, -1000, 1000, 0, -1000, 0))
    assert ap.health.sticks == Sticks(x=-1.0, y=1.0, z=0.0, r=-1.0)
    gcs.send(gcs.mav.manual_control_encode(1, 200, 0, 32767, 0, 0))  # INT16_MAX: unused axis -> centred
    assert ap.health.sticks == Sticks(x=0.2, y=0.0, z=0.5, r=0.0)
    gcs.send(gcs.mav.manual_control_encode(1, 32767, 32767, -1, 32767, 0))  # nothing usable
    assert ap.health.sticks == Sticks(x=0.2, y=0.0, z=0.5, r=0.0)


def test_virtual_joystick_flies_position_mode():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 5.0)

    def sticks(x):
        return gcs.send(gcs.mav.manual_control_encode(1, x, 0, 500, 0, 0))

    stream(f, gcs, 0.2, lambda: sticks(0))
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0) == 0  # Position
    stream(f, gcs, 5.0, lambda: sticks(1000))  # full forward at 20 Hz
    assert f.ap.mode is Mode.POSCTL
    assert f.truth.velocity_ned[0] > 3.0 and abs(f.alt - 5.0) < 0.7


def test_gcs_heartbeat_feeds_the_data_link_other_vehicles_do_not(bench):
    svc, ctx, gcs = bench
    ap = ctx.autopilot
    other = Gcs(svc, ctx, sysid=2, compid=1)
    other.send(other.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, 12, 1, 0, 3))
    assert ap.health.gcs_seen_us is None
    companion = Gcs(svc, ctx, sysid=255, compid=42)
    companion.send(companion.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 192, 0, 4))
    assert ap.health.gcs_seen_us == ap.t_us
    assert gcs.outgoing() == []


def test_ping_request_is_echoed_to_its_sender(bench):
    _, ctx, gcs = bench
    gcs.send(gcs.mav.ping_encode(123456789, 42, 0, 0))
    ((reply, to),) = gcs.outgoing()
    assert reply.get_type() == "PING" and to == GCS
    assert (reply.time_usec, reply.seq, reply.target_system, reply.target_component) == (123456789, 42, 255, 190)
    gcs.send(gcs.mav.ping_encode(1, 1, 1, 1))  # an answer to a ping of ours: not answered again
    assert gcs.outgoing() == []
