"""The world of one vehicle, built the same way for every firmware: the airframe file, home,
wind (steady, turbulence, gusts), the sensors, the battery, the seed and the spawn point.

`build_world(spec, index)` is the only place a Simulation is put together from options; the
composition root gives it a WorldSpec, the built-in autopilot and the firmware bridges get
the Simulation. The pack is PX4's simulated one (sim_battery.py) or the physical LiPo
(battery.py), as spec.battery says: docs/battery.md. Instance i spawns SPAWN_SPACING_M x i metres east of home (as PX4's
multi-vehicle SITL) with seed spec.seed + i, so instances differ but each is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from .airframe import Airframe
from .battery import Battery, BatteryConfig
from .environment import Environment
from .geodesy import Home
from .sensors import SensorConfig
from .sim_battery import SimBattery
from .simulation import Simulation
from .wind import Gust, WindConfig

SPAWN_SPACING_M = 3.0  # instance i spawns this far east of instance i - 1 (m)
PACKS = ("sim", "real")  # WorldSpec.battery: PX4's simulated pack, or the physical LiPo


@dataclass(frozen=True)
class WorldSpec:
    """What a vehicle's world is made of; SI units, NED."""

    airframe: str = "x500"  # a preset's name or an airframe TOML file
    home: Home = field(default_factory=Home)
    seed: int = 0
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str | float = "none"  # a named level or a 20 ft wind speed (sitl/wind.py)
    gusts: tuple[Gust, ...] = ()
    battery_remaining: float = 1.0  # the pack's state of charge at the start, (0, 1]
    battery: str = "sim"  # one of PACKS (docs/battery.md): "sim" never drops the vehicle, "real" can

    def __post_init__(self) -> None:
        if self.battery not in PACKS:
            raise ValueError(f"battery must be one of {', '.join(PACKS)}, got {self.battery!r}")


def build_world(
    spec: WorldSpec,
    index: int = 0,
    *,
    sensors: SensorConfig,
    battery: BatteryConfig | None | Literal["airframe"] = "airframe",
) -> Simulation:
    """The Simulation of instance `index`, at rest on the ground at its spawn point.

    battery: "airframe" for the airframe file's [battery] (what the built-in autopilot's BAT1_*
    are derived from) as the pack spec.battery says (a SimBattery, connected by whoever flies
    it, or a real Battery); a BatteryConfig for a real pack of that kind (the firmware bridges:
    their parameter files describe it); None for an ideal supply. It starts at
    spec.battery_remaining. Nothing is attached; calling it again gives the start state.
    """
    af = Airframe.load(spec.airframe)
    env = Environment(home=spec.home, wind=WindConfig(spec.wind_ned_m_s, spec.turbulence, tuple(spec.gusts)))
    config = af.battery if battery == "airframe" else battery
    pack: BatteryConfig | Battery | SimBattery | None = config
    if config is not None and battery == "airframe" and spec.battery == "sim":
        pack = SimBattery(config, soc=spec.battery_remaining)
    elif config is not None and spec.battery_remaining != 1.0:
        pack = Battery(config, soc=spec.battery_remaining)
    return Simulation(
        af, env, sensors, seed=spec.seed + index, position_ned=(0.0, SPAWN_SPACING_M * index, 0.0), battery=pack
    )
