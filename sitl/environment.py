"""The world a vehicle flies in: home point, gravity, air, wind, Earth's field, ground."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .geodesy import Home
from .magnetic import MagneticField
from .wind import WindConfig

STANDARD_GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class Environment:
    """World parameters (SI). Ground is flat at home altitude; home is the NED origin."""

    home: Home = field(default_factory=Home)
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    wind: WindConfig = field(default_factory=WindConfig)
    magnetic: MagneticField = field(default_factory=MagneticField)
    ground_friction: float = 0.5  # Coulomb coefficient of the landing gear on the ground

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gravity_m_s2) and self.gravity_m_s2 >= 0):
            raise ValueError(f"gravity_m_s2 must be finite and >= 0, got {self.gravity_m_s2}")
        if not (math.isfinite(self.ground_friction) and self.ground_friction >= 0):
            raise ValueError(f"ground_friction must be finite and >= 0, got {self.ground_friction}")
