"""`sitl run --firmware ardupilot`: our physics as ArduPilot's JSON backend, over real UDP.

No ArduPilot binary here: ArduPilotPeer speaks ArduPilot's side as SIM_JSON.cpp does
(docs/ardupilot_bridge.md): one servo frame, then wait for the answer; frame_count + 1 only
after a valid answer; resend the same frame when none comes; read the last line between
newlines with ArduPilot's own strstr/sscanf rules (so a format ArduPilot could not parse
fails here). The bridge's parts (sitl_runtime.bridges.ardupilot_parts) run in sitl.loop.run_loop
in a thread of the test process; one test runs the `sitl` command as a subprocess.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import re
import socket
import subprocess
import sys
import threading
import time
from fractions import Fraction
from pathlib import Path

import pytest

from firmware_bridge.ardupilot.frames import FRAMES, match_frame
from firmware_bridge.ardupilot.outputs import PWM_MAX_US, PWM_MIN_US, MotorCheck, motor_commands, normalized
from firmware_bridge.ardupilot.protocol import ServoFrame, encode_servo_frame
from sitl import Airframe
from sitl.loop import run_loop
from sitl_runtime.bridges import ardupilot_parts
from sitl_runtime.options import RunOptions

pytestmark = pytest.mark.timeout(120)

G = 9.80665
ROOT = Path(__file__).resolve().parent.parent
DISARMED = (PWM_MIN_US,) * 4  # what ArduCopter sends to disarmed motors (MOT_SAFE_DISARM 0)
JSON_CHECK_EVERY = 16  # frames between cross-checks of our line with a real JSON parser


# --------------------------------------------------------------------------- ArduPilot's side

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
KEYS = (
    ("", "timestamp", 1),
    ("imu", "gyro", 3),
    ("imu", "accel_body", 3),
    ("", "position", 3),
    ("", "velocity", 3),
    ("", "quaternion", 4),
)


def parse_like_ardupilot(line: str) -> dict[str, float | tuple[float, ...]]:
    """SIM_JSON::parse_sensors: strstr the section, strstr the key after it, skip `key":`,
    then atof or sscanf("[%f, %f, %f]") — '[' must come at once and ',' right after each number."""
    out: dict[str, float | tuple[float, ...]] = {}
    for section, key, n in KEYS:
        p = line.find(section)
        assert p >= 0, f"no section {section!r} in {line!r}"
        p = line.find(key, p + len(section) + 1)
        assert p >= 0, f"no key {key!r} in {line!r}"
        rest = line[p + len(key) + 2 :]
        if n == 1:
            m = re.match(r"\s*(" + _NUM + ")", rest)
            assert m, f"{key}: atof would read nothing from {rest[:30]!r}"
            out[key] = float(m[1])
        else:
            m = re.match(r"\[" + r",\s*".join([r"\s*(" + _NUM + ")"] * n), rest)
            assert m, f"{key}: sscanf('[%f, ...]') fails on {rest[:40]!r}"
            out[key] = tuple(float(v) for v in m.groups())
    return out


class ArduPilotPeer:
    """ArduPilot's JSON backend client: servo frames out, the last JSON line of the answer in."""

    def __init__(self, port: int, channels: int = 16, rate_hz: int = 1200):
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.channels, self.rate_hz = channels, rate_hz
        self.frame_count = 0
        self.last_raw = b""

    def close(self) -> None:
        self.sock.close()

    def frame(self, pwm, count: int | None = None, rate_hz: int | None = None) -> bytes:
        pwm = tuple(pwm) + (0,) * (self.channels - len(pwm))  # ArduPilot sends 0 on undriven channels
        return encode_servo_frame(
            ServoFrame(rate_hz or self.rate_hz, self.frame_count if count is None else count, pwm)
        )

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def recv(self, timeout_s: float) -> bytes | None:
        self.sock.settimeout(timeout_s)
        try:
            return self.sock.recv(65536)
        except (TimeoutError, ConnectionRefusedError):
            return None

    def exchange(
        self,
        pwm,
        count: int | None = None,
        rate_hz: int | None = None,
        timeout_s: float = 2.0,
        resend_s: float | None = None,
    ) -> dict:
        """One frame and its state. resend_s: resend the same frame after that long without an
        answer, until timeout_s (ArduPilot does so every second)."""
        data = self.frame(pwm, count, rate_hz)
        deadline = time.monotonic() + timeout_s
        while True:
            self.send(data)
            raw = self.recv(min(resend_s or timeout_s, max(deadline - time.monotonic(), 0.01)))
            if raw is not None:
                break
            if resend_s is None or time.monotonic() > deadline:
                raise AssertionError(f"no answer to frame {count if count is not None else self.frame_count}")
        self.last_raw = raw
        text = raw.decode("ascii")
        assert text.startswith("\n") and text.endswith("\n"), "an answer is framed by newlines"
        line = text.rstrip("\n").rsplit("\n", 1)[-1]
        state = parse_like_ardupilot(line)
        if self.frame_count % JSON_CHECK_EVERY == 0:
            assert state == _flatten(json.loads(line)), "ArduPilot's parser and JSON agree"
        if count is None:
            self.frame_count += 1  # SIM_JSON: frame_counter++ after a parsed answer
        return state

    def expect_silence(self, timeout_s: float = 0.3) -> None:
        assert self.recv(timeout_s) is None, "garbage got an answer"


