"""The built-in autopilot flown in lockstep on the real physics, x500, sensor noise on
(issue 3, section 10). Each test states its tolerance."""

import math

import numpy as np

from autopilot_harness import fly, takeoff
from firmware_bridge.autopilot.events import Failsafe, ItemReached, StatusText
from firmware_bridge.autopilot.manual import Sticks
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.autopilot.types import TrajectorySetpoint
from sitl import Environment, WindConfig


def hold_spread(f, seconds):
    """RMS distance of the true position from its mean while holding (m)."""
    start = len(f.trace)
    f.run(seconds)
    pts = np.array([p for _, p, _ in f.trace[start:]])
    return float(np.sqrt(((pts - pts.mean(axis=0)) ** 2).sum(axis=1).mean())), pts


def test_takeoff_reaches_altitude_then_holds_still_air():
    f = fly()
    t0 = f.t
    assert f.ap.arm().ok and f.ap.takeoff().ok  # NaN altitude: MIS_TAKEOFF_ALT = 2.5 m
    f.run(6.0, 0.02)
    alts = [-p[2] for t, p, _ in f.trace if t > t0]
    assert abs(f.alt - 2.5) <= 0.1, f"altitude {f.alt:.2f} m at 6 s"
    assert max(alts) - 2.5 < 0.3, f"overshoot {max(alts) - 2.5:.2f} m"
    f.run_until(lambda: f.ap.mode is Mode.AUTO_LOITER, 5)
    rms, _ = hold_spread(f, 30)
    assert rms < 0.05, f"hold RMS {rms:.3f} m"


def test_hold_in_steady_wind_with_turbulence():
    f = fly(environment=Environment(wind=WindConfig(steady_ned_m_s=(5.0, 0.0, 0.0), turbulence="moderate")))
    takeoff(f, 10.0)
    f.run(5)
    _, pts = hold_spread(f, 30)
    target = pts.mean(axis=0)
    dev = np.sqrt(((pts - target) ** 2).sum(axis=1))
    assert np.percentile(dev, 95) < 0.5, f"95th percentile {np.percentile(dev, 95):.2f} m"


def test_goto_100_m_stays_on_the_line():
    f = fly()
    takeoff(f, 10.0)
    lat, lon, alt = f.geodetic(60.0, 80.0, 10.0)
    start = np.array(f.truth.position_ned[:2])
    first = len(f.trace)
    assert f.ap.goto(lat, lon, alt).ok
    goal = np.array([60.0, 80.0])
    f.run_until(
        lambda: (
            np.linalg.norm(np.array(f.truth.position_ned[:2]) - goal) < f.ap.param("NAV_ACC_RAD")
            and np.linalg.norm(f.truth.velocity_ned[:2]) < 0.3
        ),
        60,
    )
    u = (goal - start) / np.linalg.norm(goal - start)
    cross = [abs(u[0] * (p[1] - start[1]) - u[1] * (p[0] - start[0])) for _, p, _ in f.trace[first:]]
    assert max(cross) < 1.0, f"cross-track {max(cross):.2f} m"


def test_square_mission_with_rtl_lands_home_and_disarms():
    f = fly()
    items = [f.waypoint(0, 0, 0, 20.0, command=22)]
    for i, (n, e) in enumerate([(30, 0), (30, 30), (0, 30), (0, 0)], start=1):
        items.append(f.waypoint(i, n, e, 20.0))
    items.append(f.waypoint(5, 0, 0, 0.0, command=20))
    assert f.ap.upload(items).ok
    assert f.ap.arm().ok and f.ap.start_mission().ok
    f.run_until(lambda: not f.ap.armed, 240)
    reached = [e.seq for e in f.events(ItemReached)]
    assert reached[:5] == [0, 1, 2, 3, 4]
    assert math.dist(f.truth.position_ned[:2], (0, 0)) < 1.0
    assert f.truth.on_ground


