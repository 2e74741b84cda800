"""The MAVLink shell's commands: a few PX4 nsh commands as Python functions (docs/ftp_shell.md §4).

Input is split on whitespace and looked up in one table; nothing is ever handed to a system
shell or evaluated. Commands read the autopilot through its API and command it through the same
methods the MAVLink commands use; `param set` goes through the parameter store's checks. Output
imitates PX4's (`param show`'s lines, `listener`'s topic dumps, `ver all`).
"""

from __future__ import annotations

import fnmatch
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from sitl.sensors import ImuReading

from ...autopilot.api import AutopilotApi
from ...autopilot.modes import NAV_STATE, Mode
from ...param_defs import ParamType
from .telemetry_messages import FLIGHT_SW_VERSION, PRODUCT_ID, UID_BASE, VENDOR_ID

MAX_PARAMS_SHOWN = 2000
MAX_LISTENER_SAMPLES = 50
LISTENER_PERIOD_US = 100_000  # listener -n N: one sample every 0.1 s of simulated time
DMESG_LINES = 50

# `commander mode` names as PX4's commander accepts them
COMMANDER_MODES = {
    "manual": Mode.MANUAL,
    "altctl": Mode.ALTCTL,
    "posctl": Mode.POSCTL,
    "position:orbit": Mode.ORBIT,
    "auto:mission": Mode.AUTO_MISSION,
    "auto:loiter": Mode.AUTO_LOITER,
    "auto:rtl": Mode.AUTO_RTL,
    "auto:takeoff": Mode.AUTO_TAKEOFF,
    "auto:land": Mode.AUTO_LAND,
    "acro": Mode.ACRO,
    "offboard": Mode.OFFBOARD,
    "stabilized": Mode.STABILIZED,
}


@dataclass
class Job:
    """A command that prints more samples later (listener -n N): one every period_us."""

    sample: Callable[[int], str]
    remaining: int
    period_us: int = LISTENER_PERIOD_US


