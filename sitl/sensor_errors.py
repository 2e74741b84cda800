"""A sensor's bias random walk and white noise, computed a block of samples at a time (docs/speed.md §5).

A measurement is truth + bias + white noise, and the bias takes one random-walk step per sample
(sensors.py). Per sample the sensor draws its white normals, then its walk normals, from its
own stream. Drawing those for a block of samples at once, scaling them with numpy (the same IEEE
products) and summing the walk with np.add.accumulate (strictly sequential, so each bias is the
previous one plus its step, rounded as the per-sample loop rounds it) gives exactly the values the
per-sample Python gave, for a fraction of the cost; the caller only adds them to the truth.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from .noise import NormalStream

BLOCK_SAMPLES = 256  # samples per refill: about 1 s of IMU, a few s of the slower sensors


def bias_and_white_blocks(
    stream: NormalStream, white_sigma: Sequence[float], walk_step: Sequence[float], block: int = BLOCK_SAMPLES
) -> Iterator[np.ndarray[Any, np.dtype[np.float64]]]:
    """Endless blocks of `block` per-sample rows: the biases before the sample (one per walk_step),
    then the white noise (one per white_sigma). Each sample draws len(white_sigma) normals for the
    white noise and then len(walk_step) for the walk; the walk starts at zero bias; units are the
    sigmas'."""
    white = np.array(white_sigma, dtype=np.float64)
    walk = np.array(walk_step, dtype=np.float64)
    nw, nb = len(white), len(walk)
    bias = np.zeros((1, nb))
    while True:
        n = stream.block(block * (nw + nb)).reshape(block, nw + nb)
        # bias[k + 1] = bias[k] + step * n_walk[k], summed in order (no pairwise summation)
        biases = np.add.accumulate(np.concatenate((bias, n[:, nw:] * walk)), axis=0)
        bias = biases[block:]
        yield np.concatenate((biases[:block], n[:, :nw] * white), axis=1)


def bias_and_white(
    stream: NormalStream, white_sigma: Sequence[float], walk_step: Sequence[float], block: int = BLOCK_SAMPLES
) -> Iterator[list[float]]:
    """bias_and_white_blocks' rows one at a time, as lists of floats."""
    for rows in bias_and_white_blocks(stream, white_sigma, walk_step, block):
        yield from rows.tolist()
