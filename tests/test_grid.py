"""SPH interpolation onto a grid: closed-form smoothed fields, uniformity, periodic images."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import vdwsph.lattice
from vdwsph import grid, kernels


def lattice(box: float, spacing: float, dim: int) -> np.ndarray:
    """Cell-centred simple cubic lattice filling a periodic box."""
    return vdwsph.lattice.sites((round(box / spacing),) * dim, spacing)


@functools.cache
def lattice_error(ratio: float, dim: int) -> float:
    """Relative non-uniformity, between lattice sites, of a uniform lattice's field at h/s.

    It depends on h/s only (the field scales with the lattice), so a small box will do.
    """
    box = 4.0 * max(ratio, 1.0)
    x = lattice(box, 1.0, dim)
    f = grid.density_field(x, 1.0, ratio, box, True, 3 * round(box) + 1)
    return float(np.ptp(f.values) / f.values.mean())


@pytest.mark.parametrize("dim", [2, 3])
def test_uniform_lattice_gives_a_uniform_field_on_matching_grid_points(dim: int) -> None:
    # Every grid point sits at the same place relative to the lattice, so any missing
    # periodic image (near a face or corner) would show as a non-uniformity.
    box, s = 8.0, 1.0
    x = lattice(box, s, dim)
    f = grid.density_field(x, 0.4, 2.0, box, True, round(box / s))
    assert np.ptp(f.values) <= 1e-12 * f.values.mean()
    # and its mean is the mass per lattice cell, up to the kernel's lattice-sum error
    assert f.values.mean() == pytest.approx(0.4 / s**dim, rel=2 * lattice_error(2.0 / s, dim))


@pytest.mark.parametrize("dim", [2, 3])
def test_smooth_periodic_density_is_reproduced_and_the_error_shrinks(dim: int) -> None:
    box = 10.0
    kv = 2 * np.pi / box * np.array([1.0, 1.0, 0.0][:dim])
    amplitude = 0.5

    def rho(x: np.ndarray) -> np.ndarray:
        return 1.0 + amplitude * np.sin(x @ kv)

    errors = []
    for s in (1.0, 0.5, 0.25) if dim == 2 else (1.0, 0.5):
        h = 2.5 * s
        x = lattice(box, s, dim)
        f = grid.density_field(x, rho(x) * s**dim, h, box, True, 20)
        points = f.points().reshape(-1, dim)
        exact = rho(points).reshape(f.cells)
        # Closed form: a plane wave convolved with a radial kernel keeps its shape and
        # is damped by the kernel's Fourier transform.
        smoothed = (1.0 + amplitude * kernels.fourier_transform(np.linalg.norm(kv), h, dim)
                    * np.sin(points @ kv)).reshape(f.cells)
        tolerance = 2 * lattice_error(h / s, dim) * exact.max()
        assert np.abs(f.values - smoothed).max() <= tolerance
        errors.append(np.abs(f.values - exact).max())
    # The smoothing error falls as h^2: about 4x per halving of h and spacing.
    assert all(fine < coarse / 3 for coarse, fine in zip(errors, errors[1:], strict=False))
    assert errors[-1] < 0.06 * amplitude


def test_field_interpolation_matches_the_closed_form_and_vectors_stack() -> None:
    box, s, h, dim = 10.0, 0.5, 1.25, 3
    kv = 2 * np.pi / box * np.array([0.0, 1.0, 1.0])
    x = lattice(box, s, dim)
    rho = np.full(len(x), 0.4 / s**3)
    a = np.sin(x @ kv)
    f = grid.interpolate_field(x, 0.4, rho, a, h, box, True, 16)
    points = f.points().reshape(-1, dim)
    smoothed = (kernels.fourier_transform(np.linalg.norm(kv), h, dim) * np.sin(points @ kv))
    assert np.abs(f.values.ravel() - smoothed).max() <= 2 * lattice_error(h / s, dim)
    both = grid.interpolate_field(x, 0.4, rho, np.stack([a, 2 * a], axis=1), h, box, True, 16)
    assert both.values.shape == (16, 16, 16, 2)
    np.testing.assert_allclose(both.values[..., 1], 2 * f.values, rtol=1e-12, atol=1e-14)


def test_a_support_wider_than_the_box_sums_every_image() -> None:
    # One particle in a periodic box of side 1 with h = 2.5: each grid point sees the
    # particle through many images; the sum must equal the direct image sum.
    box, h = 1.0, 2.5
    x = np.array([[0.3, 0.6]])
    f = grid.density_field(x, 1.0, h, box, True, 5)
    shifts = np.arange(-4, 5)
    direct = np.zeros(f.cells)
    for i, px in enumerate(f.axis(0)):
        for j, py in enumerate(f.axis(1)):
            r = np.hypot(px - x[0, 0] - shifts[:, None], py - x[0, 1] - shifts[None, :])
            direct[i, j] = kernels.lucy(r, h, 2).sum()
    np.testing.assert_allclose(f.values, direct, rtol=1e-12)


def test_wall_axes_take_no_images() -> None:
    x = np.array([[0.2, 5.0]])
    walls = grid.density_field(x, 1.0, 1.0, 10.0, (False, True), 50)
    periodic = grid.density_field(x, 1.0, 1.0, 10.0, True, 50)
    near_far_face = walls.axis(0) > 9.5
    assert np.all(walls.values[near_far_face] == 0)
    assert np.all(periodic.values[near_far_face].max(axis=1) > 0)
    # mass inside the box: only the part of the kernel that lies within x >= 0
    assert walls.values.sum() * walls.cell_volume < 0.9


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"x": np.zeros((3, 4))}, "shape"),
        ({"h": 0.0}, "h must be positive"),
        ({"cells": (4, 0)}, "cells"),
        ({"box": (1.0, -1.0)}, "box"),
        ({"periodic": (True,)}, "periodic"),
    ],
)
def test_bad_input_is_a_clear_error(kwargs: dict, message: str) -> None:
    args = {"x": np.zeros((3, 2)), "m": 1.0, "h": 1.0, "box": 5.0, "periodic": True,
            "cells": 8}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        grid.density_field(**args)
    with pytest.raises(ValueError, match="positive particle densities"):
        grid.interpolate_field(np.zeros((3, 2)), 1.0, [1.0, 0.0, 1.0], [1, 2, 3], 1.0, 5.0,
                               True, 8)
