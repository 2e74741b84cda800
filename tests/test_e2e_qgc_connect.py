"""End to end as QGroundControl connecting: a scripted ground station replays QGC's connection
sequence (docs/qgc.md §11.1), a parameter edit, an unknown command and a silent-GCS comm check
against a real `sitl run` subprocess over UDP.

Raw pymavlink on a plain socket, MAVLink 2 from 255/190, HEARTBEAT at 1 Hz, and QGC's own
timeouts as hard limits (wall-clock: QGC's timers are wall time; the vehicle runs at 4x, so
its 1 Hz streams arrive at 4 Hz). The tests run in file order against one vehicle, the
connect sequence first. Every wait is bounded.
"""

from __future__ import annotations

import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fake_qgc import (
    ON_GROUND,
    PROTOCOL_VERSION_ID,
    PX4_MODES,
    Gcs,
    is_,
    param_decoded,
    param_raw,
    running_vehicle,
)
from qgc_e2e_support import (
    ACK_TIMEOUT_S,
    COMM_LOST_S,
    PARAM_FIRST_S,
    PARAM_GAP_S,
    PARAM_READ_S,
    PARAM_READ_TRIES,
    ack_ok,
    download,
    param_set,
)

M = mavlink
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


# ---------------------------------------------------------------------------------- 11.2 operations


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