def _flatten(obj: dict) -> dict:
    imu = obj["imu"]
    return {
        "timestamp": obj["timestamp"],
        "gyro": tuple(imu["gyro"]),
        "accel_body": tuple(imu["accel_body"]),
        "position": tuple(obj["position"]),
        "velocity": tuple(obj["velocity"]),
        "quaternion": tuple(obj["quaternion"]),
    }


# --------------------------------------------------------------------------- the bridge in a thread


def bridge(**opts):
    """The ArduPilot parts of RunOptions(**opts) on ephemeral ports, as the composition root builds them."""
    return ardupilot_parts(RunOptions(**opts, ardupilot_port=0))[0]


class Running:
    def __init__(self, instances: list):
        self.instances = instances
        self.stopping = False
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="ardupilot-bridge", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            run_loop(self.instances, lambda: self.stopping)
        except BaseException as e:  # surfaced by stop()
            self.error = e
        finally:
            for inst in self.instances:
                inst.close()

    @property
    def inst(self):
        return self.instances[0]

    @property
    def ports(self) -> list[int]:
        return [inst.port for inst in self.instances]

    def peer(self, index: int = 0, **kw) -> ArduPilotPeer:
        return ArduPilotPeer(self.ports[index], **kw)

    def stop(self) -> None:
        self.stopping = True
        self.thread.join(5.0)
        assert not self.thread.is_alive(), "the bridge did not stop"
        if self.error is not None:
            raise self.error


@pytest.fixture
def serve():
    running: list[Running] = []

    def start(**opts) -> Running:
        opts.setdefault("speed", None)
        r = Running(bridge(**opts))
        running.append(r)
        return r

    yield start
    for r in running:
        r.stop()


def hover_pwm() -> int:
    return round(PWM_MIN_US + Airframe.load("x500").hover_command * (PWM_MAX_US - PWM_MIN_US))


# --------------------------------------------------------------------------- mapping and parameters


def test_pwm_maps_linearly_and_off_range_stops_the_motor():
    assert math.isnan(normalized(0)) and math.isnan(normalized(PWM_MIN_US)) and math.isnan(normalized(900))
    assert math.isnan(normalized(PWM_MAX_US + 1)) and math.isnan(normalized(65535))
    assert normalized(1001) == pytest.approx(0.001) and normalized(1500) == 0.5 and normalized(2000) == 1.0
    frame, mapping = match_frame(Airframe.load("x500"))
    assert (frame.frame_class, frame.frame_type) == (1, 1) and mapping == (0, 1, 2, 3)  # quad X is our order
    cmd = motor_commands((1100, 1200, 0, 2000, 1500, 1500), mapping)
    assert cmd[:2] == [pytest.approx(0.1), pytest.approx(0.2)] and math.isnan(cmd[2]) and cmd[3] == 1.0
    assert len(cmd) == 4  # SERVO5+ never drive our rotors


