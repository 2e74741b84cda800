"""What every MAVLink command handler shares: the normalised command, the parameter checks
(NaN means default; infinite, out of range or non-integral values are refused with DENIED)
and the constants of the command microservice (see commands.py for the rules)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from ...autopilot.status import Result
from ...autopilot.types import NAN
from ..context import Peer

if TYPE_CHECKING:
    from ...autopilot.api import AutopilotApi

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
_MAV_RESULTS = frozenset(range(0, 10))

FORCE_MAGIC = 21196  # ARM_DISARM p2: forced (PX4)
INT32_MAX = 2**31 - 1
NAN_AS_INT = 0x7FF80000  # a float NaN's upper bits sent as an int: PX4 refuses the command
MSG_ID_MAX = 2**24 - 1  # MAVLink 2 message ids are 24 bits
MSG_AUTOPILOT_VERSION, MSG_HOME_POSITION, MSG_PROTOCOL_VERSION = 148, 242, 300

# MAV_MODE_FLAG
MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_FLAG_AUTO, MODE_FLAG_GUIDED = 1, 4, 8
MODE_FLAG_STABILIZE, MODE_FLAG_MANUAL_INPUT = 16, 64
FRAMES_AMSL = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})
FRAMES_RELATIVE = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
FRAMES_TERRAIN = frozenset({mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})

FAILURE_UNIT_MOTOR = 101  # FAILURE_UNIT_SYSTEM_MOTOR: instance 1..n (PX4's motor order), 0 all
FAILURE_UNITS = frozenset({*range(0, 9), *range(100, 106)})  # docs/mavsdk.md §10: sensors 0-8, systems 100-105
FAILURE_TYPES = frozenset(range(0, 8))  # OK .. INTERMITTENT
MOTOR_TEST_PERCENT = mavlink.MOTOR_TEST_THROTTLE_PERCENT
MOTOR_TEST_MAX_S = 3.0  # PX4: timeout 0 or above 3 s becomes 3 s
MOTOR_TEST_STOP_S = 0.001  # PX4 stops a motor tested at 0 %: a 1 ms test at 0 ends on the next tick
DEFAULT_ORBIT_SPEED_M_S = 1.0  # PX4 FlightTaskOrbit's default tangential speed
ACTUATOR_SET_SIZE = 6  # DO_SET_ACTUATOR: p1..p6 of actuator set p7
LOG_EVERY_US = 1_000_000  # a repeated setpoint refusal is logged at most once per second


class TelemetryRequests(Protocol):
    """What the command service delegates to the telemetry service."""

    def request_message(self, msg_id: int, peer: Peer, t_us: int, params: tuple[float, ...]) -> int: ...

    def set_interval(self, msg_id: int, interval_us: float, peer: Peer, t_us: int) -> int: ...


class Refuse(Exception):
    """A command refused before it reached the autopilot: its MAV_RESULT and why. `announce`:
    the reason also goes out as a STATUSTEXT (a limit refusal, docs/limits.md §2, as PX4's
    navigator announces "Reposition is outside geofence"); other refusals are only logged."""

    def __init__(self, result: int, reason: str, announce: bool = False):
        super().__init__(reason)
        self.result = result
        self.reason = reason
        self.announce = announce


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised.

    `params` are param1..param7 (params[0] is param1). For COMMAND_INT, param5/param6 are x/y
    as plain numbers and param7 is z; `lat_lon` decodes x/y as degE7 for the commands that
    carry a position.
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None  # COMMAND_INT only
    x: int | None
    y: int | None
    src_system: int
    src_component: int
    peer: Peer
    t_us: int

    @property
    def is_int(self) -> bool:
        return self.frame is not None

    def p(self, i: int) -> float:
        """param i (1-based)."""
        return self.params[i - 1]

    def lat_lon(self) -> tuple[float, float]:
        """(lat, lon) in degrees, NaN where not given."""
        if not self.is_int:
            return self.p(5), self.p(6)
        assert self.x is not None and self.y is not None  # a COMMAND_INT carries both
        if self.x == INT32_MAX and self.y == INT32_MAX:
            return NAN, NAN
        return self.x / 1e7, self.y / 1e7


def to_float(v: Any) -> float:
    return float(v)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def finite_or_nan(v: float, what: str) -> float:
    """v itself; NaN allowed ('default'), infinity refused."""
    if math.isinf(v):
        raise Refuse(DENIED, f"{what} is not finite")
    return v


def required(v: float, what: str) -> float:
    if not math.isfinite(v):
        raise Refuse(DENIED, f"{what} missing or not finite")
    return v


def integer(v: float, what: str, lo: int, hi: int, default: int | None = None) -> int:
    """An integer parameter: NaN gives `default` (refused if None), non-integral or out of
    [lo, hi] is refused."""
    if v != v:
        if default is None:
            raise Refuse(DENIED, f"{what} missing")
        return default
    if math.isinf(v):
        raise Refuse(DENIED, f"{what} is not finite")
    n = round(v)
    if abs(v - n) > 1e-3:
        raise Refuse(DENIED, f"{what} {v:g} is not an integer")
    if not lo <= n <= hi:
        raise Refuse(DENIED, f"{what} {n} out of range {lo}..{hi}")
    return n


def answer(r: Result | int | object) -> tuple[int, str]:
    """An Autopilot Result (or a bare MAV_RESULT) as (MAV_RESULT, reason); anything else is FAILED."""
    ack: Any = r.ack if isinstance(r, Result) else r
    reason = r.reason if isinstance(r, Result) else ""
    try:
        value = int(ack)
    except (TypeError, ValueError):
        return FAILED, f"bad result {r!r}"
    if value not in _MAV_RESULTS:
        return FAILED, f"bad result {r!r}"
    return value, reason


def param_or(ap: AutopilotApi, name: str, default: float) -> float:
    """The autopilot's parameter `name` as a float, or `default` if it has no such parameter."""
    try:
        return float(ap.param(name))
    except KeyError:
        return default
