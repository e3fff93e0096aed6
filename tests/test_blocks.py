"""Block averages (vdwsph.blocks): exact cases and the iid limit sigma / sqrt(n)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vdwsph.blocks import block_average, block_means


def test_block_means_of_equal_blocks() -> None:
    values = np.repeat([1.0, 3.0, 2.0, 2.0], 5)
    np.testing.assert_array_equal(block_means(values, 4), [1.0, 3.0, 2.0, 2.0])
    mean, err = block_average(values, 4)
    assert mean == pytest.approx(2.0)
    assert err == pytest.approx(np.std([1, 3, 2, 2], ddof=1) / 2)


def test_uneven_and_short_series() -> None:
    # 7 values in 3 blocks: lengths 3, 2, 2 (array_split); the mean is the samples' mean
    values = np.arange(7.0)
    np.testing.assert_allclose(block_means(values, 3), [1.0, 3.5, 5.5])
    assert block_average(values, 3).mean == pytest.approx(3.0)
    assert block_average(np.full(7, 4.0), 3) == (pytest.approx(4.0), 0.0)
    # fewer values than blocks: each value is a block
    assert block_average([1.0, 3.0], 5).error == pytest.approx(1.0)
    assert math.isnan(block_average(np.ones(3), 1).error)
    with pytest.raises(ValueError, match="empty"):
        block_means([], 5)


@pytest.mark.parametrize("blocks", [5, 20])
def test_error_of_independent_samples_is_sigma_over_root_n(blocks: int) -> None:
    # For iid samples the block error estimates sigma / sqrt(n) whatever the block count;
    # its own relative scatter is 1 / sqrt(2 (B - 1)), so average over many series.
    rng = np.random.default_rng(7)
    n, sigma, series = 400, 2.5, 400
    errors = [block_average(rng.normal(1.0, sigma, n), blocks).error for _ in range(series)]
    spread = 1.0 / math.sqrt(2 * (blocks - 1) * series)
    assert np.sqrt(np.mean(np.square(errors))) == pytest.approx(sigma / math.sqrt(n),
                                                                rel=4 * spread)


def test_correlated_samples_have_a_larger_error_than_the_naive_one() -> None:
    # An AR(1) series with correlation 0.9 per step: the error of its mean is about
    # sqrt((1 + 0.9) / (1 - 0.9)) = 4.4 times sigma / sqrt(n); blocks of 200 see most of it.
    rng = np.random.default_rng(11)
    n, phi = 4000, 0.9
    x = np.empty(n)
    x[0] = rng.normal()
    for i in range(1, n):
        x[i] = phi * x[i - 1] + math.sqrt(1 - phi * phi) * rng.normal()
    naive = x.std(ddof=1) / math.sqrt(n)
    assert block_average(x, 20).error > 2.5 * naive
