"""MAV_CMD_INJECT_FAILURE of the built-in autopilot's MAVLink side, applied to the simulated
world through sitl/faults.py (the same effects as `--inject` and a scenario's failure steps).

Sensors by MAVLink FAILURE_UNIT 0..4 (gyro, accel, mag, baro, gps) ok, off or stuck; motors
(FAILURE_UNIT 101) by instance 1..n in PX4's motor order (our rotor order), 0 for all.
"""

from __future__ import annotations

from sitl.faults import set_motors_failed, set_sensor_fault
from sitl.simulation import Simulation


class FaultInjector:
    """MAV_CMD_INJECT_FAILURE onto the simulated sensors and motors (docs/mavsdk.md §10):
    p1 FAILURE_UNIT (0..4 sensors, 101 motors), p2 FAILURE_TYPE, p3 the instance."""

    SENSORS = {0: "gyro", 1: "accel", 2: "mag", 3: "baro", 4: "gps"}
    TYPES = {0: None, 1: "off", 2: "stuck"}

    def __init__(self, sim: Simulation):
        self.sim = sim

    def __call__(self, unit: int, failure_type: int, instance: int) -> tuple[bool, str]:
        if unit in self.SENSORS:
            if failure_type not in self.TYPES:
                return False, f"failure type {failure_type} is not simulated for sensors (ok, off, stuck)"
            set_sensor_fault(self.sim, self.SENSORS[unit], self.TYPES[failure_type])
            return True, ""
        if unit == 101:  # motor: instance 1..n in PX4's motor order, 0 all
            if failure_type not in (0, 1):
                return False, "motors can only be failed off (1) or restored (0)"
            failed = self.sim.vehicle.motor_failed
            n = len(failed)
            motors = range(n) if instance == 0 else [instance - 1] if 1 <= instance <= n else []
            if not motors:
                return False, f"no motor {instance}: this vehicle has motors 1..{n}"
            set_motors_failed(self.sim, motors, failure_type == 1)
            return True, ""
        return False, f"failure unit {unit} is not simulated"