def test_an_airframe_that_is_no_arducopter_frame_is_refused():
    with pytest.raises(ValueError, match="airframe seed_plus .* matches no ArduCopter frame"):
        bridge(airframe="seed_plus")


def test_the_motor_check_names_the_frame_class_of_a_hexa(caplog):
    """ArduPilot spinning up 4 or 8 motors for our hexa X: one error each, naming FRAME_CLASS 2, FRAME_TYPE 1."""
    caplog.set_level(logging.ERROR, "firmware_bridge.ardupilot")
    check = MotorCheck("vehicle 1", "hex", next(f for f in FRAMES if (f.frame_class, f.frame_type) == (2, 1)))
    t = 0

    def spool(off, on):
        nonlocal t
        for pwm in (off,) * 5 + (on,) * 30:
            check.observe(t, pwm + (0,) * (16 - len(pwm)))
            t += 833

    for _ in range(2):
        spool((1000,) * 6, (1000, 1000, 1300, 1000, 1000, 1000))  # the motor test: one alone, fine
        spool((1000,) * 6, (1100,) * 6)  # the right frame
    assert not caplog.records
    for _ in range(2):
        spool((1000,) * 4, (1100,) * 4)  # FRAME_CLASS 1
    check.restart()  # ArduPilot restarted with FRAME_CLASS 3
    for _ in range(2):
        spool((1000,) * 8, (1100,) * 8)
    errors = [rec.getMessage() for rec in caplog.records]
    assert len(errors) == 2, errors
    assert "only motors 1,2,3,4 of airframe hex's 6" in errors[0] and "SERVO5 at 0 us" in errors[0]
    assert "SERVO1-6_FUNCTION 33-38" in errors[0]
    assert "spun up 8 motors" in errors[1] and "airframe hex has 6" in errors[1]
    assert all("set FRAME_CLASS 2 and FRAME_TYPE 1 (hexa X" in e for e in errors)


def test_sensor_failures_are_refused_motor_failures_accepted():
    with pytest.raises(ValueError, match="only motors"):
        bridge(inject=("gps:off@3",))
    for inst in bridge(inject=("motor2:off@3",)):
        inst.close()


# --------------------------------------------------------------------------- the lockstep protocol


def test_at_rest_it_reports_home_level_and_gravity(serve):
    r = serve()
    peer = r.peer()
    for pwm in (DISARMED, (0,) * 4):
        for _ in range(20):
            s = peer.exchange(pwm)
            assert s["accel_body"] == pytest.approx((0.0, 0.0, -G), abs=1e-9)
            assert s["gyro"] == (0.0, 0.0, 0.0)
            assert s["position"] == (0.0, 0.0, 0.0) and s["velocity"] == (0.0, 0.0, 0.0)
            assert s["quaternion"] == (1.0, 0.0, 0.0, 0.0)
    assert r.inst.sim.vehicle.state.rotor_speeds == (0.0,) * 4  # 1000 us and 0 stop the motors
    peer.close()


def test_timestamps_advance_exactly_one_frame_per_new_frame(serve):
    r = serve()
    peer = r.peer()
    expected = Fraction(0)
    for rate, frames in ((1200, 50), (1000, 7), (400, 5), (1200, 13)):
        for _ in range(frames):
            s = peer.exchange(DISARMED, rate_hz=rate)
            expected += Fraction(1, rate)
            assert s["timestamp"] == float(expected)
            assert abs(r.inst.sim.t_us * 1e-6 - s["timestamp"]) <= 0.5e-6  # physics on the nearest microsecond
    peer.close()