def test_landing_is_soft_and_disarms_in_time():
    f = fly()
    takeoff(f, 5.0)
    assert f.ap.land().ok
    f.run_until(lambda: f.truth.on_ground, 30, 0.02)
    touchdown = f.t
    assert f.sim.vehicle.contact.last_impact_speed_m_s < 0.8
    f.run_until(lambda: not f.ap.armed, f.ap.param("COM_DISARM_LAND") + 3.0, 0.02)
    assert f.t - touchdown <= f.ap.param("COM_DISARM_LAND") + 1.0 + 1.0  # + the land detector's trigger time


def test_rtl_from_far_climbs_to_return_altitude_first():
    f = fly(params={"RTL_RETURN_ALT": 30.0})
    takeoff(f, 10.0)
    lat, lon, alt = f.geodetic(200.0, 0.0, 10.0)
    assert f.ap.goto(lat, lon, alt, 10.0).ok
    f.run_until(
        lambda: math.dist(f.truth.position_ned[:2], (200, 0)) < 2 and math.hypot(*f.truth.velocity_ned[:2]) < 0.3, 60
    )
    assert f.ap.rtl().ok
    start = len(f.trace)
    f.run_until(lambda: f.truth.position_ned[0] < 150, 60)
    climb = [(p[0], -p[2]) for _, p, _ in f.trace[start:]]
    at_29 = next(i for i, (_, a) in enumerate(climb) if a > 29.0)
    assert all(n > 197 for n, _ in climb[:at_29]), "moved home before reaching the return altitude"


def test_refused_arming_says_why():
    f = fly()
    assert f.ap.set_mode(Mode.POSCTL).ack.name == "DENIED"  # no manual control yet
    f.ap.manual_control(Sticks(z=0.9))
    assert f.ap.set_mode(Mode.POSCTL).ok
    f.run(0.1)
    r = f.ap.arm()
    assert not r.ok and "throttle above center" in r.reason
    assert any("throttle above center" in e.text for e in f.events(StatusText))


def test_data_link_loss_triggers_return():
    f = fly()
    f.ap.gcs_heartbeat()
    takeoff(f, 5.0)
    t_loss = f.ap.param("COM_DL_LOSS_T")
    f.run(t_loss + 1.0)
    assert f.ap.mode is Mode.AUTO_RTL  # x500's NAV_DLL_ACT = 2


def test_offboard_loss_falls_back():
    f = fly()
    takeoff(f, 5.0)
    hold = TrajectorySetpoint(position_ned=f.truth.position_ned, yaw_rad=0.0)
    f.ap.offboard_setpoint(hold)
    assert f.ap.set_mode(Mode.OFFBOARD).ok
    for _ in range(20):
        f.ap.offboard_setpoint(hold)
        f.run(0.1)
    assert f.ap.mode is Mode.OFFBOARD
    f.run(f.ap.param("COM_OF_LOSS_T") + 0.5)
    assert f.ap.mode is not Mode.OFFBOARD and f.ap.armed
    assert any("offboard" in e.reason for e in f.events(Failsafe))


def test_manual_control_loss_in_position_mode():
    f = fly(params={"NAV_RCL_ACT": 3})
    takeoff(f, 5.0)
    f.ap.manual_control(Sticks())
    assert f.ap.set_mode(Mode.POSCTL).ok
    for _ in range(10):
        f.ap.manual_control(Sticks())
        f.run(0.1)
    f.run(f.ap.param("COM_RC_LOSS_T") + 0.5)
    assert f.ap.mode is Mode.AUTO_LAND


def test_geofence_breach_triggers_its_action():
    f = fly(params={"GF_MAX_HOR_DIST": 20.0, "GF_ACTION": 3})
    takeoff(f, 5.0)
    lat, lon, alt = f.geodetic(40.0, 0.0, 5.0)
    assert f.ap.goto(lat, lon, alt).ok
    f.run_until(lambda: f.ap.mode is Mode.AUTO_RTL, 30)
    assert f.truth.position_ned[0] < 30


def test_gps_loss_lands():
    f = fly()
    takeoff(f, 5.0)
    f.sim.sensors.set_fault("gps", "off")
    f.run_until(lambda: f.ap.mode is Mode.AUTO_LAND, 10)
    f.run_until(lambda: f.truth.on_ground, 30)
    assert f.sim.vehicle.contact.last_impact_speed_m_s < 2.0


