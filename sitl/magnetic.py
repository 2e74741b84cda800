"""Constant Earth magnetic field at home, in NED (tesla).

Declination is the angle of horizontal field east of true north; inclination (dip) is
positive when the field points below the horizon (northern hemisphere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class MagneticField:
    """Field declination/inclination (rad) and total strength (T). Defaults: roughly Zurich."""

    declination_rad: float = math.radians(3.0)
    inclination_rad: float = math.radians(63.3)
    strength_tesla: float = 48.5e-6

    def __post_init__(self) -> None:
        for name in ("declination_rad", "inclination_rad", "strength_tesla"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"MagneticField.{name} must be finite, got {v!r}")
        if abs(self.inclination_rad) > math.pi / 2:
            raise ValueError(f"MagneticField.inclination_rad must be in [-pi/2, pi/2], got {self.inclination_rad!r}")
        if self.strength_tesla < 0:
            raise ValueError(f"MagneticField.strength_tesla must be >= 0, got {self.strength_tesla!r}")


def field_ned_tesla(mf: MagneticField) -> tuple[float, float, float]:
    """The field vector (north, east, down) in tesla."""
    h = mf.strength_tesla * math.cos(mf.inclination_rad)
    return (
        h * math.cos(mf.declination_rad),
        h * math.sin(mf.declination_rad),
        mf.strength_tesla * math.sin(mf.inclination_rad),
    )
