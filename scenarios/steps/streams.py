"""Stream steps: offboard setpoints, sticks and a Follow Me target (FOLLOW_TARGET), sent every
STREAM_PERIOD_US of simulated time by the client (Client.stream_step / pump), and the steps that stop them."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink

from sitl.geodesy import ned_to_geodetic
from sitl.rotation import euler_to_quat

from ..keys import REQ, Keys, in_range
from .registry import StepKind, Ticks, register

# SET_POSITION_TARGET_LOCAL_NED type masks as MAVSDK's set_position_ned / set_velocity_ned send them
MASK_POSITION, MASK_VELOCITY, MASK_NO_YAW = 0x09F8, 0x09C7, 0x0400
MASK_ATTITUDE = 0x07  # SET_ATTITUDE_TARGET: body rates ignored (MAVSDK's set_attitude)
PATTERNS = ("figure_eight",)
MANUAL_MODE_NAMES = ("MANUAL", "STABILIZED", "ACRO", "ALTCTL", "POSCTL")
Build = Callable[[int, float], Any]  # (t_us, seconds since the stream's start) -> message


def figure_eight_velocity(t_s: float, radius_m: float, period_s: float, heading_rad: float) -> tuple[float, float]:
    """NE velocity (m/s) along a figure eight of two circles of radius_m that touch at the
    start point, flown at constant speed in period_s: the first half turns right (clockwise
    seen from above) from the initial heading, the second half turns left back to it."""
    half = period_s / 2.0
    omega = 2.0 * math.pi / half  # rad/s of course change
    tau = t_s % period_s
    course = heading_rad + omega * tau if tau < half else heading_rad - omega * (tau - half)
    speed = omega * radius_m
    return speed * math.cos(course), speed * math.sin(course)


def _time_boot_ms(t_us: int) -> int:
    return (t_us // 1000) & 0xFFFFFFFF


def _yaw(step) -> tuple[float, int]:
    """(yaw in rad, the no-yaw mask bit): unset yaw_deg keeps the heading."""
    yaw_deg = step.get("yaw_deg")
    return (math.radians(yaw_deg) if yaw_deg is not None else 0.0), (MASK_NO_YAW if yaw_deg is None else 0)


class Offboard(StepKind):
    """An offboard setpoint stream; switches to OFFBOARD when `start`."""

    def check(self, t, a, base):
        if not a["duration_s"] > 0:
            raise t.fail("duration_s", f"expected a duration > 0 s, got {a['duration_s']!r}")
        return self.check_stream(t, a)

    def check_stream(self, t, a):
        return a

    def builder(self, step, mav: Any, target: int) -> Build:
        raise NotImplementedError

    def run(self, client, step) -> Ticks:
        build = self.builder(step, client.gcs.mav, client.target)
        yield from client.stream_step("offboard", build, step, "OFFBOARD" if step.get("start") else None)


@register
class OffboardPosition(Offboard):
    action = "offboard_position"
    keys: ClassVar[Keys] = {
        "north_m": ("number", REQ),
        "east_m": ("number", REQ),
        "alt_m": ("number", REQ),
        "yaw_deg": ("number", None),
        "duration_s": ("number", REQ),
        "start": ("bool", True),
        "keep": ("bool", False),
    }
    doc_keys = (
        "`north_m`, `east_m`, `alt_m` (required), `yaw_deg` (unset: the heading is kept), "
        "`duration_s` (required), `start` (true), `keep` (false)"
    )
    doc = (
        "SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, type mask 0x09F8 as MAVSDK's `set_position_ned` "
        "(0x0DF8 without a yaw); z = -alt_m"
    )

    def builder(self, step, mav, target) -> Build:
        yaw, no_yaw = _yaw(step)
        n, e, d = step.get("north_m"), step.get("east_m"), -step.get("alt_m")
        return lambda t_us, _: mav.set_position_target_local_ned_encode(
            _time_boot_ms(t_us),
            target,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            MASK_POSITION | no_yaw,
            n,
            e,
            d,
            0,
            0,
            0,
            0,
            0,
            0,
            yaw,
            0,
        )


@register
class OffboardVelocity(Offboard):
    action = "offboard_velocity"
    keys: ClassVar[Keys] = {
        "vn_m_s": ("number", None),
        "ve_m_s": ("number", None),
        "vd_m_s": ("number", None),
        "yaw_deg": ("number", None),
        "pattern": ("text", None),
        "radius_m": ("number", None),
        "period_s": ("number", None),
        "heading_deg": ("number", None),
        "duration_s": ("number", REQ),
        "start": ("bool", True),
        "keep": ("bool", False),
    }
    doc_keys = (
        '`vn_m_s`, `ve_m_s`, `vd_m_s` (0 each), or `pattern = "figure_eight"` with `radius_m`, '
        "`period_s` (required), `heading_deg` (0), `vd_m_s` (0); `yaw_deg` (unset), `duration_s` "
        "(required), `start` (true), `keep` (false)"
    )
    doc = "SET_POSITION_TARGET_LOCAL_NED, mask 0x09C7 as `set_velocity_ned` (0x0DC7 without a yaw)"

    def check_stream(self, t, a):
        """The defaults resolved by whether there is a pattern."""
        a = dict(a)
        if a["pattern"] is None:
            for key in ("radius_m", "period_s", "heading_deg"):
                if a[key] is not None:
                    raise t.fail(key, "only with a pattern (pattern = 'figure_eight')")
            a.update({k: a[k] if a[k] is not None else 0.0 for k in ("vn_m_s", "ve_m_s", "vd_m_s")})
            return a
        if a["pattern"] not in PATTERNS:
            raise t.fail("pattern", f"unknown pattern {a['pattern']!r}; expected one of {', '.join(PATTERNS)}")
        for key in ("vn_m_s", "ve_m_s"):
            if a[key] is not None:
                raise t.fail(key, "not with a pattern: the pattern gives the horizontal velocity")
        for key in ("radius_m", "period_s"):
            if a[key] is None:
                t.raw(key)  # raises 'missing key'
            if not a[key] > 0:
                raise t.fail(key, f"expected a value > 0, got {a[key]!r}")
        a["vd_m_s"] = a["vd_m_s"] if a["vd_m_s"] is not None else 0.0
        a["heading_deg"] = a["heading_deg"] if a["heading_deg"] is not None else 0.0
        return a

    def builder(self, step, mav, target) -> Build:
        yaw, no_yaw = _yaw(step)
        vd = step.get("vd_m_s")
        if step.get("pattern") == "figure_eight":
            r, period, heading = step.get("radius_m"), step.get("period_s"), math.radians(step.get("heading_deg"))

            def velocity(t_s: float) -> tuple[float, float]:
                return figure_eight_velocity(t_s, r, period, heading)
        else:
            vn, ve = step.get("vn_m_s"), step.get("ve_m_s")

            def velocity(t_s: float) -> tuple[float, float]:
                return vn, ve

        def build(t_us: int, t_s: float) -> Any:
            vn_, ve_ = velocity(t_s)
            return mav.set_position_target_local_ned_encode(
                _time_boot_ms(t_us),
                target,
                1,
                mavlink.MAV_FRAME_LOCAL_NED,
                MASK_VELOCITY | no_yaw,
                0,
                0,
                0,
                vn_,
                ve_,
                vd,
                0,
                0,
                0,
                yaw,
                0,
            )

        return build


@register
class OffboardAttitude(Offboard):
    action = "offboard_attitude"
    keys: ClassVar[Keys] = {
        "roll_deg": ("number", 0.0),
        "pitch_deg": ("number", 0.0),
        "yaw_deg": ("number", 0.0),
        "thrust": ("number", REQ),
        "duration_s": ("number", REQ),
        "start": ("bool", True),
        "keep": ("bool", False),
    }
    doc_keys = (
        "`roll_deg`, `pitch_deg` (0; within ±90), `yaw_deg` (0), `thrust` (required, 0..1 of full "
        "thrust; the x500 hovers near 0.6), `duration_s` (required), `start` (true), `keep` (false)"
    )
    doc = "SET_ATTITUDE_TARGET, mask 7 (body rates ignored) as `set_attitude`"

    def check_stream(self, t, a):
        for key in ("roll_deg", "pitch_deg"):
            in_range(t, key, a[key], -90.0, 90.0, "an angle between -90 and 90 degrees (exclusive)", open_=True)
        in_range(t, "thrust", a["thrust"], 0.0, 1.0, "a collective thrust in 0..1")
        return a

    def builder(self, step, mav, target) -> Build:
        yaw, _ = _yaw(step)
        q = euler_to_quat(math.radians(step.get("roll_deg")), math.radians(step.get("pitch_deg")), yaw)
        thrust = step.get("thrust")
        return lambda t_us, _: mav.set_attitude_target_encode(
            _time_boot_ms(t_us), target, 1, MASK_ATTITUDE, q, 0, 0, 0, thrust
        )


@register
class OffboardStop(StepKind):
    action = "offboard_stop"
    doc = "MAVSDK's `offboard.stop()`: the offboard stream stops, then DO_SET_MODE Hold"
    needs = (("offboard_position", "offboard_velocity", "offboard_attitude"), "no offboard stream was started")

    def run(self, client, step) -> Ticks:
        client.streams.pop("offboard", None)
        yield from client.set_mode("HOLD")


@register
class ManualSticks(StepKind):
    action = "manual_sticks"
    keys: ClassVar[Keys] = {
        "x": ("number", 0.0),
        "y": ("number", 0.0),
        "z": ("number", 0.5),
        "r": ("number", 0.0),
        "duration_s": ("number", REQ),
        "mode": ("text", None),
        "keep": ("bool", False),
    }
    doc_keys = (
        "`x` (pitch, forward +), `y` (roll, right +), `r` (yaw, right +): -1..1 (0); `z` (throttle 0..1, "
        f"0.5: centre, hold altitude); `duration_s` (required); `mode` (unset; one of "
        f"`{' '.join(MANUAL_MODE_NAMES)}`); `keep` (false)"
    )
    doc = (
        "MANUAL_CONTROL x, y, r times 1000 and z times 1000 (MAVSDK's `set_manual_control_input`); with "
        "`mode`, DO_SET_MODE to it after the first 0.5 s (MAVSDK's `start_position_control()` / "
        "`start_altitude_control()`)"
    )

    def check(self, t, a, base):
        if not a["duration_s"] > 0:
            raise t.fail("duration_s", f"expected a duration > 0 s, got {a['duration_s']!r}")
        for key in ("x", "y", "r"):
            in_range(t, key, a[key], -1.0, 1.0, "a stick position in -1..1")
        in_range(t, "z", a["z"], 0.0, 1.0, "a throttle in 0..1 (0.5: centre)")
        if a["mode"] is not None and a["mode"] not in MANUAL_MODE_NAMES:
            raise t.fail("mode", f"expected a manual mode ({', '.join(MANUAL_MODE_NAMES)}), got {a['mode']!r}")
        return a

    def run(self, client, step) -> Ticks:
        """MANUAL_CONTROL: x pitch, y roll, r yaw in -1000..1000, z throttle 0..1000 (MAVSDK's manual_control)."""
        mav, target = client.gcs.mav, client.target
        x, y, z, r = (round(step.get(k) * 1000) for k in ("x", "y", "z", "r"))
        yield from client.stream_step(
            "manual", lambda t_us, _: mav.manual_control_encode(target, x, y, z, r, 0), step, step.get("mode")
        )


@register
class ManualStop(StepKind):
    action = "manual_stop"
    doc = "the stick stream stops"
    needs = (("manual_sticks",), "no stick stream was started")

    def run(self, client, step) -> Ticks:
        client.streams.pop("manual", None)
        return
        yield


FOLLOW_PATHS = ("line", "circle")
FOLLOW_CAPS = 3  # FOLLOW_TARGET est_capabilities: position and velocity


def follow_target_path(
    t_s: float, path: str, start_ne: tuple[float, float], speed_m_s: float, heading_rad: float, radius_m: float
) -> tuple[float, float, float, float]:
    """(north, east, vn, ve) of a moving target t_s after the start: a straight line from start_ne
    along heading_rad, or a circle of radius_m around start_ne flown clockwise from above, starting
    at bearing heading_rad from the centre; both at speed_m_s (metres, m/s, NED)."""
    if path == "circle":
        w = speed_m_s / radius_m
        a = heading_rad + w * t_s
        n, e = start_ne[0] + radius_m * math.cos(a), start_ne[1] + radius_m * math.sin(a)
        return n, e, -speed_m_s * math.sin(a), speed_m_s * math.cos(a)
    vn, ve = speed_m_s * math.cos(heading_rad), speed_m_s * math.sin(heading_rad)
    return start_ne[0] + vn * t_s, start_ne[1] + ve * t_s, vn, ve


@register
class FollowTarget(StepKind):
    action = "follow_target"
    keys: ClassVar[Keys] = {
        "north_m": ("number", REQ),
        "east_m": ("number", REQ),
        "alt_m": ("number", 0.0),
        "path": ("text", "line"),
        "speed_m_s": ("number", 0.0),
        "heading_deg": ("number", 0.0),
        "radius_m": ("number", None),
        "duration_s": ("number", REQ),
        "start": ("bool", True),
        "keep": ("bool", False),
    }
    doc_keys = (
        '`north_m`, `east_m` (required: the start, or the centre of a circle), `alt_m` (0, above home), `path` ("line" '
        "or \"circle\"), `speed_m_s` (0), `heading_deg` (0: the line's course, or the circle's start bearing), "
        "`radius_m` (circle only, required there), `duration_s` (required), `start` (true), `keep` (false)"
    )
    doc = (
        "FOLLOW_TARGET (position and velocity, as MAVSDK's `follow_me.set_target_location`) of a target moving "
        "along the path; with `start`, DO_SET_MODE Follow Me (4/8) after the first 0.5 s (`follow_me.start()`)"
    )

    def check(self, t, a, base):
        if not a["duration_s"] > 0:
            raise t.fail("duration_s", f"expected a duration > 0 s, got {a['duration_s']!r}")
        if a["path"] not in FOLLOW_PATHS:
            raise t.fail("path", f"unknown path {a['path']!r}; expected one of {', '.join(FOLLOW_PATHS)}")
        in_range(t, "speed_m_s", a["speed_m_s"], 0.0, 30.0, "a target speed in 0..30 m/s")
        if a["path"] == "circle":
            if a["radius_m"] is None:
                t.raw("radius_m")  # raises 'missing key'
            if not a["radius_m"] > 0:
                raise t.fail("radius_m", f"expected a radius > 0 m, got {a['radius_m']!r}")
        elif a["radius_m"] is not None:
            raise t.fail("radius_m", 'only with path = "circle"')
        return a

    def run(self, client, step) -> Ticks:
        mav, home = client.gcs.mav, client.home
        start = (step.get("north_m"), step.get("east_m"))
        path, speed = step.get("path"), step.get("speed_m_s")
        heading, radius = math.radians(step.get("heading_deg")), step.get("radius_m") or 1.0
        alt = home.alt_m + step.get("alt_m")
        nan3, nan4 = [math.nan] * 3, [1.0, math.nan, math.nan, math.nan]

        def build(t_us: int, t_s: float) -> Any:
            n, e, vn, ve = follow_target_path(t_s, path, start, speed, heading, radius)
            lat, lon, _ = ned_to_geodetic(home, n, e, 0.0)
            return mav.follow_target_encode(
                t_us // 1000, FOLLOW_CAPS, round(lat * 1e7), round(lon * 1e7), alt, [vn, ve, 0.0], nan3, nan4, nan3,
                nan3, 0
            )  # fmt: skip

        yield from client.stream_step("follow", build, step, "FOLLOW_ME" if step.get("start") else None)


@register
class FollowStop(StepKind):
    action = "follow_stop"
    doc = "MAVSDK's `follow_me.stop()`: the FOLLOW_TARGET stream stops, then DO_SET_MODE Hold"
    needs = (("follow_target",), "no target stream was started")

    def run(self, client, step) -> Ticks:
        client.streams.pop("follow", None)
        yield from client.set_mode("HOLD")
