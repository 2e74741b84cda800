"""The flat float vectors the control kernels keep their state and configuration in
(docs/speed.md §4): numpy arrays for the compiled functions, plain lists of Python floats with
SITL_JIT=0, so the uncompiled functions compute in Python floats (and return them)."""

from __future__ import annotations

from typing import Any

import numpy as np

from sitl import jit


def vector(size: int) -> Any:
    """A zeroed vector of `size` floats (float64[:] when compiled, list[float] when not)."""
    return np.zeros(size) if jit.ENABLED else [0.0] * size


def vec3(v: Any, i: int) -> tuple[float, float, float]:
    """v[i:i+3] as a tuple of Python floats."""
    return (float(v[i]), float(v[i + 1]), float(v[i + 2]))
