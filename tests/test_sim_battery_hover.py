"""The issue's Done-when: a 30-minute hover as fast as possible ends in the air, with the
simulated pack (the default, docs/battery.md §1) at SIM_BAT_MIN_PCT and BATTERY_STATUS saying so.

The built-in autopilot with its EKF on noisy sensors, wired to the pack as sitl_runtime's
build_flight wires it, flown in lockstep with no sockets; the telemetry service turns the
autopilot's state into BATTERY_STATUS and SYS_STATUS (pymavlink messages) at the end. The physics
runs at 250 Hz, one step per control tick, so that 30 simulated minutes take well under a
minute and a half here: the pack drains by time armed and never sees the physics rate.
"""

from __future__ import annotations

from firmware_bridge.autopilot.autopilot import Autopilot
from firmware_bridge.autopilot.battery_estimator import connect_sim_battery
from firmware_bridge.mavlink.context import NodeContext, new_encoder
from firmware_bridge.mavlink.services.telemetry import TelemetryService
from sitl import Airframe, Environment, SensorConfig, Simulation
from sitl.sim_battery import SimBattery

HOVER_S = 30 * 60.0
ALT_M = 10.0
PHYSICS_RATE_HZ = 250.0
TELEMETRY_S = 60  # the last minute goes through the telemetry service
KEPT = ("BATTERY_STATUS", "SYS_STATUS", "STATUSTEXT")  # what the test reads of the telemetry


class Telemetry:
    """The firmware the simulation ticks: the autopilot, then its telemetry service on its events."""

    def __init__(self, ap: Autopilot):
        self.ap = ap
        self.ctx = NodeContext(new_encoder(1), ap)
        self.svc = TelemetryService(self.ctx)
        self.sent: list = []

    def tick(self, t_us, readings, truth):
        out = self.ap.tick(t_us, readings, truth)
        while self.ap.events:
            self.svc.on_event(self.ap.events.popleft(), t_us)
        self.svc.tick(t_us)
        self.sent.extend(m for m, _ in self.ctx.outbox if m.get_type() in KEPT)
        self.ctx.outbox.clear()
        return out


def test_a_30_minute_hover_ends_in_the_air_at_sim_bat_min_pct():
    af = Airframe.load("x500")
    env = Environment()
    sim = Simulation(af, env, SensorConfig(), seed=7, physics_rate_hz=PHYSICS_RATE_HZ, battery=SimBattery(af.battery))
    ap = Autopilot(af, env.home, magnetic=env.magnetic)
    sim.attach(ap)
    pack = sim.vehicle.battery
    connect_sim_battery(pack, ap.params, lambda: ap.armed)
    floor = ap.param("SIM_BAT_MIN_PCT") / 100.0
    assert floor == 0.5 and ap.param("SIM_BAT_DRAIN") == 60.0  # PX4's defaults

    sim.advance(2.0)
    assert ap.arm().ok and ap.takeoff(env.home.alt_m + ALT_M).ok
    sim.advance(20.0)
    lowest_alt, highest_alt, lowest_charge, lowest_estimate = ALT_M, ALT_M, 1.0, 1.0
    for second in range(int(HOVER_S)):
        if second == HOVER_S - TELEMETRY_S:  # the last minute with the telemetry service
            node = Telemetry(ap)
            sim.attach(node)
        sim.advance(1.0)
        alt = -sim.vehicle.state.position_ned[2]
        lowest_alt, highest_alt = min(lowest_alt, alt), max(highest_alt, alt)
        lowest_charge = min(lowest_charge, pack.soc)
        lowest_estimate = min(lowest_estimate, ap.battery.remaining)  # what BATTERY_STATUS reports
        assert ap.armed and not sim.vehicle.contact.on_ground, f"down at t={sim.t_us * 1e-6:.0f} s"

    assert sim.t_us * 1e-6 > HOVER_S + 20.0
    assert ap.mode.name == "AUTO_LOITER" and not sim.vehicle.contact.crashed
    assert lowest_alt > ALT_M - 0.5 and highest_alt < ALT_M + 0.5, (lowest_alt, highest_alt)
    assert lowest_charge == floor and pack.soc == floor  # reached after 30 s armed, held since
    assert lowest_estimate >= floor - 1e-9 and ap.battery_status().warning == "none"

    batt = [m for m in node.sent if m.get_type() == "BATTERY_STATUS"]
    sys_status = [m for m in node.sent if m.get_type() == "SYS_STATUS"]
    assert len(batt) >= TELEMETRY_S / 2 - 1  # at its 0.5 Hz
    assert all(m.battery_remaining == 50 for m in batt) and sys_status[-1].battery_remaining == 50
    assert batt[-1].voltages[0] == round(1000 * (3.6 + 0.5 * 0.45))  # mV a cell: BAT1_V_EMPTY..V_CHARGED
    assert batt[-1].current_battery == -1  # PX4's simulated pack has no current sensor
    texts = [m.text for m in node.sent if m.get_type() == "STATUSTEXT"]  # since the start: events queue up
    assert "Armed by external command" in texts
    assert not [t for t in texts if any(w in t for w in ("attery", "ailsafe", "Crash"))], texts