def test_a_repeated_frame_count_gets_the_same_answer_and_no_step(serve):
    r = serve()
    peer = r.peer()
    for _ in range(30):
        peer.exchange((1900,) * 4)
    first = peer.last_raw
    t_us = r.inst.sim.t_us
    for pwm in ((1900,) * 4, (1100,) * 4):  # ArduPilot resends the same frame; even a changed one is not stepped
        peer.exchange(pwm, count=peer.frame_count - 1)
        assert peer.last_raw == first and r.inst.sim.t_us == t_us
    assert peer.exchange((1900,) * 4)["timestamp"] == pytest.approx(31 / 1200, abs=1e-15)
    peer.close()


def test_a_lower_frame_count_restarts_the_vehicle(serve):
    r = serve()
    peer = r.peer()
    for _ in range(600):
        s = peer.exchange((1950,) * 4)
    assert s["position"][2] < -0.3 and s["velocity"][2] < -1.0
    peer.frame_count = 0  # ArduPilot restarted: it counts from 0 again
    s = peer.exchange(DISARMED)
    assert s["timestamp"] == 1 / 1200  # a fresh physics run: time restarts (ArduPilot reads a decrease as a reset)
    assert s["position"] == (0.0, 0.0, 0.0) and s["velocity"] == (0.0, 0.0, 0.0)
    assert s["accel_body"] == pytest.approx((0.0, 0.0, -G)) and r.inst.runs == 2
    peer.close()


def test_joining_an_arducopter_that_is_already_running(serve):
    r = serve()
    peer = r.peer()
    peer.frame_count = 123_456  # it ran against someone else (or us, before a restart)
    assert peer.exchange(DISARMED)["timestamp"] == 1 / 1200
    assert peer.exchange(DISARMED)["timestamp"] == 2 / 1200 and r.inst.runs == 1
    peer.close()


def test_32_channel_frames(serve):
    r = serve()
    peer = r.peer(channels=32)
    for _ in range(240):
        s = peer.exchange((1800,) * 4 + (1500,) * 28)
    assert s["timestamp"] == pytest.approx(0.2, abs=1e-12) and s["velocity"][2] < -0.1  # climbing
    assert r.inst.sim.vehicle.state.rotor_speeds[0] > 700
    peer.close()


def test_garbage_gets_no_answer_is_logged_once_and_changes_nothing(serve, caplog):
    caplog.set_level(logging.WARNING, "firmware_bridge.ardupilot")
    r = serve()
    peer = r.peer()
    peer.exchange(DISARMED)
    t_us = r.inst.sim.t_us
    good = peer.frame(DISARMED)
    garbage = [
        b"",
        b"\x1a",
        b"\x00" * 40,
        good[:-1],
        good + b"\x00",
        good[:2] + b"\x00\x00" + good[4:],
        b"\x81\x73" + good[2:],
        bytes(range(256)) * 4,
        b'{"timestamp": 1}\n',
    ]
    for data in garbage * 3:
        peer.send(data)
    peer.expect_silence()
    assert r.inst.sim.t_us == t_us
    assert peer.exchange(DISARMED)["timestamp"] == 2 / 1200  # still serving, nothing stepped
    warnings = [rec.getMessage() for rec in caplog.records if "ignored a datagram" in rec.getMessage()]
    assert len(warnings) == 3, warnings  # one per kind: length, magic, frame_rate
    assert any("magic" in w for w in warnings) and any("frame_rate 0" in w for w in warnings)
    assert r.inst.ignored == len(garbage) * 3
    peer.close()


def test_same_frames_same_answers_and_a_restart_replays_them(serve):
    r = serve(turbulence="moderate", seed=7)
    frames = [(1000 + (k * 37) % 1000,) * 4 for k in range(300)]
    runs = []
    for _ in range(2):  # the second time as a restarted ArduPilot: frame_count from 0 again
        peer = r.peer()
        runs.append([(peer.exchange(pwm), peer.last_raw)[1] for pwm in frames])
        peer.close()
    assert runs[0] == runs[1] and r.inst.runs == 2


