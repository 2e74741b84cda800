"""The multicopter control cascade, closed loop against the real physics.

The x500 (sitl.Vehicle, Airframe 'x500', no sensor noise) is flown on its true state as the
estimate: control at 250 Hz, four 1 ms physics steps per control step, PX4 default gains.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_bridge.airframe_params import px4_defaults
from firmware_bridge.autopilot.control.allocation import ControlAllocator, ThrustCurve, allocation_config
from firmware_bridge.autopilot.control.attitude import ATTITUDE_PARAMS, AttitudeControl, AttitudeControlConfig
from firmware_bridge.autopilot.control.controller import MulticopterControl
from firmware_bridge.autopilot.control.position import thrust_to_attitude
from firmware_bridge.autopilot.types import (
    NAN,
    ActuatorSetpoint,
    AttitudeSetpoint,
    EstimatedState,
    RateSetpoint,
    TrajectorySetpoint,
)
from firmware_bridge.param_defs import load_definitions
from firmware_bridge.params import ParamStore, bind
from sitl import Airframe, Vehicle
from sitl.rotation import euler_to_quat, quat_multiply

X500_DEFAULTS = px4_defaults(Airframe.load("x500"))  # what the built-in autopilot flies the x500 with

CONTROL_DT = 0.004
PHYSICS_DT = 0.001
PHYSICS_PER_CONTROL = 4
YAW_RATE_MAX = math.radians(200.0)  # MC_YAWRATE_MAX
TILT_MAX = math.radians(45.0)  # MPC_TILTMAX_AIR
VEL_MAX = 12.0  # MPC_XY_VEL_MAX


def estimate(s) -> EstimatedState:
    return EstimatedState(s.t_us, s.position_ned, s.velocity_ned, s.quaternion, s.rate_frd)


def tilt_rad(q) -> float:
    _, x, y, _ = q
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))


def thrust_axis_error_rad(q, q_sp) -> float:
    """Angle between the body z axes (thrust directions) of two attitudes."""

    def zaxis(q):
        w, x, y, z = q
        return 2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z

    a, b = zaxis(q), zaxis(q_sp)
    return math.acos(max(-1.0, min(1.0, sum(i * j for i, j in zip(a, b)))))


class Rig:
    """One x500 with its controller; fly() steps both and records what the check needs."""

    def __init__(self, position_ned=(0.0, 0.0, -10.0), hovering=True, **vehicle_kw):
        self.af = Airframe.load("x500")
        self.store = ParamStore(load_definitions(X500_DEFAULTS))
        speeds = [self.af.hover_speed_rad_s] * 4 if hovering else None
        self.vehicle = Vehicle(self.af, position_ned=position_ned, rotor_speeds=speeds, **vehicle_kw)
        self.ctl = MulticopterControl(self.af, self.store)

    @property
    def t(self) -> float:
        return self.vehicle.state.t_s

    def fly(self, setpoint, seconds: float, landed_from_contact: bool = False, watch=None) -> list:
        """Fly `setpoint` (or setpoint(t)) for `seconds`; returns watch(state, ctl) per step."""
        out = []
        v, ctl = self.vehicle, self.ctl
        for _ in range(round(seconds / CONTROL_DT)):
            s = v.state
            sp = setpoint(s.t_s) if callable(setpoint) else setpoint
            landed = v.contact.on_ground if landed_from_contact else False
            cmd = ctl.update(CONTROL_DT, estimate(s), sp, landed=landed)
            for _ in range(PHYSICS_PER_CONTROL):
                v.step(PHYSICS_DT, cmd)
            if watch is not None:
                out.append(watch(v.state, ctl))
        return out


def assert_finite(rows):
    assert all(math.isfinite(x) for row in rows for x in row)


# ---- closed loop ----------------------------------------------------------------------------
def test_hover_holds_10_m_within_2_cm_for_10_s():
    rig = Rig()
    target = (0.0, 0.0, -10.0)
    sp = TrajectorySetpoint(position_ned=target, yaw_rad=0.0)
    # settle first: the velocity integrator absorbs MPC_THR_HOVER 0.60 against the true 0.592
    start = rig.fly(sp, 3.0, watch=lambda s, c: math.dist(s.position_ned, target))
    assert max(start) < 0.05
    err = rig.fly(sp, 10.0, watch=lambda s, c: math.dist(s.position_ned, target))
    assert max(err) < 0.02, f"hover error {max(err):.4f} m"
    assert not rig.vehicle.contact.crashed


def test_takeoff_climb_to_2_5_m():
    rig = Rig(position_ned=(0.0, 0.0, 0.0), hovering=False)

    def ramp(t):  # position setpoint ramped at 1.5 m/s up to 2.5 m
        return TrajectorySetpoint(position_ned=(0.0, 0.0, -min(1.5 * t, 2.5)), yaw_rad=0.0)

    first = rig.fly(ramp, CONTROL_DT, landed_from_contact=True, watch=lambda s, c: c.integrators)
    assert first[0]["velocity"] == (0.0, 0.0, 0.0)  # nothing integrated on the ground
    rows = rig.fly(
        ramp,
        8.0,
        landed_from_contact=True,
        watch=lambda s, c: (s.t_s, -s.position_ned[2], math.hypot(*s.position_ned[:2])),
    )
    alt = [h for _, h, _ in rows]
    assert max(alt) - 2.5 < 0.3, f"overshoot {max(alt) - 2.5:.3f} m"
    outside = [t for t, h, _ in rows if abs(h - 2.5) > 0.1]
    assert outside and max(outside) <= 6.0, f"still outside 2.5 +- 0.1 m at {max(outside):.2f} s"
    assert max(d for _, _, d in rows) < 0.05  # straight up
    assert not rig.vehicle.contact.crashed


def test_20_m_step_respects_speed_limit_and_settles():
    rig = Rig()
    target = (20.0, 0.0, -10.0)
    rows = rig.fly(
        TrajectorySetpoint(position_ned=target, yaw_rad=0.0),
        14.0,
        watch=lambda s, c: (
            math.hypot(*s.velocity_ned[:2]),
            math.dist(s.position_ned, target),
            abs(s.position_ned[2] + 10.0),
        ),
    )
    assert_finite(rows)
    speed = max(r[0] for r in rows)
    assert speed <= VEL_MAX * 1.1, f"max speed {speed:.2f} m/s"
    assert speed > 8.0  # it did use the speed
    settled = rows[-round(3.0 / CONTROL_DT) :]  # the last 3 s
    assert max(r[1] for r in settled) < 0.2
    assert max(r[2] for r in rows) < 0.5  # altitude kept during the dash


def test_90_deg_yaw_step_settles():
    rig = Rig()
    rows = rig.fly(
        TrajectorySetpoint(position_ned=(0.0, 0.0, -10.0), yaw_rad=math.pi / 2),
        7.0,
        watch=lambda s, c: (s.euler[2], s.rate_frd[2], math.dist(s.position_ned, (0, 0, -10))),
    )
    last = rows[-round(1.5 / CONTROL_DT) :]
    assert max(abs(y - math.pi / 2) for y, _, _ in last) < math.radians(2.0)
    assert max(abs(r) for _, r, _ in last) < math.radians(3.0)
    assert max(d for _, _, d in rows) < 0.3  # yawing does not throw it off its position


def _velocity_corner(vn, ve, yaw_rate):
    n = math.hypot(vn, ve)
    return TrajectorySetpoint(
        position_ned=(NAN, NAN, -30.0), velocity_ned=(VEL_MAX * vn / n, VEL_MAX * ve / n, NAN), yaw_rate_rad_s=yaw_rate
    )


def _attitude_corner(roll, pitch, yaw_rate):
    tilt = euler_to_quat(roll, pitch, 0.0)
    thrust = 0.592 / math.cos(TILT_MAX)

    def sp(t):  # full tilt, the heading turning at yaw_rate (so the setpoint is consistent)
        return AttitudeSetpoint(quat_multiply(euler_to_quat(0.0, 0.0, yaw_rate * t), tilt), thrust, yaw_rate)

    return sp


D = TILT_MAX / math.sqrt(2.0)
CORNERS = {
    "max speed N": _velocity_corner(1, 0, 0.0),
    "max speed E, max yaw rate +": _velocity_corner(0, 1, YAW_RATE_MAX),
    "max speed SW, max yaw rate -": _velocity_corner(-1, -1, -YAW_RATE_MAX),
    "max speed NW, max yaw rate +": _velocity_corner(1, -1, YAW_RATE_MAX),
    "full tilt roll": _attitude_corner(TILT_MAX, 0.0, 0.0),
    "full tilt pitch, max yaw rate +": _attitude_corner(0.0, -TILT_MAX, YAW_RATE_MAX),
    "full tilt diagonal, max yaw rate -": _attitude_corner(D, D, -YAW_RATE_MAX),
    "hover, max yaw rate +": TrajectorySetpoint(position_ned=(0.0, 0.0, -30.0), yaw_rate_rad_s=YAW_RATE_MAX),
}


@pytest.mark.parametrize("name", list(CORNERS))
def test_envelope_corner_is_stable(name):
    sp = CORNERS[name]
    rig = Rig(position_ned=(0.0, 0.0, -30.0))
    demand_s = 1.5 if callable(sp) else 4.0  # full tilt accelerates at 1 g: keep it short

    def watch(s, c):
        a = c.attitude_setpoint
        return (
            tilt_rad(s.quaternion),
            thrust_axis_error_rad(s.quaternion, a.quaternion),
            -s.position_ned[2],
            *s.rate_frd,
            *c.motor_commands,
        )

    on = rig.fly(sp, demand_s, watch=watch)
    assert_finite(on)
    assert max(r[0] for r in on) < math.radians(60.0), "tilt ran away"
    # The thrust axis tracks with a bounded error, which does not grow. Spinning at full yaw rate
    # at full tilt costs PX4's law up to ~w sin(tilt) / MC_ROLL_P (~22 deg at 200 deg/s, 45 deg):
    # its yaw feed-forward turns about NED down, which drags a fixed thrust direction along.
    settled = on[round(0.5 / CONTROL_DT) :]
    assert max(r[1] for r in settled) < math.radians(30.0), "tilt (roll/pitch) tracking lost"
    assert max(r[1] for r in on[-round(0.5 / CONTROL_DT) :]) < math.radians(15.0), "tilt error not decaying"
    if getattr(sp, "yaw_rate_rad_s", 0.0) or (callable(sp) and sp(0.0).yaw_rate_ff_rad_s):
        assert max(abs(r[5]) for r in on) > math.radians(60.0)  # it does yaw
    # remove the demand: stop and hold altitude, heading free
    hold = TrajectorySetpoint(position_ned=(NAN, NAN, -30.0), velocity_ned=(0.0, 0.0, NAN))
    off = rig.fly(hold, 7.0, watch=watch)
    assert_finite(off)
    assert max(r[0] for r in off) < math.radians(60.0)
    last, before = off[-round(1.0 / CONTROL_DT) :], off[-round(2.0 / CONTROL_DT) : -round(1.0 / CONTROL_DT)]
    for axis, limit in ((3, 1.0), (4, 1.0), (5, 5.0)):
        peak = max(abs(r[axis]) for r in last)
        assert peak < math.radians(limit), f"rate axis {axis - 3} still at {math.degrees(peak):.2f} deg/s"
        # no limit cycle: the rate keeps decaying rather than oscillating at a constant amplitude
        assert peak <= max(abs(r[axis]) for r in before) + math.radians(0.05)
    assert math.hypot(*rig.vehicle.state.velocity_ned) < 0.5
    assert min(r[2] for r in on + off) > 20.0 and not rig.vehicle.contact.crashed


def test_lowering_max_speed_in_flight_takes_effect_at_once():
    rig = Rig()
    sp = TrajectorySetpoint(position_ned=(60.0, 0.0, -10.0), yaw_rad=0.0)
    speed = lambda s, c: math.hypot(*s.velocity_ned[:2])  # noqa: E731
    before = rig.fly(sp, 5.0, watch=speed)
    assert max(before) > 9.0
    assert rig.store.set("MPC_XY_VEL_MAX", 4.0).ok
    after = rig.fly(sp, 6.0, watch=speed)
    assert rig.ctl.velocity_setpoint_ned[0] <= 4.0 + 1e-9  # the very next steps use the new limit
    assert max(after[round(3.0 / CONTROL_DT) :]) < 4.4


def test_landed_keeps_integrators_from_winding_up():
    af = Airframe.load("x500")
    ctl = MulticopterControl(af, ParamStore(load_definitions(X500_DEFAULTS)))
    tilted = euler_to_quat(0.05, -0.05, 0.0)
    ground = EstimatedState(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), tilted, (0.0, 0.0, 0.0))
    sp = TrajectorySetpoint(position_ned=(3.0, -2.0, -1.0), yaw_rad=1.0)
    for _ in range(500):
        ctl.update(CONTROL_DT, ground, sp, landed=True)
    assert ctl.integrators == {"velocity": (0.0, 0.0, 0.0), "rate": (0.0, 0.0, 0.0)}
    for _ in range(10):
        ctl.update(CONTROL_DT, ground, sp, landed=False)
    assert all(abs(v) > 0 for v in ctl.integrators["velocity"])
    assert any(abs(v) > 0 for v in ctl.integrators["rate"])
    ctl.reset()
    assert ctl.integrators == {"velocity": (0.0, 0.0, 0.0), "rate": (0.0, 0.0, 0.0)}


# ---- setpoint levels and NaN handling --------------------------------------------------------
def test_velocity_controlled_axes_and_acceleration_only_axes():
    rig = Rig()
    sp = TrajectorySetpoint(position_ned=(NAN, NAN, -10.0), velocity_ned=(2.0, -1.0, NAN), yaw_rad=0.0)
    rows = rig.fly(sp, 4.0, watch=lambda s, c: (*s.velocity_ned, s.position_ned[2]))
    vn, ve, vd, z = rows[-1]
    assert abs(vn - 2.0) < 0.05 and abs(ve + 1.0) < 0.05 and abs(z + 10.0) < 0.05
    # acceleration only horizontally (zero: level), velocity only vertically (climb at 1 m/s)
    sp = TrajectorySetpoint(velocity_ned=(NAN, NAN, -1.0), acceleration_ned=(0.0, 0.0, NAN), yaw_rad=0.0)
    rows = rig.fly(sp, 3.0, watch=lambda s, c: (tilt_rad(c.attitude_setpoint.quaternion), s.velocity_ned[2]))
    assert max(r[0] for r in rows) < 1e-9  # zero horizontal acceleration: a level attitude setpoint
    assert abs(rows[-1][1] + 1.0) < 0.05
    assert not rig.ctl.position_failsafe


def test_unusable_setpoint_flies_px4_failsafe():
    rig = Rig()
    # z has no setpoint at all, and x without y: PX4 rejects it and stops in place
    bad = TrajectorySetpoint(position_ned=(5.0, NAN, NAN))
    rows = rig.fly(bad, 3.0, watch=lambda s, c: (*s.velocity_ned, c.position_failsafe))
    assert all(r[3] for r in rows)
    assert math.hypot(*rows[-1][:3]) < 0.1
    # lost horizontal position while a position is commanded: stop, keep altitude ...
    s = rig.vehicle.state
    est = EstimatedState(s.t_us, s.position_ned, s.velocity_ned, s.quaternion, s.rate_frd, local_position_valid=False)
    rig.ctl.update(CONTROL_DT, est, TrajectorySetpoint(position_ned=(5.0, 5.0, -10.0)))
    assert rig.ctl.position_failsafe
    assert math.isnan(rig.ctl.velocity_setpoint_ned[0])  # ... flown on zero acceleration, not velocity
    assert rig.ctl.acceleration_setpoint_ned[0] == 0.0


def test_rate_and_actuator_setpoints():
    rig = Rig()
    hover = rig.af.hover_thrust_fraction
    rows = rig.fly(RateSetpoint((0.0, 0.0, 0.5), hover), 5.0, watch=lambda s, c: s.rate_frd)
    assert abs(rows[-1][2] - 0.5) < 0.03 and abs(rows[-1][0]) < 0.01 and abs(rows[-1][1]) < 0.01
    motors = (0.1, 0.2, math.nan, 0.4)
    out = rig.ctl.update(CONTROL_DT, estimate(rig.vehicle.state), ActuatorSetpoint(motors))
    assert out[:2] == motors[:2] and math.isnan(out[2]) and out[3] == 0.4
    assert rig.ctl.rate_setpoint is None and not rig.ctl.saturated


def test_switching_setpoint_levels_causes_no_kick():
    rig = Rig(position_ned=(0.0, 0.0, -30.0))
    hold = TrajectorySetpoint(position_ned=(NAN, NAN, -30.0), velocity_ned=(0.0, 0.0, NAN), yaw_rad=0.0)
    rig.fly(hold, 1.0)
    rig.fly(_attitude_corner(0.0, -TILT_MAX, 0.0), 1.0)  # dash forward at full tilt, ~9 m/s
    acc = rig.fly(hold, 0.2, watch=lambda s, c: math.hypot(*c.acceleration_setpoint_ned[:2]))
    # back under velocity control: P on ~9 m/s of error, no derivative kick from the gap
    assert acc[0] < 1.8 * 10.0 + 2.0


# ---- pieces ----------------------------------------------------------------------------------
@pytest.fixture
def allocator() -> ControlAllocator:
    return ControlAllocator(allocation_config(ParamStore(load_definitions(X500_DEFAULTS))))


def test_effectiveness_follows_the_px4_rotor_parameters(allocator):
    b = allocator.effectiveness
    ct, km, a = 8.549, 0.016, 0.174  # the x500's rotors: k_f w_max^2, moment per thrust, arm (x500.toml)
    assert b[:, 0] == pytest.approx([-a * ct, a * ct, km * ct, 0.0, 0.0, -ct])
    assert b[:, 1] == pytest.approx([a * ct, -a * ct, km * ct, 0.0, 0.0, -ct])
    assert b[:, 2] == pytest.approx([a * ct, a * ct, -km * ct, 0.0, 0.0, -ct])
    assert b[:, 3] == pytest.approx([-a * ct, -a * ct, -km * ct, 0.0, 0.0, -ct])
    # full thrust is all motors at 1, hover thrust all at the hover fraction
    assert allocator.allocate((0.0, 0.0, 0.0), 1.0) == pytest.approx((1.0,) * 4)
    assert allocator.allocate((0.0, 0.0, 0.0), 0.6) == pytest.approx((0.6,) * 4)


def test_allocation_within_capacity_is_exact(allocator):
    rng = np.random.default_rng(1)
    scale = allocator.scale
    for _ in range(200):
        torque = tuple(float(x) for x in rng.uniform(-0.15, 0.15, 3))
        thrust = float(rng.uniform(0.35, 0.65))
        u = np.array(allocator.allocate(torque, thrust))
        produced = (allocator.effectiveness @ u) * scale  # back to normalized units
        assert produced[[0, 1, 2]] == pytest.approx(torque, abs=1e-9)
        assert -produced[5] == pytest.approx(thrust, abs=1e-9)
        assert not allocator.motor_saturated and allocator.torque_achieved
        assert allocator.saturation_positive == allocator.saturation_negative == (False, False, False)


def test_saturation_keeps_roll_pitch_and_gives_up_yaw_first(allocator):
    torque = (0.4, -0.3, 0.9)
    u = allocator.allocate(torque, 0.6)
    assert all(0.0 <= x <= 1.0 for x in u)
    r, p, y = allocator.allocated_torque
    assert (r, p) == pytest.approx(torque[:2], abs=1e-6)  # roll and pitch kept
    assert 0.0 <= y < 0.5 * torque[2]  # yaw given up
    assert allocator.saturation_positive == (False, False, True)
    assert not allocator.torque_achieved
    # too much roll for the thrust: thrust is lowered (never raised, airmode off) before roll is cut
    u = allocator.allocate((0.7, 0.0, 0.0), 0.9)  # a symmetric X mixes roll 0.7 into motors at +-0.495
    assert allocator.allocated_torque[0] == pytest.approx(0.7, abs=1e-6)
    assert allocator.allocated_thrust < 0.9 and max(u) <= 1.0


def test_rate_integrator_stops_in_the_saturated_direction():
    rig = Rig()
    sat = RateSetpoint((0.0, 0.0, 3.0), rig.af.hover_thrust_fraction)  # a yaw rate it cannot reach at once
    rig.ctl.update(CONTROL_DT, estimate(rig.vehicle.state), sat)
    integrals = []
    for _ in range(50):
        rig.ctl.update(CONTROL_DT, estimate(rig.vehicle.state), sat)
        assert rig.ctl.saturated and rig.ctl.allocator.saturation_positive[2]
        integrals.append(rig.ctl.integrators["rate"][2])
    assert max(integrals) == integrals[0]  # frozen while yaw is saturated positively


def test_thrust_curve_inverts_the_motor_model():
    af = Airframe.load("x500")
    curve = ThrustCurve(af)
    for t in (0.05, 0.3, af.hover_thrust_fraction, 0.9, 1.0):
        u = curve.command(t)
        w = af.speed_for_command(u)
        assert af.thrust_coefficient_n_s2_rad2 * w * w * 4 == pytest.approx(t * af.max_thrust_n, rel=1e-12)
    assert curve.command(af.hover_thrust_fraction) == pytest.approx(af.hover_command, rel=1e-12)
    assert curve.command(0.0) == 0.0 and curve.command(1.5) == 1.0 and math.isnan(curve.command(math.nan))


def test_rotor_parameter_change_rebuilds_the_allocator():
    af = Airframe.load("x500")
    store = ParamStore(load_definitions(X500_DEFAULTS))
    ctl = MulticopterControl(af, store)
    est = EstimatedState(0, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    ctl.update(CONTROL_DT, est, RateSetpoint((0.0, 0.0, 0.0), 0.5))
    old = ctl.allocator
    assert store.set("CA_ROTOR0_KM", 0.03).ok
    ctl.update(CONTROL_DT, est, RateSetpoint((0.0, 0.0, 0.0), 0.5))
    assert ctl.allocator is not old and ctl.allocator.effectiveness[2, 0] == pytest.approx(8.549 * 0.03)


def test_attitude_law_matches_px4_on_simple_cases():
    store = ParamStore(load_definitions(X500_DEFAULTS))
    att = AttitudeControl(bind(store, AttitudeControlConfig, ATTITUDE_PARAMS))
    level = (1.0, 0.0, 0.0, 0.0)
    r = att.update(level, euler_to_quat(0.1, 0.0, 0.0))
    assert r[0] == pytest.approx(6.5 * 2 * math.sin(0.05)) and r[1:] == pytest.approx((0.0, 0.0), abs=1e-12)
    # a yaw error is weighted by MC_YAW_WEIGHT and the gain compensated: 2.8 / 0.4 * 2 sin(0.4 * 0.2 / 2)
    r = att.update(level, euler_to_quat(0.0, 0.0, 0.2))
    assert r[2] == pytest.approx(2.8 / 0.4 * 2 * math.sin(0.4 * 0.1))
    assert r[:2] == pytest.approx((0.0, 0.0), abs=1e-12)
    # rates limited, yaw-rate feed-forward about NED down
    assert att.update(level, euler_to_quat(2.0, 0.0, 0.0))[0] == pytest.approx(math.radians(220.0))
    assert att.update(level, level, 0.7) == pytest.approx((0.0, 0.0, 0.7))


def test_thrust_to_attitude_points_body_z_against_thrust():
    q = thrust_to_attitude(0.0, 0.0, -0.6, 0.5)
    assert q == pytest.approx(euler_to_quat(0.0, 0.0, 0.5))
    q = thrust_to_attitude(0.3, 0.0, -0.3, 0.0)  # thrust forward-up: pitch nose down 45 deg
    assert q == pytest.approx(euler_to_quat(0.0, -math.pi / 4, 0.0))
