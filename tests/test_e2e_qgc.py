"""End to end as QGroundControl: a scripted ground station replays QGC's connection sequence
and flight operations (docs/qgc.md §11) against a real `sitl run` subprocess over UDP.

Raw pymavlink on a plain socket, MAVLink 2 from 255/190, HEARTBEAT at 1 Hz, and QGC's own
timeouts as hard limits (wall-clock: QGC's timers are wall time; the vehicle runs at 4x, so
its 1 Hz streams arrive at 4 Hz and its flight takes a quarter of the time). The tests run
in file order against one vehicle: connect, then edits and flights. Every wait is bounded.
"""

from __future__ import annotations

import struct
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fake_qgc import (
    HOLD,
    IN_AIR,
    LAND,
    LANDING,
    MISSION,
    NAN,
    ON_GROUND,
    POSITION,
    PROTOCOL_VERSION_ID,
    PX4_MODES,
    RETURN,
    TAKEOFF,
    TAKING_OFF,
    Gcs,
    distance_m,
    int32_as_float,
    is_,
    offset_deg,
    param_decoded,
    param_raw,
    running_vehicle,
)

M = mavlink
ACK_TIMEOUT_S = 1.2  # QGC 5.1 command ack timeout (4.4/5.0: 3 s)
ARMED_WITHIN_S = 1.5  # start-mission / start-takeoff check of the armed bit
MODE_WITHIN_S = 1.3  # _setFlightModeAndValidate, per try
COMM_LOST_S = 3.5  # QGC declares comm lost after this long without a vehicle heartbeat
PARAM_FIRST_S, PARAM_GAP_S, PARAM_READ_S, PARAM_READ_TRIES = 5.0, 3.0, 1.0, 5
PARAM_SET_ECHO_S = 1.0
MISSION_COUNT_S, MISSION_ITEM_S, MISSION_REQUEST_S = 1.5, 0.25, 1.5
FLIGHT_S = 60.0  # bound on physical progress (climb, transit, landing), wall seconds
HOME = (47.397742, 8.545594, 488.0)  # PX4's default home, which `sitl run` uses

# docs/qgc.md §12: the minimal PX4 parameter set that keeps QGC quiet (name, type I/F)
APPENDIX = """
SYS_AUTOSTART I  SYS_AUTOCONFIG I  MAV_SYS_ID I  MAV_TYPE I  SYS_HITL I  SYS_HAS_MAG I  SYS_HAS_GPS I
SYS_HAS_BARO I  CAL_GYRO0_ID I  CAL_ACC0_ID I  CAL_MAG0_ID I  CAL_MAG1_ID I  CAL_MAG2_ID I  CAL_MAG0_ROT I
CAL_MAG1_ROT I  CAL_MAG2_ROT I  SENS_BOARD_ROT I  SENS_DPRES_OFF F  COM_RC_IN_MODE I  RC_MAP_ROLL I
RC_MAP_PITCH I  RC_MAP_THROTTLE I  RC_MAP_YAW I  RC_MAP_FLAPS I  RC_MAP_AUX1 I  RC_MAP_AUX2 I  RC_MAP_FLTMODE I
COM_FLTMODE1 I  COM_FLTMODE2 I  COM_FLTMODE3 I  COM_FLTMODE4 I  COM_FLTMODE5 I  COM_FLTMODE6 I
BAT1_SOURCE I  BAT1_N_CELLS I  BAT1_V_CHARGED F  BAT1_V_EMPTY F  BAT1_V_LOAD_DROP F  BAT1_V_DIV F
BAT1_A_PER_V F  BAT_LOW_THR F  BAT_CRIT_THR F  BAT_EMERGEN_THR F  COM_LOW_BAT_ACT I  COM_RC_LOSS_T F
NAV_RCL_ACT I  NAV_DLL_ACT I  COM_DL_LOSS_T I  COM_DISARM_LAND F  RTL_RETURN_ALT F  RTL_DESCEND_ALT F
RTL_LAND_DELAY F  GF_ACTION I  GF_MAX_HOR_DIST F  GF_MAX_VER_DIST F  CP_DIST F  MPC_LAND_SPEED F
MPC_XY_VEL_MAX F  MPC_XY_CRUISE F  MIS_TAKEOFF_ALT F  NAV_ACC_RAD F  MPC_XY_VEL_ALL F  MPC_Z_VEL_ALL F
COM_OBS_AVOID I  SDLOG_MODE I
"""
APPENDIX_TYPES = {
    name: {"I": M.MAV_PARAM_TYPE_INT32, "F": M.MAV_PARAM_TYPE_REAL32}[t]
    for name, t in zip(APPENDIX.split()[::2], APPENDIX.split()[1::2])
}

