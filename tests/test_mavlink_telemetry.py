"""The telemetry service, sans I/O, on a real Autopilot flown in lockstep on a real Simulation."""

from __future__ import annotations

import collections
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot_harness import fly, takeoff
from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.events import StatusText
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.mavlink import units as u
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services import telemetry as tm
from firmware_bridge.mavlink.services.telemetry import DEFAULT_RATES_HZ, TelemetryService
from sitl import Airframe
from sitl.battery import BatteryConfig
from sitl.geodesy import geodetic_to_ned
from sitl.rotation import quat_to_euler
from sitl.sensors import GpsReading

TICK_US = 4000  # the 250 Hz control tick
PEER = ("127.0.0.1", 14550)


class Node:
    """The part of a MAVLink node this service needs: drains the autopilot's events into
    the service, ticks it after every control tick and stamps what it sent with the tick
    time and the true state then."""

    def __init__(self, flight, rates_hz=None):
        self.flight = flight
        self.ap = flight.ap
        self.ctx = NodeContext(new_encoder(1), flight.ap)
        self.svc = TelemetryService(self.ctx, rates_hz)
        self.log: list[tuple[int, object, object, object]] = []  # (t_us, msg, to, truth)
        flight.sim.attach(self)

    def tick(self, t_us, readings, truth):
        out = self.ap.tick(t_us, readings, truth)
        events = self.ap.events
        while events:
            self.svc.on_event(events.popleft(), t_us)
        self.svc.tick(t_us)
        self.collect(t_us, truth)
        return out

    def collect(self, t_us, truth=None):
        box = self.ctx.outbox
        if box:
            state = truth() if truth is not None else None
            self.log.extend((t_us, m, to, state) for m, to in box)
            box.clear()

    @property
    def t_us(self) -> int:
        return self.ap.t_us

    def since(self, t_us: int, name: str | None = None):
        return [(t, m) for t, m, _, _ in self.log if t >= t_us and (name is None or m.get_type() == name)]

    def last(self, name: str):
        for _t, m, _to, truth in reversed(self.log):
            if m.get_type() == name:
                return m, truth
        raise AssertionError(f"no {name} sent")

    def count(self, start_us: int, seconds: float) -> collections.Counter:
        end = start_us + round(seconds * 1e6)
        return collections.Counter(m.get_type() for t, m, _, _ in self.log if start_us <= t < end)


def window(node: Node, seconds: float = 10.0, start_us: int | None = None) -> collections.Counter:
    """Messages sent in the next `seconds` (from start_us, default the next tick)."""
    start = node.t_us + TICK_US if start_us is None else start_us
    node.flight.run(seconds + 0.1)
    return node.count(start, seconds)


NAMES = {
    tm.HEARTBEAT: "HEARTBEAT",
    tm.SYS_STATUS: "SYS_STATUS",
    tm.EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
    tm.GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    tm.LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    tm.ATTITUDE: "ATTITUDE",
    tm.ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
    tm.GPS_RAW_INT: "GPS_RAW_INT",
    tm.HOME_POSITION: "HOME_POSITION",
    tm.BATTERY_STATUS: "BATTERY_STATUS",
    tm.VFR_HUD: "VFR_HUD",
    tm.ALTITUDE: "ALTITUDE",
    tm.HIGHRES_IMU: "HIGHRES_IMU",
    tm.AUTOPILOT_VERSION: "AUTOPILOT_VERSION",
    tm.SERVO_OUTPUT_RAW: "SERVO_OUTPUT_RAW",
    tm.ACTUATOR_OUTPUT_STATUS: "ACTUATOR_OUTPUT_STATUS",
}


@pytest.fixture(scope="module")
def idle():
    """On the ground, disarmed, with a battery; 10 s of telemetry recorded after settling."""
    f = fly(battery=BatteryConfig())
    node = Node(f)
    f.run(1.0)
    counts = window(node)
    return node, counts


# --------------------------------------------------------------------------- rates


def test_every_stream_at_its_table_rate(idle):
    node, counts = idle
    assert set(NAMES) == set(DEFAULT_RATES_HZ)
    for msg_id, rate in DEFAULT_RATES_HZ.items():
        expected = 10.0 * rate
        got = counts.get(NAMES[msg_id], 0)
        assert abs(got - expected) <= 0.02 * expected, (NAMES[msg_id], got, expected)
    # the table is PX4's normal mode where docs/qgc.md §7.1 / docs/mavsdk.md §2 need it
    assert DEFAULT_RATES_HZ[tm.GLOBAL_POSITION_INT] == 5.0 and DEFAULT_RATES_HZ[tm.ATTITUDE] == 15.0
    assert DEFAULT_RATES_HZ[tm.HOME_POSITION] == 0.5 and DEFAULT_RATES_HZ[tm.BATTERY_STATUS] == 0.5


