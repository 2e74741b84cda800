"""A ground station (or MAVSDK) talking to one CommandService, sans-I/O: what
test_mavlink_commands.py and test_mavlink_setpoints.py share. Every message goes through a
real pack/parse; a real Autopilot flies in lockstep on the real Simulation (autopilot_harness.fly)."""

import math

from pymavlink.dialects.v20 import common as mavlink

from autopilot_harness import fly
from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.modes import Mode
from firmware_bridge.autopilot.types import EstimatedState
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.commands import CommandService
from sitl.geodesy import Home
from sitl.rotation import euler_to_quat

NAN = math.nan
GCS = ("127.0.0.1", 14550)
API = ("127.0.0.1", 14540)
SETPOINT_PERIOD_S = 0.05  # MAVSDK offboard resend period (20 Hz)
# MAVSDK offboard type masks (docs/mavsdk.md §8)
MASK_POSITION, MASK_VELOCITY, MASK_POS_VEL, MASK_POS_VEL_ACC = 2552, 2503, 2496, 2048
MASK_ACCELERATION, MASK_VELOCITY_BODY = 3135, 1479
PX4_ARM = 400


# ---------------------------------------------------------------------- helpers
def on_wire(msg, sender):
    parsed = mavlink.MAVLink(None).parse_buffer(msg.pack(sender))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


class Gcs:
    """A ground station (or MAVSDK) talking to one CommandService, message by message."""

    def __init__(self, svc, ctx, clock=lambda: 0, sysid=255, compid=190, peer=GCS):
        self.svc, self.ctx, self.clock, self.peer = svc, ctx, clock, peer
        self.mav = new_encoder(sysid, compid)

    def send(self, msg):
        self.svc.handlers[msg.get_type()](on_wire(msg, self.mav), self.peer, self.clock())

    def outgoing(self):
        """Everything the service queued since the last call, decoded as a GCS would."""
        out = [(on_wire(m, self.ctx.mav), to) for m, to in self.ctx.outbox]
        self.ctx.outbox.clear()
        return out

    def acks(self):
        out = self.outgoing()
        assert all(m.get_type() == "COMMAND_ACK" for m, _ in out), out
        return [m for m, _ in out]

    def long(self, command, *params, target=(1, 1)):
        p = list(params) + [NAN] * (7 - len(params))
        self.send(self.mav.command_long_encode(*target, command, 0, *p))
        return self.one_ack(command)

    def int_(self, command, frame, p1=NAN, p2=NAN, p3=NAN, p4=NAN, x=0, y=0, z=NAN, target=(1, 1)):
        self.send(self.mav.command_int_encode(*target, frame, command, 0, 0, p1, p2, p3, p4, x, y, z))
        return self.one_ack(command)

    def one_ack(self, command):
        acks = self.acks()
        assert len(acks) == 1, f"expected exactly one ACK, got {acks}"
        ack = acks[0]
        assert ack.command == command
        assert (ack.target_system, ack.target_component) == (self.mav.srcSystem, self.mav.srcComponent)
        assert ack.get_srcSystem() == 1 and ack.get_srcComponent() == 1
        return ack.result

    def velocity_ned(self, vn, ve, vd, yaw=0.0):
        self.send(
            self.mav.set_position_target_local_ned_encode(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, MASK_VELOCITY, 0, 0, 0, vn, ve, vd, 0, 0, 0, yaw, 0
            )
        )


class FakeTelemetry:
    def __init__(self, result=mavlink.MAV_RESULT_ACCEPTED):
        self.result, self.calls = result, []

    def request_message(self, msg_id, peer, t_us, params):
        self.calls.append(("request", msg_id, peer, params))
        return self.result

    def set_interval(self, msg_id, interval_us, peer, t_us):
        self.calls.append(("interval", msg_id, interval_us, peer))
        return self.result


def new_bench(airframe):
    """A service on an autopilot that has not flown (no estimate yet): (svc, ctx, gcs)."""
    ctx = NodeContext(new_encoder(1), Autopilot(airframe, Home()))
    svc = CommandService(ctx)
    return svc, ctx, Gcs(svc, ctx)


def in_flight(**kw):
    f = fly(**kw)
    ctx = NodeContext(new_encoder(1), f.ap)
    svc = CommandService(ctx)
    return f, svc, ctx, Gcs(svc, ctx, clock=lambda: f.sim.t_us)


def level_estimate(yaw=0.0, t_us=0):
    return EstimatedState(t_us, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), euler_to_quat(0.0, 0.0, yaw), (0.0, 0.0, 0.0))


def stream(f, gcs, seconds, send):
    """Fly for `seconds`, calling send() every 50 ms as MAVSDK's offboard plugin does."""
    for _ in range(round(seconds / SETPOINT_PERIOD_S)):
        send()
        f.run(SETPOINT_PERIOD_S, SETPOINT_PERIOD_S)


def take_off(f, gcs, alt=5.0):
    home = f.sim.environment.home
    assert gcs.long(mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, 0, NAN, NAN, home.alt_m + alt) == 0
    assert gcs.long(PX4_ARM, 1) == 0
    f.run_until(lambda: f.ap.mode is Mode.AUTO_LOITER and abs(f.alt - alt) < 0.3, 20)
