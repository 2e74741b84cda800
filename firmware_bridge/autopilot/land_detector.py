"""Multicopter land detector, as PX4's: ground contact -> maybe landed -> landed.

The vehicle is landed once, for LNDMC_TRIG_TIME, it neither moves vertically
(|v_down| < LNDMC_Z_VEL_MAX) nor horizontally (< LNDMC_XY_VEL_MAX) nor rotates
(< LNDMC_ROT_MAX) while the controller either asks for little thrust or asks to
descend and the ground stops it. It is in the air again as soon as it climbs.
States are MAV_LANDED_STATE: ON_GROUND 1, IN_AIR 2, TAKEOFF 3, LANDING 4.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .types import EstimatedState

ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4
DEG = math.pi / 180


class LandDetector:
    def __init__(self, param: Callable[[str], float]):
        self.param = param
        self.landed = True
        self._since_us: int | None = None

    def update(self, t_us: int, est: EstimatedState, armed: bool, thrust: float, descend_sp_m_s: float) -> bool:
        """Returns landed. thrust: collective fraction; descend_sp_m_s: commanded v_down."""
        if not armed:
            self.landed, self._since_us = True, None
            return True
        p = self.param
        vn, ve, vd = est.velocity_ned
        if self.landed:
            # airborne once it climbs clear of the ground with thrust above idle
            if vd < -0.3 and thrust > 0.5 * p("MPC_THR_HOVER"):
                self.landed = False
            return self.landed
        still = (
            abs(vd) < p("LNDMC_Z_VEL_MAX")
            and math.hypot(vn, ve) < p("LNDMC_XY_VEL_MAX")
            and max(abs(w) for w in est.rate_frd) < p("LNDMC_ROT_MAX") * DEG
        )
        pushing_down = descend_sp_m_s > 0.5 * p("MPC_LAND_SPEED") and vd < 0.5 * descend_sp_m_s
        low_thrust = thrust < 0.3 * p("MPC_THR_HOVER")
        if still and (low_thrust or pushing_down):
            if self._since_us is None:
                self._since_us = t_us
            if (t_us - self._since_us) * 1e-6 >= p("LNDMC_TRIG_TIME"):
                self.landed = True
        else:
            self._since_us = None
        return self.landed
