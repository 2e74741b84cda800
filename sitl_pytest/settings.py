"""What one test's vehicle is: the `sitl` marker's keywords over the `--sitl-*` options over the
defaults, checked, then turned into the composition root's RunOptions (docs/pytest_plugin.md §2, §3).

Every bad value is a SettingsError whose text names the keyword (or option) and what it
accepts; the plugin adds the test's id. Units as everywhere: wind NED m/s, home in degrees
and metres AMSL, battery a state of charge in (0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the simulator is imported when a vehicle is asked for: pytest starts as fast without one
    from sitl import Home
    from sitl_runtime.options import RunOptions

FIRMWARES = ("builtin", "px4", "ardupilot")  # who can fly a test's vehicle (docs/pytest_plugin.md §7)
ESTIMATORS = ("ekf", "truth")
MAX_SPEED = 100.0  # the top of --speed's range, as `sitl run`


class SettingsError(ValueError):
    """A marker keyword or option with a value the plugin cannot fly; the text says which and why."""


@dataclass(frozen=True)
class VehicleSettings:
    """One test's vehicle: the marker's keywords and the options, resolved (docs/pytest_plugin.md §2)."""

    airframe: str = "x500"  # a preset name or an airframe TOML file
    speed: float | None = 1.0  # simulated seconds per wall-clock second; None: as fast as possible
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0
    firmware: str = "builtin"
    home: Home | None = None  # None: PX4's SITL home (sitl.Home's default)
    battery: float = 1.0  # the pack's state of charge at the start, (0, 1]
    estimator: str = "ekf"
    noise: bool = True
    px4_bin: str | None = None  # --sitl-px4-bin (else $SITL_PX4_BIN): PX4's bin/px4 for firmware="px4"
    ardupilot_bin: str | None = None  # --sitl-ardupilot-bin (else $SITL_ARDUPILOT_BIN): arducopter

    def run_options(self, log_dir: Path, gcs: tuple[str, int], api: tuple[str, int]) -> RunOptions:
        """The RunOptions of one vehicle on ephemeral local ports sending to gcs and api, logging
        into log_dir; link-loss timeouts scaled at a speed other than 1 (the test's clients live on
        the wall clock, as `sitl run`'s do)."""
        from sitl import Home
        from sitl_runtime.options import RunOptions

        return RunOptions(
            airframe=self.airframe,
            home=Home() if self.home is None else self.home,
            seed=self.seed,
            wind_ned_m_s=self.wind_ned_m_s,
            speed=self.speed,
            gcs=gcs,
            api=api,
            gcs_bind_port=0,
            api_bind_port=0,
            log_dir=log_dir,
            estimator=self.estimator,
            noise=self.noise,
            battery_remaining=self.battery,
            firmware=self.firmware,
            scale_timeouts=self.speed != 1.0,
        )


def parse_speed(value: object, what: str = "speed") -> float | None:
    """A speed factor: a number in (0, 100] or "max" (None: as fast as possible)."""
    if isinstance(value, str):
        if value.strip().lower() == "max":
            return None
        try:
            value = float(value)
        except ValueError:
            raise SettingsError(f"{what}={value!r}: expected a factor in (0, {MAX_SPEED:g}] or 'max'") from None
    if not _number(value) or not 0.0 < float(value) <= MAX_SPEED:  # type: ignore[arg-type]
        raise SettingsError(f"{what}={value!r}: expected a factor in (0, {MAX_SPEED:g}] or 'max'")
    return float(value)  # type: ignore[arg-type]


def check_airframe(value: object, what: str = "airframe") -> str:
    """A preset name or an airframe file that loads (the error is the loader's)."""
    if not isinstance(value, (str, Path)) or not str(value):
        raise SettingsError(f"{what}={value!r}: expected a preset name (x500, ...) or an airframe TOML file")
    from sitl import Airframe, AirframeError

    try:
        Airframe.load(str(value))
    except (AirframeError, OSError, ValueError) as e:
        raise SettingsError(f"{what}={value!r}: {e}") from None
    return str(value)


def _number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _wind(v: object) -> tuple[float, float, float]:
    items = tuple(v) if isinstance(v, (tuple, list)) else ()
    if len(items) != 3 or not all(_number(x) for x in items):
        raise SettingsError(f"wind={v!r}: expected (north, east, down) in m/s, 3 finite numbers")
    return (float(items[0]), float(items[1]), float(items[2]))


def _seed(v: object) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise SettingsError(f"seed={v!r}: expected an integer >= 0")
    return v


def _firmware(v: object) -> str:
    if v in FIRMWARES:
        return str(v)
    raise SettingsError(f"firmware={v!r}: expected one of {', '.join(map(repr, FIRMWARES))}")


def _home(v: object) -> Home:
    items = tuple(v) if isinstance(v, (tuple, list)) else ()
    if len(items) != 3 or not all(_number(x) for x in items):
        raise SettingsError(f"home={v!r}: expected (lat_deg, lon_deg, alt_m AMSL), 3 finite numbers")
    from sitl import Home

    try:
        return Home(float(items[0]), float(items[1]), float(items[2]))
    except ValueError as e:
        raise SettingsError(f"home={v!r}: {e}") from None


def _battery(v: object) -> float:
    if not _number(v) or not 0.0 < float(v) <= 1.0:  # type: ignore[arg-type]
        raise SettingsError(f"battery={v!r}: expected the state of charge at the start, in (0, 1]")
    return float(v)  # type: ignore[arg-type]


def _estimator(v: object) -> str:
    if v not in ESTIMATORS:
        raise SettingsError(f"estimator={v!r}: expected one of {', '.join(map(repr, ESTIMATORS))}")
    return str(v)


def _noise(v: object) -> bool:
    if not isinstance(v, bool):
        raise SettingsError(f"noise={v!r}: expected True or False")
    return v


# marker keyword -> (VehicleSettings field, its check): the marker's whole vocabulary
KEYWORDS: dict[str, tuple[str, Any]] = {
    "airframe": ("airframe", check_airframe),
    "speed": ("speed", parse_speed),
    "wind": ("wind_ned_m_s", _wind),
    "seed": ("seed", _seed),
    "firmware": ("firmware", _firmware),
    "home": ("home", _home),
    "battery": ("battery", _battery),
    "estimator": ("estimator", _estimator),
    "noise": ("noise", _noise),
}
MARKER_HELP = (
    "sitl(airframe='x500', speed=1.0|'max', wind=(n, e, d), seed=0, firmware='builtin'|'px4'|'ardupilot', "
    "home=(lat, lon, alt), battery=1.0, estimator='ekf', noise=True): the sitl_vehicle "
    "fixture's vehicle for this test (docs/pytest_plugin.md §2)"
)


def resolve(
    defaults: VehicleSettings, marker_args: tuple[Any, ...], marker_kwargs: Mapping[str, Any]
) -> VehicleSettings:
    """defaults (the options') overridden by the marker's keywords, each checked."""
    if marker_args:
        raise SettingsError(f"@pytest.mark.sitl takes keywords only ({', '.join(KEYWORDS)}), got {marker_args!r}")
    changes: dict[str, Any] = {}
    for key, value in marker_kwargs.items():
        if key not in KEYWORDS:
            raise SettingsError(f"@pytest.mark.sitl: unknown keyword {key!r}; expected one of {', '.join(KEYWORDS)}")
        name, check = KEYWORDS[key]
        changes[name] = check(value)
    return replace(defaults, **changes)
