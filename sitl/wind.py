"""Wind in world NED (m/s): a steady vector, plus seeded turbulence, plus discrete gusts.

Turbulence is the MIL-F-8785C / MIL-HDBK-1797 low-altitude (h < 1000 ft) Dryden
model's intensities and scale lengths, with h in feet inside the formulas and clamped
to [10 ft, 1000 ft]:

    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    L_w = h,            L_u = L_v = h / (0.177 + 0.000823 h)^1.2

W20 is the wind speed at 20 ft: 15, 30, 45 knots for light, moderate, severe.

"Dryden or similar": each component is a first-order Gauss-Markov process with
correlation time L / V, discretised exactly (a = exp(-V dt / L),
z <- a z + sqrt(1 - a^2) n, with z of unit variance and output sigma z), so its
stationary std is exactly sigma at any step size. For u that is Dryden's own
spectrum; for v and w Dryden is second order and this is its first-order
approximation. V is the airspeed through the air mass, floored at 1 m/s so that a
hovering vehicle still sees the turbulence evolve (true Dryden freezes at V = 0).
Keeping z normalised means a change of altitude rescales sigma at once.

u is along the horizontal mean-wind direction (the steady wind's; north when it has no
horizontal part), v across it (to the right, seen from above), w down; the result is
rotated into NED. The turbulence state starts drawn from its stationary distribution.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from numbers import Real
from typing import Any

import numpy as np

from . import stretch_layout as sl

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]

KNOT_M_S = 1852.0 / 3600.0
FT_PER_M = 1.0 / 0.3048
TURBULENCE_W20_KNOTS = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
MIN_ALTITUDE_FT = 10.0
MAX_ALTITUDE_FT = 1000.0
MIN_AIRSPEED_M_S = 1.0  # turbulence advances as if moving at least this fast
NORMAL_BLOCK = 1024  # normals are drawn 3 x this at a time


def _is_finite_number(x: Any) -> bool:
    return isinstance(x, Real) and not isinstance(x, bool) and math.isfinite(x)


def _vec3(owner: str, name: str, value: Any) -> Vec3:
    """A 3-tuple of finite floats, or ValueError naming owner.name."""
    try:
        items = tuple(value)
    except TypeError:
        items = ()
    if len(items) != 3 or not all(_is_finite_number(v) for v in items):
        raise ValueError(f"{owner}.{name}: expected 3 finite numbers (m/s, NED), got {value!r}")
    return (float(items[0]), float(items[1]), float(items[2]))


@dataclass(frozen=True)
class Gust:
    """A discrete '1 - cosine' gust in NED (m/s), added to the wind for start <= t <= end.

    w(t) = peak / 2 * (1 - cos(2 pi (t - start_s) / duration_s)); it peaks at mid-duration.
    """

    start_s: float
    duration_s: float
    peak_ned_m_s: Vec3

    def __post_init__(self) -> None:
        if not _is_finite_number(self.start_s):
            raise ValueError(f"Gust.start_s: expected a finite number (s), got {self.start_s!r}")
        if not (_is_finite_number(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"Gust.duration_s: expected a finite number > 0 (s), got {self.duration_s!r}")
        object.__setattr__(self, "peak_ned_m_s", _vec3("Gust", "peak_ned_m_s", self.peak_ned_m_s))

    def at(self, t_s: float) -> Vec3:
        """This gust's wind NED (m/s) at time t_s (s)."""
        if not self.start_s <= t_s <= self.start_s + self.duration_s:
            return (0.0, 0.0, 0.0)
        f = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - self.start_s) / self.duration_s))
        n, e, d = self.peak_ned_m_s
        return (n * f, e * f, d * f)


@dataclass(frozen=True)
class WindConfig:
    """Wind: steady NED vector (m/s), turbulence level or W20 (m/s), discrete gusts.

    turbulence is 'none', 'light', 'moderate', 'severe' (W20 = 0, 15, 30, 45 knots) or a
    number: W20, the wind speed at 20 ft, in m/s.
    """

    steady_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    turbulence: str | float = "none"
    gusts: tuple[Gust, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "steady_ned_m_s", _vec3("WindConfig", "steady_ned_m_s", self.steady_ned_m_s))
        t = self.turbulence
        if isinstance(t, str):
            if t not in TURBULENCE_W20_KNOTS:
                raise ValueError(
                    f"WindConfig.turbulence: expected one of "
                    f"{', '.join(repr(k) for k in TURBULENCE_W20_KNOTS)} or W20 in m/s "
                    f"(a finite number >= 0), got {t!r}"
                )
        elif not (_is_finite_number(t) and t >= 0):
            raise ValueError(
                f"WindConfig.turbulence: expected a level name or W20 in m/s (a finite number >= 0), got {t!r}"
            )
        if isinstance(self.gusts, (str, bytes)):
            raise ValueError(f"WindConfig.gusts: expected a sequence of Gust, got {self.gusts!r}")
        try:
            gusts = tuple(self.gusts)
        except TypeError:
            raise ValueError(f"WindConfig.gusts: expected a sequence of Gust, got {self.gusts!r}") from None
        for i, g in enumerate(gusts):
            if not isinstance(g, Gust):
                raise ValueError(f"WindConfig.gusts[{i}]: expected a Gust, got {g!r}")
        object.__setattr__(self, "gusts", gusts)

    @property
    def w20_m_s(self) -> float:
        """The turbulence's wind speed at 20 ft (m/s); 0 means no turbulence."""
        t = self.turbulence
        if isinstance(t, str):
            return TURBULENCE_W20_KNOTS[t] * KNOT_M_S
        return float(t)