pytestmark = pytest.mark.timeout(120)


vehicle = pytest.fixture(scope="module", name="vehicle")(running_vehicle)


@pytest.fixture(scope="module")
def gcs(vehicle):
    g = Gcs(vehicle.gcs_sock)
    g.state = {}  # facts learned by earlier steps (param list, capabilities, ...)
    yield g
    g.close()


def ack_ok(ack, result=M.MAV_RESULT_ACCEPTED):
    assert ack.result == result, f"COMMAND_ACK({ack.command}) result {ack.result}, expected {result}"
    assert (ack.target_system, ack.target_component) == (255, 190), "ACK not addressed to the GCS"


class Joystick:
    """QGC's virtual joystick: MANUAL_CONTROL to the vehicle at a steady rate. QGC sends 25 Hz to
    a real-time vehicle; against 4x time that is 100 Hz wall (25 Hz of simulated time)."""

    def __init__(self, gcs: Gcs, rate_hz: float = 100.0):
        self.gcs, self.period = gcs, 1.0 / rate_hz
        self.x = self.y = self.r = 0
        self.z = 500
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="joystick")
        self.sent = 0

    def _run(self):
        while not self._stop.is_set():
            self.gcs.send(self.gcs.mav.manual_control_encode(self.gcs.V, self.x, self.y, self.z, self.r, 0))
            self.sent += 1
            self._stop.wait(self.period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2)


def wait_landed_disarmed(gcs: Gcs, timeout: float = FLIGHT_S) -> None:
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND, timeout, "landed_state ON_GROUND")
    try:
        gcs.wait_until(lambda: not gcs.armed(), 3.0, "auto-disarm after landing")
    except AssertionError:  # auto-disarm is optional for QGC: disarm as the user would
        ack_ok(gcs.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0))
        gcs.wait_until(lambda: not gcs.armed(), ARMED_WITHIN_S, "armed bit cleared")


def arm(gcs: Gcs) -> float:
    """QGC's arm after takeoff / start mission: ACK ACCEPTED, then the heartbeat's armed bit
    within 1.5 s. Returns the seconds to the armed bit."""
    t0 = time.monotonic()
    since = gcs.mark()
    ack_ok(gcs.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    gcs.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
        ARMED_WITHIN_S,
        since,
        "heartbeat with the armed bit",
    )
    return time.monotonic() - t0


def landed_states(gcs: Gcs, since: int) -> list[int]:
    """The sequence of distinct EXTENDED_SYS_STATE.landed_state values since `since`."""
    out: list[int] = []
    for m in gcs.collect(since):
        if m.get_type() == "EXTENDED_SYS_STATE" and (not out or out[-1] != m.landed_state):
            out.append(m.landed_state)
    return out


def settle(gcs: Gcs, seconds: float) -> None:
    time.sleep(seconds)


# ---------------------------------------------------------------------------------- 11.1 connect