def test_parameter_change_applies_at_once_and_survives_restart(tmp_path):
    f = fly(state_dir=tmp_path)
    takeoff(f, 10.0)
    assert f.ap.params.set("MPC_XY_CRUISE", 3.0).ok
    lat, lon, alt = f.geodetic(40.0, 0.0, 10.0)
    assert f.ap.goto(lat, lon, alt).ok
    f.run(12)
    top = max(math.hypot(*v[:2]) for _, _, v in f.trace[-100:])
    assert 2.5 < top < 3.4, f"top speed {top:.2f} m/s with MPC_XY_CRUISE 3"
    g = fly(state_dir=tmp_path, settle_s=0.1)
    assert g.ap.param("MPC_XY_CRUISE") == 3.0


def test_low_battery_returns_then_lands():
    from sitl.battery import Battery, BatteryConfig

    # the voltage-based first estimate of a 20 % pack reads ~29 %: warn at 20 %, return at 15 %
    f = fly(
        battery=Battery(BatteryConfig(), soc=0.2),
        params={
            "COM_LOW_BAT_ACT": 3,
            "BAT_CRIT_THR": 0.15,
            "BAT_LOW_THR": 0.2,
            "RTL_RETURN_ALT": 15.0,
            "RTL_DESCEND_ALT": 10.0,
        },
    )
    takeoff(f, 10.0)
    lat, lon, alt = f.geodetic(30.0, 0.0, 10.0)
    assert f.ap.goto(lat, lon, alt).ok
    f.run_until(lambda: f.ap.mode is Mode.AUTO_RTL, 300)
    assert any(e.reason == "battery critical" for e in f.events(Failsafe))
    f.run_until(lambda: not f.ap.armed, 120)
    assert math.dist(f.truth.position_ned[:2], (0, 0)) < 2.0


def test_failed_motor_in_flight_is_physics_not_an_exception():
    f = fly()
    takeoff(f, 20.0)
    f.sim.vehicle.motor_failed[0] = True
    f.run(15)
    c = f.sim.vehicle.contact
    assert c.touchdowns >= 1 and c.crashed  # it fell; the crash is reported, nothing raised


def test_kill_in_the_air_stops_the_motors():
    f = fly()
    takeoff(f, 10.0)
    assert f.ap.disarm().ack.name == "DENIED"  # not landed
    assert f.ap.disarm(force=True).ok
    f.run(0.5)
    assert not f.ap.armed and all(c != c for c in f.ap.commands)
    f.run_until(lambda: f.truth.on_ground, 10)


def test_orbit_keeps_its_radius():
    f = fly()
    takeoff(f, 10.0)
    lat, lon, _ = f.geodetic(15.0, 0.0, 0.0)
    assert f.ap.orbit(10.0, 3.0, 0, lat, lon).ok
    f.run(20)
    start = len(f.trace)
    f.run(15)
    radii = [math.dist(p[:2], (15.0, 0.0)) for _, p, _ in f.trace[start:]]
    assert max(abs(r - 10.0) for r in radii) < 1.0
    assert f.ap.mode is Mode.ORBIT


def test_rtl_goes_to_the_closest_rally_point():
    f = fly()
    rally = f.waypoint(0, 40.0, 20.0, 10.0, command=5100)
    assert f.ap.upload([rally], 2).ok
    takeoff(f, 10.0)
    lat, lon, alt = f.geodetic(35.0, 15.0, 10.0)
    assert f.ap.goto(lat, lon, alt).ok
    f.run(15)
    assert f.ap.rtl().ok
    f.run_until(lambda: not f.ap.armed, 150)
    assert math.dist(f.truth.position_ned[:2], (40.0, 20.0)) < 2.0


def test_polygon_fence_breach():
    f = fly()
    corners = [(-30, -30), (-30, 30), (30, 30), (30, -30)]
    fence = [f.waypoint(i, n, e, 0.0, command=5001, param1=4) for i, (n, e) in enumerate(corners)]
    assert f.ap.upload(fence, 1).ok
    takeoff(f, 5.0)
    lat, lon, alt = f.geodetic(60.0, 0.0, 5.0)
    assert f.ap.goto(lat, lon, alt).ok
    f.run_until(lambda: any("geofence" in e.reason for e in f.events(Failsafe)), 30)
    f.run(10)
    assert f.truth.position_ned[0] < 40  # GF_ACTION 2: hold near the fence


