"""Block averages: the mean of a correlated time series and its standard error.

Successive samples of a run are correlated, so sigma / sqrt(n) understates
the error of their mean.  Cutting the series into ``blocks`` contiguous
blocks longer than the correlation time makes the block means nearly
independent; their scatter then gives the error:

    mean  = (1 / n) sum_i x_i        (the blocks' mean when they are equal)
    error = std(mean_b, ddof=1) / sqrt(B)

For independent samples (and blocks of equal length) the error tends to
sigma / sqrt(n).  The blocks are ``numpy.array_split``'s: as equal as the
count allows, the longer ones first.  Values keep their units; the error has
the units of the values.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BlockAverage", "block_means", "block_average"]


class BlockAverage(NamedTuple):
    """Mean of the samples and its standard error (NaN from a single block)."""

    mean: float
    error: float


def block_means(values: ArrayLike, blocks: int) -> NDArray[np.float64]:
    """Means of ``blocks`` contiguous blocks of ``values`` (1D), as equal in length as can be.

    With fewer values than blocks each value is a block.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    if len(v) == 0:
        raise ValueError("block means of an empty series")
    blocks = max(1, min(int(blocks), len(v)))
    return np.array([chunk.mean() for chunk in np.array_split(v, blocks)])


def block_average(values: ArrayLike, blocks: int = 5) -> BlockAverage:
    """Mean of ``values`` and its standard error from ``blocks`` contiguous block means.

    See the module docstring; with a single block the error is NaN.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    means = block_means(v, blocks)
    b = len(means)
    error = float(means.std(ddof=1) / math.sqrt(b)) if b > 1 else float("nan")
    return BlockAverage(float(v.mean()), error)