def test_connect_sequence(vehicle, gcs):
    """docs/qgc.md §11.1, steps 0-11, with both profiles' requests (4.4/5.0 PROTOCOL_VERSION and 5.1
    _HASH_CHECK): every step within QGC's hard timeout and with the values QGC checks."""
    timings: dict[str, float] = {}
    # 0: the vehicle heartbeat (QGC creates the Vehicle from it)
    gcs.wait_vehicle(timeout=15.0)  # process start-up (Python imports) is not QGC's to time
    hb = gcs.heartbeat()
    timings["first heartbeat after launch"] = time.monotonic() - vehicle.started
    first_rx, hb_rx = gcs.msgs[0][0], next(t for t, m in gcs.msgs if m.get_type() == "HEARTBEAT")
    assert hb_rx - first_rx < 1.0, "first heartbeat more than 1 s after the vehicle's first datagram"
    assert hb.get_srcComponent() == 1 and hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode in PX4_MODES and hb.custom_mode & 0xFFFF == 0, hex(hb.custom_mode)
    assert gcs.v1_frames == 0 and hb.get_msgbuf()[0] == 0xFD, "MAVLink 2 from the first heartbeat on"
    V = gcs.V
    assert 1 <= V < 255
    t_connect = time.monotonic()
    # 1: the GCS heartbeat goes out every second from now on (thread); send one at once
    gcs.send_heartbeat()

    # 2: AUTOPILOT_VERSION
    t = time.monotonic()
    ack, av = gcs.request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    timings["AUTOPILOT_VERSION"] = time.monotonic() - t
    ack_ok(ack)
    caps = av.capabilities
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
    ):
        assert caps & bit, f"capability {bit} missing from {caps:#x}"
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_TERRAIN, "TERRAIN must not be claimed"
    assert av.flight_sw_version >> 8 >= 0x010401, f"flight_sw_version {av.flight_sw_version:#x} < 1.4.1"
    assert av.flight_sw_version & 0xFF != M.FIRMWARE_VERSION_TYPE_OFFICIAL
    gcs.state["fence"] = bool(caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE)
    gcs.state["rally"] = bool(caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

    # 2b (4.4/5.0): PROTOCOL_VERSION, or QGC falls back to MAVLink 1
    t = time.monotonic()
    ack, pv = gcs.request_message(PROTOCOL_VERSION_ID)
    timings["PROTOCOL_VERSION"] = time.monotonic() - t
    ack_ok(ack)
    assert pv.max_version >= 200 and pv.min_version <= 200 <= pv.max_version, vars(pv)

    # 3: standard modes (UNSUPPORTED recommended; ACCEPTED needs the whole list)
    ack = gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE, 435, 1, tries=3)
    assert ack.result in (M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_ACCEPTED), ack
    assert ack.result == M.MAV_RESULT_UNSUPPORTED, "AVAILABLE_MODES accepted: this pymavlink cannot check it"
    # 4 / 4b: component metadata, then component information
    ack = gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE, 397, tries=3)
    assert ack.result in (M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_FAILED), (
        "COMPONENT_METADATA accepted: would need an FTP download"
    )
    ack = gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE, 395, tries=3)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED

    # 5 (5.1): _HASH_CHECK read, 1 s wait; silence or a UINT32 PARAM_VALUE both pass
    since = gcs.mark()
    gcs.send(gcs.mav.param_request_read_encode(V, 1, b"_HASH_CHECK", -1))
    time.sleep(1.0)
    for m in gcs.collect(since):
        if m.get_type() == "PARAM_VALUE" and m.param_id == "_HASH_CHECK":
            assert m.param_type == M.MAV_PARAM_TYPE_UINT32

    # 6: the parameter list, to component 0
    t = time.monotonic()
    since = gcs.mark()
    gcs.send(gcs.mav.param_request_list_encode(V, 0))
    params: dict[int, object] = {}
    count = None
    first = True
    last_t = time.monotonic()
    while count is None or len(params) < count:
        try:
            m, t_rx, since = gcs.wait_t(
                lambda m: m.get_type() == "PARAM_VALUE" and m.param_id != "_HASH_CHECK" and m.param_index != 65535,
                PARAM_FIRST_S if first else PARAM_GAP_S,
                since,
                "first PARAM_VALUE" if first else "next PARAM_VALUE",
            )
        except AssertionError:
            if first:
                raise
            break  # QGC's 3 s timer: re-read what is missing (6b)
        if first:
            timings["first PARAM_VALUE"] = t_rx - t
            first = False
        assert m.get_srcComponent() == 1
        assert count is None or m.param_count == count, "param_count changed during the download"
        count = m.param_count
        assert 0 <= m.param_index < count
        assert m.param_type in (M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_REAL32), (m.param_id, m.param_type)
        assert m.param_index not in params or params[m.param_index].param_id == m.param_id, "index not stable"
        params.setdefault(m.param_index, m)
        assert t_rx - last_t <= PARAM_GAP_S
        last_t = t_rx
    timings["parameter list"] = time.monotonic() - t
    # 6b: missing indices by index, 1 s each, up to 5 tries
    rereads = 0
    for i in sorted(set(range(count)) - set(params)):
        for _ in range(PARAM_READ_TRIES):
            rereads += 1
            since = gcs.mark()
            gcs.send(gcs.mav.param_request_read_encode(V, 1, b"", i))
            try:
                params[i] = gcs.wait(is_("PARAM_VALUE", param_index=i), PARAM_READ_S, since)
                break
            except AssertionError:
                continue
        assert i in params, f"parameter index {i} never arrived"
    timings["parameter re-reads"] = rereads
    # by-index reads (QGC's recovery path) answer with the list's numbering
    for i in sorted({0, count - 1, count // 2, count // 3, 2 * count // 3}):
        since = gcs.mark()
        gcs.send(gcs.mav.param_request_read_encode(V, 1, b"", i))
        m = gcs.wait(is_("PARAM_VALUE", param_index=i), PARAM_READ_S, since, f"PARAM_VALUE index {i}")
        assert (m.param_id, m.param_count, param_raw(m)) == (params[i].param_id, count, param_raw(params[i]))
    names = {m.param_id: m for m in params.values()}
    assert len(names) == count, "duplicate parameter names"
    gcs.state["params"] = names
    # 6c: the values QGC's setup checks read (INT32 decoded byte-wise)
    value = {n: param_decoded(m) for n, m in names.items()}
    assert value["SYS_AUTOSTART"] != 0 and value["SYS_AUTOSTART"] < 1_000_000, "INT32 sent as float?"
    assert value["CAL_GYRO0_ID"] != 0 and value["CAL_ACC0_ID"] != 0
    assert value["CAL_MAG0_ID"] != 0 or value.get("SYS_HAS_MAG") == 0
    assert value["COM_RC_IN_MODE"] == 1
    assert value["SYS_HITL"] == 0, "QGC would pop up 'HITL simulation is enabled'"
    assert value["BAT1_SOURCE"] == -1 or all(value[n] != 0 for n in ("BAT1_V_CHARGED", "BAT1_V_EMPTY", "BAT1_N_CELLS"))
    missing = sorted(set(APPENDIX_TYPES) - set(names))
    assert not missing, f"QGC would report missing parameters: {missing}"
    wrong = {n: names[n].param_type for n, t in APPENDIX_TYPES.items() if names[n].param_type != t}
    assert not wrong, f"parameter types differ from QGC's PX4 metadata: {wrong}"
    # 6d: SYSTEM_TIME a few times (the vehicle may ignore it, must not choke)
    for _ in range(3):
        gcs.send(gcs.mav.system_time_encode(int(time.time() * 1e6), 0))

    # 7-9: mission, fence (FENCE bit), rally (RALLY bit) download
    for mt in [0] + [1] * gcs.state["fence"] + [2] * gcs.state["rally"]:
        t = time.monotonic()
        items = download(gcs, mt)
        timings[f"download type {mt}"] = time.monotonic() - t
        gcs.state[f"downloaded {mt}"] = items
    timings["initialConnectComplete"] = time.monotonic() - t_connect

    # 10: the gimbal probe, once per vehicle heartbeat, 6 times
    for _ in range(6):
        gcs.wait(is_("HEARTBEAT"), COMM_LOST_S)
        ack = gcs.command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION)
        assert ack.result in (M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED)

    # 11: telemetry QGC consumes (docs/qgc.md §7.1), within 2 s; HOME_POSITION within 5 s
    since = gcs.mark()
    wanted = {
        "GLOBAL_POSITION_INT": lambda m: m.lat != 0 and m.lon != 0,
        "ATTITUDE_QUATERNION": lambda m: True,
        "VFR_HUD": lambda m: True,
        "SYS_STATUS": lambda m: True,
        "BATTERY_STATUS": lambda m: True,
        "GPS_RAW_INT": lambda m: m.fix_type >= 3,
        "EXTENDED_SYS_STATE": lambda m: m.landed_state == ON_GROUND,
    }
    for kind, check in wanted.items():
        gcs.wait(lambda m, k=kind, c=check: m.get_type() == k and c(m), 2.0, since, kind)
    home = gcs.wait(is_("HOME_POSITION"), 5.0, since)
    gpi = gcs.position()
    assert abs(gpi.lat / 1e7 - HOME[0]) < 1e-4 and abs(gpi.lon / 1e7 - HOME[1]) < 1e-4, gpi
    assert abs(gpi.alt / 1000 - HOME[2]) < 3.0 and abs(gpi.relative_alt / 1000) < 1.0, gpi
    assert abs(home.latitude / 1e7 - HOME[0]) < 1e-4 and abs(home.altitude / 1000 - HOME[2]) < 3.0, home
    # altitude consistency: GLOBAL_POSITION_INT.alt and HOME_POSITION.altitude in one AMSL frame
    assert abs((gpi.alt - home.altitude) - gpi.relative_alt) < 500, (gpi, home)
    ss = gcs.last["SYS_STATUS"]
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    assert ss.onboard_control_sensors_present & prearm and ss.onboard_control_sensors_health & prearm, (
        "QGC would show 'Not Ready'"
    )
    for bit in (
        M.MAV_SYS_STATUS_SENSOR_3D_GYRO,
        M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
        M.MAV_SYS_STATUS_SENSOR_3D_MAG,
        M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
        M.MAV_SYS_STATUS_SENSOR_GPS,
    ):
        assert ss.onboard_control_sensors_health & bit, f"sensor {bit:#x} unhealthy"
    bat = gcs.last["BATTERY_STATUS"]
    volts = sum(v for v in bat.voltages if v != 65535) / 1000
    assert 10.0 < volts < 26.0 and 0 <= bat.battery_remaining <= 100, bat
    assert gcs.v1_frames == 0, "MAVLink 1 frames from the vehicle"
    assert not gcs.foreign, gcs.foreign[:5]
    # a healthy vehicle coming up: no text QGC would pop up as critical (severity <= ERROR)
    critical = [m.text for m in gcs.collect(0) if m.get_type() == "STATUSTEXT" and m.severity <= M.MAV_SEVERITY_ERROR]
    assert not critical, f"critical STATUSTEXT at start-up: {critical}"
    gcs.state["home"] = home
    print("connect timings (s):", {k: round(v, 3) for k, v in timings.items()})
    assert timings["initialConnectComplete"] < 10.0


def download(gcs: Gcs, mission_type: int) -> list:
    """QGC's PlanManager download: REQUEST_LIST (1.5 s), each REQUEST_INT (250 ms), final ACK."""
    V = gcs.V
    since = gcs.mark()
    gcs.send(gcs.mav.mission_request_list_encode(V, 1, mission_type))
    count = gcs.wait(
        lambda m: m.get_type() == "MISSION_COUNT" and m.get_srcComponent() == 1,
        MISSION_COUNT_S,
        since,
        f"MISSION_COUNT type {mission_type}",
    )
    assert count.mission_type == mission_type, "mission_type not echoed"
    assert (count.target_system, count.target_component) == (255, 190)
    items = []
    for seq in range(count.count):
        since = gcs.mark()
        gcs.send(gcs.mav.mission_request_int_encode(V, 1, seq, mission_type))
        item = gcs.wait(
            lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq,
            MISSION_ITEM_S,
            since,
            f"MISSION_ITEM_INT {seq} type {mission_type}",
        )
        assert item.mission_type == mission_type
        items.append(item)
    gcs.send(gcs.mav.mission_ack_encode(V, 1, M.MAV_MISSION_ACCEPTED, mission_type))
    return items


def upload(gcs: Gcs, items: list, mission_type: int = 0) -> object:
    """QGC's upload: MISSION_COUNT, answer each MISSION_REQUEST_INT (in order, each within 1.5 s)
    with MISSION_ITEM_INT, then the final MISSION_ACK. Returns the ACK."""
    V = gcs.V
    since = gcs.mark()
    gcs.send(gcs.mav.mission_count_encode(V, 1, len(items), mission_type))
    for seq in range(len(items)):
        req = gcs.wait(
            lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"),
            MISSION_REQUEST_S,
            since,
            f"request for item {seq}",
        )
        assert req.get_type() == "MISSION_REQUEST_INT", f"got {req} for item {seq}"
        assert req.seq == seq and req.mission_type == mission_type, req
        since = gcs.mark()
        f, cmd, cur, p1, p2, p3, p4, x, y, z = items[seq]
        gcs.send(gcs.mav.mission_item_int_encode(V, 1, seq, f, cmd, cur, 1, p1, p2, p3, p4, x, y, z, mission_type))
    ack = gcs.wait(lambda m: m.get_type() == "MISSION_ACK", MISSION_REQUEST_S, since, "final MISSION_ACK")
    assert ack.mission_type == mission_type
    return ack


# ---------------------------------------------------------------------------------- 11.2 operations


def param_set(gcs: Gcs, name: str, value: float, ptype: int) -> object:
    """QGC 5.1's write: PARAM_SET, an echo with the same name, type and value within 1 s, 3 tries."""
    wire = int32_as_float(int(value)) if ptype == M.MAV_PARAM_TYPE_INT32 else float(value)
    for _ in range(3):
        since = gcs.mark()
        gcs.send(gcs.mav.param_set_encode(gcs.V, 1, name.encode(), wire, ptype))
        try:
            return gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, PARAM_SET_ECHO_S, since)
        except AssertionError:
            continue
    raise AssertionError(f"no PARAM_VALUE echo for {name}")


