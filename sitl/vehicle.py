"""One multirotor (3 to 8 rotors) in its environment: motor commands in, rigid-body state out.

Each step runs the fixed pipeline: commands -> rotor speed targets -> wind and air
(refreshed at 100 Hz) -> RK4 of the packed state (dynamics.py) -> quaternion
renormalisation -> ground contact (ground.py). Time is integer microseconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from . import air_kernel as ak
from . import flight_kernel as fk
from . import physics_kernel as pk
from . import stretch_layout as sl
from .airframe import Airframe
from .atmosphere import isa
from .battery import Battery, BatteryConfig, rotor_power_coefficient
from .dynamics import (
    N_RIGID,
    Decay,
    Floats,
    Inputs,
    make_derivative,
    motor_decay,
    ned_to_frd,
    normalize_quaternion,
)
from .environment import Environment
from .ground import GROUND_DOWN_M
from .noise import RunRandom
from .rotation import Quat, Vec3, euler_to_quat, quat_to_euler
from .sensors import CrashReading
from .sim_battery import SimBattery
from .wind import WindConfig, WindModel, check_sample

WIND_UPDATE_US = 10_000  # wind, turbulence and air density refresh at 100 Hz
CRASH_IMPACT_SPEED_M_S = 4.0  # a touchdown faster than this is a crash (docs/battery.md §3)
CRASH_TILT_COS = 0.5  # ... and so is one tilted more than 60 degrees


@dataclass(frozen=True)
class VehicleState:
    """A snapshot of the true state (NED world, FRD body, SI)."""

    t_us: int
    position_ned: Vec3
    velocity_ned: Vec3
    quaternion: Quat  # (w, x, y, z), FRD -> NED
    rate_frd: Vec3
    rotor_speeds: tuple[float, ...]  # rad/s, one per rotor (Airframe.num_rotors), PX4 motor order
    on_ground: bool

    @property
    def euler(self) -> Vec3:
        """(roll, pitch, yaw) in radians, Z-Y-X."""
        return quat_to_euler(self.quaternion)

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6


@dataclass(frozen=True)
class Contact:
    """What the ground did: the land detector and crash reports read this."""

    on_ground: bool
    touchdowns: int
    last_impact_speed_m_s: float
    crashed: bool


class Vehicle:
    """A multirotor stepped with normalized motor commands, one per rotor (see airframe.py for
    the mapping; motor_failed has one flag per rotor).

    battery=None is an ideal supply; a BatteryConfig (or a Battery, e.g. part-charged) is
    drained by the rotors' power and scales the motors' speed span (battery.py); a SimBattery
    (sim_battery.py) drains by time armed and never touches the motors (docs/battery.md).
    Every crash touchdown is kept in `crashes` (sensors.CrashReading), in order.
    """

    def __init__(
        self,
        airframe: Airframe,
        environment: Environment | None = None,
        *,
        position_ned: Sequence[float] = (0.0, 0.0, 0.0),
        velocity_ned: Sequence[float] = (0.0, 0.0, 0.0),
        euler: Sequence[float] | None = None,
        quaternion: Sequence[float] | None = None,
        rate_frd: Sequence[float] = (0.0, 0.0, 0.0),
        rotor_speeds: Sequence[float] | None = None,
        seed: int = 0,
        random: RunRandom | None = None,
        battery: BatteryConfig | Battery | SimBattery | None = None,
    ):
        self.airframe = airframe
        self.environment = environment if environment is not None else Environment()
        if quaternion is None:
            quaternion = euler_to_quat(*euler) if euler is not None else (1.0, 0.0, 0.0, 0.0)
        n = self.num_rotors = airframe.num_rotors
        if rotor_speeds is None:
            rotor_speeds = (0.0,) * n
        values = [*position_ned, *velocity_ned, *quaternion, *rate_frd, *rotor_speeds]
        if len(values) != N_RIGID + n or not all(math.isfinite(float(v)) for v in values):
            raise ValueError(f"initial state needs 3+3+4+3+{n} finite numbers ({n} rotor speeds for {airframe.name})")
        if not all(0.0 <= w <= airframe.speed_max_rad_s for w in rotor_speeds):
            raise ValueError(f"rotor_speeds must lie in [0, {airframe.speed_max_rad_s}] rad/s")
        if position_ned[2] > GROUND_DOWN_M:
            raise ValueError(f"position_ned down = {position_ned[2]} m is below the ground (down <= 0)")
        x0 = normalize_quaternion(tuple(float(v) for v in values))
        # The packed state lives in float64 arrays the compiled kernel advances in place
        # (physics_kernel.py, docs/speed.md §3); packed_state hands out a tuple of it.
        par = pk.pack_params(airframe, self.environment.gravity_m_s2, self.environment.ground_friction)
        x_at, xp_at, cmd_at, inp_at, st_at, wk_at, par_at = pk.layout(n)
        self._buf = buf = np.zeros(par_at + len(par), dtype=np.float64)
        buf[par_at:] = par
        self._xa, self._xp = buf[x_at:xp_at], buf[xp_at:cmd_at]  # views: the state, and before the last step
        self._cmd_arr, self._inp, self._st = buf[cmd_at:inp_at], buf[inp_at:st_at], buf[st_at:wk_at]
        self._xa[:] = x0
        self._x: Floats | None = x0  # the tuple of _xa, made when asked for (None: stale)
        self._stepped = False
        self._f = make_derivative(airframe, self.environment.gravity_m_s2)
        self._random = random if random is not None else RunRandom(seed)
        self.t_us = 0
        # the wind and the density ratio held over a step live in the inputs (the air update writes
        # them there, air_kernel.air_update); until the first update, the steady wind at sea level
        self._inp[pk.I_WIND : pk.I_WIND + 3] = self.environment.wind.steady_ned_m_s
        self._inp[pk.I_RHO] = 1.0
        self._no_sensors = np.full(sl.ROWS, float(1 << 62))  # step_many's sensor array when it samples none
        # the commands last mapped to speed targets, and what the mapping depended on
        self._cmd_in: tuple[float, ...] | None = None
        self._cmd_failed: list[bool] = []
        self._decay: dict[int, Decay] = {}  # motor lag factors per step length
        self._step_arg_s = math.nan  # the last dt_s given to step(), and what it converts to
        self._step_us = 0
        self._step_s = 0.0
        self._step_decay: Decay = (0.0, 0.0, 0.0, 0.0)  # set with the first step's length
        self.motor_failed = [False] * n
        self.force_ext_frd_n: Vec3 = (0.0, 0.0, 0.0)
        self.moment_ext_frd_nm: Vec3 = (0.0, 0.0, 0.0)
        self._force_in: Vec3 | None = None  # the external wrench last written into the inputs
        self._moment_in: Vec3 | None = None
        on_ground = x0[2] >= GROUND_DOWN_M
        self._st[pk.S_ON_GROUND] = on_ground
        self._st[pk.S_SUPPORTED] = on_ground and x0[5] >= 0
        self._touchdowns = 0
        self._last_impact = 0.0
        self._crashed = False
        self.crashes: list[CrashReading] = []
        # Supply: None is ideal (no sag, no drain); a battery is drained and sags at 100 Hz.
        self.battery = Battery(battery) if isinstance(battery, BatteryConfig) else battery
        self._power_coeff = rotor_power_coefficient(airframe, self.battery.config) if self.battery is not None else 0.0
        self._battery_t_us = 0
        self._speed_min = airframe.speed_min_rad_s
        self._speed_span = airframe.speed_max_rad_s - airframe.speed_min_rad_s
        self._wind_model = self._new_wind_model(self.environment.wind, 0)

    # ---- stepping ----
    def step(self, dt_s: float, commands: Sequence[float]) -> None:
        """Advance dt_s seconds holding the normalized motor commands (NaN = stopped)."""
        if dt_s != self._step_arg_s:  # the step length rarely changes: convert it once
            self._set_step_length(dt_s)
        self._hold(tuple(commands))
        st = self._st
        if st[pk.S_FIXED] == 0.0:  # else resting, nothing changed: the step would change nothing
            pk.advance(self._buf, self.num_rotors, 1)
            self._x = None
            self._stepped = True
            if st[pk.S_TOUCHDOWN] != 0.0:
                self.t_us += self._step_us
                self._touchdown()
                return
        self.t_us += self._step_us

    def step_many(self, dt_s: float, commands: Sequence[float], count: int, sensors: pk.Arr | None = None) -> None:
        """Advance count steps of dt_s seconds holding the commands: the same as count step()
        calls, in one compiled call (flight_kernel.run, the air updated inside it) until Python
        must act: a touchdown to book, a battery to drain, the air's normals to refill.

        sensors, a sensor suite's kernel array (SensorSuite.kernel), has the IMU, magnetometer and
        barometer sampled at their ticks in the same call; then the steps stop early at a tick
        where the kernel left a sample to the caller (docs/speed.md §5)."""
        if dt_s != self._step_arg_s:
            self._set_step_length(dt_s)
        dt_us, held = self._step_us, tuple(commands)
        buf, n, st, wind = self._buf, self.num_rotors, self._st, self._wind_model.state
        sensed = sensors if sensors is not None else self._no_sensors
        while count > 0:
            self._hold_inputs(held)
            steps = fk.run(buf, n, count, self.t_us, dt_us, wind, sensed)
            self._next_air_us = int(wind[sl.W_NEXT_US])
            if steps:
                self._x = None
                self._stepped = True
                self.t_us += steps * dt_us
                count -= steps
            if st[pk.S_TOUCHDOWN] != 0.0:
                self._touchdown()
            if count:
                if sensors is not None and sensors[sl.K_LEFT] != 0.0:
                    return  # a sample the kernel left to the caller
                if self.t_us >= self._next_air_us:
                    self._update_air()  # an air update the kernel left to Python

    def _hold(self, commands: tuple[float, ...]) -> None:
        """Bring what the next steps hold up to date: the air (at 100 Hz), the speed targets of
        the commands, the external wrench (each written into the kernel's buffer when it changes)."""
        if self.t_us >= self._next_air_us:
            self._update_air()
        self._hold_inputs(commands)

    def _hold_inputs(self, commands: tuple[float, ...]) -> None:
        """_hold without the air (flight_kernel.run updates it)."""
        if commands != self._cmd_in or self.motor_failed != self._cmd_failed:
            self._map_commands(commands)  # commands are held for several steps: map them once
        if self._force_in is not self.force_ext_frd_n or self._moment_in is not self.moment_ext_frd_nm:
            self._renew_inputs()

    def _set_step_length(self, dt_s: float) -> None:
        """Whole microseconds of a step of dt_s, its length in seconds and its motor lag factors."""
        dt_us = round(dt_s * 1e6)
        if dt_us <= 0:
            raise ValueError(f"dt_s must be at least 1 us, got {dt_s}")
        decay = self._decay.get(dt_us)
        if decay is None:
            decay = self._decay[dt_us] = motor_decay(self.airframe, dt_us * 1e-6)
        self._step_arg_s, self._step_us, self._step_s, self._step_decay = dt_s, dt_us, dt_us * 1e-6, decay
        self._renew_inputs()

    def _renew_inputs(self) -> None:
        """Write the inputs held over a step into the kernel's buffer (the wind and density are the
        air update's). Only a change, bit for bit, clears its S_FIXED (the idle fast path holds
        while nothing changes: a steady wind sampled again is no change)."""
        self._force_in, self._moment_in = self.force_ext_frd_n, self.moment_ext_frd_nm
        held = np.array(
            (*self.force_ext_frd_n, *self.moment_ext_frd_nm, self._step_s) + self._step_decay, dtype=np.float64
        )
        inp = self._inp
        wrench, rest = inp[pk.I_FORCE : pk.I_RHO], inp[pk.I_DT :]
        if held.tobytes() != wrench.tobytes() + rest.tobytes():
            wrench[:] = held[:6]
            rest[:] = held[6:]
            self._st[pk.S_FIXED] = 0.0

    def _map_commands(self, commands: tuple[float, ...]) -> None:
        """Rotor speed targets (rad/s) for normalized commands; a NaN or failed motor stops.

        One command per rotor; extra commands (e.g. a firmware's unused outputs) are ignored.
        The mapping is kept until the commands, the failed motors or the motors' speed range
        (battery sag, _update_battery) change.
        """
        n = self.num_rotors
        if len(commands) < n or len(self.motor_failed) != n:
            raise ValueError(
                f"{self.airframe.name} has {n} rotors: got {len(commands)} motor commands"
                if len(commands) < n
                else f"motor_failed has {len(self.motor_failed)} flags for {n} rotors"
            )
        failed = self.motor_failed
        wmin, span = self._speed_min, self._speed_span
        self._cmd_in, self._cmd_failed = commands, list(failed)
        cmd = []
        for i in range(n):
            u = commands[i]
            if u != u or failed[i]:
                cmd.append(0.0)
            else:
                cmd.append(wmin + (0.0 if u < 0.0 else 1.0 if u > 1.0 else u) * span)
        self._cmd_arr[:] = cmd
        self._st[pk.S_FIXED] = 0.0

    def _touchdown(self) -> None:
        """Book the touchdown the kernel stopped at (its contact is applied): a crash if too fast
        or too tilted (docs/battery.md §3), judged on the attitude the free step reached."""
        st = self._st
        st[pk.S_TOUCHDOWN] = 0.0  # booked
        self._touchdowns += 1
        impact = self._last_impact = float(st[pk.S_IMPACT])
        north, east, qx, qy = st[pk.S_TOUCH_AT : pk.S_TOUCH_AT + 4].tolist()
        r22 = 1 - 2 * (qx**2 + qy**2)  # cos(tilt)
        if impact > CRASH_IMPACT_SPEED_M_S or r22 < CRASH_TILT_COS:
            self._crashed = True
            tilt = math.acos(max(-1.0, min(1.0, r22)))
            self.crashes.append(CrashReading(self.t_us, impact, tilt, (north, east, GROUND_DOWN_M)))

    def _update_air(self) -> None:
        """The 100 Hz air update (air_kernel.air_update: the wind at the airspeed through the air,
        the density at the altitude), then the battery's."""
        model = self._wind_model
        status = ak.air_update(self._buf, self.num_rotors, self.t_us, model.state)
        if status == ak.AIR_REFILL:
            model.refill()
            status = ak.air_update(self._buf, self.num_rotors, self.t_us, model.state)
        if status != ak.AIR_OK:  # outside the models: raise what they raise
            x, w0 = self.packed_state, self.wind_ned_m_s
            airspeed = math.sqrt((x[3] - w0[0]) ** 2 + (x[4] - w0[1]) ** 2 + (x[5] - w0[2]) ** 2)
            check_sample(WIND_UPDATE_US * 1e-6, -x[2], airspeed)
            isa(self.environment.home.alt_m - x[2])
            raise AssertionError(f"the air update failed at {x}")  # unreachable: one of them raised
        self._next_air_us = int(model.state[sl.W_NEXT_US])
        if self.battery is not None:
            self._update_battery()

    def _update_battery(self) -> None:
        """Drain the pack for the time since the last update at the rotors' power; rescale the motors."""
        b, af = self.battery, self.airframe
        assert b is not None, "called only with a battery"
        cubes = 0.0
        for w in self.packed_state[N_RIGID:]:  # left to right, as the 4-rotor sum was written out before
            cubes += w * w * w
        power_w = self._power_coeff * cubes
        b.draw((self.t_us - self._battery_t_us) * 1e-6, power_w)
        self._battery_t_us = self.t_us
        scale = b.speed_scale  # sag lowers the top speed; an empty pack stops the motors
        speed_min = af.speed_min_rad_s if scale > 0.0 else 0.0
        speed_span = (af.speed_max_rad_s - af.speed_min_rad_s) * scale
        if speed_min != self._speed_min or speed_span != self._speed_span:
            self._speed_min, self._speed_span = speed_min, speed_span
            self._cmd_in = None  # map the commands again for the new speed range

    def set_wind(self, config: WindConfig) -> None:
        """Blow `config` from now on (a test changing the weather mid-flight: sitl_pytest's
        set_wind, docs/pytest_plugin.md §4): a new model on the run's seeded wind stream,
        sampled at the next step. Never called in a flight that does not ask for it."""
        self.environment = replace(self.environment, wind=config)
        self._wind_model = self._new_wind_model(config, self.t_us)

    def _new_wind_model(self, config: WindConfig, first_update_us: int) -> WindModel:
        """A wind model on the run's wind stream, its air updates scheduled every WIND_UPDATE_US from
        first_update_us, made inside the compiled stretches unless a battery drains at each."""
        model = WindModel(config, self._random.generator("wind"))
        w = model.state
        w[sl.W_NEXT_US], w[sl.W_PERIOD_US] = first_update_us, WIND_UPDATE_US
        w[sl.W_HOME_ALT], w[sl.W_IN_KERNEL] = self.environment.home.alt_m, self.battery is None
        self._next_air_us = first_update_us  # W_NEXT_US as an int, for step()'s check
        return model

    # ---- what the world sees ----
    @property
    def state(self) -> VehicleState:
        x = self.packed_state
        # slices of the packed state have the fields' lengths (dynamics.py's layout)
        return VehicleState(self.t_us, x[0:3], x[3:6], x[6:10], x[10:13], x[13:], bool(self._st[pk.S_ON_GROUND]))  # type: ignore[arg-type]

    @property
    def packed_state(self) -> Floats:
        """The (13 + num_rotors)-float packed state (layout in dynamics.py), for tests and logging."""
        x = self._x
        if x is None:
            x = self._x = tuple(self._xa.tolist())
        return x

    @property
    def contact(self) -> Contact:
        st = self._st
        return Contact(bool(st[pk.S_ON_GROUND]), self._touchdowns, self._last_impact, self._crashed)

    @property
    def wind_ned_m_s(self) -> Vec3:
        """The wind NED (m/s) held over the present step."""
        n, e, d = self._inp[pk.I_WIND : pk.I_WIND + 3].tolist()
        return (n, e, d)

    def specific_force_frd(self) -> Vec3:
        """Non-gravitational acceleration in FRD (m/s^2): what an ideal accelerometer reads.

        Airborne it is the mean acceleration over the last step (the RK4 velocity change
        over dt, what a band-limited IMU integrates) minus gravity; resting on the ground
        the ground carries the weight, so it is -g along NED down.
        """
        x = self.packed_state
        g = self.environment.gravity_m_s2
        q = x[6:10]
        if self._st[pk.S_SUPPORTED] != 0.0:
            return ned_to_frd(q, (0.0, 0.0, -g))
        if not self._stepped:  # before the first step: the dynamics at the current state
            inp = Inputs(self.wind_ned_m_s, self.force_ext_frd_n, self.moment_ext_frd_nm, self._inp[pk.I_RHO].item())
            d = self._f(x[:13], x[13:], inp)
            return ned_to_frd(q, (d[3], d[4], d[5] - g))
        x0 = self._xp.tolist()
        k = 1.0 / self._step_s
        return ned_to_frd(q, ((x[3] - x0[3]) * k, (x[4] - x0[4]) * k, (x[5] - x0[5]) * k - g))

    def thrust_n(self) -> float:
        """Total rotor thrust (N) at the current rotor speeds."""
        kf = self.airframe.thrust_coefficient_n_s2_rad2
        return kf * sum(w * w for w in self.packed_state[N_RIGID:])
