"""Limits on every setpoint a client gives the built-in autopilot (docs/limits.md).

Each check is a pure function that returns None when the value is acceptable, else the reason
it is refused (a short phrase the caller prefixes with what was refused). The MAVLink side calls
them for every path that sets a target: takeoff, reposition, orbit, set home, mission, fence and
rally uploads, offboard setpoints. Frames and units: local NED metres from the origin (whose
altitude AMSL is `Envelope.origin_alt_m`), m/s, m/s^2, rad/s.

Two kinds of limit (docs/limits.md §1):
- the simulator's hard envelope, always on: no PX4 parameter bounds these, and no legitimate
  SITL flight comes near them (MAX_FROM_HOME_M, MAX_ABOVE_HOME_M, the AMSL band, MAX_SPEED_M_S,
  MAX_ACCELERATION_M_S2, MAX_RATE_RAD_S);
- PX4's own: the geofence (GF_MAX_HOR_DIST, GF_MAX_VER_DIST and the uploaded fence zones) when
  GF_ACTION makes PX4 refuse targets outside it (neither None nor Warning, as PX4's
  navigator), and MIS_DIST_1WP for the first waypoint of a mission (PX4's feasibility checker).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .geofence import Zone, breach
from .mission_fence import fence_zones
from .types import Vec3

if TYPE_CHECKING:
    from .api import AutopilotApi

MAX_FROM_HOME_M = 100_000.0  # MIS_DIST_1WP's own maximum; beyond any multicopter's range
MAX_ABOVE_HOME_M = 10_000.0  # GF_MAX_VER_DIST's own maximum; beyond any multicopter's ceiling
MIN_ALT_AMSL_M = -500.0  # below the lowest dry land (the Dead Sea shore, -430 m)
MAX_ALT_AMSL_M = 20_000.0  # twice the highest summit
MAX_SPEED_M_S = 100.0  # 5x the largest MPC_XY_VEL_MAX PX4 allows (20 m/s)
MAX_ACCELERATION_M_S2 = 100.0  # about 10 g: 6x the largest MPC_ACC_HOR_MAX PX4 allows (15 m/s^2)
MAX_RATE_RAD_S = math.radians(1800.0)  # the largest MC_*RATE_MAX PX4 allows
GF_ACTION_NONE, GF_ACTION_WARN = 0, 1
FENCE = 1  # MAV_MISSION_TYPE_FENCE


@dataclass(frozen=True)
class Envelope:
    """Where a target may be: around home (local NED m), with the geofence that refuses targets
    (0 and no zones: none). origin_alt_m is the AMSL altitude of down = 0."""

    home_ned: Vec3
    origin_alt_m: float
    fence_hor_m: float = 0.0
    fence_ver_m: float = 0.0
    zones: tuple[Zone, ...] = ()

    @property
    def home_alt_m(self) -> float:
        """Home's altitude AMSL."""
        return self.origin_alt_m - self.home_ned[2]

    @property
    def has_fence(self) -> bool:
        return self.fence_hor_m > 0 or self.fence_ver_m > 0 or bool(self.zones)


def fence_refuses_targets(gf_action: float) -> bool:
    """PX4's navigator refuses a target outside the geofence unless GF_ACTION is None or Warning."""
    return int(gf_action) not in (GF_ACTION_NONE, GF_ACTION_WARN)


def envelope(
    home_ned: Sequence[float],
    origin_alt_m: float,
    param: Callable[[str], float] | None = None,
    zones: tuple[Zone, ...] = (),
) -> Envelope:
    """The envelope around home; with `param`, the geofence too when GF_ACTION refuses targets."""
    home = (float(home_ned[0]), float(home_ned[1]), float(home_ned[2]))
    if param is None or not fence_refuses_targets(param("GF_ACTION")):
        return Envelope(home, origin_alt_m)
    return Envelope(home, origin_alt_m, max(param("GF_MAX_HOR_DIST"), 0.0), max(param("GF_MAX_VER_DIST"), 0.0), zones)


def envelope_of(ap: AutopilotApi, fence: bool = True) -> Envelope:
    """The envelope of a running autopilot: its home (the origin until home is set) and, when
    `fence`, its geofence parameters and uploaded fence zones."""
    home = ap.home_status()
    if not fence:
        return envelope(home.position_ned, ap.origin.alt_m)

    def param(name: str) -> float:
        try:
            return float(ap.param(name))
        except KeyError:
            return 0.0

    zones = fence_zones(ap.mission_items(FENCE), ap.origin) if fence_refuses_targets(param("GF_ACTION")) else ()
    return envelope(home.position_ned, ap.origin.alt_m, param, zones)