def test_param_edit(gcs):
    names = gcs.state.get("params") or {}
    echo = param_set(gcs, "RTL_RETURN_ALT", 40.0, M.MAV_PARAM_TYPE_REAL32)
    assert echo.param_type == M.MAV_PARAM_TYPE_REAL32 and echo.param_value == 40.0, echo
    if "RTL_RETURN_ALT" in names:
        assert (
            echo.param_index == names["RTL_RETURN_ALT"].param_index
            and echo.param_count == names["RTL_RETURN_ALT"].param_count
        )
    echo = param_set(gcs, "COM_RC_IN_MODE", 1, M.MAV_PARAM_TYPE_INT32)
    assert echo.param_type == M.MAV_PARAM_TYPE_INT32 and param_raw(echo) == struct.pack("<i", 1), echo
    # read back by name, as QGC does after a refresh
    since = gcs.mark()
    gcs.send(gcs.mav.param_request_read_encode(gcs.V, 1, b"RTL_RETURN_ALT", -1))
    back = gcs.wait(is_("PARAM_VALUE", param_id="RTL_RETURN_ALT"), PARAM_READ_S, since)
    assert back.param_value == 40.0


def test_unknown_command_is_unsupported(gcs):
    t = time.monotonic()
    ack = gcs.command_long(31000, 1, 2, 3, 4, 5, 6, 7)
    ack_ok(ack, M.MAV_RESULT_UNSUPPORTED)
    assert time.monotonic() - t < ACK_TIMEOUT_S


