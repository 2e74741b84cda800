"""FOLLOW_TARGET (msg 144) from a ground station, as PX4's mavlink_receiver reads it: the target's
position (lat/lon 1e7 degrees, alt AMSL metres) and, when finite, its velocity NED (m/s), handed to
the autopilot for Follow Me (autopilot/follow_target.py, docs/follow_me.md §3). PX4 takes a report
only with the position bit (bit 0) of est_capabilities set. A report without it, or with a latitude
or longitude out of range or a non-finite altitude, is dropped and logged (at most once per second
per reason); nothing changes and nothing is answered (the message has no acknowledgement).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from ...autopilot.events import Event
from ...autopilot.follow_target import TargetFix
from ..context import NodeContext, Peer
from .command_params import LOG_EVERY_US

logger = logging.getLogger(__name__)
CAP_POS, CAP_VEL = 1, 2  # FOLLOW_TARGET est_capabilities bits


def target_fix(msg: Any) -> TargetFix | str:
    """The fix a FOLLOW_TARGET carries, or why it is refused."""
    if not int(msg.est_capabilities) & CAP_POS:
        return "no position (est_capabilities bit 0 clear)"
    lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, float(msg.alt)
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        return f"latitude/longitude out of range ({lat:.7f}, {lon:.7f})"
    if not math.isfinite(alt):
        return "altitude not finite"
    vel = tuple(float(v) for v in msg.vel)
    velocity = vel if len(vel) == 3 and all(math.isfinite(v) and abs(v) < 100.0 for v in vel) else (math.nan,) * 3
    return TargetFix(lat, lon, alt, velocity)  # type: ignore[arg-type]


class FollowTargetService:
    """Feeds FOLLOW_TARGET reports to the autopilot (node.py lists it with the other services)."""

    def __init__(self, ctx: NodeContext):
        self.ctx = ctx
        self.dropped = 0
        self._logged: dict[str, int] = {}
        self.handlers: dict[str, Callable[[Any, Peer, int], None]] = {"FOLLOW_TARGET": self._on_follow_target}

    def _on_follow_target(self, msg: Any, peer: Peer, t_us: int) -> None:
        try:
            fix = target_fix(msg)
        except Exception:  # a malformed field: a handler never raises (context.py)
            fix = "malformed message"
        if isinstance(fix, str):
            self.dropped += 1
            last = self._logged.get(fix)
            if last is None or t_us - last >= LOG_EVERY_US or t_us < last:
                self._logged[fix] = t_us
                logger.warning("FOLLOW_TARGET from %s dropped: %s (%d dropped so far)", peer, fix, self.dropped)
            return
        self.ctx.autopilot.follow_target(fix)

    periodic = False  # tick does nothing: the node leaves it out of its tick (context.Service)

    def tick(self, t_us: int) -> None:
        pass

    def on_event(self, event: Event, t_us: int) -> None:
        pass
