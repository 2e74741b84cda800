"""A hexacopter through both firmware bridges, against the scripted firmware peers of
test_px4_bridge.py (PX4's simulator MAVLink API over TCP, a subprocess of `sitl run`) and
test_ardupilot_bridge.py (ArduPilot's JSON backend over UDP, the bridge in a thread): each
firmware output drives the rotor it should, and a firmware set up for another frame gets
its one clear error."""

from __future__ import annotations

import csv
import logging

import pytest

from inline_airframes import HEXA_ARDUPILOT_MAP, HEXA_BEARINGS_DEG, write_hexa_x
from sitl import Airframe
from test_ardupilot_bridge import AltitudePid, _spool, fly_altitude, serve  # noqa: F401 (serve: a fixture)
from test_px4_bridge import Server

pytestmark = pytest.mark.timeout(120)


def test_px4_controls_drive_our_rotors_in_our_order_and_mismatches_are_told(tmp_path):
    hexa = write_hexa_x(tmp_path)
    af = Airframe.load(hexa)
    srv = Server(tmp_path, "--speed", "max", "--airframe", str(hexa), "--log", str(tmp_path / "logs"))
    controls = [0.05 * (k + 1) for k in range(6)]  # a different command on each output, too little to lift off
    try:
        p = srv.connect()
        sensors = p.lockstep(250, controls)  # 1 s armed on the ground
        t_end_s = sensors[-1].time_usec * 1e-6
        p.lockstep(20, controls + [0.3, 0.3])  # an octo's outputs 7 and 8
        p.lockstep(300, [0.3] * 5 + [0.0])  # a quad-to-penta setup: output 6 never driven
        p.close()
        text = srv.wait_log("PX4 disconnected")
    finally:
        srv.close()
    assert srv.proc.returncode == 0 and "Traceback" not in srv.text()
    assert text.count(f"PX4 drives output(s) 7, 8 but airframe {hexa} has 6 motors") == 1
    assert text.count("PX4 drives fewer motors") == 1 and "output(s) 6 stayed at 0" in text
    assert "CA_ROTOR_COUNT 6" in text and f"sitl airframe export {hexa} --px4" in text
    (truth,) = (tmp_path / "logs").glob("*-truth.csv")
    rows = list(csv.DictReader(truth.open()))
    assert list(rows[0])[14:] == [f"w{k}_rad_s" for k in range(1, 7)] + ["on_ground"]
    row = min(rows, key=lambda r: abs(float(r["t_s"]) - (t_end_s - 0.1)))
    for k, u in enumerate(controls):  # controls[k] -> our rotor k, speed_min + u span
        assert float(row[f"w{k + 1}_rad_s"]) == pytest.approx(af.speed_for_command(u), abs=1.0), k
    assert row["on_ground"] == "1"


def test_ardupilot_motors_drive_the_rotors_at_their_bearings(serve, tmp_path):  # noqa: F811
    hexa = write_hexa_x(tmp_path)
    af = Airframe.load(hexa)
    r = serve(airframe=str(hexa))
    assert (r.inst.frame.frame_class, r.inst.frame.frame_type) == (2, 1) and r.inst.mapping == HEXA_ARDUPILOT_MAP
    peer = r.peer()
    pwm = tuple(1050 + 50 * k for k in range(6))  # SERVOk+1 = ArduCopter's hexa-X motor k + 1
    for _ in range(1200):  # 1 s on the ground
        peer.exchange(pwm + (1500,) * 2)  # SERVO7, 8: a gimbal, never a motor
    speeds = r.inst.sim.vehicle.state.rotor_speeds
    assert len(speeds) == 6
    for k, p in enumerate(pwm):
        rotor = HEXA_ARDUPILOT_MAP[k]
        assert speeds[rotor] == pytest.approx(af.speed_for_command((p - 1000) / 1000), abs=1.0), k
    peer.close()


def test_ardupilot_motor_1_is_the_right_arm(serve, tmp_path):  # noqa: F811
    """Hovering on equal PWM, more on ArduCopter's motor 1 (90 deg, on the right arm) rolls the hexa left."""
    r = serve(airframe=str(write_hexa_x(tmp_path)))
    peer = r.peer()
    state = None
    pid = AltitudePid(2.0)
    for state in fly_altitude(peer, 4.0, _six(pid)):
        pass
    assert abs(-state["position"][2] - 2.0) < 0.3 and max(map(abs, state["gyro"])) < 1e-6
    base = _six(pid).pwm(state, 1 / 1200)
    for _ in range(120):  # 0.1 s with motor 1 at +100 us
        state = peer.exchange((base[0] + 100,) + base[1:])
    p, q, _ = state["gyro"]
    assert p < -0.3 and abs(q) < 0.2 * abs(p), state["gyro"]  # roll left, hardly any pitch
    assert HEXA_BEARINGS_DEG[HEXA_ARDUPILOT_MAP[0]] == 90
    peer.close()


class _six:
    """AltitudePid's equal PWM on six motors."""

    def __init__(self, pid: AltitudePid):
        self.pid = pid

    def pwm(self, state: dict, dt_s: float) -> tuple[int, ...]:
        return self.pid.pwm(state, dt_s)[:1] * 6


def test_ardupilot_with_another_frame_class_is_told_which_to_set(serve, tmp_path, caplog):  # noqa: F811
    caplog.set_level(logging.ERROR, "firmware_bridge.ardupilot")
    r = serve(airframe=str(write_hexa_x(tmp_path)))
    quad = r.peer()
    for _ in range(2):
        _spool(quad, (1000,) * 4 + (0, 0), (1100,) * 4 + (0, 0))  # FRAME_CLASS 1: four motors spin up
    octo = r.peer()
    octo.frame_count = 0  # ArduPilot restarted with FRAME_CLASS 3
    for _ in range(2):
        _spool(octo, (1000,) * 8, (1100,) * 8)
    errors = [rec.getMessage() for rec in caplog.records]
    assert len(errors) == 2, errors
    assert "only motors 1,2,3,4 of airframe" in errors[0] and "SERVO5 at 0 us" in errors[0]
    assert "spun up 8 motors" in errors[1] and "has 6" in errors[1]
    assert all("FRAME_CLASS 2 and FRAME_TYPE 1 (hexa X" in e for e in errors)
    quad.close()
    octo.close()