def test_guided_takeoff(gcs):
    """Takeoff slider: NAV_TAKEOFF with p7 = AMSL now + 10 while disarmed, then ARM after its ACK."""
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND and not gcs.armed(), 10, "on the ground, disarmed")
    amsl = gcs.amsl()
    since = gcs.mark()
    ack_ok(gcs.command_long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, 0, NAN, NAN, amsl + 10.0))
    gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == TAKEOFF, MODE_WITHIN_S, since, "mode Takeoff")
    arm(gcs)
    # the landed state follows the mode by up to one land-detector period (20 ms of sim time)
    gcs.wait_until(
        lambda: gcs.rel_alt() > 9.0 and gcs.mode() == HOLD and gcs.landed_state() == IN_AIR,
        FLIGHT_S,
        "climb to 10 m, then Hold in the air",
    )
    states = landed_states(gcs, since)
    assert TAKING_OFF in states and IN_AIR in states[states.index(TAKING_OFF) :], f"landed_state went {states}"
    settle(gcs, 1.0)
    assert abs(gcs.rel_alt() - 10.0) < 1.0, gcs.position()
    assert gcs.mode() == HOLD and gcs.landed_state() == IN_AIR


def test_go_to_location(gcs):
    p = gcs.position()
    lat, lon = offset_deg(p.lat / 1e7, p.lon / 1e7, 15.0, 10.0)
    amsl = gcs.amsl()
    ack_ok(
        gcs.command_int(
            M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 1, 0, NAN, round(lat * 1e7), round(lon * 1e7), amsl
        )
    )
    gcs.wait_until(
        lambda: distance_m(gcs.position().lat / 1e7, gcs.position().lon / 1e7, lat, lon) < 1.5,
        FLIGHT_S,
        "go to: position converges",
    )
    assert gcs.mode() == HOLD
    assert abs(gcs.amsl() - amsl) < 1.5


