"""The command service, sans-I/O: a pymavlink encoder plays the ground station (255/190), every
message goes through a real pack/parse, and a real Autopilot flies in lockstep on the real
Simulation (autopilot_harness.fly) while the test inspects ctx.outbox
(docs/mavsdk.md §4-§6, §8, §10; docs/qgc.md §2, §5, §8). Sticks and setpoints: test_mavlink_setpoints.py."""

import logging
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from command_bench import (
    API,
    GCS,
    MASK_POSITION,
    MASK_VELOCITY,
    NAN,
    PX4_ARM,
    FakeTelemetry,
    Gcs,
    in_flight,
    level_estimate,
    new_bench,
    on_wire,
    take_off,
)
from firmware_bridge.autopilot.events import StatusText
from firmware_bridge.autopilot.manual import Sticks
from firmware_bridge.autopilot.modes import Mode
from sitl.airframe import Airframe
from sitl.geodesy import ned_to_geodetic


@pytest.fixture(scope="module")
def airframe():
    return Airframe.load("x500")


@pytest.fixture
def bench(airframe):
    return new_bench(airframe)


# ---------------------------------------------------------------------- protocol rules
def test_unknown_command_is_unsupported_with_one_ack_to_the_sender(bench):
    _, ctx, gcs = bench
    assert gcs.long(31000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert gcs.int_(31001, mavlink.MAV_FRAME_GLOBAL) == mavlink.MAV_RESULT_UNSUPPORTED
    mavsdk = Gcs(gcs.svc, ctx, sysid=245, compid=190, peer=API)
    assert mavsdk.long(31000) == mavlink.MAV_RESULT_UNSUPPORTED  # ACK goes to that peer, targets 245/190
    gcs.send(gcs.mav.command_long_encode(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0))
    ((ack, to),) = gcs.outgoing()
    assert to == GCS


def test_commands_for_someone_else_are_ignored_broadcast_is_answered(bench):
    svc, ctx, gcs = bench
    for target in ((2, 1), (2, 0), (1, 100)):
        gcs.send(gcs.mav.command_long_encode(*target, 31000, 0, *[NAN] * 7))
    assert gcs.outgoing() == []
    assert gcs.long(31000, target=(0, 0)) == mavlink.MAV_RESULT_UNSUPPORTED
    # REQUEST_AUTOPILOT_CAPABILITIES is for the system, whatever the component (PX4)
    assert (
        gcs.long(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, target=(1, 100)) == mavlink.MAV_RESULT_UNSUPPORTED
    )  # no telemetry service here
    # our own command echoed back: not answered
    me = Gcs(svc, ctx, sysid=1, compid=1)
    me.send(me.mav.command_long_encode(1, 1, 31000, 0, *[NAN] * 7))
    assert me.outgoing() == []


def test_messages_for_another_system_change_nothing(bench):
    svc, ctx, gcs = bench
    ap = ctx.autopilot
    ap.est = level_estimate()
    gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 2, 1, 1, MASK_VELOCITY, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0))
    gcs.send(
        gcs.mav.set_position_target_global_int_encode(
            0, 2, 0, 5, MASK_POSITION, 473977420, 85455940, 500, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    gcs.send(gcs.mav.set_attitude_target_encode(0, 3, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
    gcs.send(gcs.mav.set_actuator_control_target_encode(0, 0, 2, 1, [0.5] * 8))
    gcs.send(gcs.mav.manual_control_encode(2, 0, 0, 500, 0, 0))
    gcs.send(gcs.mav.set_mode_encode(2, 1, Mode.AUTO_LAND.custom_mode))
    assert ap.health.offboard_sp is None and ap.health.sticks is None
    assert gcs.outgoing() == []
    gcs.send(gcs.mav.manual_control_encode(0, 0, 0, 500, 0, 0))  # 0: broadcast
    assert ap.health.sticks == Sticks(0.0, 0.0, 0.5, 0.0)


def test_nan_means_default_infinite_or_out_of_range_is_denied_and_changes_nothing(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    denied = mavlink.MAV_RESULT_DENIED
    assert gcs.long(PX4_ARM, NAN) == denied  # no default for arm/disarm
    assert gcs.long(PX4_ARM, 2) == denied
    assert gcs.long(PX4_ARM, 0.5) == denied
    assert gcs.long(mavlink.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, math.inf) == denied
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, math.inf, 4, 3) == denied
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 300, 0) == denied
    assert gcs.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, math.inf) == denied
    assert gcs.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 100.0) == denied  # above MPC_XY_VEL_MAX
    assert gcs.long(mavlink.MAV_CMD_DO_SET_HOME, 0, NAN, NAN, NAN, 95.0, 8.0, 500.0) == denied
    assert gcs.int_(mavlink.MAV_CMD_DO_REPOSITION, 0, p2=1, x=0x7FF80000, y=0x7FF80000, z=500) == denied
    assert not ap.armed and ap.mode is Mode.AUTO_LOITER
    assert ap.nav.cruise_speed != ap.nav.cruise_speed  # still NaN: unchanged
    assert gcs.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, -1) == 0  # -1: no change
    assert gcs.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 7.5) == 0
    assert ap.nav.cruise_speed == 7.5
    assert gcs.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, -2) == 0  # -2: back to MPC_XY_CRUISE
    assert ap.nav.cruise_speed == ap.param("MPC_XY_CRUISE")
    assert gcs.long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 2, 1.0) == mavlink.MAV_RESULT_UNSUPPORTED


