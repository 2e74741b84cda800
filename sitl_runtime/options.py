"""The options of one run: everything the composition root builds a run's vehicles from.

One RunOptions is what `sitl run` parses its arguments into, what the scenario runner and
the campaign workers fill from a scenario, and what the PX4 and ArduPilot bridges get; the
fields are SI and NED as everywhere (wind_ned_m_s, duration_s), ports are (host, port).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from firmware_bridge.param_defs import SITL_DEFAULTS, load_definitions
from sitl import Home
from sitl.world import WorldSpec

if TYPE_CHECKING:
    from sitl.wind import Gust

CONTROL_RATE_HZ = 250  # the built-in autopilot's control loop and the MAVLink side's tick (simulated time)
CONTROL_PERIOD_US = 1_000_000 // CONTROL_RATE_HZ
# PX4 init.d-posix/rcS: multiplied by PX4_SIM_SPEED_FACTOR
SPEED_SCALED_TIMEOUTS = ("COM_DL_LOSS_T", "COM_RC_LOSS_T", "COM_OF_LOSS_T", "COM_OBC_LOSS_T")
AS_FAST_AS_POSSIBLE_FACTOR = 100.0  # the factor they get with --speed max (the top of its range)


@dataclass
class RunOptions:
    airframe: str = "x500"
    home: Home = field(default_factory=Home)
    seed: int = 0
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: str | float = "none"
    speed: float | None = 1.0  # None: as fast as possible
    instances: int = 1
    gcs: tuple[str, int] = ("127.0.0.1", 14550)
    api: tuple[str, int] = ("127.0.0.1", 14540)
    bind: str = "127.0.0.1"
    gcs_bind_port: int = 18570  # 0: an ephemeral port for every instance
    api_bind_port: int = 14580  # 0: an ephemeral port for every instance
    log_dir: Path | None = None
    state_dir: Path | None = None
    ulog_dir: Path | None = None  # .ulg flight logs without a state dir: ulog_dir/ulog-vehicleN (docs/ulog.md §3)
    estimator: str = "ekf"
    noise: bool = True
    duration_s: float | None = None  # stop after this much simulated time
    processes: int | None = None  # worker processes for the instances; None: as process_count decides
    scale_timeouts: bool = False  # link-loss timeouts times the speed (clients on the wall clock: sitl run)
    gusts: tuple[Gust, ...] = ()  # sitl.wind.Gust discrete gusts on top of the steady wind
    battery_remaining: float = 1.0  # the pack's state of charge at the start, (0, 1] (a part-drained pack)
    battery: str = "sim"  # the built-in autopilot's pack: "sim" (PX4's simulated) or "real" (docs/battery.md)
    firmware: str = "builtin"  # who flies: "builtin" (our autopilot), "px4" or "ardupilot" (real SITL firmware)
    px4_port: int = 4560  # --firmware px4: instance i listens for PX4 on TCP px4_port + i
    ardupilot_port: int = 9002  # --firmware ardupilot: instance i listens for ArduPilot on UDP ardupilot_port + 10 i
    inject: tuple[str, ...] = ()  # --firmware px4/ardupilot: failures WHAT:FAULT@S (firmware_bridge.external)
    signing_key_file: Path | None = None  # a passphrase: MAVLink 2 signing with its SHA-256 (docs/signing.md)

    def world_spec(self) -> WorldSpec:
        """What every vehicle's world of this run is made of (sitl.world.build_world)."""
        return WorldSpec(
            airframe=self.airframe,
            home=self.home,
            seed=self.seed,
            wind_ned_m_s=self.wind_ned_m_s,
            turbulence=self.turbulence,
            gusts=tuple(self.gusts),
            battery_remaining=self.battery_remaining,
            battery=self.battery,
        )


@functools.cache
def speed_scaled_timeouts(speed: float | None) -> dict[str, float | int]:
    """Defaults of SPEED_SCALED_TIMEOUTS times the speed factor, within each one's range."""
    if speed == 1.0:
        return {}
    factor = AS_FAST_AS_POSSIBLE_FACTOR if speed is None else speed
    defs = {d.name: d for d in load_definitions(SITL_DEFAULTS)}
    out: dict[str, float | int] = {}
    for name in SPEED_SCALED_TIMEOUTS:
        d = defs.get(name)
        if d is None:
            continue
        v = d.default * factor
        v = min(v, d.max) if d.max is not None else v
        v = max(v, d.min) if d.min is not None else v
        out[name] = round(v) if d.type == "INT32" else float(v)
    return out