def test_the_grid_is_exact_for_rates_that_are_not_whole_microseconds():
    s = tm._Stream(30, lambda t, f: None, tm._period(15.0))
    s.configure(s.default, 0)
    sent = []
    for t in range(0, 30_000_000, TICK_US):  # 250 Hz ticks for 30 s
        if s.due <= t:
            sent.append(t)
            s.advance(t)
    for start in (0, 1_000_000, 7_348_000, 19_996_000):
        assert sum(start <= t < start + 10_000_000 for t in sent) == 150
    # a late tick sends once and returns to the grid
    s.configure(tm._period(15.0), 0)
    s.advance(5_000_000)
    assert s.due == 5_066_666 and s.k == 76


def test_tick_builds_only_what_is_due():
    f = fly(noise=False, settle_s=0.1)
    node = Node(f)
    f.run(0.1)
    built = []
    for s in node.svc._order:
        s.build = (lambda orig: lambda t, forced: built.append(t) or orig(t, forced))(s.build)
    f.run(2.0)
    due_per_s = sum(DEFAULT_RATES_HZ.values())  # about 95 messages a second over 250 ticks
    assert 2 * due_per_s - 5 <= len(built) <= 2 * due_per_s + 5


# --------------------------------------------------------------------------- heartbeat


def test_heartbeat_fields_and_the_immediate_heartbeat_on_arming():
    f = fly()
    node = Node(f)
    f.run(1.5)
    hb, _ = node.last("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (2, 12, 3)
    assert hb.base_mode == 1 | 4 | 8 | 16  # CUSTOM_MODE | AUTO | GUIDED | STABILIZE, as PX4 in Hold
    assert hb.custom_mode == Mode.AUTO_LOITER.custom_mode == 0x03040000
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    f.run(0.55)  # away from the 1 Hz grid
    t_arm = node.t_us
    assert f.ap.arm().ok
    f.run(0.004)
    hbs = node.since(t_arm + 1, "HEARTBEAT")
    assert hbs and hbs[0][0] <= t_arm + TICK_US
    hb = hbs[0][1]
    assert hb.base_mode & 128 and hb.system_status == mavlink.MAV_STATE_ACTIVE
    t_mode = node.t_us
    assert f.ap.takeoff(f.sim.environment.home.alt_m + 2.5).ok
    f.run(0.008)
    modes = [m.custom_mode for t, m in node.since(t_mode + 1, "HEARTBEAT")]
    assert Mode.AUTO_TAKEOFF.custom_mode in modes
    hb, _ = node.last("HEARTBEAT")
    assert hb.base_mode == 1 | 4 | 8 | 16 | 128


@pytest.mark.parametrize(
    "mode, flags",
    [
        (Mode.MANUAL, 64 | 16),
        (Mode.STABILIZED, 64 | 16),
        (Mode.ALTCTL, 64 | 16),
        (Mode.POSCTL, 64 | 16),
        (Mode.ACRO, 64),
        (Mode.ORBIT, 16),
        (Mode.OFFBOARD, 0),
        (Mode.AUTO_MISSION, 4 | 8 | 16),
        (Mode.AUTO_RTL, 4 | 8 | 16),
        (Mode.AUTO_LAND, 4 | 8 | 16),
        (Mode.AUTO_TAKEOFF, 4 | 8 | 16),
    ],
)
def test_base_mode_flags_per_mode_as_px4(mode, flags):
    ap = Autopilot(Airframe.load("x500"))
    svc = TelemetryService(NodeContext(new_encoder(1), ap))
    ap.mode = mode
    hb = svc.messages.heartbeat(0, True)
    assert hb.base_mode == 1 | flags and hb.custom_mode == mode.custom_mode
    ap.terminated = True
    hb = svc.messages.heartbeat(0, True)
    assert hb.base_mode == 1 and hb.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION


def test_gcs_heartbeat_keeps_the_data_link():
    f = fly(noise=False, settle_s=0.5)
    node = Node(f)
    gcs = new_encoder(255, 190)
    hb = gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 192, 0, 4)
    hb = mavlink.MAVLink(None).decode(bytearray(hb.pack(gcs)))  # as the node hands it over
    node.svc.handlers["HEARTBEAT"](hb, PEER, node.t_us)
    assert f.ap.health.gcs_seen_us == f.ap.t_us


