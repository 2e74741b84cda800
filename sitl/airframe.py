"""Airframes: one strict TOML file is the whole multirotor (3 to 8 rotors).

The file holds what can be measured or looked up: mass and inertia, each rotor's position,
spin and (if tilted) thrust axis, the motor and rotor constants, body drag, the battery, and
the autopilot tuning a vehicle needs as PX4 / ArduPilot parameter overrides ([px4],
[ardupilot] tables, as PX4's airframe scripts). Everything else (hover speed, hover command,
the effectiveness of each rotor, the parameters a firmware is given) is derived from it, never
stored twice. docs/airframes.md describes the format and how to add a vehicle.

Frames: rotor positions in body FRD (metres from the centre of mass). A rotor's spin is
'ccw' or 'cw' seen from above; a CCW rotor's reaction moment on the body is +Z (FRD, nose
right), as PX4's positive CA_ROTORn_KM. A rotor's thrust acts along its unit axis (FRD,
default (0, 0, -1): straight up); its reaction moment acts along minus that axis times spin.

Motor command mapping (documented for every firmware bridge): a normalized command
u in [0, 1] asks for rotor speed w_min + u (w_max - w_min) rad/s, linear in speed as
PX4's Gazebo motor model does (so thrust ~ speed^2 is quadratic in u); NaN means the
motor is stopped (disarmed, as PX4's actuator_motors NaN), which asks for 0 rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .battery import BatteryConfig
from .strict_toml import ConfigError, Table, parse

GRAVITY_M_S2 = 9.80665
PRESET_DIR = "airframes"
MIN_ROTORS, MAX_ROTORS = 3, 8
COINCIDENT_M = 0.01  # two rotors closer than this are one rotor written twice
UP_FRD = (0.0, 0.0, -1.0)
PARAM_NAME_CHARS = set("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")
BATTERY_KEYS = (
    "capacity_mah",
    "cells",
    "internal_resistance_ohm",
    "v_full_cell",
    "v_empty_cell",
    "motor_efficiency",
    "shaft_torque_scale",
    "avionics_current_a",
)


class AirframeError(ConfigError):
    """A bad airframe file; the message names the file and the key."""


@dataclass(frozen=True)
class Rotor:
    position_frd_m: tuple[float, float, float]
    spin: int  # +1 counter-clockwise seen from above, -1 clockwise
    axis_frd: tuple[float, float, float] = UP_FRD  # unit thrust direction (tilted rotors lean it)


@dataclass(frozen=True)
class Airframe:
    """A multirotor. Rotors are in the autopilot's motor order (index 0 is PX4's motor 1)."""

    name: str
    mass_kg: float
    inertia_kg_m2: tuple[tuple[float, float, float], ...]
    rotors: tuple[Rotor, ...]
    thrust_coefficient_n_s2_rad2: float  # T = k_f w^2
    moment_per_thrust_m: float  # reaction moment = this * T, signed by spin
    speed_min_rad_s: float
    speed_max_rad_s: float
    time_constant_up_s: float
    time_constant_down_s: float
    drag_linear_n_s_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_quadratic_n_s2_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotor_drag_n_s_m_rad: float = 0.0
    battery: BatteryConfig = BatteryConfig()
    # Firmware parameter overrides (name, value), applied on top of what is derived from the
    # file: per-airframe tuning, as PX4's airframe scripts set it. Names are checked by the
    # firmware side (firmware_bridge), which knows the parameter tables.
    px4_params: tuple[tuple[str, float], ...] = ()
    ardupilot_params: tuple[tuple[str, float], ...] = ()
    description: str = ""
    source: str = "<memory>"

    @classmethod
    def load(cls, name_or_path: str | Path) -> Airframe:
        """A preset by name (see presets()) or a path to a TOML file."""
        text = str(name_or_path)
        path = Path(text)
        if path.suffix == ".toml" or path.exists():
            if not path.is_file():
                raise AirframeError(f"{path}: no such airframe file")
            try:
                content = path.read_text()
            except (OSError, UnicodeDecodeError) as e:
                raise AirframeError(f"{path}: cannot read: {e}") from None
            return cls.from_toml(content, source=str(path))
        pkg = resources.files("sitl") / PRESET_DIR / f"{text}.toml"
        if not pkg.is_file():
            raise AirframeError(f"unknown airframe '{text}': presets are {', '.join(presets())}")
        return cls.from_toml(pkg.read_text(), source=f"{text}.toml")

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>") -> Airframe:
        return cls.from_table(parse(text, source, AirframeError))

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> Airframe:
        return cls.from_table(Table(data, source, "", AirframeError))

    @classmethod
    def from_table(cls, t: Table) -> Airframe:
        name = t.text("name")
        description = t.text("description", "")
        body, motors, rotor_tables = t.table("body"), t.table("motors"), t.tables("rotors")
        battery = _battery(t.table("battery", {}))
        px4, ardupilot = _overrides(t.table("px4", {})), _overrides(t.table("ardupilot", {}))
        t.done()
        values: dict[str, Any] = dict(
            mass_kg=body.number("mass_kg"),
            inertia_kg_m2=body.matrix3("inertia_kg_m2"),
            drag_linear_n_s_m=body.vec3("drag_linear_n_s_m", (0.0, 0.0, 0.0)),
            drag_quadratic_n_s2_m2=body.vec3("drag_quadratic_n_s2_m2", (0.0, 0.0, 0.0)),
        )
        body.done()
        for key in (
            "thrust_coefficient_n_s2_rad2",
            "moment_per_thrust_m",
            "speed_min_rad_s",
            "speed_max_rad_s",
            "time_constant_up_s",
            "time_constant_down_s",
        ):
            values[key] = motors.number(key)
        values["rotor_drag_n_s_m_rad"] = motors.number("rotor_drag_n_s_m_rad", 0.0)
        motors.done()
        rotors = []
        for rt in rotor_tables:
            pos = rt.vec3("position_frd_m")
            spin = rt.text("spin")
            if spin not in ("ccw", "cw"):
                raise rt.fail("spin", f"expected 'ccw' or 'cw', got '{spin}'")
            axis = rt.vec3("axis_frd", UP_FRD)
            norm = math.sqrt(sum(c * c for c in axis))
            if not norm > 1e-6 or axis[2] >= 0.0:
                raise rt.fail("axis_frd", f"expected a thrust direction with an upward (-Z) part, got {list(axis)}")
            rt.done()
            unit = UP_FRD if axis == UP_FRD else tuple(c / norm for c in axis)
            rotors.append(Rotor(pos, 1 if spin == "ccw" else -1, unit))  # type: ignore[arg-type]
        af = cls(
            name=name,
            rotors=tuple(rotors),
            battery=battery,
            px4_params=px4,
            ardupilot_params=ardupilot,
            description=description,
            source=t.source,
            **values,
        )
        af.validate()
        return af

    def validate(self) -> None:
        """Physical checks; each failure names the file and the key."""
        s = self.source
        if not self.mass_kg > 0:
            raise AirframeError(f"{s}: body.mass_kg must be positive, got {self.mass_kg}")
        m = np.array(self.inertia_kg_m2, dtype=float)
        if not np.allclose(m, m.T, rtol=0, atol=1e-12):
            raise AirframeError(f"{s}: body.inertia_kg_m2 must be symmetric")
        eig = np.linalg.eigvalsh(m)
        if not np.all(eig > 0):
            raise AirframeError(f"{s}: body.inertia_kg_m2 is not positive definite (eigenvalues {eig.tolist()})")
        a, b, c = sorted(eig)
        if a + b < c * (1 - 1e-9):
            raise AirframeError(
                f"{s}: body.inertia_kg_m2 breaks the triangle inequality of a rigid body "
                f"(principal moments {eig.tolist()})"
            )
        n = len(self.rotors)
        if not MIN_ROTORS <= n <= MAX_ROTORS:
            raise AirframeError(f"{s}: rotors: a multirotor here has {MIN_ROTORS} to {MAX_ROTORS} [[rotors]], got {n}")
        for key in ("thrust_coefficient_n_s2_rad2", "speed_max_rad_s"):
            if not getattr(self, key) > 0:
                raise AirframeError(f"{s}: motors.{key} must be positive, got {getattr(self, key)}")
        for key in (
            "moment_per_thrust_m",
            "speed_min_rad_s",
            "time_constant_up_s",
            "time_constant_down_s",
            "rotor_drag_n_s_m_rad",
        ):
            if not getattr(self, key) >= 0:
                raise AirframeError(f"{s}: motors.{key} must be >= 0, got {getattr(self, key)}")
        if not self.speed_min_rad_s < self.speed_max_rad_s:
            raise AirframeError(f"{s}: motors.speed_min_rad_s must be below motors.speed_max_rad_s")
        for key in ("drag_linear_n_s_m", "drag_quadratic_n_s2_m2"):
            if min(getattr(self, key)) < 0:
                raise AirframeError(f"{s}: body.{key} must be >= 0 on every axis")
        for i, ri in enumerate(self.rotors):
            for j in range(i):
                d = math.dist(ri.position_frd_m, self.rotors[j].position_frd_m)
                if d < COINCIDENT_M:
                    raise AirframeError(
                        f"{s}: rotors[{i}].position_frd_m: rotors {j + 1} and {i + 1} coincide "
                        f"({d * 1000:.1f} mm apart, less than {COINCIDENT_M * 1000:.0f} mm)"
                    )
        self._check_authority()
        self._check_hover()

    def _check_authority(self) -> None:
        """Roll, pitch, yaw and thrust must be commandable independently (rank 4)."""
        b = np.array(self.effectiveness)
        s = self.source
        if np.linalg.matrix_rank(b[[0, 1, 5]], tol=1e-9 * max(1.0, float(np.abs(b).max()))) < 3:
            raise AirframeError(
                f"{s}: rotors.position_frd_m: the rotors cannot make roll and pitch torque independently "
                f"(all in a line through the centre of mass?)"
            )
        if np.linalg.matrix_rank(b[[0, 1, 2, 5]], tol=1e-9 * max(1.0, float(np.abs(b).max()))) < 4:
            raise AirframeError(
                f"{s}: rotors.spin: no yaw authority: with these spins, positions and motors.moment_per_thrust_m "
                f"the rotors cannot make a yaw torque without also rolling, pitching or changing thrust"
            )

    def _check_hover(self) -> None:
        """The least-norm hover solution (what a pseudo-inverse allocator flies) must be in range."""
        s = self.source
        weight = self.mass_kg * GRAVITY_M_S2
        if self.max_thrust_n <= weight:
            raise AirframeError(
                f"{s}: motors.speed_max_rad_s: cannot hover: full thrust {self.max_thrust_n:.2f} N "
                f"({len(self.rotors)} x k_f x speed_max^2 along the rotor axes) is not above the weight "
                f"{weight:.2f} N (body.mass_kg)"
            )
        b = np.array(self.effectiveness)
        target = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -weight])
        w2 = np.linalg.pinv(b) @ target
        residual = float(np.abs(b @ w2 - target).max())
        if residual > 1e-6 * weight:
            raise AirframeError(
                f"{s}: rotors.axis_frd: cannot hover: the tilted rotors leave {residual:.3g} N or N m "
                f"of force or torque that no combination of thrusts cancels"
            )
        for i, v in enumerate(w2):
            if v < 0:
                raise AirframeError(
                    f"{s}: rotors[{i}].spin: spin directions do not balance: to hover with no net torque "
                    f"rotor {i + 1} would need negative thrust"
                )
        wmin, wmax = self.speed_min_rad_s, self.speed_max_rad_s
        for i, v in enumerate(w2):
            w = math.sqrt(v)
            if not wmin < w < wmax:
                # name the bound it crosses: one rotor can need more than the top speed even when
                # all of them together lift more than the weight (a mass off the rotors' centre)
                key = "speed_min_rad_s" if w <= wmin else "speed_max_rad_s"
                raise AirframeError(
                    f"{s}: motors.{key}: hover throttle outside the motor range: rotor {i + 1} "
                    f"hovers at {w:.1f} rad/s, outside ({wmin:g}, {wmax:g}) rad/s"
                )

    # ---- derived quantities, computed once ----
    @cached_property
    def num_rotors(self) -> int:
        return len(self.rotors)

    @cached_property
    def max_thrust_n(self) -> float:
        """Upward (-Z) thrust of all rotors at full speed."""
        kf = self.thrust_coefficient_n_s2_rad2
        return sum(-r.axis_frd[2] for r in self.rotors) * kf * self.speed_max_rad_s**2

    @cached_property
    def hover_speeds_rad_s(self) -> tuple[float, ...]:
        """Each rotor's speed in hover (standard g): the least-norm solution of zero torque and
        thrust = weight, as a pseudo-inverse allocator finds it; all equal on a symmetric frame."""
        b = np.array(self.effectiveness)
        w2 = np.linalg.pinv(b) @ np.array([0.0, 0.0, 0.0, 0.0, 0.0, -self.mass_kg * GRAVITY_M_S2])
        return tuple(math.sqrt(max(float(v), 0.0)) for v in w2)

    @cached_property
    def hover_speed_rad_s(self) -> float:
        """Rotor speed at which the rotors, all at one speed, carry the weight (standard g)."""
        kf = self.thrust_coefficient_n_s2_rad2
        return math.sqrt(self.mass_kg * GRAVITY_M_S2 / (sum(-r.axis_frd[2] for r in self.rotors) * kf))

    @cached_property
    def hover_command(self) -> float:
        """Normalized motor command for hover, by the linear speed mapping above."""
        return self.command_for_speed(self.hover_speed_rad_s)

    @cached_property
    def hover_thrust_fraction(self) -> float:
        """Hover thrust over full thrust (PX4's MPC_THR_HOVER in a linear thrust model)."""
        return self.mass_kg * GRAVITY_M_S2 / self.max_thrust_n

    def command_for_speed(self, speed_rad_s: float) -> float:
        return (speed_rad_s - self.speed_min_rad_s) / (self.speed_max_rad_s - self.speed_min_rad_s)

    def speed_for_command(self, u: float) -> float:
        """Commanded rotor speed (rad/s) for a normalized command; NaN stops the motor."""
        if u != u:
            return 0.0
        u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
        return self.speed_min_rad_s + u * (self.speed_max_rad_s - self.speed_min_rad_s)

    @cached_property
    def effectiveness(self) -> tuple[tuple[float, ...], ...]:
        """6 x n: body moment (FRD, N m) and force (FRD, N) per w_i^2 of each rotor.

        Rows: moment x, y, z, force x, y, z. Rotor i at r_i with unit thrust axis a_i makes
        force k_f w^2 a_i and moment k_f w^2 (r_i x a_i - spin_i k_m a_i). For an upright rotor
        (a = (0, 0, -1)) that is (-y_i, x_i, spin_i k_m) k_f w^2: for 001's '+' layout exactly
        001 eqs 49-51 (and eq 52's thrust, taken as a magnitude along -Z; see dynamics.py).
        """
        kf, km = self.thrust_coefficient_n_s2_rad2, self.moment_per_thrust_m
        cols = []
        for r in self.rotors:
            (x, y, z), (ax, ay, az), sp = r.position_frd_m, r.axis_frd, r.spin
            cols.append(
                (
                    kf * (y * az - z * ay - sp * km * ax),
                    kf * (z * ax - x * az - sp * km * ay),
                    kf * (x * ay - y * ax - sp * km * az),
                    kf * ax,
                    kf * ay,
                    kf * az,
                )
            )
        return tuple(tuple(c[k] for c in cols) for k in range(6))

    @cached_property
    def moment_matrix(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Body moment (FRD, N m) per w_i^2 for each rotor: tau = M @ w^2 (effectiveness rows 0-2)."""
        e = self.effectiveness
        return (e[0], e[1], e[2])

    @cached_property
    def force_matrix(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Body force (FRD, N) per w_i^2 for each rotor: F = M @ w^2 (effectiveness rows 3-5)."""
        e = self.effectiveness
        return (e[3], e[4], e[5])

    @cached_property
    def upright(self) -> bool:
        """Whether every rotor thrusts straight up (-Z): then the force is (0, 0, -k_f sum w^2)."""
        return all(r.axis_frd == UP_FRD for r in self.rotors)

    @cached_property
    def inertia_inverse(self) -> tuple[tuple[float, float, float], ...]:
        inv = np.linalg.inv(np.array(self.inertia_kg_m2, dtype=float))
        return tuple((float(row[0]), float(row[1]), float(row[2])) for row in inv)


def _battery(t: Table) -> BatteryConfig:
    """The [battery] table (every key optional; the defaults are BatteryConfig's 5000 mAh 4S pack)."""
    defaults = BatteryConfig()
    values: dict[str, Any] = {}
    for key in BATTERY_KEYS:
        if t.has(key):
            values[key] = t.integer(key) if key == "cells" else t.number(key)
    t.done()
    if not values:
        return defaults
    try:
        return BatteryConfig(**values)
    except ValueError as e:  # BatteryConfig names the field: point at the key
        field = str(e).split(" ")[0].removeprefix("BatteryConfig.")
        key = field if field in BATTERY_KEYS else next(iter(values))
        raise t.fail(key, str(e)) from None


def _overrides(t: Table) -> tuple[tuple[str, float], ...]:
    """A [px4] / [ardupilot] table: parameter names (upper case, at most 16 characters) to numbers."""
    out = []
    for name in sorted(t.data):
        if not (isinstance(name, str) and 0 < len(name) <= 16 and set(name) <= PARAM_NAME_CHARS):
            raise t.fail(name, "expected a parameter name: upper-case letters, digits and '_', at most 16")
        v = t.raw(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise t.fail(name, f"expected a finite number, got {v!r}")
        out.append((name, v))
    t.done()
    return tuple(out)


def presets() -> list[str]:
    folder = resources.files("sitl") / PRESET_DIR
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))
