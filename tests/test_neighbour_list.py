"""The neighbour list's rebuild test: the compiled largest-displacement pass against NumPy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vdwsph import _neighbours


def _reference(x: np.ndarray, x_ref: np.ndarray, box: np.ndarray) -> float:
    d = x - x_ref
    d -= box * np.rint(d / box)
    return float(np.einsum("ij,ij->i", d, d).max()) if len(d) else 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_largest_displacement_matches_numpy_and_ignores_periodic_wraps(dim: int) -> None:
    rng = np.random.default_rng(7)
    box = np.linspace(8.0, 12.0, dim)
    x_ref = rng.uniform(0.0, 1.0, (500, dim)) * box
    x = x_ref + rng.normal(0.0, 0.2, x_ref.shape)
    x[::7] += box  # wrapped into the next image: no real move
    x[::11] -= box
    got = _neighbours.max_displacement2(np.ascontiguousarray(x), x_ref, box)
    assert got == pytest.approx(_reference(x, x_ref, box), rel=1e-14)
    assert got < (0.2 * 8) ** 2  # the wraps were not counted as moves of a box length


def test_largest_displacement_of_no_particles_is_zero_and_nan_is_reported() -> None:
    box = np.array([5.0, 5.0, 5.0])
    empty = np.zeros((0, 3))
    assert _neighbours.max_displacement2(empty, empty, box) == 0.0
    x_ref = np.ones((4, 3))
    x = x_ref.copy()
    x[2, 1] = np.nan
    assert math.isnan(_neighbours.max_displacement2(x, x_ref, box))