# --------------------------------------------------------------------------- set interval, request


def test_set_message_interval_changes_a_rate_and_minus_one_stops_it():
    f = fly(noise=False)
    node = Node(f)
    svc = node.svc

    def set_interval(msg_id, interval_us):
        t = node.t_us  # the new schedule starts at the next tick: counted from just after this one
        return svc.set_interval(msg_id, interval_us, PEER, t), t + 1

    result, t = set_interval(tm.ATTITUDE, 20_000)
    assert result == tm.ACCEPTED and svc.message_interval_us(tm.ATTITUDE) == 20_000
    assert window(node, start_us=t)["ATTITUDE"] == 500
    assert set_interval(tm.HIGHRES_IMU, 1e6 / 200)[0] == tm.ACCEPTED  # MAVSDK set_rate_imu(200)
    result, t = set_interval(tm.ATTITUDE, -1)
    assert result == tm.ACCEPTED and svc.message_interval_us(tm.ATTITUDE) == -1
    c = window(node, start_us=t)
    assert c["ATTITUDE"] == 0 and abs(c["HIGHRES_IMU"] - 2000) <= 40
    result, t = set_interval(tm.ATTITUDE, 0)  # back to the default
    assert result == tm.ACCEPTED and window(node, start_us=t)["ATTITUDE"] == 150
    result, t = set_interval(tm.GPS_RAW_INT, 1e6 / 20)
    assert result == tm.ACCEPTED
    assert abs(window(node, 5.0, start_us=t)["GPS_RAW_INT"] - 50) <= 1  # one per GPS fix (10 Hz), as PX4
    assert svc.set_interval(tm.HEARTBEAT, 100_000, PEER, node.t_us) == tm.FAILED  # as PX4
    assert svc.set_interval(12345, 100_000, PEER, node.t_us) == tm.UNSUPPORTED
    assert svc.set_interval(tm.STATUSTEXT, 100_000, PEER, node.t_us) == tm.UNSUPPORTED


