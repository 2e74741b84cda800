"""`sitl run --firmware px4` against a scripted peer that speaks PX4's side of the simulator
MAVLink API as SimulatorMavlink does (no PX4 binary on CI; docs/px4_bridge.md §12).

The peer connects to our TCP port (a free one, not 4560), sends HEARTBEAT and
SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us), reads HIL_SENSOR / HIL_GPS /
HIL_STATE_QUATERNION with pymavlink and answers each HIL_SENSOR with one
HIL_ACTUATOR_CONTROLS stamped with its time, as PX4's lockstep sender does. The server runs
as a subprocess of the real command line; every wait is bounded.
"""

from __future__ import annotations

import math
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from firmware_bridge.external import PX4_ACCEL_LSB_M_S2, commands_from_outputs, sensor_config
from firmware_bridge.px4.actuators import ActuatorMapper
from firmware_bridge.px4.messages import BARO_BITS, FULL_RESET_BIT, MAG_BITS, HilSensorState
from sitl import Airframe, Home
from sitl.atmosphere import isa
from sitl.faults import parse_injection

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parent.parent
SITL = [sys.executable, "-m", "sitl_cli.main"]
HOME = Home()
IMU_BITS = 0b111111
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
DISARMED = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


# --------------------------------------------------------------------------- the scripted PX4


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ScriptedPx4:
    """PX4's simulator_mavlink, scripted: connects (retrying, as PX4 does), says hello, answers."""

    def __init__(self, port: int, timeout_s: float = 20.0):
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.decoder = M.MAVLink(None)
        self.decoder.robust_parsing = True
        self.inbox: list = []
        self.states: list = []  # every HIL_STATE_QUATERNION received, even those recv() skipped
        self.closed = False

    def hello(self) -> None:
        """What PX4 sends first: a HEARTBEAT, then SET_MESSAGE_INTERVAL(115, 5000 us)."""
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, DISARMED, 0, 3))
        self.send(self.mav.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))

    def send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav))

    def actuators(self, time_usec: int, controls, armed: bool = True) -> None:
        c = list(controls) + [0.0] * (16 - len(controls))
        self.send(self.mav.hil_actuator_controls_encode(time_usec, c, ARMED if armed else DISARMED, 1))

    def _fill(self, timeout_s: float) -> None:
        self.sock.settimeout(max(timeout_s, 1e-4))
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            return
        if not data:
            self.closed = True
            return
        msgs = [m for m in self.decoder.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        self.inbox.extend(msgs)
        self.states.extend(m for m in msgs if m.get_type() == "HIL_STATE_QUATERNION")  # every one, kept

    def recv(self, kind: str | None = None, timeout_s: float = 5.0):
        """The next message (of `kind`); the others before it are dropped. None on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            while self.inbox:
                m = self.inbox.pop(0)
                if kind is None or m.get_type() == kind:
                    return m
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self.closed:
                return None
            self._fill(remaining)

    def collect(self, kind: str, count: int, timeout_s: float = 10.0, keep: tuple[str, ...] = ()) -> dict:
        """Messages until `count` of `kind` arrived: {type: [messages]} of kind and `keep`."""
        out: dict[str, list] = {k: [] for k in (kind, *keep)}
        deadline = time.monotonic() + timeout_s
        while len(out[kind]) < count:
            m = self.recv(None, deadline - time.monotonic())
            assert m is not None, f"timed out with {len(out[kind])} of {count} {kind}"
            if m.get_type() in out:
                out[m.get_type()].append(m)
        return out

    def pending(self, kind: str, wait_s: float) -> bool:
        """Whether a message of `kind` arrives within wait_s (it stays in the inbox)."""
        deadline = time.monotonic() + wait_s
        while True:
            if any(m.get_type() == kind for m in self.inbox):
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self._fill(remaining)

    def lockstep(self, steps: int, controls, armed: bool = True, on_sensor=None) -> list:
        """Answer `steps` HIL_SENSOR as PX4 does: one HIL_ACTUATOR_CONTROLS stamped with its time."""
        sensors = []
        for _ in range(steps):
            s = self.recv("HIL_SENSOR", 5.0)
            assert s is not None, "no HIL_SENSOR"
            sensors.append(s)
            c = on_sensor(s) if on_sensor is not None else controls
            self.actuators(s.time_usec, c, armed)
        return sensors

    def close(self) -> None:
        self.sock.close()


class Server:
    """`sitl run --firmware px4` in a subprocess, its log in a file."""

    def __init__(self, tmp: Path, *args: str, wait: bool = True):
        self.port = free_port()
        self.log = tmp / f"server-{self.port}.log"
        self._log_file = open(self.log, "w")
        self.proc = subprocess.Popen(
            [*SITL, "run", "--firmware", "px4", "--px4-port", str(self.port), *args],
            cwd=ROOT,
            stdout=self._log_file,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        deadline = time.monotonic() + 30
        while wait and "waiting for PX4" not in self.text():
            assert self.proc.poll() is None, self.text()
            assert time.monotonic() < deadline, "server did not start:\n" + self.text()
            time.sleep(0.05)

    def text(self) -> str:
        return self.log.read_text()

    def wait_log(self, needle: str, timeout_s: float = 5.0) -> str:
        deadline = time.monotonic() + timeout_s
        while needle not in (text := self.text()):
            assert time.monotonic() < deadline, f"{needle!r} not logged:\n{text[-3000:]}"
            time.sleep(0.02)
        return text

    def connect(self) -> ScriptedPx4:
        peer = ScriptedPx4(self.port)
        peer.hello()
        return peer

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log_file.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("px4"), "--speed", "max")
    yield s
    s.close()
    assert s.proc.returncode == 0, s.text()[-3000:]
    assert "Traceback" not in s.text(), s.text()


@pytest.fixture
def peer(server):
    p = server.connect()
    yield p
    p.close()


# --------------------------------------------------------------------------- pure pieces


def test_outputs_are_our_rotors_in_our_order_for_any_geometry(tmp_path):
    """controls[k] drives our rotor k: the exported CA_ROTORn_* are our rotors in our order."""
    from inline_airframes import write_hexa_x
    from sitl_runtime.bridges import px4_parts
    from sitl_runtime.options import RunOptions

    for airframe in ("x500", "seed_plus", "hex_x", str(write_hexa_x(tmp_path))):  # '+' and hexa: no refusal any more
        (b,), _ = px4_parts(RunOptions(airframe=airframe, px4_port=free_port()))
        try:
            n = Airframe.load(airframe).num_rotors
            assert b.mapping == b.mapper.mapping == tuple(range(n))
        finally:
            b.close()
    cmd = commands_from_outputs([0.5, math.nan, 2.0, -1.0], (1, 0, 2, 3))  # output k -> our rotor mapping[k]
    assert math.isnan(cmd[0]) and cmd[1:] == [0.5, 1.0, 0.0]


def test_actuator_mapping_disarmed_stops_armed_zero_idles():
    m = ActuatorMapper((0, 1, 2, 3), "x500")
    assert all(math.isnan(u) for u in m.commands([0.0] * 16, DISARMED, 0))  # PX4's zeros: stopped
    assert m.commands([0.0] * 16, ARMED, 0) == [0.0] * 4  # armed 0: idle at speed_min
    assert m.commands([0.2, 0.4, 1.5, -0.1] + [0.0] * 12, ARMED, 0) == [0.2, 0.4, 1.0, 0.0]
    assert len(m.errors) == 1 and "outside [0, 1]" in m.errors[0]
    m.commands([0.5] * 5 + [0.0] * 11, ARMED, 4000)
    m.commands([0.5] * 6 + [0.0] * 10, ARMED, 8000)
    assert sum("output(s) 5" in e for e in m.errors) == 1 and len(m.errors) == 2  # once


def test_a_hexa_mapper_drives_six_and_tells_of_seven_or_five():
    m = ActuatorMapper(tuple(range(6)), "hex")
    u = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    assert m.commands(u + [0.0] * 10, ARMED, 0) == u and not m.errors  # controls[k] -> our rotor k
    m.commands(u + [0.4] + [0.0] * 9, ARMED, 4000)
    assert len(m.errors) == 1 and "output(s) 7 but airframe hex has 6 motors" in m.errors[0]
    assert "CA_ROTOR_COUNT 6 and PWM_MAIN_FUNC7.. 0" in m.errors[0]
    for t in range(0, 1_100_000, 4000):
        m.commands(u[:5] + [0.0] * 11, ARMED, 8000 + t)
    assert len(m.errors) == 2 and "output(s) 6 stayed at 0" in m.errors[1]
    assert "PWM_MAIN_FUNC1..6 = 101..106" in m.errors[1] and "sitl airframe export hex --px4" in m.errors[1]


def test_injection_specs():
    assert parse_injection("gps:off@30").t_us == 30_000_000
    assert parse_injection("motor2:off@1.5").motors == (1,)
    assert parse_injection("imu:stuck").fault == "stuck"
    for bad in ("gps", "gps:broken", "radar:off", "motor9:off", "motor1:stuck", "gps:off@-2", "gps:off@x"):
        with pytest.raises(ValueError, match="--inject"):
            parse_injection(bad)


def test_sensors_never_quiet_enough_to_look_stale():
    cfg = sensor_config(noise=False)
    assert cfg.imu.accel_noise_m_s2 >= PX4_ACCEL_LSB_M_S2 and cfg.imu.gyro_noise_rad_s > 0
    assert cfg.mag.noise_tesla > 0 and cfg.baro.noise_pa > 0
    assert cfg.imu.accel_bias_rw_m_s2_sqrt_s == 0  # only white noise is floored
    assert HilSensorState().update([]) == 0


def test_bad_inject_option_is_a_clear_error():
    r = subprocess.run(
        [*SITL, "run", "--firmware", "px4", "--inject", "gps:sideways@3"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "--inject 'gps:sideways@3'" in r.stderr and "Traceback" not in r.stderr


# --------------------------------------------------------------------------- at rest


def test_handshake_and_sensors_at_rest(peer):
    ack = peer.recv("COMMAND_ACK", 5)
    assert ack is not None and ack.command == 511 and ack.result == M.MAV_RESULT_ACCEPTED
    got = peer.collect("HIL_SENSOR", 250, keep=("HIL_GPS", "HIL_STATE_QUATERNION"))  # 1 s, no actuators
    sensors = got["HIL_SENSOR"]
    times = [s.time_usec for s in sensors]
    assert times[0] == 4000 and all(b - a == 4000 for a, b in zip(times, times[1:]))
    assert all(s.id == 0 and s.fields_updated & IMU_BITS == IMU_BITS for s in sensors)
    n = len(sensors)
    acc = [sum(getattr(s, k) for s in sensors) / n for k in ("xacc", "yacc", "zacc")]
    gyro = [sum(getattr(s, k) for s in sensors) / n for k in ("xgyro", "ygyro", "zgyro")]
    assert abs(acc[0]) < 0.03 and abs(acc[1]) < 0.03 and abs(acc[2] + 9.80665) < 0.03
    assert max(abs(g) for g in gyro) < 0.003
    baro = [s for s in sensors if s.fields_updated & BARO_BITS == BARO_BITS]
    mag = [s for s in sensors if s.fields_updated & MAG_BITS == MAG_BITS]
    assert 48 <= len(baro) <= 50 and 48 <= len(mag) <= 50  # 50 Hz each, only when sampled
    p_hpa = isa(HOME.alt_m)[0] / 100
    assert all(abs(s.abs_pressure - p_hpa) < 0.1 for s in baro)
    assert all(abs(s.pressure_alt - HOME.alt_m) < 1.0 and abs(s.temperature - (15 - 0.0065 * 488)) < 0.1 for s in baro)
    assert all(abs(math.sqrt(s.xmag**2 + s.ymag**2 + s.zmag**2) - 0.485) < 0.005 for s in mag)
    assert mag[0].zmag > 0.4 and mag[0].xmag > 0.2  # dip down, field north: level, nose north
    gps = got["HIL_GPS"]
    assert 9 <= len(gps) <= 10  # 10 Hz, the first after the 0.1 s latency
    for g in gps:
        assert g.fix_type == 3 and g.satellites_visible == 10 and g.eph == 80 and g.epv == 100
        assert abs(g.lat - round(HOME.lat_deg * 1e7)) < 100 and abs(g.lon - round(HOME.lon_deg * 1e7)) < 150
        assert abs(g.alt - 488_000) < 1500 and abs(g.vn) < 20 and abs(g.ve) < 20 and abs(g.vd) < 30
    state = got["HIL_STATE_QUATERNION"]
    assert 190 <= len(state) <= 200  # 200 Hz, as asked
    s = state[-1]
    assert list(s.attitude_quaternion) == [1.0, 0.0, 0.0, 0.0]
    assert (s.lat, s.lon, s.alt) == (round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7), 488_000)


# --------------------------------------------------------------------------- lockstep


def test_lockstep_one_step_per_actuator_message(peer):
    free = peer.collect("HIL_SENSOR", 50)["HIL_SENSOR"]  # before the first actuator message: free-running
    t0 = free[-1].time_usec
    peer.inbox.clear()
    sensors = peer.lockstep(400, [0.0] * 4)  # armed, idle
    times = [s.time_usec for s in sensors]
    assert all(b > a for a, b in zip(times, times[1:]))
    # one step per answer: the server never ran ahead of us (a few waits may time out on a busy machine)
    steps = [b - a for a, b in zip(times, times[1:])]
    assert sum(d == 4000 for d in steps) >= 0.97 * len(steps) and all(d % 4000 == 0 for d in steps)
    assert times[0] > t0
    # it waits for our answer: we give none for 5 ms, and no new HIL_SENSOR comes (the bound is 10 ms)
    late = 0
    for _ in range(5):
        s = peer.recv("HIL_SENSOR", 5)
        late += peer.pending("HIL_SENSOR", 0.005)
        peer.actuators(s.time_usec, [0.0] * 4)
    assert late <= 1


def test_bounded_wait_when_armed_and_silent(peer):
    peer.lockstep(100, [0.0] * 4)  # lockstep, armed
    peer.inbox.clear()
    t_start = time.monotonic()
    got = peer.collect("HIL_SENSOR", 30, timeout_s=5)["HIL_SENSOR"]  # and now we say nothing
    wall = time.monotonic() - t_start
    assert got[-1].time_usec - got[0].time_usec == 29 * 4000  # it goes on, one step per bounded wait
    assert 0.25 <= wall <= 1.5, wall  # ~10 ms per step, not a hang and not free-running
    # disarmed (PX4's zeros) and silent: at --speed max the bounded wait still paces the steps
    peer.lockstep(5, [0.0] * 4, armed=False)
    peer.inbox.clear()
    t_start = time.monotonic()
    peer.collect("HIL_SENSOR", 20, timeout_s=5)
    assert time.monotonic() - t_start >= 0.15


# --------------------------------------------------------------------------- robustness


def test_garbage_is_logged_and_ignored(server, peer):
    rng = random.Random(6)
    peer.sock.sendall(bytes(rng.randrange(256) for _ in range(3000)))
    frame = bytearray(peer.mav.heartbeat_encode(2, 12, 0, 0, 3).pack(peer.mav))
    frame[-1] ^= 0xFF  # bad CRC
    peer.sock.sendall(bytes(frame) + b"\xfd\x09" + bytes(40))  # and a truncated v2 header
    peer.send(peer.mav.command_long_encode(0, 0, 511, 0, math.nan, 5000, 0, 0, 0, 0, 0))
    peer.send(peer.mav.command_long_encode(0, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0))  # arm: not on this link
    acks = [peer.recv("COMMAND_ACK", 5) for _ in range(3)]  # the hello, then the two above
    assert [a.result for a in acks] == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED]
    peer.inbox.clear()
    sensors = peer.lockstep(50, [0.0] * 4)  # still serving, still in step
    assert sensors[-1].time_usec > sensors[0].time_usec
    server.wait_log("ignored bad data from PX4")


def test_disconnect_and_reconnect_reset_the_vehicle(server):
    af = Airframe.load("x500")
    p = server.connect()
    lift = [af.command_for_speed(af.hover_speed_rad_s * 1.1)] * 4
    p.lockstep(500, lift)  # 2 s climbing
    s = p.recv("HIL_STATE_QUATERNION", 5)
    assert s.alt > HOME.alt_m * 1000 + 500  # off the ground
    p.close()
    server.wait_log("PX4 disconnected")
    p2 = server.connect()
    try:
        first = p2.recv("HIL_SENSOR", 5)
        assert first.time_usec == 4000  # a new world: PX4's clock starts again
        s = p2.recv("HIL_STATE_QUATERNION", 5)
        assert s.alt == 488_000 and s.vz == 0
        # a second connection while this one is open replaces it (PX4 restarted, the old one half-open)
        p3 = server.connect()
        try:
            assert p3.recv("HIL_SENSOR", 5).time_usec == 4000
            server.wait_log("replaces PX4")
            deadline = time.monotonic() + 5
            while not p2.closed and time.monotonic() < deadline:
                p2.inbox.clear()
                p2._fill(0.1)
            assert p2.closed  # the old connection was closed by the server
        finally:
            p3.close()
    finally:
        p2.close()


def test_px4_clock_going_back_resets(server, peer):
    peer.lockstep(300, [0.0] * 4)  # t > 1.2 s
    peer.actuators(8000, [0.0] * 4)  # a PX4 that restarted: its clock is back near zero
    s = peer.recv("HIL_SENSOR", 5)
    while s.time_usec != 4000:
        s = peer.recv("HIL_SENSOR", 5)
        assert s is not None
    assert s.fields_updated & FULL_RESET_BIT
    server.wait_log("PX4's clock went back")


def test_wrong_motor_count_is_a_clear_error_once(server):
    p = server.connect()
    try:
        p.lockstep(20, [0.6] * 4 + [0.5, 0.5])  # a hexa mixer on our quad
        p.lockstep(300, [0.6, 0.6, 0.6, 0.0])  # only three motors driven, for 1.2 s
    finally:
        p.close()
    text = server.wait_log("PX4 drives fewer motors")
    assert text.count("PX4 drives output(s) 5, 6 but airframe x500 has 4 motors") == 1
    assert text.count("PX4 drives fewer motors") == 1 and "output(s) 4 stayed at 0" in text


# --------------------------------------------------------------------------- closed loop


def test_closed_loop_hover_holds_altitude(peer):
    """The peer flies an altitude PID on HIL_STATE_QUATERNION, as PX4 would fly on its estimate."""
    af = Airframe.load("x500")
    kf, g, m = af.thrust_coefficient_n_s2_rad2, 9.80665, af.mass_kg
    target_m, state = 2.0, {"alt": 0.0, "climb": 0.0, "i": 0.0, "t": 0}
    errors = []

    def take_state() -> None:
        if peer.states:
            msg = peer.states[-1]  # the latest truth (200 Hz, one sensor step old at most)
            state["alt"] = msg.alt / 1000 - HOME.alt_m
            state["climb"] = -msg.vz / 100
            state["t"] = msg.time_usec

    def control(sensor) -> list[float]:
        take_state()
        e = target_m - state["alt"]
        state["i"] = min(max(state["i"] + e * 0.004, -5.0), 5.0)
        accel = 4.0 * e - 3.0 * state["climb"] + 1.0 * state["i"]
        thrust = min(max(m * (g + accel), 0.0), 0.95 * af.max_thrust_n)
        u = af.command_for_speed(math.sqrt(thrust / (4 * kf)))
        if sensor.time_usec > 6_000_000:
            errors.append(abs(e))
        return [min(max(u, 0.0), 1.0)] * 4

    t0 = time.monotonic()
    sensors = peer.lockstep(round(36.0 / 0.004), None, on_sensor=control)  # 6 s to climb, then 30 s
    wall = time.monotonic() - t0
    held_s = sum(1 for s in sensors if s.time_usec > 6_000_000) * 0.004
    assert held_s >= 29.9
    assert max(errors) < 0.2, max(errors)
    print(
        f"closed loop: {len(sensors)} lockstep steps in {wall:.1f} s = {len(sensors) / wall:.0f} steps/s "
        f"({len(sensors) * 0.004 / wall:.1f}x real time); max altitude error {max(errors) * 100:.1f} cm"
    )


def test_two_vehicles_in_one_loop_each_in_lockstep_with_its_px4(tmp_path):
    """Vehicle i on TCP port + i, both parts of one sitl.loop.run_loop: each steps with its own PX4."""
    srv = Server(tmp_path, "--speed", "max", "--instances", "2", "--duration", "1")
    got: dict[int, list] = {}

    def fly(i: int) -> None:
        p = ScriptedPx4(srv.port + i)
        p.hello()
        sensors = p.lockstep(249, [0.0] * 4)  # t = 4 ms .. 996 ms: the last step ends at 1 s
        deadline = time.monotonic() + 10
        while not p.closed and time.monotonic() < deadline:  # the server closes at --duration
            p._fill(0.1)
        got[i] = [sensors, p.states[-1], p.closed]
        p.close()

    threads = [threading.Thread(target=fly, args=(i,)) for i in range(2)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        srv.proc.wait(20)  # both reach --duration: the run ends by itself
    finally:
        srv.close()
    assert srv.proc.returncode == 0 and "Traceback" not in srv.text()
    for i in range(2):
        times = [s.time_usec for s in got[i][0]]
        assert times[0] == 4000 and all(b - a == 4000 for a, b in zip(times, times[1:])), i
        assert f"vehicle {i + 1}: 1.0 s of simulated time done" in srv.text()
        assert got[i][2], f"vehicle {i + 1}: its PX4 connection stayed open after --duration"
    assert got[1][1].lon > got[0][1].lon  # vehicle 2 spawns 3 m east


# --------------------------------------------------------------------------- options


def test_pacing_no_noise_injection_and_logs(tmp_path):
    srv = Server(
        tmp_path,
        "--speed",
        "5",
        "--no-noise",
        "--inject",
        "gps:off@1",
        "--inject",
        "baro:stuck@0.5",
        "--inject",
        "motor1:off@2.5",
        "--log",
        str(tmp_path / "logs"),
        wait=False,
    )
    try:
        p = srv.connect()  # PX4 started first: it retries until we listen
        got = p.collect("HIL_SENSOR", 125, keep=("HIL_GPS",))  # 0.5 s, free-running before any actuator
        t0 = time.monotonic()
        sensors = p.lockstep(250, [0.0] * 4, armed=False)  # disarmed: no lockstep wait, the pacing rules
        wall = time.monotonic() - t0
        assert 0.15 <= wall <= 0.6, wall  # 1 s of simulated time at 5x is 0.2 s
        p.actuators(sensors[-1].time_usec, [0.0] * 4, armed=False)
        p.inbox.clear()
        t0 = time.monotonic()
        silent = p.collect("HIL_SENSOR", 250, keep=("HIL_GPS",), timeout_s=5)  # disarmed and silent: still 5x
        wall = time.monotonic() - t0
        assert 0.15 <= wall <= 0.6, wall
        # --no-noise still varies every sample by about one LSB of PX4's IMU FIFO
        zacc = [s.zacc for s in got["HIL_SENSOR"]]
        assert len(set(zacc)) > 100 and abs(sum(zacc) / len(zacc) + 9.80665) < 0.002
        # GPS off from 1 s, baro stuck from 0.5 s
        gps_times = [g.time_usec for g in got["HIL_GPS"] + silent["HIL_GPS"]]
        assert gps_times and max(gps_times) < 1_000_000
        baro = [s.abs_pressure for s in silent["HIL_SENSOR"] if s.fields_updated & BARO_BITS == BARO_BITS]
        assert len(baro) > 40 and len(set(baro)) == 1
        # motor 1 (front right) failed from 2.5 s: four equal commands lift and roll it right, nose down
        p.states.clear()
        p.lockstep(150, [0.95] * 4)
        assert len(p.states) > 100
        assert max(m.rollspeed for m in p.states) > 0.5 and min(m.pitchspeed for m in p.states) < -0.5
        p.close()
        srv.wait_log("PX4 disconnected")
    finally:
        srv.close()
    assert srv.proc.returncode == 0 and "Traceback" not in srv.text()
    logs = sorted((tmp_path / "logs").iterdir())
    tlog = [f for f in logs if f.suffix == ".tlog"]
    csv = [f for f in logs if f.name.endswith("-truth.csv")]
    assert len(tlog) == 1 and len(csv) == 1
    rows = csv[0].read_text().splitlines()
    assert rows[0].startswith("t_s,north_m") and len(rows) > 50
    kinds: dict[str, int] = {}
    mlog = mavutil.mavlink_connection(str(tlog[0]))
    while (msg := mlog.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
    assert kinds.get("HIL_SENSOR", 0) > 500 and kinds.get("HIL_ACTUATOR_CONTROLS", 0) >= 250
    assert kinds.get("COMMAND_LONG") == 1 and kinds.get("COMMAND_ACK") == 1