def test_garbage_does_not_raise(bench, caplog):
    svc, ctx, gcs = bench
    ctx.autopilot.est = level_estimate()
    hb = gcs.mav.heartbeat_encode(6, 8, 192, 0, 4)
    wrong = on_wire(hb, gcs.mav)
    with caplog.at_level(logging.CRITICAL):
        for handler in svc.handlers.values():
            handler(wrong, GCS, 0)  # a HEARTBEAT where each handler expects its own message
            handler(object(), GCS, 0)
    gcs.outgoing()
    for command in (
        0,
        1,
        65535,
        PX4_ARM,
        mavlink.MAV_CMD_DO_REPOSITION,
        mavlink.MAV_CMD_DO_ORBIT,
        mavlink.MAV_CMD_DO_MOTOR_TEST,
        mavlink.MAV_CMD_INJECT_FAILURE,
        mavlink.MAV_CMD_DO_SET_MODE,
    ):
        for params in ([math.inf] * 7, [-math.inf] * 7, [1e38] * 7, [-1e38] * 7, [NAN] * 7):
            gcs.send(gcs.mav.command_long_encode(1, 1, command, 255, *params))
            assert len(gcs.acks()) == 1
            gcs.send(gcs.mav.command_int_encode(1, 1, 255, command, 9, 9, *params[:4], -(2**31), 2**31 - 1, params[6]))
            assert len(gcs.acks()) == 1
    for mask in (0, 0xFFFF, 7, 0x200):
        for frame in (0, 1, 8, 200):
            gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, frame, mask, *[math.inf] * 11))
            gcs.send(
                gcs.mav.set_position_target_global_int_encode(
                    0, 1, 1, frame, mask, 2**31 - 1, -(2**31), NAN, *[NAN] * 8
                )
            )
            gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, mask & 0xFF, [NAN, 0, 0, 0], NAN, NAN, NAN, 2.0))
    gcs.send(gcs.mav.manual_control_encode(1, 32767, -32768, 32767, -32768, 0xFFFF))
    gcs.send(gcs.mav.set_actuator_control_target_encode(0, 0, 1, 1, [math.inf] * 8))
    assert ctx.autopilot.health.offboard_sp is None and ctx.autopilot.health.sticks is None
    parsed = mavlink.MAVLink(None)
    parsed.robust_parsing = True
    for m in parsed.parse_buffer(bytes(range(256)) * 4) or []:
        if m.get_type() in svc.handlers:
            svc.handlers[m.get_type()](m, GCS, 0)


