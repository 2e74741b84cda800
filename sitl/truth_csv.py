"""The truth log: the true state of a vehicle at 50 Hz of simulated time, as CSV.

Written by every entry point that logs (`sitl run --log`, the scenario runner's report, the
PX4 and ArduPilot bridges) with the same columns: time, the 13 rigid-body states (NED
position and velocity, quaternion body FRD to NED, FRD body rates), each rotor's speed and
the ground contact flag. SI units, as the column names say.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import TextIO

from .simulation import Simulation

TRUTH_CSV_PERIOD_US = 20_000  # 50 Hz of simulated time
STATE_CSV_COLUMNS = (
    "t_s",
    "north_m",
    "east_m",
    "down_m",
    "vn_m_s",
    "ve_m_s",
    "vd_m_s",
    "qw",
    "qx",
    "qy",
    "qz",
    "p_rad_s",
    "q_rad_s",
    "r_rad_s",
)


def truth_csv_columns(rotors: int) -> tuple[str, ...]:
    """The truth CSV's header: time, the 13 rigid-body states, w1..wn (rad/s) of n rotors, on_ground."""
    return (*STATE_CSV_COLUMNS, *(f"w{i + 1}_rad_s" for i in range(rotors)), "on_ground")


class TruthCsv:
    """The true state at 50 Hz of simulated time, the columns of `sitl run --log`'s truth CSV
    (truth_csv_columns: one w column for each of the vehicle's `rotors`).
    """

    def __init__(self, path: Path, rotors: int):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: TextIO | None = open(path, "w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerow(truth_csv_columns(rotors))
        self._flushed = time.monotonic()

    def write(self, sim: Simulation) -> None:
        """One row if sim.t_us is on the 50 Hz grid (call it after every physics step)."""
        if self._file is None or sim.t_us % TRUTH_CSV_PERIOD_US:
            return
        x = sim.vehicle.packed_state
        self._writer.writerow([f"{sim.t_us * 1e-6:.3f}", *(f"{v:.6g}" for v in x), int(sim.vehicle.state.on_ground)])
        if time.monotonic() - self._flushed >= 1.0:
            self._file.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def log_paths(log_dir: Path, index: int, what: str = "") -> tuple[Path, Path]:
    """(tlog, truth CSV) paths of vehicle `index` in log_dir: STAMP-vehicleN[-what].tlog and
    STAMP-vehicleN[-what]-truth.csv; `what` tells a link apart (e.g. "px4", "ardupilot")."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = f"{stamp}-vehicle{index + 1}" + (f"-{what}" if what else "")
    return log_dir / f"{base}.tlog", log_dir / f"{base}-truth.csv"
