"""The commands that fly the vehicle somewhere: takeoff, land, return, reposition, orbit,
speed, home and mission start / current item (MAV_CMD_NAV_* and their DO_* companions).

They are kept apart from the command service's addressing, ACK and dispatch (commands.py)
because they alone read positions: COMMAND_INT frames and lat/lon/alt are converted here, once,
for all of them. Each handler takes a normalised Command and returns (MAV_RESULT, reason), or
raises Refuse; PX4 behaviour unless a "choice" is noted in its docstring. Every target is
checked against the limits around home first (autopilot/limits.py, docs/limits.md §2): outside
them the command is DENIED with the reason, announced as a STATUSTEXT, and nothing changes.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from sitl.geodesy import geodetic_to_ned, ned_to_geodetic

from ...autopilot.api import AutopilotApi
from ...autopilot.limits import envelope_of, position_problem, speed_problem
from ...autopilot.modes import Mode
from ...autopilot.types import NAN, EstimatedState, Vec3
from ..context import NodeContext
from .command_params import (
    ACCEPTED,
    DEFAULT_ORBIT_SPEED_M_S,
    DENIED,
    FRAMES_AMSL,
    FRAMES_RELATIVE,
    FRAMES_TERRAIN,
    UNSUPPORTED,
    Command,
    Refuse,
    answer,
    finite_or_nan,
    integer,
    param_or,
    wrap_pi,
)

_SENTINEL_CURRENT = -1  # MISSION_START / DO_SET_MISSION_CURRENT p1: keep the current item


class NavCommands:
    """The navigation command handlers; the command service puts them in its table."""

    def __init__(self, ctx: NodeContext):
        self.ctx = ctx

    @property
    def ap(self) -> AutopilotApi:
        return self.ctx.autopilot

    # ---- altitude and position helpers
    def _home_alt_amsl(self) -> float:
        return float(self.ap.home_status().alt_m)

    def _alt_amsl(self, cmd: Command) -> float:
        """param7 / z as AMSL (NaN stays NaN), converted from a COMMAND_INT frame."""
        z = finite_or_nan(cmd.p(7), "altitude")
        if not cmd.is_int or cmd.frame in FRAMES_AMSL:
            return z
        if cmd.frame in FRAMES_RELATIVE:
            return self._home_alt_amsl() + z
        if cmd.frame in FRAMES_TERRAIN:
            return self.ap.origin.alt_m + z  # flat terrain at the origin's altitude
        raise Refuse(DENIED, f"frame {cmd.frame} not supported")

    @staticmethod
    def _lat_lon(cmd: Command) -> tuple[float, float]:
        """Both given (and valid) or both NaN; half a position is refused."""
        lat, lon = cmd.lat_lon()
        lat, lon = finite_or_nan(lat, "latitude"), finite_or_nan(lon, "longitude")
        if (lat != lat) != (lon != lon):
            raise Refuse(DENIED, "only one of latitude / longitude given")
        if lat == lat and not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
            raise Refuse(DENIED, f"invalid coordinates {lat:g}, {lon:g}")
        return lat, lon

    def _here_ne(self) -> tuple[float, float]:
        """Where the vehicle is (north, east m), home without a position estimate."""
        est = self.ap.est
        if est is not None and est.local_position_valid:
            return est.position_ned[0], est.position_ned[1]
        home = self.ap.home_status().position_ned
        return home[0], home[1]

    def _within_limits(self, what: str, target_ned: Vec3, fence: bool = False) -> None:
        """Refuse (DENIED, announced) a target outside the limits around home, and with `fence`
        outside the geofence when GF_ACTION makes PX4 refuse such targets (docs/limits.md §2)."""
        why = position_problem(envelope_of(self.ap, fence), target_ned, fence)
        if why:
            raise Refuse(DENIED, f"{what} denied: target {why}", announce=True)

    @staticmethod
    def _speed_within_limits(what: str, speed_m_s: float) -> None:
        why = speed_problem(speed_m_s)
        if why:
            raise Refuse(DENIED, f"{what} denied: {why}", announce=True)

    def _estimate(self) -> EstimatedState:
        est = self.ap.est
        if est is None or not est.local_position_valid:
            raise Refuse(DENIED, "no position estimate")
        return est

    # ---- commands
    def takeoff(self, cmd: Command) -> tuple[int, str]:
        """p7 (z) AMSL altitude, NaN: MIS_TAKEOFF_ALT above home. p4 yaw and p5/p6 position are
        not used (the autopilot takes off where it stands, keeping its heading). The target, here
        at that altitude, must be within the limits (not the geofence: PX4 checks no takeoff)."""
        alt = self._alt_amsl(cmd)
        target_alt = alt if alt == alt else self._home_alt_amsl() + param_or(self.ap, "MIS_TAKEOFF_ALT", 0.0)
        self._within_limits("Takeoff", (*self._here_ne(), self.ap.origin.alt_m - target_alt))
        return answer(self.ap.takeoff(alt))

    def land(self, cmd: Command) -> tuple[int, str]:
        """Land at the current position (PX4 "Landing at current position"; p5/p6 ignored)."""
        return answer(self.ap.land())

    def rtl(self, cmd: Command) -> tuple[int, str]:
        return answer(self.ap.rtl())

    def reposition(self, cmd: Command) -> tuple[int, str]:
        """DO_REPOSITION: fly to p5/p6/p7 in Hold at ground speed p1 (<= 0 or NaN: cruise),
        heading p4 rad (NaN: keep). p2 bit 0 (CHANGE_MODE) switches to Hold; without it the
        command only applies while already in Hold, and other flag bits are UNSUPPORTED (PX4).
        NaN lat/lon keeps the horizontal position, NaN alt the altitude; all of lat, lon, alt
        and yaw NaN is QGC's "Pause": brake and hold where the vehicle stops (PX4). The target
        must be within the limits and the geofence, and the speed within its bound."""
        flags = integer(cmd.p(2), "reposition flags", 0, 2**32 - 1, default=0)
        if flags & ~mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            raise Refuse(UNSUPPORTED, f"reposition flags {flags:#x} not supported")
        if (
            not flags & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
            and self.ap.vehicle_status().mode is not Mode.AUTO_LOITER
        ):
            raise Refuse(UNSUPPORTED, "reposition without CHANGE_MODE outside Hold")
        speed = finite_or_nan(cmd.p(1), "speed")
        yaw = finite_or_nan(cmd.p(4), "yaw")
        lat, lon = self._lat_lon(cmd)
        alt = self._alt_amsl(cmd)
        if lat != lat and alt != alt and yaw != yaw:
            return answer(self.ap.hold())
        if lat != lat or alt != alt:
            est = self._estimate()
            n, e, d = est.position_ned
            here_lat, here_lon, here_alt = ned_to_geodetic(self.ap.origin, n, e, d)
            if lat != lat:
                lat, lon = here_lat, here_lon
            if alt != alt:
                alt = here_alt
        self._within_limits("Reposition", geodetic_to_ned(self.ap.origin, lat, lon, alt), fence=True)
        speed = speed if speed == speed and speed > 0 else NAN
        self._speed_within_limits("Reposition", speed)
        return answer(self.ap.goto(lat, lon, alt, speed, wrap_pi(yaw) if yaw == yaw else NAN))

    def orbit(self, cmd: Command) -> tuple[int, str]:
        """DO_ORBIT: p1 radius (sign: + clockwise, NaN default), p2 tangential speed (NaN 1 m/s),
        p3 yaw behaviour 0-4 (NaN or 5 UNCHANGED: MC_ORBIT_YAW_MOD), p5/p6 centre (NaN: here),
        p7 altitude AMSL (NaN: current). As PX4 (and MAVSDK, which sends frame 3 with an AMSL z)
        the COMMAND_INT frame is not used: z is always AMSL. p4 (orbit count) is ignored. The
        centre must be within the limits and the speed within its bound; within it the speed is
        clamped to MPC_XY_VEL_MAX, as PX4's orbit task does."""
        radius = finite_or_nan(cmd.p(1), "radius")
        speed = finite_or_nan(cmd.p(2), "velocity")
        clockwise = not (radius == radius and radius < 0)
        speed = speed if speed == speed else DEFAULT_ORBIT_SPEED_M_S
        self._speed_within_limits("Orbit", speed)
        vel_max = param_or(self.ap, "MPC_XY_VEL_MAX", speed)
        speed = max(-vel_max, min(vel_max, speed))
        yaw_mode = integer(
            cmd.p(3),
            "yaw behaviour",
            0,
            mavlink.ORBIT_YAW_BEHAVIOUR_UNCHANGED,
            default=mavlink.ORBIT_YAW_BEHAVIOUR_UNCHANGED,
        )
        if yaw_mode == mavlink.ORBIT_YAW_BEHAVIOUR_UNCHANGED:
            yaw_mode = int(param_or(self.ap, "MC_ORBIT_YAW_MOD", 0))
        lat, lon = self._lat_lon(cmd)
        alt = finite_or_nan(cmd.p(7), "altitude")
        n, e = self._here_ne() if lat != lat else geodetic_to_ned(self.ap.origin, lat, lon, self.ap.origin.alt_m)[:2]
        self._within_limits("Orbit", (n, e, self.ap.origin.alt_m - alt if alt == alt else NAN))
        return answer(
            self.ap.orbit(
                abs(radius) if radius == radius else NAN, speed if clockwise else -speed, yaw_mode, lat, lon, alt
            )
        )

    def change_speed(self, cmd: Command) -> tuple[int, str]:
        """DO_CHANGE_SPEED: p1 speed type (0 air / 1 ground: the horizontal cruise speed; 2 climb
        / 3 descent: UNSUPPORTED), p2 m/s (-1 or NaN: no change, -2: back to MPC_XY_CRUISE).
        p3 (throttle) is not used by a multicopter."""
        kind = integer(cmd.p(1), "speed type", 0, 3, default=1)
        if kind in (2, 3):
            raise Refuse(UNSUPPORTED, "climb/descent speed change not supported")
        speed = finite_or_nan(cmd.p(2), "speed")
        if speed != speed or speed == -1:
            return ACCEPTED, ""
        if speed == -2:
            return answer(self.ap.change_speed(param_or(self.ap, "MPC_XY_CRUISE", NAN)))
        return answer(self.ap.change_speed(speed))

    def set_home(self, cmd: Command) -> tuple[int, str]:
        """DO_SET_HOME: p1 1 = here, else p5/p6/p7 (all needed; COMMAND_INT frames converted).
        DENIED while COM_HOME_EN is 0 (PX4). A new home must be within the limits around the
        current one (choice: PX4 has no such check; a home 1000 km away would make RTL fly there)."""
        if int(param_or(self.ap, "COM_HOME_EN", 1)) == 0:
            raise Refuse(DENIED, "home position disabled (COM_HOME_EN)")
        use_current = finite_or_nan(cmd.p(1), "param1")
        if use_current == use_current and use_current > 0.5:
            return answer(self.ap.set_home(use_current=True))
        lat, lon = self._lat_lon(cmd)
        alt = self._alt_amsl(cmd)
        if not (lat == lat and alt == alt):
            raise Refuse(DENIED, "home position needs latitude, longitude and altitude")
        self._within_limits("Set home", geodetic_to_ned(self.ap.origin, lat, lon, alt))
        return answer(self.ap.set_home(lat, lon, alt))

    def mission_start(self, cmd: Command) -> tuple[int, str]:
        """MISSION_START: p1 first item (NaN or -1: the current one), then arm if disarmed, as
        PX4's commander does (p2, the last item, is not supported and ignored)."""
        first = integer(cmd.p(1), "first item", _SENTINEL_CURRENT, 2**16, default=_SENTINEL_CURRENT)
        result, reason = answer(self.ap.start_mission(None if first == _SENTINEL_CURRENT else first))
        if result != ACCEPTED or self.ap.vehicle_status().armed:
            return result, reason
        return answer(self.ap.arm())

    def set_mission_current(self, cmd: Command) -> tuple[int, str]:
        """DO_SET_MISSION_CURRENT: p1 seq (NaN or -1: keep), p2 1 restarts the current item."""
        seq = integer(cmd.p(1), "mission item", _SENTINEL_CURRENT, 2**16, default=_SENTINEL_CURRENT)
        reset = integer(cmd.p(2), "reset", 0, 1, default=0)
        if seq == _SENTINEL_CURRENT:
            if not reset or not self.ap.mission_items(0):
                return ACCEPTED, ""
            seq = self.ap.vehicle_status().mission_current
        return answer(self.ap.set_current_item(seq))
