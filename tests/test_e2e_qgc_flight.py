"""End to end as QGroundControl flying: a scripted ground station runs QGC's flight operations
(docs/qgc.md §11.2) against a real `sitl run` subprocess over UDP: guided takeoff, go to,
change altitude, pause, the mode menu with the virtual joystick and stick loss, a mission
upload and run with set-waypoint and Return, and a kill in the air.

Raw pymavlink on a plain socket, MAVLink 2 from 255/190, HEARTBEAT at 1 Hz, and QGC's own
timeouts as hard limits (wall-clock; the vehicle runs at 4x, so its flight takes a quarter
of the time). The tests run in file order against one vehicle. Every wait is bounded.
"""

from __future__ import annotations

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
    RETURN,
    TAKEOFF,
    TAKING_OFF,
    Gcs,
    connected_gcs,
    distance_m,
    is_,
    offset_deg,
    running_vehicle,
)
from qgc_e2e_support import (
    ARMED_WITHIN_S,
    COMM_LOST_S,
    FLIGHT_S,
    MISSION_REQUEST_S,
    MODE_WITHIN_S,
    ack_ok,
    download,
    param_set,
)

M = mavlink
pytestmark = pytest.mark.timeout(120)


vehicle = pytest.fixture(scope="module", name="vehicle")(running_vehicle)

gcs = pytest.fixture(scope="module", name="gcs")(connected_gcs)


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
