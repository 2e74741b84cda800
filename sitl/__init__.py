"""The vehicle and its world: a 6-DOF quadrotor in NED (body FRD), rotors, wind,
ground, sensors and the simulated clock. Never speaks MAVLink (see firmware_bridge)."""

from typing import TYPE_CHECKING

from .airframe import Airframe, AirframeError, presets
from .environment import Environment
from .geodesy import Home
from .magnetic import MagneticField
from .sensors import SensorConfig
from .wind import Gust, WindConfig

# The vehicle and the simulation import the compiled physics (numba, ~0.5 s and more on a first
# start, docs/speed.md §1): loaded when first named, so `from sitl import Airframe` stays light.
if TYPE_CHECKING:
    from .simulation import Simulation
    from .vehicle import Contact, Vehicle, VehicleState
_LAZY = {"Simulation": "simulation", "Contact": "vehicle", "Vehicle": "vehicle", "VehicleState": "vehicle"}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'sitl' has no attribute {name!r}")


__all__ = [
    "Airframe",
    "AirframeError",
    "Contact",
    "Environment",
    "Gust",
    "Home",
    "MagneticField",
    "SensorConfig",
    "Simulation",
    "Vehicle",
    "VehicleState",
    "WindConfig",
    "presets",
]
