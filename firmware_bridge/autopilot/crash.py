"""What the autopilot says when the world reports a crash (docs/battery.md §3).

The world hands a sitl.sensors.CrashReading to the firmware among its readings; this turns it
into the operator's EMERGENCY STATUSTEXT and the Crashed event, and logs it as an error.
"""

from __future__ import annotations

import logging
import math

from sitl.sensors import CrashReading

from .events import Crashed, StatusText

log = logging.getLogger(__name__)


def crash_report(r: CrashReading) -> tuple[StatusText, Crashed]:
    """The events of one crash; the text fits one STATUSTEXT (50 characters)."""
    what = f"impact {r.impact_speed_m_s:.1f} m/s, tilt {math.degrees(r.tilt_rad):.0f} deg"
    log.error("crash at t=%.2f s: %s", r.t_us * 1e-6, what)
    return StatusText(0, f"Crash detected: {what}"), Crashed(r.impact_speed_m_s, r.tilt_rad)  # 0: EMERGENCY