def test_request_message_sends_exactly_one():
    f = fly(noise=False)
    node = Node(f)
    f.run(0.5)
    svc = node.svc
    svc.set_interval(tm.ATTITUDE, -1, PEER, node.t_us)  # a stopped stream can still be requested
    node.collect(node.t_us)
    for msg_id, name in (
        (tm.AUTOPILOT_VERSION, "AUTOPILOT_VERSION"),
        (tm.HOME_POSITION, "HOME_POSITION"),
        (tm.ATTITUDE, "ATTITUDE"),
        (tm.GPS_RAW_INT, "GPS_RAW_INT"),
        (tm.EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE"),
    ):
        assert svc.request_message(msg_id, PEER, node.t_us, (0.0,) * 6) == tm.ACCEPTED
        box = node.ctx.outbox
        assert [(m.get_type(), to) for m, to in box] == [(name, PEER)]
        box.clear()
    assert svc.request_message(435, PEER, node.t_us, ()) == tm.UNSUPPORTED  # AVAILABLE_MODES
    assert svc.request_message(280, PEER, node.t_us, ()) == tm.UNSUPPORTED  # GIMBAL_MANAGER_INFORMATION
    assert not node.ctx.outbox
    # param7 = 2: broadcast; a 7-tuple (param1 first) is accepted as well
    assert svc.request_message(tm.HOME_POSITION, PEER, node.t_us, (242, 0, 0, 0, 0, 0, 2)) == tm.ACCEPTED
    assert [to for m, to in node.ctx.outbox] == [None]
    node.ctx.outbox.clear()
    # MESSAGE_INTERVAL answers with the interval of param2's message
    assert svc.request_message(tm.MESSAGE_INTERVAL, PEER, node.t_us, (tm.GLOBAL_POSITION_INT,)) == tm.ACCEPTED
    ((mi, _),) = node.ctx.outbox
    assert (mi.message_id, mi.interval_us) == (tm.GLOBAL_POSITION_INT, 200_000)
    node.ctx.outbox.clear()
    # PROTOCOL_VERSION (300), which pymavlink lacks, goes out as a valid MAVLink 2 frame
    assert svc.request_message(tm.PROTOCOL_VERSION, PEER, node.t_us, ()) == tm.ACCEPTED
    ((pv, _),) = node.ctx.outbox
    frame = pv.pack(node.ctx.mav)
    assert frame[0] == 0xFD and int.from_bytes(frame[7:10], "little") == 300
    assert int.from_bytes(frame[10:12], "little") == 200
    node.ctx.outbox.clear()


def test_request_before_there_is_anything_to_send_is_denied():
    ap = Autopilot(Airframe.load("x500"))
    svc = TelemetryService(NodeContext(new_encoder(1), ap))
    for msg_id in (tm.HOME_POSITION, tm.GPS_RAW_INT, tm.GLOBAL_POSITION_INT, tm.BATTERY_STATUS):
        assert svc.request_message(msg_id, PEER, 0, ()) == tm.DENIED
    assert svc.request_message(tm.AUTOPILOT_VERSION, PEER, 0, ()) == tm.ACCEPTED


def test_autopilot_version():
    ap = Autopilot(Airframe.load("x500"))
    av = TelemetryService(NodeContext(new_encoder(7), ap, sysid=7)).autopilot_version()
    need = (
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    )
    assert av.capabilities & need == need
    assert not av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP  # not implemented here
    v = av.flight_sw_version
    assert (v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF) == (1, 15, 0)
    assert v >= (1 << 24 | 4 << 16 | 1 << 8)  # QGC: PX4 1.4.1 and above
    assert av.uid & 0xFF == 7 and av.vendor_id and av.product_id
    av.pack(new_encoder(7))


# --------------------------------------------------------------------------- values


@pytest.fixture(scope="module")
def flying():
    f = fly(battery=BatteryConfig())
    node = Node(f)
    takeoff(f, 5.0)
    assert f.ap.goto(*f.geodetic(8.0, 4.0, 5.0)).ok
    f.run(3.0)  # moving
    return node


def test_global_position_int_matches_the_truth(flying):
    node = flying
    home = node.flight.sim.environment.home
    checked = 0
    for t, m, _, truth in node.log[-2000:]:
        if m.get_type() != "GLOBAL_POSITION_INT":
            continue
        n, e, d = geodetic_to_ned(home, u.from_deg_e7(m.lat), u.from_deg_e7(m.lon), u.from_mm(m.alt))
        tn, te, td = truth.position_ned
        assert math.hypot(n - tn, e - te) < 0.5 and abs(d - td) < 0.5
        assert abs(u.from_mm(m.relative_alt) - (node.ap.nav.home_ned[2] - td)) < 0.5
        for v, tv in zip((m.vx, m.vy, m.vz), truth.velocity_ned):
            assert abs(u.from_cm_s(v) - tv) < 0.3
        yaw = quat_to_euler(truth.quaternion)[2] % (2 * math.pi)
        err = (u.from_heading_cdeg(m.hdg) - yaw + math.pi) % (2 * math.pi) - math.pi
        assert abs(err) < math.radians(3)
        assert m.time_boot_ms == t // 1000
        checked += 1
    assert checked > 10
    speeds = [math.hypot(m.vx, m.vy) for t, m, _, _ in node.log[-2000:] if m.get_type() == "GLOBAL_POSITION_INT"]
    assert max(speeds) > 100  # it was moving (> 1 m/s)


def test_attitude_and_local_position_match_the_truth(flying):
    node = flying
    att, truth = node.last("ATTITUDE")
    for got, want in zip((att.roll, att.pitch, att.yaw), quat_to_euler(truth.quaternion)):
        assert abs((got - want + math.pi) % (2 * math.pi) - math.pi) < math.radians(2)
    for got, want in zip((att.rollspeed, att.pitchspeed, att.yawspeed), truth.rate_frd):
        assert abs(got - want) < 0.05
    aq, truth = node.last("ATTITUDE_QUATERNION")
    q = (aq.q1, aq.q2, aq.q3, aq.q4)
    assert abs(sum(a * b for a, b in zip(q, truth.quaternion))) > math.cos(math.radians(1))
    lp, truth = node.last("LOCAL_POSITION_NED")
    assert math.dist((lp.x, lp.y, lp.z), truth.position_ned) < 0.5
    hud, truth = node.last("VFR_HUD")
    assert abs(hud.alt - (node.flight.sim.environment.home.alt_m - truth.position_ned[2])) < 0.5
    assert abs(hud.climb + truth.velocity_ned[2]) < 0.3 and 0 < hud.throttle <= 100
    alt, truth = node.last("ALTITUDE")
    assert abs(alt.altitude_relative - (node.ap.nav.home_ned[2] - truth.position_ned[2])) < 0.5
    es, _ = node.last("EXTENDED_SYS_STATE")
    assert (es.vtol_state, es.landed_state) == (0, mavlink.MAV_LANDED_STATE_IN_AIR)


def test_battery_matches_the_simulated_pack(flying):
    node = flying
    pack = node.flight.sim.vehicle.battery
    bs, _ = node.last("BATTERY_STATUS")
    cells = [v for v in bs.voltages if v != u.UINT16_UNKNOWN]
    assert len(cells) == 4 and max(cells) - min(cells) == 0
    assert abs(sum(cells) / 1000 - pack.voltage_v) < 0.05
    assert abs(u.from_ca(bs.current_battery) - pack.current_a) < 1.0 and pack.current_a > 5
    # BATTERY_STATUS goes out at 0.5 Hz: the pack has drawn more since this one was sent
    sent_us = next(t for t, m, _, _ in reversed(node.log) if m is bs)
    age_s = (node.flight.sim.t_us - sent_us) * 1e-6
    assert abs(bs.current_consumed - (pack.consumed_mah - pack.current_a * age_s / 3.6)) < 5
    assert abs(bs.battery_remaining - 100 * node.ap.battery.remaining) <= 1
    assert (bs.type, bs.battery_function, bs.charge_state) == (1, 1, mavlink.MAV_BATTERY_CHARGE_STATE_OK)
    ss, _ = node.last("SYS_STATUS")
    assert abs(u.from_mv(ss.voltage_battery) - pack.voltage_v) < 0.05
    assert ss.battery_remaining == math.ceil(100 * node.ap.battery.remaining - 1e-9)
    assert ss.onboard_control_sensors_health & tm.BATTERY


def test_no_battery_no_battery_status():
    f = fly(noise=False, settle_s=0.5)
    node = Node(f)
    f.run(3.0)
    assert not node.since(0, "BATTERY_STATUS")
    ss, _ = node.last("SYS_STATUS")
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (65535, -1, -1)
    assert not ss.onboard_control_sensors_present & tm.BATTERY


def test_gps_raw_int_and_home_position(idle):
    node, _ = idle
    g = node.ap.reading(GpsReading)
    raw, _ = node.last("GPS_RAW_INT")
    assert raw.fix_type == 3 and raw.satellites_visible == g.satellites
    assert abs(u.from_deg_e7(raw.lat) - g.lat_deg) < 1e-6 and abs(u.from_mm(raw.alt) - g.alt_m) < 0.2
    assert (raw.eph, raw.epv) == (u.cm(g.eph_m), u.cm(g.epv_m))
    home, _ = node.last("HOME_POSITION")
    lat, lon, alt = node.ap.home_geodetic
    assert (home.latitude, home.longitude, home.altitude) == (u.deg_e7(lat), u.deg_e7(lon), u.mm(alt))
    assert (home.x, home.y, home.z) == pytest.approx(node.ap.nav.home_ned)


def test_highres_imu(idle):
    node, _ = idle
    imu, _ = node.last("HIGHRES_IMU")
    assert imu.fields_updated & 0b111111 == 0b111111
    assert abs(imu.zacc + 9.80665) < 0.3 and 950 < imu.abs_pressure < 960  # hPa at 488 m
    assert 0.1 < math.hypot(imu.xmag, imu.ymag, imu.zmag) < 0.7  # gauss


# --------------------------------------------------------------------------- health


def test_sys_status_health_all_ok_and_the_gps_bit_clears_when_gps_fails():
    f = fly()
    node = Node(f)
    f.run(2.0)
    ss, _ = node.last("SYS_STATUS")
    ready = tm.GYRO | tm.ACCEL | tm.MAG | tm.BARO | tm.GPS | tm.AHRS | tm.MOTORS | tm.PREARM
    for field in (
        "onboard_control_sensors_present",
        "onboard_control_sensors_enabled",
        "onboard_control_sensors_health",
    ):
        assert getattr(ss, field) & ready == ready, field
    f.sim.sensors.set_fault("gps", "off")
    t_fault = node.t_us
    f.run(3.0)
    ss, _ = node.last("SYS_STATUS")
    assert not ss.onboard_control_sensors_health & tm.GPS
    assert ss.onboard_control_sensors_present & tm.GPS and ss.onboard_control_sensors_enabled & tm.GPS
    assert ss.onboard_control_sensors_health & tm.GYRO
    assert not [t for t, m in node.since(t_fault + 1_500_000, "GPS_RAW_INT")]  # GPS_RAW_INT stops
    f.sim.sensors.set_fault("gps", None)
    f.run(3.0)
    ss, _ = node.last("SYS_STATUS")
    assert ss.onboard_control_sensors_health & tm.GPS


def test_a_failed_magnetometer_clears_its_bit():
    f = fly(noise=False)
    node = Node(f)
    f.sim.sensors.set_fault("mag", "off")
    f.run(2.0)
    ss, _ = node.last("SYS_STATUS")
    assert not ss.onboard_control_sensors_health & tm.MAG and ss.onboard_control_sensors_health & tm.BARO


# --------------------------------------------------------------------------- statustext


def _decode(frames: list[bytes]):
    parser = mavlink.MAVLink(None)
    return [parser.decode(bytearray(b)) for b in frames]


def test_statustext_chunking():
    ap = Autopilot(Airframe.load("x500"))
    ctx = NodeContext(new_encoder(1), ap)
    svc = TelemetryService(ctx)
    svc.on_event(StatusText(4, "short"), 0)
    long_text = "".join(chr(ord("a") + i % 26) for i in range(120))
    svc.on_event(StatusText(2, long_text), 0)
    exact = "x" * 100
    svc.on_event(StatusText(6, exact), 0)
    msgs = _decode([m.pack(ctx.mav) for m, _ in ctx.outbox])
    assert [(m.severity, m.text, m.id, m.chunk_seq) for m in msgs[:1]] == [(4, "short", 0, 0)]
    chunks = msgs[1:4]
    assert [m.chunk_seq for m in chunks] == [0, 1, 2] and len({m.id for m in chunks}) == 1 and chunks[0].id
    assert "".join(m.text for m in chunks) == long_text and all(m.severity == 2 for m in chunks)
    tail = msgs[4:]
    assert [len(m.text) for m in tail] == [50, 50, 0] and tail[0].id != chunks[0].id
    assert "".join(m.text for m in tail) == exact


def test_statustext_for_every_autopilot_event():
    f = fly(noise=False)
    node = Node(f)
    f.run(0.1)
    f.ap.arm()
    f.run(0.1)
    texts = [m.text for t, m in node.since(0, "STATUSTEXT")]
    assert "Armed by external command" in texts


# --------------------------------------------------------------------------- packing


def test_every_message_packs_and_decodes(flying):
    node = flying
    svc = node.svc
    svc.on_event(StatusText(3, "y" * 77), node.t_us)
    svc.request_message(tm.AUTOPILOT_VERSION, PEER, node.t_us, ())
    svc.request_message(tm.MESSAGE_INTERVAL, PEER, node.t_us, (33,))
    svc.request_message(tm.ACTUATOR_OUTPUT_STATUS, PEER, node.t_us, ())
    node.collect(node.t_us)
    seen = set()
    parser = mavlink.MAVLink(None)
    mav = node.ctx.mav
    for _t, m, _to, _ in node.log:
        frame = m.pack(mav)
        back = parser.decode(bytearray(frame))
        assert back.get_type() == m.get_type()
        seen.add(m.get_type())
    assert seen >= set(NAMES.values()) | {"STATUSTEXT", "MESSAGE_INTERVAL"}


def test_units_round_trip_and_clamp():
    assert u.deg_e7(47.397742) == 473977420 and u.from_deg_e7(473977420) == pytest.approx(47.397742)
    assert u.mm(488.0) == 488000 and u.cm_s(-1.234) == -123 and u.cm_s(1e9) == 32767
    assert u.heading_cdeg(-0.01) == 36000 - 57 and u.heading_cdeg(math.nan) == 65535
    assert u.cdeg(math.pi / 2) == 9000 and u.from_cdeg(9000) == pytest.approx(math.pi / 2)
    assert u.mv(16.8) == 16800 and u.mv(math.nan) == 65535 and u.from_mv(65535) != u.from_mv(65535)
    assert u.ca(15.6) == 1560 and u.ca(math.nan) == -1 and u.mah(math.nan) == -1
    assert u.percent(0.004) == 0 and u.percent_ceil(0.004) == 1 and u.percent_ceil(0.5) == 50
    assert u.percent(math.nan) == -1 and u.percent(1.7) == 100
    assert u.cm(0.8) == 80 and u.cm(1e6) == 65534 and u.cm(math.nan) == 65535
    assert u.hpa(95598.0) == pytest.approx(955.98) and u.gauss(5e-5) == pytest.approx(0.5)
    assert u.time_boot_ms(22_999_999) == 22999
