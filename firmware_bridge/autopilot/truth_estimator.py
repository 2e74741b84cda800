"""The true state as the estimate, for tests and runs that fly on ground truth."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from sitl.geodesy import Home
from sitl.magnetic import MagneticField
from sitl.sensors import Reading, Truth

from .estimator_config import EstimatorConfig
from .types import EstimatedState, Vec3


class TruthEstimator:
    """The true state as the estimate (all valid), for tests that fly on ground truth.

    Same call signature as Estimator; update() needs truth_fn.
    """

    def __init__(
        self, home: Home | None = None, magnetic: MagneticField | None = None, config: EstimatorConfig | None = None
    ) -> None:
        self.home = home if home is not None else Home()

    def update(
        self, t_us: int, readings: Sequence[Reading], truth_fn: Callable[[], Truth] | None = None
    ) -> EstimatedState:
        """EstimatedState from truth_fn() (sitl.sensors.Truth), stamped t_us; readings ignored."""
        if truth_fn is None:
            raise ValueError("TruthEstimator.update needs truth_fn")
        s = truth_fn()
        return EstimatedState(t_us, s.position_ned, s.velocity_ned, s.quaternion, s.rate_frd)

    def reset(self) -> None:
        """Nothing to forget."""

    @property
    def gyro_bias(self) -> Vec3:
        return (0.0, 0.0, 0.0)

    @property
    def status(self) -> dict[str, Any]:
        return {"source": "truth"}
