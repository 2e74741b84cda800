"""Reproducible random numbers: one seed per run, split per component by name.

Each component asks ``RunRandom(seed)`` for its own generator by a stable name; the
generator is seeded from ``SeedSequence(entropy=seed, spawn_key=(crc32(name),))``, so
a component's noise depends only on (seed, name): adding, removing or reordering other
components never changes it. RunRandom holds no state: asking twice for the same name
gives two generators that produce the same sequence from the start.
"""

from __future__ import annotations

import zlib
from typing import Any

import numpy as np

BLOCK_SIZE = 1024


def name_key(name: str) -> int:
    """Stable 32-bit key of a component name (CRC-32 of its UTF-8 bytes)."""
    return zlib.crc32(name.encode("utf-8"))


class RunRandom:
    """The run's seed; hands out independent per-name generators."""

    __slots__ = ("seed",)

    def __init__(self, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        self.seed = seed

    def generator(self, name: str) -> np.random.Generator:
        """A fresh PCG64 generator for the component ``name``."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"component name must be a non-empty str, got {name!r}")
        ss = np.random.SeedSequence(entropy=self.seed, spawn_key=(name_key(name),))
        return np.random.Generator(np.random.PCG64(ss))

    def normal_stream(self, name: str) -> NormalStream:
        """A standard-normal scalar stream for the component ``name``."""
        return NormalStream(self.generator(name))

    def __repr__(self) -> str:
        return f"RunRandom(seed={self.seed})"


class NormalStream:
    """Callable returning one standard-normal float per call.

    Draws blocks of BLOCK_SIZE from the generator and hands them out as Python floats,
    so a scalar draw costs a list index rather than a numpy call.
    """

    __slots__ = ("_gen", "_buf", "_i")

    def __init__(self, gen: np.random.Generator) -> None:
        self._gen = gen
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        i = self._i
        if i >= len(self._buf):
            self._buf = self._gen.standard_normal(BLOCK_SIZE).tolist()
            i = 0
        self._i = i + 1
        return self._buf[i]

    def take(self, n: int) -> list[float]:
        """The next n draws as a list (the same values as n calls)."""
        i = self._i
        if i + n > len(self._buf):
            return [self() for _ in range(n)]
        self._i = i + n
        return self._buf[i : i + n]

    def block(self, n: int) -> np.ndarray[Any, np.dtype[np.float64]]:
        """The next n draws as a float64 array (the same values as n calls, in order): the
        generator fills arrays contiguously, so drawing in big blocks changes no value."""
        i = self._i
        left = self._buf[i:]
        if len(left) >= n:
            self._i = i + n
            return np.array(left[:n], dtype=np.float64)
        self._buf, self._i = [], 0
        fresh = self._gen.standard_normal(n - len(left))
        return np.concatenate((np.array(left, dtype=np.float64), fresh)) if left else fresh

    def vec3(self) -> tuple[float, float, float]:
        """Three draws (the next three values of the same sequence)."""
        i = self._i
        buf = self._buf
        if i + 3 > len(buf):
            return (self(), self(), self())
        self._i = i + 3
        return (buf[i], buf[i + 1], buf[i + 2])
