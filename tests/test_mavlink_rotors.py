"""What the MAVLink side says and accepts for a vehicle of n rotors: HEARTBEAT type from MAV_TYPE,
n outputs in SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS, motor test and failure injection for
motors 1..n (refused beyond), and the .plan's vehicleType. Real pack/parse of every message."""

from __future__ import annotations

import json
import logging
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware_bridge.airframe_params import MAV_TYPE_BY_ROTORS
from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.mission import MissionItem
from firmware_bridge.inject_failure import FaultInjector
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services import telemetry as tm
from firmware_bridge.mavlink.services.commands import CommandService
from firmware_bridge.mavlink.services.telemetry import TelemetryService
from inline_airframes import hexa_airframe
from sitl import Airframe, Simulation
from sitl.geodesy import Home
from test_mavlink_commands import Gcs

NAN = math.nan


def on_wire(msg, mav):
    parsed = mavlink.MAVLink(None).parse_buffer(msg.pack(mav))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def node(airframe, **kw):
    ap = Autopilot(airframe, Home(), **kw)
    ctx = NodeContext(new_encoder(1), ap)
    return ap, ctx, TelemetryService(ctx), CommandService(ctx)


def requested(ctx, svc, msg_id):
    ctx.outbox.clear()
    assert svc.request_message(msg_id, None, 0) == tm.ACCEPTED
    ((msg, _),) = ctx.outbox
    ctx.outbox.clear()
    return on_wire(msg, ctx.mav)


@pytest.mark.parametrize(
    "name, mav_type",
    [
        ("x500", mavlink.MAV_TYPE_QUADROTOR),
        ("seed_plus", mavlink.MAV_TYPE_QUADROTOR),
        ("hexa", mavlink.MAV_TYPE_HEXAROTOR),
    ],
)
def test_heartbeat_type_follows_the_airframe(name, mav_type):
    af = hexa_airframe() if name == "hexa" else Airframe.load(name)
    ap, ctx, telemetry, _ = node(af)
    assert ap.param("MAV_TYPE") == mav_type
    assert requested(ctx, telemetry, tm.HEARTBEAT).type == mav_type
    assert ap.params.set("MAV_TYPE", mavlink.MAV_TYPE_OCTOROTOR).ok  # a saved value wins, as in PX4
    assert requested(ctx, telemetry, tm.HEARTBEAT).type == mavlink.MAV_TYPE_OCTOROTOR


def test_mav_type_by_rotor_count():
    assert MAV_TYPE_BY_ROTORS[3] == mavlink.MAV_TYPE_TRICOPTER
    assert MAV_TYPE_BY_ROTORS[4] == mavlink.MAV_TYPE_QUADROTOR
    assert MAV_TYPE_BY_ROTORS[6] == mavlink.MAV_TYPE_HEXAROTOR
    assert MAV_TYPE_BY_ROTORS[8] == mavlink.MAV_TYPE_OCTOROTOR


def test_servo_output_raw_and_actuator_output_status_carry_six_outputs():
    ap, ctx, telemetry, _ = node(hexa_airframe())
    ap.tick(0, [], None)
    raw = requested(ctx, telemetry, tm.SERVO_OUTPUT_RAW)
    servos = [getattr(raw, f"servo{i}_raw") for i in range(1, 17)]
    assert servos == [900] * 6 + [0] * 10  # disarmed: stopped (PWM_MAIN_DISn); unused channels 0
    assert ap.motor_test(5, 0.5, 1.0).ok  # motor 6 at 50 %
    ap.tick(4000, [], None)
    raw = requested(ctx, telemetry, tm.SERVO_OUTPUT_RAW)
    assert [getattr(raw, f"servo{i}_raw") for i in range(1, 8)] == [900] * 5 + [1500, 0]
    status = requested(ctx, telemetry, tm.ACTUATOR_OUTPUT_STATUS)
    assert status.active == 6 and list(status.actuator[:7]) == [900.0] * 5 + [1500.0, 0.0]
    assert tm.DEFAULT_RATES_HZ[tm.SERVO_OUTPUT_RAW] == 1.0  # PX4 normal mode: SERVO_OUTPUT_RAW_0 at 1 Hz


def test_motor_test_and_failure_injection_take_motors_one_to_six(caplog):
    ap, ctx, _, commands = node(hexa_airframe())
    gcs = Gcs(commands, ctx)
    calls = []
    ctx.faults = lambda unit, kind, instance: calls.append((unit, kind, instance)) or (True, "")
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 6, 0, 30, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.long(mavlink.MAV_CMD_DO_MOTOR_TEST, 7, 0, 30, 1) == mavlink.MAV_RESULT_DENIED
    assert ap.params.set("SYS_FAILURE_EN", 1).ok
    assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 101, 1, 6) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 101, 1, 0) == mavlink.MAV_RESULT_ACCEPTED  # all
    with caplog.at_level(logging.INFO, logger="firmware_bridge.mavlink.services.commands"):
        assert gcs.long(mavlink.MAV_CMD_INJECT_FAILURE, 101, 1, 7) == mavlink.MAV_RESULT_DENIED
    assert calls == [(101, 1, 6), (101, 1, 0)]
    assert "no motor 7: this vehicle has motors 1..6" in caplog.text


def test_fault_injector_fails_any_motor_of_the_vehicle():
    sim = Simulation(Airframe.load("x500"))
    inject = FaultInjector(sim)
    n = len(sim.vehicle.motor_failed)
    assert inject(101, 1, n) == (True, "") and sim.vehicle.motor_failed[n - 1]
    assert inject(101, 0, 0) == (True, "") and not any(sim.vehicle.motor_failed)
    ok, reason = inject(101, 1, n + 1)
    assert not ok and reason == f"no motor {n + 1}: this vehicle has motors 1..{n}"
    assert not any(sim.vehicle.motor_failed)


def test_saved_plan_records_the_vehicle_type(tmp_path):
    ap, *_ = node(hexa_airframe(), state_dir=tmp_path)
    item = MissionItem.at(0, 16, 47.3977, 8.5456, 10.0, current=True)
    assert ap.upload((item,), 0).ok
    plan = json.loads((tmp_path / "missions.plan").read_text())
    assert plan["mission"]["vehicleType"] == mavlink.MAV_TYPE_HEXAROTOR