def test_change_altitude(gcs):
    home = gcs.state.get("home") or gcs.last["HOME_POSITION"]
    p0 = gcs.position()
    ack_ok(gcs.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, home.altitude / 1000 + 20.0))
    gcs.wait_until(lambda: abs(gcs.rel_alt() - 20.0) < 0.7, FLIGHT_S, "relative altitude 20 m")
    p = gcs.position()
    assert distance_m(p0.lat / 1e7, p0.lon / 1e7, p.lat / 1e7, p.lon / 1e7) < 2.0, "moved while changing altitude"
    assert gcs.mode() == HOLD


def test_pause(gcs):
    """Fly toward a far point, then Pause: 192 with p4-p7 NaN (brake and hold), then after its
    ACK the same with p7 = home AMSL + the slider altitude."""
    home = gcs.state.get("home") or gcs.last["HOME_POSITION"]
    p = gcs.position()
    lat, lon = offset_deg(p.lat / 1e7, p.lon / 1e7, -60.0, 0.0)
    ack_ok(
        gcs.command_int(
            M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 1, 0, NAN, round(lat * 1e7), round(lon * 1e7), gcs.amsl()
        )
    )
    gcs.wait_until(lambda: gcs.last["VFR_HUD"].groundspeed > 2.0, 20, "moving toward the far point")
    ack_ok(gcs.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, NAN))
    ack_ok(gcs.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, home.altitude / 1000 + 15.0))
    gcs.wait_until(
        lambda: gcs.last["VFR_HUD"].groundspeed < 0.3 and abs(gcs.rel_alt() - 15.0) < 0.7,
        FLIGHT_S,
        "paused: hovering at 15 m",
    )
    here = gcs.position()
    settle(gcs, 1.0)
    now = gcs.position()
    assert distance_m(here.lat / 1e7, here.lon / 1e7, now.lat / 1e7, now.lon / 1e7) < 1.0, "drifts after pause"
    assert distance_m(now.lat / 1e7, now.lon / 1e7, lat, lon) > 20.0, "did not stop short of the target"
    assert gcs.mode() == HOLD