# ---------------------------------------------------------------------- arming and modes
def test_arm_refused_says_why_and_disarm_on_the_ground(bench):
    _, ctx, gcs = bench
    ap = ctx.autopilot
    result = gcs.long(PX4_ARM, 1)
    assert result == mavlink.MAV_RESULT_DENIED and not ap.armed
    texts = [e.text for e in ap.events if isinstance(e, StatusText)]
    assert any(t.startswith("Arming denied") for t in texts), texts
    assert gcs.long(PX4_ARM, 0) == 0  # disarming a disarmed vehicle is fine
    # PX4 (Commander: arm(command_external, !forced)): the force magic skips the checks
    assert gcs.long(PX4_ARM, 1, 21196) == 0 and ap.armed


def test_arm_disarm_and_kill_in_flight():
    f, _, _, gcs = in_flight()
    assert gcs.long(PX4_ARM, 1) == 0 and f.ap.armed
    assert gcs.long(PX4_ARM, 1) == 0  # already armed: accepted
    assert gcs.long(PX4_ARM, 0) == 0 and not f.ap.armed
    take_off(f, gcs, 3.0)
    assert gcs.long(PX4_ARM, 0) == mavlink.MAV_RESULT_DENIED and f.ap.armed  # not landed
    assert gcs.long(PX4_ARM, 0, 21196) == 0 and not f.ap.armed  # kill (MAVSDK kill / arm_force)


def test_takeoff_over_command_long_climbs_to_mis_takeoff_alt():
    f, _, _, gcs = in_flight()
    assert gcs.long(PX4_ARM, 1) == 0
    assert gcs.long(mavlink.MAV_CMD_NAV_TAKEOFF) == 0  # MAVSDK: every param NaN
    f.run(8)
    assert abs(f.alt - f.ap.param("MIS_TAKEOFF_ALT")) < 0.3
    assert f.ap.mode is Mode.AUTO_LOITER


def test_qgc_takeoff_amsl_then_arm_then_land():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 6.0)  # QGC: takeoff p7 = AMSL while disarmed, then arm
    assert gcs.long(mavlink.MAV_CMD_NAV_LAND) == 0
    f.run_until(lambda: not f.ap.armed, 30)
    assert f.truth.on_ground


def test_do_set_mode_and_set_mode_message():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 5.0)
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 5) == 0  # Return
    f.run(0.1)
    assert f.ap.mode is Mode.AUTO_RTL
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 129, 4, 3) == 0  # Hold, armed bit in p1 ignored
    f.run(0.1)
    assert f.ap.mode is Mode.AUTO_LOITER
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 9) == mavlink.MAV_RESULT_UNSUPPORTED  # Precision land
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 1) == mavlink.MAV_RESULT_DENIED  # Ready
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_DENIED  # no setpoints
    # QGC: SET_MODE with the heartbeat's base_mode (armed) | 1; PX4 answers COMMAND_ACK(176)
    gcs.send(gcs.mav.set_mode_encode(1, 129, Mode.AUTO_RTL.custom_mode))
    assert gcs.one_ack(mavlink.MAV_CMD_DO_SET_MODE) == 0
    f.run(0.1)
    assert f.ap.mode is Mode.AUTO_RTL
    gcs.send(gcs.mav.set_mode_encode(1, 1, (4 << 16) | (99 << 24)))
    assert gcs.one_ack(mavlink.MAV_CMD_DO_SET_MODE) == mavlink.MAV_RESULT_DENIED
    assert f.ap.mode is Mode.AUTO_RTL