def test_unflyable_mission_is_refused_at_upload():
    f = fly()
    good = [f.waypoint(0, 0, 0, 10.0, command=22), f.waypoint(1, 20, 0, 10.0)]
    assert f.ap.upload(good).ok
    bad = good + [f.waypoint(2, 20, 20, 10.0, command=31)]  # LOITER_TO_ALT: not flown here
    r = f.ap.upload(bad)
    assert not r.ok and r.mission_result == 3  # MAV_MISSION_UNSUPPORTED
    assert f.ap.missions[0] == tuple(good)


def test_mission_jump_repeats_and_timed_items():
    f = fly()
    items = [
        f.waypoint(0, 0, 0, 8.0, command=22),
        f.waypoint(1, 10, 0, 8.0),
        f.waypoint(2, 0, 0, 8.0, command=19, param1=2.0),  # loiter 2 s
        f.waypoint(3, 0, 0, 0.0, command=177, param1=1, param2=1),  # jump to 1 once
        f.waypoint(4, 0, 0, 0.0, command=21),
    ]
    assert f.ap.upload(items).ok and f.ap.arm().ok and f.ap.start_mission().ok
    f.run_until(lambda: not f.ap.armed, 150)
    assert [e.seq for e in f.events(ItemReached)][:5] == [0, 1, 2, 1, 2]


def test_manual_modes_fly_with_sticks():
    f = fly()
    f.ap.manual_control(Sticks(z=0.0))
    assert f.ap.set_mode(Mode.STABILIZED).ok
    f.run(0.1)
    assert f.ap.arm().ok
    for _ in range(30):  # throttle above hover: climbs
        f.ap.manual_control(Sticks(z=0.7))
        f.run(0.1)
    assert f.alt > 1.0
    f.ap.manual_control(Sticks())
    assert f.ap.set_mode(Mode.ALTCTL).ok
    for _ in range(10):  # brakes the climb
        f.ap.manual_control(Sticks())
        f.run(0.1)
    a0 = f.alt
    for _ in range(30):  # centred throttle holds altitude
        f.ap.manual_control(Sticks())
        f.run(0.1)
    assert abs(f.alt - a0) < 0.5
    assert f.ap.set_mode(Mode.POSCTL).ok
    n0 = f.truth.position_ned[0]
    for _ in range(30):  # pitch stick forward: flies north (yaw is north)
        f.ap.manual_control(Sticks(x=0.5))
        f.run(0.1)
    assert f.truth.position_ned[0] - n0 > 3.0
    assert f.ap.mode is Mode.POSCTL  # the sticks never went quiet: no failsafe


def test_offboard_velocity_attitude_and_actuator_setpoints():
    from firmware_bridge.autopilot.types import ActuatorSetpoint, AttitudeSetpoint
    from sitl.rotation import euler_to_quat

    f = fly()
    takeoff(f, 10.0)
    vel = TrajectorySetpoint(velocity_ned=(2.0, 0.0, 0.0), yaw_rad=0.0)
    f.ap.offboard_setpoint(vel)
    assert f.ap.set_mode(Mode.OFFBOARD).ok
    for _ in range(40):
        f.ap.offboard_setpoint(vel)
        f.run(0.1)
    assert abs(f.truth.velocity_ned[0] - 2.0) < 0.2
    att = AttitudeSetpoint(euler_to_quat(math.radians(10), 0.0, 0.0), f.ap.param("MPC_THR_HOVER"))
    for _ in range(10):
        f.ap.offboard_setpoint(att)
        f.run(0.1)
    assert abs(math.degrees(f.truth.euler[0]) - 10) < 2
    motors = ActuatorSetpoint((0.3, 0.3, 0.3, 0.3))
    for _ in range(5):
        f.ap.offboard_setpoint(motors)
        f.run(0.1)
    assert f.ap.commands == (0.3, 0.3, 0.3, 0.3)