# ---- positions
def horizontal_problem(env: Envelope, north_m: float, east_m: float) -> str | None:
    """A horizontal target beyond MAX_FROM_HOME_M of home (a NaN component: not given, no offset)."""
    dn = north_m - env.home_ned[0] if north_m == north_m else 0.0
    de = east_m - env.home_ned[1] if east_m == east_m else 0.0
    d = math.hypot(dn, de)
    if not d <= MAX_FROM_HOME_M:
        return f"{d:.6g} m from home, beyond the simulator's {MAX_FROM_HOME_M:.0f} m"
    return None


def altitude_problem(env: Envelope, down_m: float) -> str | None:
    """A target more than MAX_ABOVE_HOME_M above home or outside the AMSL band (NaN: no problem)."""
    if down_m != down_m:
        return None
    amsl = env.origin_alt_m - down_m
    above = amsl - env.home_alt_m
    if not above <= MAX_ABOVE_HOME_M:
        return f"{above:.6g} m above home, beyond the simulator's {MAX_ABOVE_HOME_M:.0f} m"
    if not MIN_ALT_AMSL_M <= amsl <= MAX_ALT_AMSL_M:
        return f"altitude {amsl:.6g} m AMSL outside the simulator's {MIN_ALT_AMSL_M:.0f}..{MAX_ALT_AMSL_M:.0f} m"
    return None


def fence_problem(env: Envelope, target_ned: Sequence[float]) -> str | None:
    """A complete target outside the geofence that refuses targets (geofence.breach)."""
    if not env.has_fence or not all(math.isfinite(v) for v in target_ned[:3]):
        return None
    why = breach(target_ned, env.home_ned, env.fence_hor_m, env.fence_ver_m, env.zones)
    return f"outside the geofence ({why})" if why else None


def position_problem(env: Envelope, target_ned: Sequence[float], fence: bool = True) -> str | None:
    """The first of the horizontal, altitude and (when `fence`) geofence problems of a target;
    NaN components are "not given" and pass."""
    n, e, d = target_ned[0], target_ned[1], target_ned[2]
    problem = horizontal_problem(env, n, e) or altitude_problem(env, d)
    return problem or (fence_problem(env, (n, e, d)) if fence else None)


def first_waypoint_problem(distance_m: float, mis_dist_1wp_m: float) -> str | None:
    """PX4's feasibility check: the first waypoint must be closer than MIS_DIST_1WP (<= 0: off)."""
    if mis_dist_1wp_m > 0 and not distance_m < mis_dist_1wp_m:
        return f"first waypoint too far away: {distance_m:.0f} m, MIS_DIST_1WP {mis_dist_1wp_m:g} m"
    return None


# ---- rates of change
def _norm(v: Sequence[float]) -> float:
    """The norm of a 3-vector's given (non-NaN) components; 0 when none is given."""
    x, y, z = v[0], v[1], v[2]
    return math.hypot(x if x == x else 0.0, y if y == y else 0.0, z if z == z else 0.0)


def speed_problem(speed_m_s: float, what: str = "speed") -> str | None:
    """A speed (or the norm of a velocity's given components) beyond MAX_SPEED_M_S."""
    if speed_m_s == speed_m_s and not abs(speed_m_s) <= MAX_SPEED_M_S:
        return f"{what} {abs(speed_m_s):.6g} m/s beyond the simulator's {MAX_SPEED_M_S:g} m/s"
    return None


def velocity_problem(velocity_ned: Sequence[float]) -> str | None:
    return speed_problem(_norm(velocity_ned), "velocity")


def acceleration_problem(acceleration_ned: Sequence[float]) -> str | None:
    a = _norm(acceleration_ned)
    if not a <= MAX_ACCELERATION_M_S2:
        return f"acceleration {a:.6g} m/s^2 beyond the simulator's {MAX_ACCELERATION_M_S2:g} m/s^2"
    return None


def rate_problem(rates_rad_s: Sequence[float], what: str = "body rate") -> str | None:
    """Any angular rate component beyond MAX_RATE_RAD_S (NaN: not given)."""
    worst = 0.0
    for r in rates_rad_s:
        if abs(r) > worst:  # NaN compares False: not given
            worst = abs(r)
    if not worst <= MAX_RATE_RAD_S:
        return f"{what} {worst:.6g} rad/s beyond the simulator's {MAX_RATE_RAD_S:.4g} rad/s"
    return None
