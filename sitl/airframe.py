"""Airframes: the measurable quantities of a quadrotor, loaded from strict TOML files.

Frames: rotor positions in body FRD (metres from the centre of mass). A rotor's spin is
'ccw' or 'cw' seen from above; a CCW rotor's reaction moment on the body is +Z (FRD,
nose right), as PX4's positive CA_ROTORn_KM. Derived quantities (hover speed, hover
command, allocation) are computed from the file, never stored twice.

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

from .strict_toml import ConfigError, Table, parse

GRAVITY_M_S2 = 9.80665
PRESET_DIR = "airframes"


class AirframeError(ConfigError):
    """A bad airframe file; the message names the file and the key."""


@dataclass(frozen=True)
class Rotor:
    position_frd_m: tuple[float, float, float]
    spin: int  # +1 counter-clockwise seen from above, -1 clockwise


@dataclass(frozen=True)
class Airframe:
    """A quadrotor. Rotors are in PX4 motor order (index 0 is PX4's motor 1)."""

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
    description: str = ""
    source: str = "<memory>"

    @classmethod
    def load(cls, name_or_path: str | Path) -> "Airframe":
        """A preset by name ('x500', 'seed_plus') or a path to a TOML file."""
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
    def from_toml(cls, text: str, source: str = "<string>") -> "Airframe":
        return cls.from_table(parse(text, source, AirframeError))

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> "Airframe":
        return cls.from_table(Table(data, source, "", AirframeError))

    @classmethod
    def from_table(cls, t: Table) -> "Airframe":
        name = t.text("name")
        description = t.text("description", "")
        body, motors, rotor_tables = t.table("body"), t.table("motors"), t.tables("rotors")
        t.done()
        fields: dict[str, Any] = dict(
            mass_kg=body.number("mass_kg"),
            inertia_kg_m2=body.matrix3("inertia_kg_m2"),
            drag_linear_n_s_m=body.vec3("drag_linear_n_s_m", (0.0, 0.0, 0.0)),
            drag_quadratic_n_s2_m2=body.vec3("drag_quadratic_n_s2_m2", (0.0, 0.0, 0.0)),
        )
        body.done()
        for key in ("thrust_coefficient_n_s2_rad2", "moment_per_thrust_m", "speed_min_rad_s",
                    "speed_max_rad_s", "time_constant_up_s", "time_constant_down_s"):
            fields[key] = motors.number(key)
        fields["rotor_drag_n_s_m_rad"] = motors.number("rotor_drag_n_s_m_rad", 0.0)
        motors.done()
        rotors = []
        for rt in rotor_tables:
            pos = rt.vec3("position_frd_m")
            spin = rt.text("spin")
            if spin not in ("ccw", "cw"):
                raise rt.fail("spin", f"expected 'ccw' or 'cw', got '{spin}'")
            rt.done()
            rotors.append(Rotor(pos, 1 if spin == "ccw" else -1))
        af = cls(name=name, rotors=tuple(rotors), description=description, source=t.source, **fields)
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
            raise AirframeError(
                f"{s}: body.inertia_kg_m2 is not positive definite (eigenvalues {eig.tolist()})")
        a, b, c = sorted(eig)
        if a + b < c * (1 - 1e-9):
            raise AirframeError(
                f"{s}: body.inertia_kg_m2 breaks the triangle inequality of a rigid body "
                f"(principal moments {eig.tolist()})")
        if len(self.rotors) != 4:
            raise AirframeError(f"{s}: rotors: a quadrotor needs exactly 4 [[rotors]], got {len(self.rotors)}")
        for key in ("thrust_coefficient_n_s2_rad2", "speed_max_rad_s"):
            if not getattr(self, key) > 0:
                raise AirframeError(f"{s}: motors.{key} must be positive, got {getattr(self, key)}")
        for key in ("moment_per_thrust_m", "speed_min_rad_s", "time_constant_up_s",
                    "time_constant_down_s", "rotor_drag_n_s_m_rad"):
            if not getattr(self, key) >= 0:
                raise AirframeError(f"{s}: motors.{key} must be >= 0, got {getattr(self, key)}")
        if not self.speed_min_rad_s < self.speed_max_rad_s:
            raise AirframeError(f"{s}: motors.speed_min_rad_s must be below motors.speed_max_rad_s")
        for key in ("drag_linear_n_s_m", "drag_quadratic_n_s2_m2"):
            if min(getattr(self, key)) < 0:
                raise AirframeError(f"{s}: body.{key} must be >= 0 on every axis")
        weight = self.mass_kg * GRAVITY_M_S2
        if self.max_thrust_n <= weight:
            raise AirframeError(
                f"{s}: cannot hover: full thrust {self.max_thrust_n:.2f} N (4 x k_f x speed_max^2) "
                f"is not above the weight {weight:.2f} N")

    # ---- derived quantities, computed once ----
    @cached_property
    def max_thrust_n(self) -> float:
        return len(self.rotors) * self.thrust_coefficient_n_s2_rad2 * self.speed_max_rad_s ** 2

    @cached_property
    def hover_speed_rad_s(self) -> float:
        """Rotor speed at which the four rotors together carry the weight (standard g)."""
        return math.sqrt(self.mass_kg * GRAVITY_M_S2 / (len(self.rotors) * self.thrust_coefficient_n_s2_rad2))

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
    def moment_matrix(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Body moment (FRD, N m) per w_i^2 for each rotor: tau = M @ w^2.

        Thrust k_f w^2 acts along body -Z at r_i, so r_i x (0, 0, -T) = (-y_i T, x_i T, 0);
        the reaction moment adds spin_i k_m T about +Z. For 001's '+' layout this is
        exactly 001 eqs 49-51.
        """
        kf, km = self.thrust_coefficient_n_s2_rad2, self.moment_per_thrust_m
        return (
            tuple(-r.position_frd_m[1] * kf for r in self.rotors),
            tuple(r.position_frd_m[0] * kf for r in self.rotors),
            tuple(r.spin * km * kf for r in self.rotors),
        )

    @cached_property
    def inertia_inverse(self) -> tuple[tuple[float, float, float], ...]:
        inv = np.linalg.inv(np.array(self.inertia_kg_m2, dtype=float))
        return tuple(tuple(float(v) for v in row) for row in inv)


def presets() -> list[str]:
    folder = resources.files("sitl") / PRESET_DIR
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))