@dataclass(frozen=True)
class DrydenParameters:
    """Low-altitude Dryden intensities (m/s) and scale lengths (m) at one altitude."""

    sigma_u_m_s: float
    sigma_v_m_s: float
    sigma_w_m_s: float
    length_u_m: float
    length_v_m: float
    length_w_m: float


def dryden_low_altitude(w20_m_s: float, altitude_agl_m: float) -> DrydenParameters:
    """MIL-HDBK-1797 low-altitude sigmas (m/s) and scale lengths (m); h clamped to 10-1000 ft."""
    h_ft = min(max(altitude_agl_m * FT_PER_M, MIN_ALTITUDE_FT), MAX_ALTITUDE_FT)
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_m_s
    sigma_uv = sigma_w / k**0.4
    length_uv_m = h_ft / k**1.2 / FT_PER_M
    return DrydenParameters(sigma_uv, sigma_uv, sigma_w, length_uv_m, length_uv_m, h_ft / FT_PER_M)


class WindModel:
    """Total wind NED (m/s) over time for one vehicle; owns its turbulence state.

    The state lives in one float64 array, `state` (air_kernel.py's W_* layout), which the
    compiled step (air_kernel.turbulent_wind) advances; the vehicle's batched physics advances it
    in the same array (docs/speed.md §3)."""

    def __init__(self, config: WindConfig, generator: np.random.Generator) -> None:
        if not isinstance(config, WindConfig):
            raise TypeError(f"config: expected a WindConfig, got {type(config).__name__}")
        if not isinstance(generator, np.random.Generator):
            raise TypeError(f"generator: expected a numpy.random.Generator, got {type(generator).__name__}")
        self.config = config
        self._generator = generator
        self._steady = config.steady_ned_m_s
        self._sigma_w_m_s = 0.1 * config.w20_m_s
        n, e, _ = self._steady
        horizontal = math.hypot(n, e)
        # Unit vector of the horizontal mean-wind direction; u is along it.
        cos, sin = (n / horizontal, e / horizontal) if horizontal > 0 else (1.0, 0.0)
        gusts = [
            (
                g.start_s,
                g.start_s + g.duration_s,
                2.0 * math.pi / g.duration_s,
                0.5 * g.peak_ned_m_s[0],
                0.5 * g.peak_ned_m_s[1],
                0.5 * g.peak_ned_m_s[2],
            )
            for g in config.gusts
        ]
        self._normals_at = sl.W_GUSTS + sl.GUST_FIELDS * len(gusts)
        w = self.state = np.zeros(self._normals_at + 3 * NORMAL_BLOCK, dtype=np.float64)
        w[sl.W_STEADY : sl.W_STEADY + 3] = self._steady
        w[sl.W_SIGMA], w[sl.W_COS], w[sl.W_SIN], w[sl.W_TWO] = self._sigma_w_m_s, cos, sin, 2.0
        w[sl.W_NGUSTS] = len(gusts)
        w[sl.W_GUSTS : self._normals_at] = [v for g in gusts for v in g]
        w[sl.W_COUNT] = 3 * NORMAL_BLOCK
        w[sl.W_INDEX] = 3 * NORMAL_BLOCK  # none drawn yet
        if self._sigma_w_m_s > 0.0:
            self.refill()
            w[sl.W_Z : sl.W_Z + 3] = w[self._normals_at : self._normals_at + 3]  # start stationary: no warm-up
            w[sl.W_INDEX] = 3
        log.debug("wind model: steady %s m/s NED, W20 %.3f m/s, %d gusts", self._steady, config.w20_m_s, len(gusts))

    def refill(self) -> None:
        """The next 3 x NORMAL_BLOCK normals of the generator, from the first."""
        w = self.state
        w[self._normals_at :] = self._generator.standard_normal(3 * NORMAL_BLOCK)
        w[sl.W_INDEX] = 0

    @property
    def turbulence_state(self) -> Vec3:
        """The normalised (unit-variance) turbulence state (u, v, w); dimensionless."""
        u, v, w = self.state[sl.W_Z : sl.W_Z + 3].tolist()
        return (u, v, w)

    def sample(self, t_s: float, dt_s: float, altitude_agl_m: float, airspeed_m_s: float) -> Vec3:
        """Advance turbulence by dt_s (s) and return the total wind NED (m/s) at t_s (s).

        altitude_agl_m (m above ground) sets the Dryden sigmas and scale lengths;
        airspeed_m_s (m/s through the air mass, floored at 1 m/s) sets how fast the
        turbulence decorrelates. dt_s = 0 reads without advancing (and draws nothing).
        """
        check_sample(dt_s, altitude_agl_m, airspeed_m_s)
        w = self.state
        if dt_s > 0.0 and self._sigma_w_m_s > 0.0 and w[sl.W_INDEX] >= w[sl.W_COUNT]:
            self.refill()
        from .air_kernel import turbulent_wind  # compiled: imported when first sampled (docs/speed.md §1)

        turbulent_wind(w, t_s, dt_s, altitude_agl_m, airspeed_m_s)
        n, e, d = w[sl.W_OUT : sl.W_OUT + 3].tolist()
        return (n, e, d)


def check_sample(dt_s: float, altitude_agl_m: float, airspeed_m_s: float) -> None:
    """WindModel.sample's arguments, or ValueError."""
    if not (dt_s >= 0.0 and airspeed_m_s >= 0.0 and altitude_agl_m == altitude_agl_m):
        raise ValueError(
            f"WindModel.sample: expected dt_s >= 0, airspeed_m_s >= 0 and a numeric "
            f"altitude_agl_m, got dt_s={dt_s!r}, airspeed_m_s={airspeed_m_s!r}, "
            f"altitude_agl_m={altitude_agl_m!r}"
        )