def test_an_arducopter_that_vanishes_mid_frame_is_survived(serve):
    r = serve()
    gone = r.peer()
    for _ in range(5):
        gone.exchange(DISARMED)
    gone.send(gone.frame(DISARMED))
    gone.close()  # our answer hits a closed port: ICMP port unreachable, ECONNREFUSED on our socket
    time.sleep(0.05)
    peer = r.peer()
    peer.frame_count = 0  # it restarted
    assert peer.exchange(DISARMED)["timestamp"] == 1 / 1200
    peer.close()


def _spool(peer: ArduPilotPeer, off, on, frames: int = 30) -> None:
    for _ in range(frames):
        peer.exchange(off)
    for _ in range(frames):
        peer.exchange(on)


def test_a_firmware_with_more_or_fewer_motors_is_told_once(serve, caplog):
    caplog.set_level(logging.ERROR, "firmware_bridge.ardupilot")
    r = serve()
    quad = r.peer()
    _spool(quad, (1000,) * 4 + (1500, 0, 1000), (1100,) * 4 + (1500, 0, 1000))  # a servo and an unused output
    _spool(quad, (1000,) * 4, (1000, 1000, 1200, 1000))  # ArduPilot's motor test: one motor alone
    assert not caplog.records
    hexa = r.peer(index=0)
    hexa.frame_count = 0  # a new ArduPilot (restart) with FRAME_CLASS 2
    for _ in range(2):
        _spool(hexa, (1000,) * 6, (1080,) * 6)
    errors = [rec.getMessage() for rec in caplog.records]
    assert len(errors) == 1 and "6 motors" in errors[0] and "FRAME_CLASS 1" in errors[0], errors
    caplog.clear()
    tri = r.peer(index=0)
    tri.frame_count = 0
    for _ in range(2):
        _spool(tri, (1000, 1000, 1000, 0), (1100, 1100, 1100, 0))
    errors = [rec.getMessage() for rec in caplog.records]
    assert len(errors) == 1 and "only motors 1,2,3" in errors[0] and "SERVO4" in errors[0], errors
    assert r.inst.sim.vehicle.state.rotor_speeds[3] == 0.0  # the undriven motor stays stopped
    for p in (quad, hexa, tri):
        p.close()


# --------------------------------------------------------------------------- flying


class AltitudePid:
    """What ArduCopter's altitude hold does, in miniature: PID on altitude -> equal PWM to all motors."""

    def __init__(self, target_m: float, kp: float = 100.0, ki: float = 30.0, kd: float = 90.0):
        self.target_m, self.kp, self.ki, self.kd = target_m, kp, ki, kd
        self.integral = 0.0

    def pwm(self, state: dict, dt_s: float) -> tuple[int, ...]:
        alt, climb = -state["position"][2], -state["velocity"][2]
        err = self.target_m - alt
        self.integral = max(-5.0, min(5.0, self.integral + err * dt_s))
        out = 1650 + self.kp * err + self.ki * self.integral - self.kd * climb
        return (int(max(1100, min(1950, out))),) * 4


def fly_altitude(peer: ArduPilotPeer, seconds: float, pid: AltitudePid, state: dict | None = None):
    dt = 1 / peer.rate_hz
    state = state or peer.exchange(DISARMED)
    for _ in range(round(seconds * peer.rate_hz)):
        state = peer.exchange(pid.pwm(state, dt))
        yield state


def test_a_hover_controller_holds_altitude_on_our_json(serve):
    r = serve(turbulence="light")  # vertical gusts to reject (seeded: the same every run)
    peer = r.peer()
    pid = AltitudePid(2.0)
    state = None
    for state in fly_altitude(peer, 5.0, pid):  # take off and settle
        pass
    worst = 0.0
    for state in fly_altitude(peer, 30.0, pid, state):
        worst = max(worst, abs(-state["position"][2] - 2.0))
    assert worst < 0.2, f"altitude off by {worst:.3f} m"
    assert state["timestamp"] == pytest.approx(35.0 + 1 / 1200, abs=1e-9)
    assert state["quaternion"] == pytest.approx((1, 0, 0, 0), abs=1e-9) and max(map(abs, state["gyro"])) < 1e-9
    assert state["accel_body"] == pytest.approx((0, 0, -G), abs=0.5)  # hovering: thrust carries the weight
    peer.close()