def test_mode_menu_joystick_and_stick_loss(gcs):
    """Mode menu Position with the virtual joystick (z = 500 holds), a stick moves the vehicle;
    stopping the stream is manual control loss (NAV_RCL_ACT 2: Return); then Land."""
    with Joystick(gcs) as js:
        time.sleep(0.3)
        gcs.set_mode(POSITION)
        p0 = gcs.position()
        alt0 = gcs.rel_alt()
        settle(gcs, 1.0)
        assert abs(gcs.rel_alt() - alt0) < 1.0, "z = 500 must hold the altitude"
        js.x = 600  # pitch forward: north at the current heading (yaw about 0)
        gcs.wait_until(
            lambda: distance_m(p0.lat / 1e7, p0.lon / 1e7, gcs.position().lat / 1e7, gcs.position().lon / 1e7) > 5.0,
            20,
            "stick moves the vehicle",
        )
        assert gcs.position().lat > p0.lat, "forward stick should fly north"
        js.x = 0
        assert gcs.mode() == POSITION
        since = gcs.mark()
    gcs.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RETURN,
        5.0,
        since,
        "Return after manual control loss (NAV_RCL_ACT 2)",
    )
    # Land action
    since = gcs.mark()
    gcs.set_mode(LAND)
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND, FLIGHT_S, "landed")
    states = landed_states(gcs, since)
    assert LANDING in states and states[-1] == ON_GROUND, f"landed_state went {states}"
    wait_landed_disarmed(gcs)


MISSION_ITEMS: list = []


def test_mission_upload(gcs):
    """A QGC plan: takeoff (current = 1), three waypoints, RTL; then empty fence and rally."""
    echo = param_set(gcs, "RTL_RETURN_ALT", 15.0, M.MAV_PARAM_TYPE_REAL32)  # keeps the RTL below short
    assert echo.param_value == 15.0
    home = gcs.state.get("home") or gcs.last["HOME_POSITION"]
    hlat, hlon = home.latitude / 1e7, home.longitude / 1e7
    wps = [offset_deg(hlat, hlon, n, e) for n, e in ((25, 0), (25, 25), (0, 25))]
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    items = [(rel, M.MAV_CMD_NAV_TAKEOFF, 1, 0, 0, 0, NAN, home.latitude, home.longitude, 10.0)]
    items += [(rel, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, NAN, round(la * 1e7), round(lo * 1e7), 10.0) for la, lo in wps]
    items += [(M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0.0)]
    ack = upload(gcs, items, 0)
    assert ack.type == M.MAV_MISSION_ACCEPTED, ack
    MISSION_ITEMS[:] = items
    for mt, bit in ((1, "fence"), (2, "rally")):
        if gcs.state.get(bit, True):
            ack = upload(gcs, [], mt)
            assert ack.type == M.MAV_MISSION_ACCEPTED, ack
    cur = gcs.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.total == len(items), 2.0, what="MISSION_CURRENT")
    assert cur.seq == 0
    back = download(gcs, 0)
    assert [(i.command, i.x, i.y) for i in back] == [(c, x, y) for _, c, _, *_, x, y, _ in items]
    assert all(i.frame in (it[0], {3: 6, 0: 5}.get(it[0])) and abs(i.z - it[9]) < 1e-3 for i, it in zip(back, items))
    assert back[0].current == 1