class Shell:
    """One nsh-like shell: `run(line, t_us)` -> (output text, a Job that goes on, or None)."""

    def __init__(self, autopilot: AutopilotApi, sysid: int = 1):
        self.ap = autopilot
        self.sysid = sysid
        self.log: deque[str] = deque(maxlen=DMESG_LINES)
        self._ticks: deque[int] = deque(maxlen=50)
        self.commands: dict[str, Callable[[list[str], int], tuple[str, Job | None]]] = {
            "help": self._help,
            "ver": self._ver,
            "param": self._param,
            "commander": self._commander,
            "listener": self._listener,
            "top": self._top,
            "dmesg": self._dmesg,
        }

    def note(self, t_us: int, text: str) -> None:
        """A STATUSTEXT the autopilot sent: what `dmesg` shows."""
        self.log.append(f"[{t_us / 1e6:10.3f}] {text}")

    def run(self, line: str, t_us: int) -> tuple[str, Job | None]:
        args = line.split()
        if not args:
            return "", None
        cmd = self.commands.get(args[0])
        if cmd is None:
            return f"nsh: {args[0][:64]}: command not found\n", None
        return cmd(args[1:], t_us)

    # ------------------------------------------------------------------ commands
    def _help(self, args: list[str], t_us: int) -> tuple[str, Job | None]:
        lines = [
            "Builtin Apps:",
            "  commander  arm [-f] | disarm [-f] | takeoff | land | rtl | mode <name> | status",
            "  dmesg      the vehicle's recent messages",
            "  help       this list",
            "  listener   <topic> [-n N]: " + ", ".join(sorted(TOPICS)),
            "  param      show [pattern] | get <name> | set <name> <value>",
            "  top        tasks and their rates",
            "  ver        all | hw | git | uid",
        ]
        return "\n".join(lines) + "\n", None

    def _ver(self, args: list[str], t_us: int) -> tuple[str, Job | None]:
        v = FLIGHT_SW_VERSION
        uid = UID_BASE | (self.sysid & 0xFF)
        parts = {
            "hw": "HW arch: SITL_BUILTIN (firmware_bridge autopilot)",
            "git": "PX4 git-hash: 0000000000000000000000000000000000000000",
            "ver": f"PX4 version: {v >> 24}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF} {v & 0xFF} (0x{v:08X})",
            "vendor": f"Vendor/product: 0x{VENDOR_ID:04X}/0x{PRODUCT_ID:04X}",
            "os": "OS: Python (simulated)",
            "uid": f"UID: {uid:016X}",
        }
        which = args[0] if args else ""
        if which == "all":
            return "\n".join(parts.values()) + "\n", None
        if which in ("hw", "git", "uid"):
            return parts[which] + "\n", None
        return "usage: ver {all|hw|git|uid}\n", None

    def _param(self, args: list[str], t_us: int) -> tuple[str, Job | None]:
        store = self.ap.params
        sub = args[0] if args else ""
        if sub == "show":
            pattern = args[1] if len(args) > 1 else "*"
            out = ["Symbols: x = used, + = saved, * = unsaved"]
            shown = 0
            for i, d in enumerate(store.definitions):
                if not fnmatch.fnmatchcase(d.name, pattern):
                    continue
                value = store.get(d.name)
                mark = "+" if value != d.default else " "
                out.append(f"x {mark} {d.name} [{i},{i}] : {_fmt(value, d.type)}")
                shown += 1
                if shown >= MAX_PARAMS_SHOWN:
                    break
            out.append(f"\n {store.count}/{store.count} parameters used.")
            return "\n".join(out) + "\n", None
        if sub == "get" and len(args) == 2:
            if args[1] not in store:
                return f"Parameter {args[1][:32]} not found.\n", None
            return _fmt(store.get(args[1]), store.definition(args[1]).type) + "\n", None
        if sub == "set" and len(args) == 3:
            name, text = args[1], args[2]
            if name not in store:
                return f"Parameter {name[:32]} not found.\n", None
            ptype = store.definition(name).type
            try:
                new: int | float = float(text) if ptype == "REAL32" else int(text, 0)
            except ValueError:
                return f"param: {text[:32]!r} is not a valid {'float' if ptype == 'REAL32' else 'integer'}\n", None
            old = store.get(name)
            result = store.set(name, new)
            if not result.ok:
                return f"param: {result.reason}\n", None
            return f"+ {name}: curr: {_fmt(old, ptype)} -> new: {_fmt(store.get(name), ptype)}\n", None
        return "usage: param show [pattern] | param get <name> | param set <name> <value>\n", None

    def _commander(self, args: list[str], t_us: int) -> tuple[str, Job | None]:
        ap = self.ap
        sub = args[0] if args else ""
        force = "-f" in args[1:]
        if sub == "status":
            vs = ap.vehicle_status()
            cs = ap.commander_status()
            text = f"arming: {'ARMED' if vs.armed else 'DISARMED'}\nmode: {vs.mode.label}\n"
            return text + f"prearm: {cs.prearm_failure or 'ok'}\n", None
        if sub == "mode":
            name = args[1] if len(args) > 1 else ""
            mode = COMMANDER_MODES.get(name)
            if mode is None:
                return "usage: commander mode " + "|".join(COMMANDER_MODES) + "\n", None
            result = ap.set_mode(mode)
        elif sub == "arm":
            result = ap.arm(force)
        elif sub == "disarm":
            result = ap.disarm(force)
        elif sub == "takeoff":
            result = ap.takeoff()
        elif sub == "land":
            result = ap.land()
        elif sub == "rtl":
            result = ap.rtl()
        else:
            return "usage: commander {arm [-f]|disarm [-f]|takeoff|land|rtl|mode <name>|status}\n", None
        if result.ok:
            return "", None
        return f"commander: {sub} denied: {result.reason or result.ack.name}\n", None

    def _listener(self, args: list[str], t_us: int) -> tuple[str, Job | None]:
        if not args or args[0] not in TOPICS:
            return "usage: listener <topic> [-n N]; topics: " + ", ".join(sorted(TOPICS)) + "\n", None
        topic, rest = args[0], args[1:]
        n = 1
        if rest and rest[0] == "-n":
            rest = rest[1:]
        if rest:
            try:
                n = max(1, min(int(rest[0]), MAX_LISTENER_SAMPLES))
            except ValueError:
                return f"listener: bad count {rest[0][:16]!r}\n", None

        def sample(now_us: int) -> str:
            return TOPICS[topic](self.ap, now_us)

        first = sample(t_us)
        return first, (Job(sample, n - 1) if n > 1 else None)

    def _top(self, args: list[str], t_us: int) -> tuple[str, Job | None]:
        est = self.ap.est
        lines = [
            f"Simulated time: {t_us / 1e6:.3f} s",
            " PID NAME                RATE      PRI",
            "   1 physics (RK4)       1000 Hz   255",
            "   2 autopilot           250 Hz    250",
            "   3 mavlink node        250 Hz    100",
            "   4 shell               250 Hz     80",
            f"estimator output at {est.t_us / 1e6:.3f} s" if est is not None else "estimator: no output yet",
        ]
        return "\n".join(lines) + "\n", None

    def _dmesg(self, args: list[str], t_us: int) -> tuple[str, Job | None]:
        return "".join(line + "\n" for line in self.log), None