def test_wind_pushes_the_hovering_vehicle(serve):
    r = serve(wind_ned_m_s=(4.0, 0.0, 0.0))
    peer = r.peer()
    pid = AltitudePid(2.0)
    for state in fly_altitude(peer, 6.0, pid):
        pass
    assert state["velocity"][0] > 1.0 and state["position"][0] > 1.0  # only altitude is held: it drifts downwind


def test_an_injected_motor_failure_upsets_the_vehicle(serve):
    r = serve(inject=("motor1:off@3",))
    peer = r.peer()
    pid = AltitudePid(2.0)
    for state in fly_altitude(peer, 2.9, pid):
        pass
    assert max(map(abs, state["gyro"])) < 1e-9 and r.inst.sim.vehicle.motor_failed == [False] * 4
    for state in fly_altitude(peer, 0.5, pid, state):
        pass
    assert r.inst.sim.vehicle.motor_failed == [True, False, False, False]
    assert r.inst.sim.vehicle.state.rotor_speeds[0] < 50  # spun down
    assert max(map(abs, state["gyro"])) > 0.5  # front right gone: it rolls and pitches away
    peer.close()


def test_a_speed_factor_paces_the_answers(serve):
    r = serve(speed=2.0)
    peer = r.peer()
    t0 = time.monotonic()
    for _ in range(360):  # 0.3 s of simulated time
        peer.exchange(DISARMED)
    wall = time.monotonic() - t0
    assert 0.14 <= wall < 3.0, wall


def test_two_instances_run_on_their_own_ports_and_clocks(serve):
    r = serve(instances=2)
    a, b = r.peer(0), r.peer(1)
    assert r.ports[0] != r.ports[1]
    for _ in range(10):
        sa = a.exchange(DISARMED)
    sb = b.exchange(DISARMED, rate_hz=1000)
    assert sa["timestamp"] == 10 / 1200 and sb["timestamp"] == 1 / 1000
    assert sb["position"] == (0.0, 3.0, 0.0)  # vehicle 2 spawns 3 m east, as in sitl run
    a.close()
    b.close()


# --------------------------------------------------------------------------- the command


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.timeout(60)
def test_sitl_run_firmware_ardupilot_serves_logs_and_stops(tmp_path):
    port = _free_udp_port()
    cmd = [
        sys.executable,
        "-m",
        "sitl_cli.main",
        "run",
        "--firmware",
        "ardupilot",
        "--ardupilot-port",
        str(port),
        "--speed",
        "max",
        "--duration",
        "0.5",
        "--log",
        str(tmp_path),
        "--inject",
        "motor:off@0.2",
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    peer = ArduPilotPeer(port)
    try:
        # ArduPilot may start first: it resends its frame until someone answers
        state = peer.exchange(DISARMED, timeout_s=30.0, resend_s=0.2)
        while proc.poll() is None and state["timestamp"] < 0.5:
            state = peer.exchange((1800,) * 4)
        out, _ = proc.communicate(timeout=20)
    finally:
        peer.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert f"UDP 127.0.0.1:{port}" in out and "motor:off@0.2" in out
    assert state["timestamp"] == pytest.approx(0.5, abs=1 / 1200)
    (path,) = tmp_path.glob("*-vehicle1-ardupilot-truth.csv")
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 26 and rows[-1]["t_s"] == "0.500"  # 50 Hz from t = 0
    assert float(rows[10]["w1_rad_s"]) > 400 and float(rows[-1]["w1_rad_s"]) < 100  # motors off from 0.2 s