# ---------------------------------------------------------------------- navigation commands
def test_reposition_command_int_relative_frame_and_command_long_degrees():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 5.0)
    lat, lon, _ = ned_to_geodetic(f.sim.environment.home, 15.0, 10.0, 0.0)
    result = gcs.int_(
        mavlink.MAV_CMD_DO_REPOSITION,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        p1=-1,
        p2=1,
        p3=0,
        x=round(lat * 1e7),
        y=round(lon * 1e7),
        z=9.0,
    )
    assert result == 0
    f.run_until(lambda: math.dist(f.truth.position_ned, (15.0, 10.0, -9.0)) < 0.5, 40)
    assert f.ap.mode is Mode.AUTO_LOITER
    # QGC "change altitude": COMMAND_LONG, lat/lon NaN, p7 = home AMSL + 6
    home_alt = f.ap.home_geodetic[2]
    assert gcs.long(mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, home_alt + 6.0) == 0
    f.run_until(lambda: abs(f.alt - 6.0) < 0.3, 20)
    assert math.dist(f.truth.position_ned[:2], (15.0, 10.0)) < 0.7
    # COMMAND_LONG with degrees in p5/p6, AMSL in p7, yaw in radians
    lat, lon, _ = ned_to_geodetic(f.sim.environment.home, 0.0, 0.0, 0.0)
    assert gcs.long(mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.pi / 2, lat, lon, home_alt + 6.0) == 0
    f.run_until(lambda: math.dist(f.truth.position_ned[:2], (0.0, 0.0)) < 0.7, 40)
    f.run(3)
    assert abs(f.truth.euler[2] - math.pi / 2) < 0.1
    # flags other than CHANGE_MODE: unsupported (PX4)
    assert (
        gcs.int_(mavlink.MAV_CMD_DO_REPOSITION, 0, p2=3, x=round(lat * 1e7), y=round(lon * 1e7), z=home_alt + 6.0)
        == mavlink.MAV_RESULT_UNSUPPORTED
    )
    assert (
        gcs.int_(mavlink.MAV_CMD_DO_REPOSITION, 2, p2=1, x=round(lat * 1e7), y=round(lon * 1e7), z=6.0)
        == mavlink.MAV_RESULT_DENIED
    )  # frame MISSION makes no position


def test_qgc_pause_brakes_and_holds():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 5.0)
    lat, lon, alt = f.geodetic(60.0, 0.0, 5.0)
    assert (
        gcs.int_(mavlink.MAV_CMD_DO_REPOSITION, 0, p1=-1, p2=1, p3=0, x=round(lat * 1e7), y=round(lon * 1e7), z=alt)
        == 0
    )
    f.run(6)
    assert f.truth.velocity_ned[0] > 2.0
    assert gcs.long(mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0) == 0  # p4..p7 NaN
    f.run(8)
    stopped = f.truth.position_ned[0]
    f.run(3)
    assert stopped < 55.0 and abs(f.truth.position_ned[0] - stopped) < 0.3
    assert f.ap.mode is Mode.AUTO_LOITER


def test_orbit_change_speed_and_rtl():
    f, _, _, gcs = in_flight()
    take_off(f, gcs, 8.0)
    home = f.sim.environment.home
    lat, lon, _ = ned_to_geodetic(home, 10.0, 0.0, 0.0)
    # MAVSDK do_orbit: COMMAND_INT, frame 3 although z is AMSL
    assert (
        gcs.int_(
            mavlink.MAV_CMD_DO_ORBIT,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            p1=-8.0,
            p2=2.0,
            p3=0,
            x=round(lat * 1e7),
            y=round(lon * 1e7),
            z=home.alt_m + 8.0,
        )
        == 0
    )
    f.run(30)
    assert f.ap.mode is Mode.ORBIT
    assert abs(math.dist(f.truth.position_ned[:2], (10.0, 0.0)) - 8.0) < 0.6 and abs(f.alt - 8.0) < 0.5
    assert gcs.long(mavlink.MAV_CMD_DO_ORBIT, 5000.0) == mavlink.MAV_RESULT_DENIED  # radius out of range
    assert gcs.long(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    f.run(0.1)
    assert f.ap.mode is Mode.AUTO_RTL


def test_set_home_mission_start_and_set_current():
    f, _, _, gcs = in_flight()
    home = f.sim.environment.home
    assert gcs.long(mavlink.MAV_CMD_MISSION_START) == mavlink.MAV_RESULT_DENIED  # no mission
    items = [f.waypoint(0, 0, 0, 5.0, command=22), f.waypoint(1, 10, 0, 5.0), f.waypoint(2, 10, 10, 5.0)]
    assert f.ap.upload(items).ok
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 7) == mavlink.MAV_RESULT_DENIED
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == 0 and f.ap.mission_current == 1
    assert gcs.long(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 0) == 0
    lat, lon, _ = ned_to_geodetic(home, 3.0, 4.0, 0.0)
    home_down = f.ap.nav.home_ned[2]  # set from the estimate on the ground: about 0
    assert (
        gcs.int_(
            mavlink.MAV_CMD_DO_SET_HOME,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            p1=0,
            x=round(lat * 1e7),
            y=round(lon * 1e7),
            z=1.0,
        )
        == 0
    )  # 1 m above the old home
    assert f.ap.nav.home_ned == pytest.approx((3.0, 4.0, home_down - 1.0), abs=0.02)
    assert (
        gcs.int_(
            mavlink.MAV_CMD_DO_SET_HOME,
            mavlink.MAV_FRAME_GLOBAL_INT,
            p1=0,
            x=round(lat * 1e7),
            y=round(lon * 1e7),
            z=home.alt_m + 2.0,
        )
        == 0
    )
    assert f.ap.nav.home_ned == pytest.approx((3.0, 4.0, -2.0), abs=0.02)
    assert gcs.long(mavlink.MAV_CMD_DO_SET_HOME, 1) == 0  # here
    assert f.ap.nav.home_ned == pytest.approx(f.ap.est.position_ned)
    assert gcs.long(mavlink.MAV_CMD_MISSION_START, 0) == 0  # PX4: switches to Mission and arms
    f.run(1)
    assert f.ap.armed and f.ap.mode is Mode.AUTO_MISSION
    f.run_until(lambda: f.ap.mission_current == 2, 60)