def _fmt(value: float | int, ptype: ParamType) -> str:
    return f"{value:.4f}" if ptype == "REAL32" else f"{int(value)}"


def _header(topic: str, stamp_us: int | None, now_us: int) -> list[str]:
    stamp = 0 if stamp_us is None else stamp_us
    return [f"TOPIC: {topic}", f" {topic}", f"    timestamp: {stamp} ({(now_us - stamp) / 1e6:.6f} seconds ago)"]


def _local_position(ap: AutopilotApi, now_us: int) -> str:
    est = ap.est
    if est is None:
        return "never published\n"
    p, v = est.position_ned, est.velocity_ned
    o = ap.origin
    lines = _header("vehicle_local_position", est.t_us, now_us) + [
        f"    x: {p[0]:.5f}",
        f"    y: {p[1]:.5f}",
        f"    z: {p[2]:.5f}",
        f"    vx: {v[0]:.5f}",
        f"    vy: {v[1]:.5f}",
        f"    vz: {v[2]:.5f}",
        f"    heading: {est.yaw_rad:.5f}",
        f"    ref_lat: {o.lat_deg:.7f}",
        f"    ref_lon: {o.lon_deg:.7f}",
        f"    ref_alt: {o.alt_m:.3f}",
        f"    xy_valid: {est.local_position_valid}",
        f"    z_valid: {est.altitude_valid}",
    ]
    return "\n".join(lines) + "\n"


def _attitude(ap: AutopilotApi, now_us: int) -> str:
    est = ap.est
    if est is None:
        return "never published\n"
    w, x, y, z = est.quaternion
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    lines = _header("vehicle_attitude", est.t_us, now_us) + [
        f"    q: [{w:.4f}, {x:.4f}, {y:.4f}, {z:.4f}] (Roll: {math.degrees(roll):.1f} deg, "
        f"Pitch: {math.degrees(pitch):.1f} deg, Yaw: {math.degrees(est.yaw_rad):.1f} deg)",
    ]
    return "\n".join(lines) + "\n"


def _status(ap: AutopilotApi, now_us: int) -> str:
    vs = ap.vehicle_status()
    lines = _header("vehicle_status", vs.t_us, now_us) + [
        f"    arming_state: {2 if vs.armed else 1}",
        f"    nav_state: {NAV_STATE.get(vs.mode, 0)} ({vs.mode.label})",
        f"    system_id: {0}",
        f"    landed_state: {vs.landed_state}",
        f"    home_set: {vs.home_set}",
        f"    terminated: {vs.terminated}",
    ]
    return "\n".join(lines) + "\n"


def _battery(ap: AutopilotApi, now_us: int) -> str:
    b = ap.battery_status()
    lines = _header("battery_status", now_us if b.seen else None, now_us) + [
        f"    connected: {b.seen}",
        f"    voltage_v: {b.voltage_v:.4f}",
        f"    current_a: {b.current_a:.4f}",
        f"    discharged_mah: {b.consumed_mah:.4f}",
        f"    remaining: {b.remaining:.4f}",
        f"    cell_count: {b.cells}",
        f"    warning: {b.warning}",
    ]
    return "\n".join(lines) + "\n"


def _sensor_combined(ap: AutopilotApi, now_us: int) -> str:
    imu = ap.reading(ImuReading)
    if imu is None:
        return "never published\n"
    g = imu.gyro_frd_rad_s or (math.nan,) * 3
    a = imu.accel_frd_m_s2 or (math.nan,) * 3
    lines = _header("sensor_combined", imu.t_us, now_us) + [
        f"    gyro_rad: [{g[0]:.5f}, {g[1]:.5f}, {g[2]:.5f}]",
        f"    accelerometer_m_s2: [{a[0]:.5f}, {a[1]:.5f}, {a[2]:.5f}]",
    ]
    return "\n".join(lines) + "\n"


TOPICS: dict[str, Callable[[AutopilotApi, int], str]] = {
    "vehicle_local_position": _local_position,
    "vehicle_attitude": _attitude,
    "vehicle_status": _status,
    "battery_status": _battery,
    "sensor_combined": _sensor_combined,
}
