"""Motor failure: ESC telemetry from the simulation, PX4's failure detector in the autopilot,
and (CA_FAILURE_MODE 1) the allocator flying on without the failed motor."""

from __future__ import annotations

import math

import pytest

from autopilot_harness import fly, takeoff
from firmware_bridge.autopilot.failure_detector import MotorCheckConfig, MotorFailureDetector
from sitl import Airframe, Environment, SensorConfig, Simulation
from sitl.sensors import EscReading

ON = MotorCheckConfig(enabled=True, command_threshold=0.2, timeout_us=100_000)  # PX4's defaults


# ---- ESC telemetry -------------------------------------------------------------------------------
def test_esc_telemetry_reports_every_rotor_at_50_hz_once_attached():
    sim = Simulation(
        Airframe.load("x500"), Environment(), SensorConfig.noise_free(), rotor_speeds=(500.0, 510.0, 520.0, 530.0)
    )
    readings = [r for _ in range(100) for r in sim.step((0.5,) * 4)]
    assert not [r for r in readings if isinstance(r, EscReading)]  # no source: no ESC telemetry
    sim.sensors.attach_esc(lambda: sim.vehicle.state.rotor_speeds)
    esc = [r for _ in range(1000) for r in sim.step((0.5,) * 4) if isinstance(r, EscReading)]
    assert 50 <= len(esc) <= 51
    assert [r.t_us % 20_000 for r in esc[1:]] == [0] * (len(esc) - 1)  # on the 50 Hz grid
    last = esc[-1]
    assert len(last.rotor_speeds_rad_s) == 4
    assert last.rotor_speeds_rad_s == pytest.approx([sim.vehicle.airframe.speed_for_command(0.5)] * 4, rel=1e-3)


def test_an_attached_firmware_gets_esc_telemetry():
    class Recorder:  # a Firmware (sitl.firmware): keeps what it is given
        def __init__(self):
            self.seen = []

        def tick(self, t_us, readings, truth):
            self.seen += readings
            return (0.5,) * 4

    sim = Simulation(Airframe.load("x500"), Environment(), SensorConfig.noise_free())
    fw = Recorder()
    sim.attach(fw)
    sim.advance(0.1)
    esc = [r for r in fw.seen if isinstance(r, EscReading)]
    assert 5 <= len(esc) <= 6 and len(esc[-1].rotor_speeds_rad_s) == 4


def test_esc_telemetry_changes_no_other_reading():
    def run(attach):
        sim = Simulation(Airframe.load("x500"), Environment(), SensorConfig(), seed=4)
        if attach:
            sim.sensors.attach_esc(lambda: sim.vehicle.state.rotor_speeds)
        return [r for _ in range(500) for r in sim.step((0.0,) * 4) if not isinstance(r, EscReading)]

    assert run(True) == run(False)


# ---- the detector --------------------------------------------------------------------------------
def detector():
    af = Airframe.load("x500")
    return MotorFailureDetector(4, af.speed_min_rad_s, af.speed_max_rad_s)


def feed(d, speeds, commands, seconds, config=ON, airborne=True, t0=0):
    new = []
    for k in range(round(seconds / 0.02)):
        new += d.update(t0 + k * 20_000, speeds, commands, config, airborne)
    return new


def test_a_motor_that_stops_responding_is_flagged_after_the_timeout():
    d = detector()
    cmd = (0.6, 0.6, 0.6, 0.6)
    good = (660.0,) * 4  # 150 + 0.6 * 850
    assert feed(d, good, cmd, 1.0) == []
    stopped = (0.0, 660.0, 660.0, 660.0)
    assert d.update(1_000_000, stopped, cmd, ON, True) == ()
    assert d.update(1_080_000, stopped, cmd, ON, True) == ()  # 80 ms: not yet
    assert d.update(1_100_000, stopped, cmd, ON, True) == (0,)  # FD_ACT_MOT_TOUT 100 ms
    assert d.failed == (0,) and d.update(1_120_000, stopped, cmd, ON, True) == ()  # announced once
    d.reset()
    assert d.failed == ()