# ---------------------------------------------------------------------- actuators, failures, system
def test_motor_test_spins_one_motor_while_disarmed():
    f, _, _, gcs = in_flight()
    assert (
        gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 2, mavlink.MOTOR_TEST_THROTTLE_PWM, 1500, 1)
        == mavlink.MAV_RESULT_UNSUPPORTED
    )
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 5, 0, 30, 1) == mavlink.MAV_RESULT_DENIED
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 2, 0, 130, 1) == mavlink.MAV_RESULT_DENIED
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 2, 0, 30, 1, 1, 0) == 0
    f.run(0.1)
    c = f.ap.commands
    assert c[1] == pytest.approx(0.3) and all(v != v for i, v in enumerate(c) if i != 1)
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 2, 0, 0, 1) == 0  # 0 %: stop
    f.run(0.1)
    assert all(v != v for v in f.ap.commands)
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 1, 0, 30, 10) == 0  # timeout capped at 3 s
    f.run(3.2)
    assert all(v != v for v in f.ap.commands)
    assert gcs.long(PX4_ARM, 1) == 0
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 1, 0, 30, 1) == mavlink.MAV_RESULT_DENIED  # armed


def test_set_actuator_is_accepted_and_spins_nothing():
    f, svc, _, gcs = in_flight()
    # MAVSDK set_actuator(3, 0.5): value in param ((3-1) % 6) + 1, p7 = (3-1) // 6
    assert gcs.long(mavlink.MAV_CMD_DO_SET_ACTUATOR, NAN, NAN, 0.5, NAN, NAN, NAN, 0) == 0
    assert gcs.long(mavlink.MAV_CMD_DO_SET_ACTUATOR, NAN, 0.25, NAN, NAN, NAN, NAN, 1) == 0
    assert gcs.long(mavlink.MAV_CMD_DO_SET_ACTUATOR, 2.0) == mavlink.MAV_RESULT_DENIED
    assert svc.actuator_set == {2: 0.5, 7: 0.25}
    f.run(0.2)
    assert all(v != v for v in f.ap.commands)