def test_mission_run_set_waypoint_and_rtl(gcs):
    """Start mission on the ground (SET_MODE Mission, then ARM), skip ahead with
    DO_SET_MISSION_CURRENT, then Return: home, land, disarm."""
    assert MISSION_ITEMS, "needs the uploaded mission"
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND and not gcs.armed(), 10, "on the ground, disarmed")
    since = gcs.mark()
    gcs.set_mode(MISSION)
    arm(gcs)
    home = gcs.wait(is_("HOME_POSITION"), 5.0, since, "HOME_POSITION after arming")  # PX4 sets home at arming
    p = gcs.position()
    assert distance_m(p.lat / 1e7, p.lon / 1e7, home.latitude / 1e7, home.longitude / 1e7) < 1.0
    gcs.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq >= 1, FLIGHT_S, since, "mission advances to 1")
    gcs.wait_until(lambda: gcs.landed_state() == IN_AIR, FLIGHT_S, "in the air")
    gcs.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq >= 2, FLIGHT_S, since, "mission advances to 2")
    assert gcs.mode() == MISSION
    since = gcs.mark()
    ack_ok(gcs.command_long(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3))
    gcs.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 3, 1.5, since, "MISSION_CURRENT 3")
    settle(gcs, 0.5)
    # Hold from the mode menu pauses the mission; Continue Mission is SET_MODE Mission again
    gcs.set_mode(HOLD)
    gcs.wait_until(lambda: gcs.last["VFR_HUD"].groundspeed < 0.5, 20, "stopped in Hold")
    since = gcs.mark()
    gcs.set_mode(MISSION)
    gcs.wait_until(lambda: gcs.last["VFR_HUD"].groundspeed > 1.0, 20, "mission continues")
    assert all(m.seq == 3 for m in gcs.collect(since) if m.get_type() == "MISSION_CURRENT"), "restarted elsewhere"
    since = gcs.mark()
    gcs.set_mode(RETURN)
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND, FLIGHT_S, "RTL lands")
    p = gcs.position()
    assert distance_m(p.lat / 1e7, p.lon / 1e7, home.latitude / 1e7, home.longitude / 1e7) < 2.0, "not home"
    assert LANDING in landed_states(gcs, since)
    wait_landed_disarmed(gcs)


def test_kill_in_air(gcs):
    """Emergency stop while flying: ARM_DISARM p1 = 0, p2 = 21196: ACK and the armed bit cleared."""
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND and not gcs.armed(), 10, "on the ground, disarmed")
    ack_ok(gcs.command_long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, 0, NAN, NAN, gcs.amsl() + 5.0))
    arm(gcs)
    gcs.wait_until(lambda: gcs.rel_alt() > 0.4, FLIGHT_S, "lift-off")
    ack_ok(gcs.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196))
    gcs.wait_until(lambda: not gcs.armed(), ARMED_WITHIN_S, "armed bit cleared by the kill")
    gcs.wait_until(lambda: gcs.landed_state() == ON_GROUND, 20, "down after the kill")
    ack_ok(gcs.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0))  # disarm when disarmed: ACK


def test_comm_check(gcs):
    """Client heartbeats stop for 5 s: the vehicle keeps heartbeating (QGC's comm lost is 3.5 s)."""
    gcs.heartbeats_on.clear()
    try:
        since = gcs.mark()
        time.sleep(5.0)
        beats = [t for t, m in gcs.msgs[since:] if m.get_type() == "HEARTBEAT"]
    finally:
        gcs.heartbeats_on.set()
    gcs.send_heartbeat()
    assert len(beats) >= 4, "vehicle heartbeats stopped with the GCS silent"
    gaps = [b - a for a, b in zip(beats, beats[1:])]
    assert max(gaps) < COMM_LOST_S / 2, gaps
    ack_ok(gcs.command_long(31001), M.MAV_RESULT_UNSUPPORTED)  # still answering


def test_vehicle_log_clean(vehicle, gcs):
    """The whole session: no Traceback in the vehicle's log, never QGC's 3.5 s comm loss, every
    frame MAVLink 2 from (V, 1)."""
    beats = [t for t, m in gcs.msgs if m.get_type() == "HEARTBEAT"]
    assert max(b - a for a, b in zip(beats, beats[1:] + [time.monotonic()])) < COMM_LOST_S
    assert vehicle.alive(), "vehicle process died"
    log = vehicle.log()
    assert "Traceback" not in log, log[-4000:]
    assert gcs.v1_frames == 0 and not gcs.foreign, gcs.foreign[:5]
    assert gcs.bad_frames == 0, "undecodable frames from the vehicle"
