"""The vehicle and its world: a 6-DOF quadrotor in NED (body FRD), rotors, wind,
ground, sensors and the simulated clock. Never speaks MAVLink (see firmware_bridge)."""

from .airframe import Airframe, AirframeError, presets
from .environment import Environment
from .geodesy import Home
from .magnetic import MagneticField
from .sensors import SensorConfig
from .simulation import Simulation
from .vehicle import Contact, Vehicle, VehicleState
from .wind import Gust, WindConfig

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