def test_inject_failure_needs_sys_failure_en():
    calls = []

    def injector(unit, failure_type, instance):
        calls.append((unit, failure_type, instance))
        return (unit == mavlink.FAILURE_UNIT_SENSOR_GPS, "GPS off" if unit == 4 else "not simulated")

    f, svc, ctx, gcs = in_flight()
    ctx.faults = injector
    gps_off = (mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_TYPE_OFF, 0)
    assert gcs.long(*gps_off) == mavlink.MAV_RESULT_DENIED and calls == []
    assert f.ap.params.set("SYS_FAILURE_EN", 1).ok
    assert gcs.long(*gps_off) == 0 and calls == [(4, 1, 0)]
    assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 101, 1, 2) == mavlink.MAV_RESULT_UNSUPPORTED
    assert calls[-1] == (101, 1, 2)
    assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 42, 1, 0) == mavlink.MAV_RESULT_DENIED  # unknown unit
    assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 4, 9, 0) == mavlink.MAV_RESULT_DENIED  # unknown type
    assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 4, 1) == 0 and calls[-1] == (4, 1, 0)  # NaN instance: all
    assert len(calls) == 3
    ctx.faults = None
    assert gcs.long(*gps_off) == mavlink.MAV_RESULT_UNSUPPORTED


def test_inject_failure_gps_off_on_the_real_sensors():
    f, _, ctx, gcs = in_flight(params={"SYS_FAILURE_EN": 1})

    def injector(unit, failure_type, instance):
        if unit == mavlink.FAILURE_UNIT_SENSOR_GPS and failure_type == mavlink.FAILURE_TYPE_OFF:
            f.sim.sensors.set_fault("gps", "off")
            return True, ""
        return False, "not simulated"

    ctx.faults = injector
    assert f.ap.est.global_position_valid
    assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 4, 1, 0) == 0
    f.run(10)
    assert not f.ap.est.global_position_valid


def test_flight_termination_and_reboot_hook():
    f, svc, ctx, gcs = in_flight()
    seen = []
    svc.on_reboot = lambda: seen.append(("reboot", [m.get_type() for m, _ in ctx.outbox]))
    assert gcs.long(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1) == mavlink.MAV_RESULT_DENIED  # disarmed
    assert gcs.long(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0) == 0 and seen == []
    assert gcs.long(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 3) == mavlink.MAV_RESULT_UNSUPPORTED
    ctx.outbox.clear()
    gcs.send(gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, *[NAN] * 6))
    assert seen == [("reboot", ["COMMAND_ACK"])]  # the hook runs once the ACK is queued
    assert gcs.one_ack(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) == 0
    assert gcs.long(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2) == 0  # shutdown, no hook set
    assert gcs.long(PX4_ARM, 1) == 0
    assert gcs.long(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == mavlink.MAV_RESULT_DENIED  # armed
    assert len(seen) == 1
    assert gcs.long(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1) == 0
    assert f.ap.terminated and not f.ap.armed


def test_requests_are_delegated_to_the_telemetry_service(bench):
    svc, ctx, gcs = bench
    assert gcs.long(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == mavlink.MAV_RESULT_UNSUPPORTED  # no telemetry
    tel = svc.telemetry = FakeTelemetry()
    assert gcs.long(mavlink.MAV_CMD_REQUEST_MESSAGE, 242) == 0
    assert tel.calls[-1][:3] == ("request", 242, GCS) and tel.calls[-1][3][0] == 242
    assert gcs.long(mavlink.MAV_CMD_REQUEST_MESSAGE, 435, 1) == 0
    assert tel.calls[-1][3][:2] == (435, 1)
    assert gcs.long(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0
    assert tel.calls[-1][:2] == ("request", 148)
    assert gcs.long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 245, 1e6) == 0
    assert tel.calls[-1] == ("interval", 245, 1e6, GCS)
    assert gcs.long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 105) == 0  # NaN interval: default (0)
    assert tel.calls[-1] == ("interval", 105, 0.0, GCS)
    assert gcs.long(mavlink.MAV_CMD_REQUEST_MESSAGE, NAN) == mavlink.MAV_RESULT_DENIED
    assert gcs.long(mavlink.MAV_CMD_REQUEST_MESSAGE, -3) == mavlink.MAV_RESULT_DENIED
    tel.result = mavlink.MAV_RESULT_UNSUPPORTED
    assert gcs.long(mavlink.MAV_CMD_REQUEST_MESSAGE, 280) == mavlink.MAV_RESULT_UNSUPPORTED
    tel.request_message = lambda *a: 1 / 0
    assert gcs.long(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == mavlink.MAV_RESULT_FAILED