def test_no_failure_from_a_short_dip_a_low_command_the_ground_or_a_disabled_check():
    d = detector()
    cmd = (0.6,) * 4
    dip = (200.0, 660.0, 660.0, 660.0)
    assert feed(d, dip, cmd, 0.08) == [] and feed(d, (660.0,) * 4, cmd, 0.1, t0=80_000) == []
    assert feed(d, dip, cmd, 0.08, t0=200_000) == []  # the timer restarted after recovery
    assert feed(d, (0.0,) * 4, (0.15,) * 4, 1.0) == []  # at or below FD_ACT_MOT_THR: not judged
    assert feed(d, (0.0,) * 4, cmd, 1.0, airborne=False) == []
    off = MotorCheckConfig(enabled=False, command_threshold=0.2, timeout_us=100_000)
    assert feed(d, (0.0,) * 4, cmd, 1.0, config=off) == []
    assert feed(d, (0.0,) * 4, (math.nan,) * 4, 1.0) == []  # stopped motors are not judged
    assert d.failed == ()


# ---- in flight -----------------------------------------------------------------------------------
def statustexts(f):
    return [d["text"] for d in f.events("statustext")]


def test_quad_motor_failure_is_detected_and_it_still_falls():
    """A quad has nothing to redistribute to: PX4 (and this autopilot) only report it."""
    f = fly(noise=False)
    takeoff(f, 20.0)
    f.run(2.0)
    assert not [t for t in statustexts(f) if "failure" in t]  # no false alarm in a normal flight
    f.sim.vehicle.motor_failed[0] = True
    f.run(0.4)
    assert "Motor 1 failure detected" in statustexts(f)
    assert f.ap.control.failed_motors == ()  # CA_FAILURE_MODE 0 (the x500's): allocation unchanged
    f.run(15)
    assert f.sim.vehicle.contact.crashed


def tilt_deg(state) -> float:
    r, p, _ = state.euler
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r) * math.cos(p)))))


@pytest.mark.parametrize("motor", [0, 3])
def test_hexa_loses_a_motor_holds_position_and_lands_under_control(motor):
    from inline_airframes import hexa_airframe

    f = fly(airframe=hexa_airframe())  # noise and the EKF, as sitl run flies
    takeoff(f, 10.0)
    f.run(2.0)
    hold = f.truth.position_ned
    f.sim.vehicle.motor_failed[motor] = True
    worst_m = worst_tilt = 0.0
    for _ in range(100):  # 10 s of hold on five motors
        f.run(0.1)
        worst_m = max(worst_m, math.dist(f.truth.position_ned, hold))
        worst_tilt = max(worst_tilt, tilt_deg(f.truth))
    texts = statustexts(f)
    assert f"Motor {motor + 1} failure detected" in texts
    assert f"Motor {motor + 1} removed from allocation" in texts
    assert f.ap.control.failed_motors == (motor,)
    assert math.isnan(f.ap.commands[motor])  # the failed motor is stopped, as PX4 publishes it
    assert worst_m < 2.0 and worst_tilt < 20.0
    assert f.ap.land().ok
    f.run_until(lambda: not f.ap.armed, 60)
    c = f.sim.vehicle.contact
    assert not c.crashed and c.last_impact_speed_m_s < 1.5
    assert math.dist(f.truth.position_ned[:2], hold[:2]) < 2.0
    assert f.ap.control.failed_motors == ()  # disarmed: every motor back in the allocation


def test_hexa_without_failure_handling_falls():
    """CA_FAILURE_MODE 0: the full allocation keeps asking for the dead motor and the hexa flips."""
    from inline_airframes import hexa_airframe

    f = fly(airframe=hexa_airframe(), params={"CA_FAILURE_MODE": 0}, noise=False)
    takeoff(f, 10.0)
    f.sim.vehicle.motor_failed[0] = True
    f.run(12.0)
    assert "Motor 1 failure detected" in statustexts(f) and f.ap.control.failed_motors == ()
    assert f.sim.vehicle.contact.crashed
