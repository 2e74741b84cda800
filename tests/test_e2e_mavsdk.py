"""End to end: the real `mavsdk` package (native libcmavsdk 4.x) flies a real `sitl run`
subprocess over UDP on loopback, as a MAVSDK script flies PX4 SITL.

Every vehicle runs on free ports (never 14540/14550) in its own subprocess, which is
always stopped. Every wait is bounded (tests/mavsdk_e2e_support.py) and every test has a
pytest-timeout, so a broken vehicle fails the test instead of hanging it.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

from mavsdk_e2e_support import (  # noqa: E402
    Drone,
    Sitl,
    angle_diff_deg,
    call,
    distance_m,
    free_udp_ports,
    in_thread,
    offset_lat_lon,
    ok,
    quat_to_euler_deg,
    read_truth,
)

SPEED = 8.0


@pytest.fixture
def sitl_factory(tmp_path: Path):
    """start(instances=1, state_dir=None, speed=SPEED) -> a running Sitl; all stopped at the end,
    together with every Drone registered through `connect`."""
    started: list[Sitl] = []
    drones: list[Drone] = []

    class Factory:
        def start(
            self, instances: int = 1, state_dir: Path | None = None, speed: float = SPEED, extra: tuple[str, ...] = ()
        ) -> Sitl:
            (gcs,) = free_udp_ports(1)
            api = free_udp_ports(instances, consecutive=True)[0]
            n = len(started)
            s = Sitl(
                api_port=api,
                gcs_port=gcs,
                log_dir=tmp_path / f"log{n}",
                state_dir=state_dir or tmp_path / f"state{n}",
                speed=speed,
                instances=instances,
                extra=extra,
            )
            started.append(s)
            return s.start()

        def connect(self, s: Sitl, index: int = 0) -> Drone:
            d = Drone(s.api_port + index, sitl=s)
            drones.append(d)
            return d

        def disconnect(self, d: Drone) -> None:
            if d in drones:
                drones.remove(d)
            d.close()

    try:
        yield Factory()
    finally:
        for s in started:
            s.stop()
        for d in drones:
            d.close()


def home_of(d: Drone):
    t = d.telemetry
    return d.wait(
        lambda: (h := t.home()) and h.latitude_deg != 0 and not math.isnan(h.latitude_deg) and h, 15.0, "home position"
    )


def item_key(m: MissionItem) -> tuple:
    """What a mission item should keep through an upload and a download."""

    def r(v: float, n: int):
        return None if math.isnan(v) else round(v, n)

    return (
        r(m.latitude_deg, 7),
        r(m.longitude_deg, 7),
        r(m.relative_altitude_m, 2),
        r(m.speed_m_s, 2),
        m.is_fly_through,
        r(m.acceptance_radius_m, 2),
        r(m.yaw_deg, 2),
        r(m.loiter_time_s, 2),
        m.vehicle_action,
        m.camera_action,
        r(m.gimbal_pitch_deg, 2),
    )


def h_distance(d: Drone, lat: float, lon: float) -> float:
    p = d.telemetry.position()
    return distance_m(p.latitude_deg, p.longitude_deg, lat, lon)


# --------------------------------------------------------------------------- (1)


@pytest.mark.timeout(180)
def test_takeoff_goto_mission_rtl(sitl_factory):
    s = sitl_factory.start()
    d = sitl_factory.connect(s)
    t = d.telemetry
    assert d.sysid() == 1
    d.wait_healthy()
    version = in_thread(d.info.get_version)
    assert version.flight_sw_major == 1
    home = home_of(d)

    landed_states: list = []
    modes: list = []
    t.subscribe_landed_state(
        lambda v, _ud: landed_states.append(v) if not landed_states or landed_states[-1] != v else None
    )
    t.subscribe_flight_mode(lambda v, _ud: modes.append(v) if not modes or modes[-1] != v else None)
    gps = d.wait(
        lambda: (g := t.gps_info()) and g.fix_type.name in ("FIX_3D", "FIX_DGPS", "RTK_FIXED") and g,
        10.0,
        "a 3D GPS fix",
    )
    assert gps.num_satellites >= 6

    ok(d.action.set_return_to_launch_altitude_async, 10.0)
    rtl_alt = ok(d.action.get_return_to_launch_altitude_async)
    assert rtl_alt == pytest.approx(10.0)

    d.arm_and_takeoff(5.0)
    assert t.flight_mode() in (FlightMode.HOLD, FlightMode.TAKEOFF)

    # goto ~30 m north-east of home, 8 m above it
    lat, lon = offset_lat_lon(home.latitude_deg, home.longitude_deg, 24.0, 18.0)
    ok(d.action.goto_location_async, lat, lon, home.absolute_altitude_m + 8.0, 0.0)
    d.wait(
        lambda: h_distance(d, lat, lon) < 1.0 and abs(t.position().relative_altitude_m - 8.0) < 0.7,
        40.0,
        "arrival at the goto point",
    )
    d.wait(lambda: abs(angle_diff_deg(t.attitude_euler().yaw_deg, 0.0)) < 5.0, 15.0, "goto yaw 0 deg")

    # a 4-item mission: a 20 m square back towards home
    corners = [(24.0, -2.0), (4.0, -2.0), (4.0, 18.0), (14.0, 18.0)]
    items = []
    for n, e in corners:
        la, lo = offset_lat_lon(home.latitude_deg, home.longitude_deg, n, e)
        items.append(
            MissionItem(
                latitude_deg=la,
                longitude_deg=lo,
                relative_altitude_m=8.0,
                speed_m_s=8.0,
                is_fly_through=False,
                acceptance_radius_m=1.0,
            )
        )
    plan = MissionPlan(items)
    ok(d.mission.upload_mission_async, plan, timeout_s=20.0)
    downloaded = ok(d.mission.download_mission_async, timeout_s=20.0)
    assert [item_key(m) for m in downloaded.mission_items] == [item_key(m) for m in items]

    progress: list[tuple[int, int]] = []
    lock = threading.Lock()

    def on_progress(p, _ud):
        with lock:
            progress.append((p.current, p.total))

    d.mission.subscribe_mission_progress(on_progress)
    ok(d.mission.start_mission_async)
    d.wait(lambda: t.flight_mode() == FlightMode.MISSION, 5.0, "flight mode MISSION")
    d.wait(lambda: in_thread(d.mission.is_mission_finished), 90.0, "mission finished", period_s=0.25)
    d.wait(lambda: progress and progress[-1] == (4, 4), 10.0, f"mission progress 4/4 (got {progress})")
    with lock:
        seen = list(progress)
    assert all(total == 4 for _, total in seen), seen
    currents = [c for c, _ in seen]
    assert currents == sorted(currents), f"progress went backwards: {seen}"
    assert {1, 2, 3, 4} <= set(currents), seen
    last_n, last_e = corners[-1]
    la, lo = offset_lat_lon(home.latitude_deg, home.longitude_deg, last_n, last_e)
    assert h_distance(d, la, lo) < 2.0

    rtl_alts: list[float] = []
    t.subscribe_position(lambda p, _ud: rtl_alts.append(p.relative_altitude_m))
    ok(d.action.return_to_launch_async)
    d.wait(lambda: t.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 5.0, "flight mode RETURN_TO_LAUNCH")
    d.wait_landed_disarmed(90.0)
    assert max(rtl_alts) == pytest.approx(10.0, abs=0.7), "RTL climbs to RTL_RETURN_ALT (10 m) first"
    assert h_distance(d, home.latitude_deg, home.longitude_deg) < 1.5
    assert abs(t.position().relative_altitude_m) < 0.5

    def in_order(seen: list, wanted: list) -> bool:
        it = iter(seen)
        return all(any(x == w for x in it) for w in wanted)

    L = type(landed_states[0])
    assert in_order(landed_states, [L.ON_GROUND, L.TAKING_OFF, L.IN_AIR, L.LANDING, L.ON_GROUND]), landed_states
    assert in_order(modes, [FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.MISSION, FlightMode.RETURN_TO_LAUNCH]), (
        modes
    )


# --------------------------------------------------------------------------- (2)


@pytest.mark.timeout(150)
def test_offboard_position_box_then_velocity(sitl_factory):
    s = sitl_factory.start()
    d = sitl_factory.connect(s)
    t, off = d.telemetry, d.offboard
    d.wait_healthy()

    # as the offboard examples: no setpoint -> start refused client-side
    result = call(off.start_async)[0]
    assert result.name == "NO_SETPOINT_SET", result

    ok(d.action.arm_async)
    d.wait(lambda: t.armed(), 5.0, "armed")
    off.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    ok(off.start_async)
    d.wait(lambda: t.flight_mode() == FlightMode.OFFBOARD, 5.0, "flight mode OFFBOARD")
    assert in_thread(off.is_active)

    def fly_to(n: float, e: float, dn: float, yaw: float = 0.0, tol: float = 0.5, timeout_s: float = 30.0):
        off.set_position_ned(PositionNedYaw(n, e, dn, yaw))

        def there():
            p = t.position_velocity_ned().position
            return math.dist((p.north_m, p.east_m, p.down_m), (n, e, dn)) < tol

        d.wait(there, timeout_s, f"offboard position {(n, e, dn)}")

    fly_to(0.0, 0.0, -5.0)
    d.wait(lambda: t.in_air(), 10.0, "in_air")
    for n, e in [(6.0, 0.0), (6.0, 6.0), (0.0, 6.0), (0.0, 0.0)]:
        fly_to(n, e, -5.0)
    fly_to(0.0, 0.0, -5.0, yaw=90.0)
    d.wait(lambda: abs(angle_diff_deg(t.attitude_euler().yaw_deg, 90.0)) < 5.0, 10.0, "yaw 90 deg")

    # velocity: 2 m/s east, then 1 m/s north and 0.5 m/s up
    for vel in [(0.0, 2.0, 0.0), (1.0, 0.0, -0.5)]:
        off.set_velocity_ned(VelocityNedYaw(*vel, 90.0))

        def steady(vel=vel):
            v = t.velocity_ned()
            return math.dist((v.north_m_s, v.east_m_s, v.down_m_s), vel) < 0.25

        d.wait(steady, 15.0, f"offboard velocity {vel}")
        time.sleep(0.5)
        assert steady(), f"velocity did not hold {vel}: {vars(t.velocity_ned())}"
    off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
    d.wait(lambda: math.hypot(t.velocity_ned().north_m_s, t.velocity_ned().east_m_s) < 0.2, 10.0, "stopped")
    p = t.position_velocity_ned().position
    assert p.east_m > 2.0 and p.north_m > 0.5 and p.down_m < -5.0, vars(p)

    ok(off.stop_async)
    d.wait(lambda: t.flight_mode() == FlightMode.HOLD, 5.0, "flight mode HOLD after offboard stop")
    assert not in_thread(off.is_active)
    ok(d.action.land_async)
    d.wait_landed_disarmed(60.0)


# --------------------------------------------------------------------------- (3)


@pytest.mark.timeout(90)
def test_params_get_set_readback(sitl_factory):
    s = sitl_factory.start()
    d = sitl_factory.connect(s)
    p = d.param

    assert in_thread(p.get_param_float, "MIS_TAKEOFF_ALT") == pytest.approx(2.5)
    in_thread(p.set_param_float, "MIS_TAKEOFF_ALT", 7.25)
    assert in_thread(p.get_param_float, "MIS_TAKEOFF_ALT") == pytest.approx(7.25)
    assert ok(d.action.get_takeoff_altitude_async) == pytest.approx(7.25)

    before = in_thread(p.get_param_int, "NAV_DLL_ACT")
    assert before in range(0, 7)  # PX4 SITL's default is 2 (Return)
    new_dll = 1 if before != 1 else 3
    in_thread(p.set_param_int, "NAV_DLL_ACT", new_dll)
    assert in_thread(p.get_param_int, "NAV_DLL_ACT") == new_dll

    assert in_thread(p.get_param_float, "COM_DISARM_LAND") == pytest.approx(2.0)
    in_thread(p.set_param_float, "COM_DISARM_LAND", 3.5)
    assert in_thread(p.get_param_float, "COM_DISARM_LAND") == pytest.approx(3.5)

    # wrong type and unknown names are refused, not hung
    from mavsdk.plugins.param import ParamError

    with pytest.raises(ParamError) as e:
        in_thread(p.get_param_int, "MIS_TAKEOFF_ALT")
    assert e.value.result.name == "WRONG_TYPE"
    with pytest.raises(ParamError) as e:
        in_thread(p.get_param_float, "NO_SUCH_PARAM", timeout_s=20.0)
    assert e.value.result.name in ("TIMEOUT", "DOES_NOT_EXIST")  # PX4 stays silent: TIMEOUT

    # the whole list, with the values just set
    allp = in_thread(p.get_all_params, timeout_s=60.0)
    ints = {x.name: x.value for x in allp.int_params}
    floats = {x.name: x.value for x in allp.float_params}
    assert len(ints) + len(floats) > 300
    assert ints["NAV_DLL_ACT"] == new_dll
    assert floats["MIS_TAKEOFF_ALT"] == pytest.approx(7.25)
    assert floats["COM_DISARM_LAND"] == pytest.approx(3.5)


# --------------------------------------------------------------------------- (4)


@pytest.mark.timeout(120)
def test_telemetry_matches_truth(sitl_factory):
    """MAVSDK's position, attitude and velocity against the truth CSV of --log. The common
    clock is ATTITUDE.time_boot_ms (simulated time since start, as the CSV's t_s): while
    hovering still, every sample is compared with the truth row of its attitude stamp; in
    forward flight, only the stamped attitude is (position and velocity carry no stamp)."""
    from sitl import Home
    from sitl.geodesy import ned_to_geodetic

    s = sitl_factory.start(extra=("--battery", "real"))  # the LiPo: its current and sag under load
    d = sitl_factory.connect(s)
    t = d.telemetry
    assert d.info is not None  # created now: it measures the speed factor from then on
    d.wait_healthy()
    home = home_of(d)
    # the local frame's origin is the simulated home (the truth CSV's NED origin)
    origin = in_thread(t.get_gps_global_origin)
    true_home = Home()
    assert (origin.latitude_deg, origin.longitude_deg) == pytest.approx(
        (true_home.lat_deg, true_home.lon_deg), abs=1e-7
    )
    assert origin.altitude_m == pytest.approx(true_home.alt_m, abs=0.01)
    assert distance_m(home.latitude_deg, home.longitude_deg, true_home.lat_deg, true_home.lon_deg) < 0.5
    assert home.absolute_altitude_m == pytest.approx(true_home.alt_m, abs=0.5)
    d.arm_and_takeoff(6.0)
    time.sleep(1.5)  # settle

    def sample(seconds: float) -> list:
        out = []
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            att = t.attitude_euler()
            out.append((att.timestamp_us, t.position(), att, t.velocity_ned()))
            time.sleep(0.05)
        return out

    hover = sample(2.0)
    # MAVSDK's speed factor compares ATTITUDE.time_boot_ms with its wall clock: at most --speed
    speed_factor = d.wait(lambda: in_thread(d.info.get_speed_factor), 10.0, "MAVSDK's speed factor")
    assert 0.5 < speed_factor < SPEED * 1.2, speed_factor
    battery = t.battery()
    lat, lon = offset_lat_lon(home.latitude_deg, home.longitude_deg, 25.0, 0.0)
    ok(d.action.goto_location_async, lat, lon, home.absolute_altitude_m + 6.0, 0.0)
    d.wait(lambda: t.velocity_ned().north_m_s > 1.0, 10.0, "moving north")
    moving = sample(1.5)
    ok(d.action.land_async)
    d.wait_landed_disarmed(60.0)
    s.stop()

    rows = read_truth(s.truth_csv())
    assert rows[0]["t_s"] == pytest.approx(0.0, abs=0.03)
    assert all(b["t_s"] - a["t_s"] == pytest.approx(0.02, abs=1e-6) for a, b in zip(rows[:200], rows[1:201]))
    by_ms = {round(r["t_s"] * 1000): r for r in rows}

    def truth_at(stamp_us: int) -> dict:
        row = by_ms.get(round(stamp_us / 20_000) * 20)  # the CSV's 50 Hz grid
        assert row is not None, f"no truth row near t = {stamp_us} us (CSV ends at {rows[-1]['t_s']} s)"
        return row

    def attitude_errors(samples: list) -> dict[str, list[float]]:
        errors: dict[str, list[float]] = {"roll_deg": [], "pitch_deg": [], "yaw_deg": []}
        for stamp_us, _, att, _ in samples:
            row = truth_at(stamp_us)
            roll, pitch, yaw = quat_to_euler_deg(row["qw"], row["qx"], row["qy"], row["qz"])
            errors["roll_deg"].append(angle_diff_deg(att.roll_deg, roll))
            errors["pitch_deg"].append(angle_diff_deg(att.pitch_deg, pitch))
            errors["yaw_deg"].append(angle_diff_deg(att.yaw_deg, yaw))
        return errors

    errors = attitude_errors(hover)
    errors.update({"horizontal_m": [], "rel_alt_m": [], "vel_m_s": []})
    for stamp_us, pos, _, vel in hover:
        row = truth_at(stamp_us)
        tlat, tlon, _ = ned_to_geodetic(true_home, row["north_m"], row["east_m"], row["down_m"])
        errors["horizontal_m"].append(distance_m(pos.latitude_deg, pos.longitude_deg, tlat, tlon))
        errors["rel_alt_m"].append(pos.relative_altitude_m - (-row["down_m"]))
        errors["vel_m_s"].append(
            math.dist((vel.north_m_s, vel.east_m_s, vel.down_m_s), (row["vn_m_s"], row["ve_m_s"], row["vd_m_s"]))
        )
    assert len(hover) > 10 and len(moving) > 5
    limits = {"horizontal_m": 0.5, "rel_alt_m": 0.5, "roll_deg": 2.0, "pitch_deg": 2.0, "yaw_deg": 2.0, "vel_m_s": 0.2}
    worst = {k: max(abs(v) for v in vs) for k, vs in errors.items()}
    mean = {k: statistics.fmean(vs) for k, vs in errors.items()}
    assert all(worst[k] < limits[k] for k in limits), f"hover: worst {worst}, mean {mean}"
    assert -truth_at(hover[-1][0])["down_m"] == pytest.approx(6.0, abs=0.5)  # the truth hovers at 6 m

    moving_errors = attitude_errors(moving)
    worst = {k: max(abs(v) for v in vs) for k, vs in moving_errors.items()}
    assert all(worst[k] < limits[k] for k in moving_errors), f"forward flight: worst {worst}"
    pitches = [quat_to_euler_deg(r["qw"], r["qx"], r["qy"], r["qz"])[1] for r in map(truth_at, [m[0] for m in moving])]
    assert min(pitches) < -2.0, "the forward-flight samples should see the vehicle pitched nose down"

    assert 50.0 < battery.remaining_percent <= 100.0  # MAVSDK reports percent
    assert 4 * 3.3 <= battery.voltage_v <= 4 * 4.25, battery.voltage_v  # a 4S pack under load
    assert battery.current_battery_a > 1.0  # hovering draws current


# --------------------------------------------------------------------------- (5)


@pytest.mark.timeout(150)
def test_two_instances_fly_independently(sitl_factory):
    s = sitl_factory.start(instances=2)
    d1 = sitl_factory.connect(s, 0)
    d2 = sitl_factory.connect(s, 1)
    assert (d1.sysid(), d2.sysid()) == (1, 2)
    for d in (d1, d2):
        d.wait_healthy()
    h1, h2 = home_of(d1), home_of(d2)
    assert distance_m(h1.latitude_deg, h1.longitude_deg, h2.latitude_deg, h2.longitude_deg) == pytest.approx(
        3.0, abs=1.0
    )  # spawned 3 m apart along east

    # vehicle 1 flies, vehicle 2 stays on the ground
    d1.arm_and_takeoff(4.0)
    assert not d2.telemetry.armed() and not d2.telemetry.in_air()
    assert abs(d2.telemetry.position().relative_altitude_m) < 0.5
    # then vehicle 2, to another altitude
    d2.arm_and_takeoff(7.0)
    assert d1.telemetry.position().relative_altitude_m == pytest.approx(4.0, abs=0.5)
    ok(d1.action.land_async)
    d1.wait_landed_disarmed(60.0)
    assert d2.telemetry.in_air() and d2.telemetry.armed()
    assert d2.telemetry.position().relative_altitude_m == pytest.approx(7.0, abs=0.5)
    ok(d2.action.land_async)
    d2.wait_landed_disarmed(60.0)
    s.stop()
    assert s.truth_csv(1).exists() and s.truth_csv(2).exists()


# --------------------------------------------------------------------------- (6)


@pytest.mark.timeout(120)
def test_state_dir_survives_restart(sitl_factory, tmp_path):
    state = tmp_path / "persistent-state"
    s = sitl_factory.start(state_dir=state)
    d = sitl_factory.connect(s)
    home = home_of(d)
    in_thread(d.param.set_param_float, "MIS_TAKEOFF_ALT", 4.5)
    in_thread(d.param.set_param_int, "NAV_DLL_ACT", 3)
    items = []
    for i, (n, e, alt) in enumerate([(10, 0, 5), (10, 10, 6), (0, 10, 7), (0, 0, 8)]):
        la, lo = offset_lat_lon(home.latitude_deg, home.longitude_deg, n, e)
        items.append(
            MissionItem(
                latitude_deg=la,
                longitude_deg=lo,
                relative_altitude_m=float(alt),
                speed_m_s=5.0 + i,
                is_fly_through=i % 2 == 0,
                acceptance_radius_m=2.0,
                yaw_deg=float(90 * i),
                loiter_time_s=3.0 if i == 1 else None,
                camera_action=MissionItem.CameraAction.TAKE_PHOTO if i == 2 else None,
            )
        )
    ok(d.mission.upload_mission_async, MissionPlan(items), timeout_s=20.0)
    before = ok(d.mission.download_mission_async, timeout_s=20.0).mission_items
    sitl_factory.disconnect(d)
    assert s.stop() == 0

    s2 = sitl_factory.start(state_dir=state)
    d2 = sitl_factory.connect(s2)
    assert in_thread(d2.param.get_param_float, "MIS_TAKEOFF_ALT") == pytest.approx(4.5)
    assert in_thread(d2.param.get_param_int, "NAV_DLL_ACT") == 3
    assert in_thread(d2.param.get_param_float, "COM_DISARM_LAND") == pytest.approx(2.0)  # untouched
    after = ok(d2.mission.download_mission_async, timeout_s=20.0).mission_items
    assert len(after) == len(before) == 4

    assert [item_key(m) for m in before] == [item_key(m) for m in items]
    assert [item_key(m) for m in after] == [item_key(m) for m in before]
    for m, (n, e, alt) in zip(after, [(10, 0, 5), (10, 10, 6), (0, 10, 7), (0, 0, 8)]):
        la, lo = offset_lat_lon(home.latitude_deg, home.longitude_deg, n, e)
        assert distance_m(m.latitude_deg, m.longitude_deg, la, lo) < 0.05
        assert m.relative_altitude_m == pytest.approx(alt)
