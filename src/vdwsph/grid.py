"""SPH interpolation of particle fields onto a regular grid covering the box.

The density field is the SPH sum

    rho(x) = sum_j m_j W(|x - x_j|, h)

and any per-particle quantity A_j is interpolated as

    A(x) = sum_j (m_j / rho_j) A_j W(|x - x_j|, h)

with the run's kernel W (:mod:`vdwsph.kernels`, support radius ``h``; Lucy's
by default).  At a
particle position the density field equals the particle's own summation
density, so thresholds found on particle densities apply to the field.

The grid is cell-centred: ``cells[a]`` points along axis ``a`` at
``(i + 1/2) L_a / cells[a]``.  Along a periodic axis a particle contributes to
every image of itself within ``h`` (indices wrap, so a support wider than the
box is also summed correctly); along a non-periodic axis contributions outside
the box are dropped.  Each particle adds to a fixed stencil of grid points
around it, processed in blocks so that memory stays bounded whatever the
particle count.  Scaled units throughout (length 2.81 nm, density
1.247e-23 kg / (2.81 nm)^d).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import kernels

__all__ = ["GridField", "cells_for_spacing", "density_field", "interpolate_field"]

Array = NDArray[np.float64]

# Largest number of (particle, grid point) pairs held in memory at once.
_MAX_PAIRS = 2_000_000


@dataclass(frozen=True)
class GridField:
    """Values on a cell-centred grid over the box ``[0, box_a)`` per axis.

    Attributes:
        values: array of shape ``cells`` (index order x, y, z); for a vector
            field a trailing axis holds the components.
        box: box lengths (scaled length units).
        periodic: per-axis periodicity the interpolation used.
        h: kernel support radius used (scaled length units).
    """

    values: Array
    box: Array
    periodic: tuple[bool, ...]
    h: float

    @property
    def dim(self) -> int:
        """Number of spatial dimensions."""
        return len(self.box)

    @property
    def cells(self) -> tuple[int, ...]:
        """Grid points per axis."""
        return tuple(self.values.shape[: self.dim])

    @property
    def spacing(self) -> Array:
        """Grid spacing per axis (scaled length)."""
        return self.box / np.asarray(self.cells, dtype=np.float64)

    @property
    def cell_volume(self) -> float:
        """Volume (area in 2D) of one grid cell."""
        return float(np.prod(self.spacing))

    def axis(self, a: int) -> Array:
        """Coordinates of the grid points along axis ``a``."""
        return (np.arange(self.cells[a]) + 0.5) * self.spacing[a]

    def points(self) -> Array:
        """Coordinates of every grid point, shape ``(*cells, dim)``."""
        mesh = np.meshgrid(*(self.axis(a) for a in range(self.dim)), indexing="ij")
        return np.stack(mesh, axis=-1)


def cells_for_spacing(box: ArrayLike, spacing: float, minimum: int = 8) -> tuple[int, ...]:
    """Grid points per axis so that the spacing is at most ``spacing`` (and >= ``minimum``)."""
    lengths = np.asarray(box, dtype=np.float64)
    if not spacing > 0:
        raise ValueError(f"grid spacing must be positive, got {spacing}")
    return tuple(max(minimum, math.ceil(float(length) / spacing - 1e-9)) for length in lengths)


def _check_common(
    x: ArrayLike, box: ArrayLike, periodic: Sequence[bool] | bool, h: float,
    cells: int | Sequence[int],
) -> tuple[Array, Array, tuple[bool, ...], tuple[int, ...]]:
    pos = np.asarray(x, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] not in (1, 2, 3):
        raise ValueError(f"positions must have shape (N, d) with d in 1..3, got {pos.shape}")
    dim = pos.shape[1]
    lengths = np.asarray(box, dtype=np.float64).reshape(-1)
    if lengths.size == 1:
        lengths = np.full(dim, lengths[0])
    if lengths.shape != (dim,) or not np.all(lengths > 0):
        raise ValueError(f"box must give {dim} positive lengths, got {box!r}")
    flags = (bool(periodic),) * dim if np.ndim(periodic) == 0 else tuple(bool(p) for p in periodic)
    if len(flags) != dim:
        raise ValueError(f"periodic must give {dim} flags, got {periodic!r}")
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"kernel support radius h must be positive, got {h}")
    n = (int(cells),) * dim if np.ndim(cells) == 0 else tuple(int(c) for c in cells)
    if len(n) != dim or min(n) < 1:
        raise ValueError(f"cells must give {dim} positive counts, got {cells!r}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions must be finite")
    return pos, lengths, flags, n


def _stencil(spacing: Array, h: float) -> NDArray[np.int64]:
    """Integer offsets from a particle's own cell to every grid point it can reach.

    The particle lies within half a spacing of its cell centre along each axis,
    so a grid point at offset o can be within h only if
    sum_a max(|o_a| - 1/2, 0)^2 spacing_a^2 < h^2.
    """
    reach = [int(np.ceil(h / s + 0.5)) for s in spacing]
    mesh = np.meshgrid(*(np.arange(-r, r + 1) for r in reach), indexing="ij")
    offsets = np.stack([m.ravel() for m in mesh], axis=1)
    gap = np.maximum(np.abs(offsets) - 0.5, 0.0) * spacing
    return offsets[np.einsum("ij,ij->i", gap, gap) < h * h]


def _kernel_sum(
    pos: Array, weights: Array, lengths: Array, flags: tuple[bool, ...], h: float,
    cells: tuple[int, ...], kernel: str = "lucy",
) -> Array:
    """sum_j weights_j W(|x_g - x_j|, h) at every grid point x_g; weights (N, k)."""
    dim = pos.shape[1]
    n = np.asarray(cells)
    spacing = lengths / n
    periodic = np.asarray(flags)
    # Wrap periodic coordinates into the box; a wall axis keeps its coordinate.
    pos = np.where(periodic, np.mod(pos, lengths), pos)
    own = np.floor(pos / spacing).astype(np.int64)
    offsets = _stencil(spacing, h)
    strides = np.cumprod((1, *cells[:0:-1]))[::-1]  # C order flat index
    out = np.zeros((int(np.prod(n)), weights.shape[1]))
    block = max(1, _MAX_PAIRS // len(offsets))
    for start in range(0, len(pos), block):
        p = pos[start:start + block]
        idx = own[start:start + block, None, :] + offsets[None, :, :]  # (B, S, d)
        delta = (idx + 0.5) * spacing - p[:, None, :]
        r = np.sqrt(np.einsum("bsd,bsd->bs", delta, delta))
        inside = r < h
        wrapped = np.where(periodic, np.mod(idx, n), idx)
        inside &= np.all((wrapped >= 0) & (wrapped < n), axis=2)
        b, s = np.nonzero(inside)
        flat = wrapped[b, s] @ strides
        w = kernels.value(r[b, s], h, dim, kernel)
        for k in range(weights.shape[1]):
            out[:, k] += np.bincount(flat, weights=w * weights[start + b, k],
                                     minlength=out.shape[0])
    return out.reshape(*cells, weights.shape[1])


def density_field(
    x: ArrayLike, m: ArrayLike, h: float, box: ArrayLike, periodic: Sequence[bool] | bool,
    cells: int | Sequence[int], kernel: str = "lucy",
) -> GridField:
    """The SPH density rho(x) = sum_j m_j W(|x - x_j|, h) on a grid over the box.

    Args:
        x: positions, shape (N, d), scaled length.
        m: masses, shape (N,) or a scalar, scaled mass.
        h: kernel support radius (the short smoothing length of the run).
        box: box lengths (a scalar for a cube).
        periodic: per-axis periodicity (or one flag for all axes).
        cells: grid points per axis (or one count for all axes).
        kernel: the kernel name (:data:`vdwsph.kernels.KERNELS`), the run's.

    Returns:
        a :class:`GridField` whose values have units of mass / length^d.
    """
    pos, lengths, flags, n = _check_common(x, box, periodic, h, cells)
    mass = np.broadcast_to(np.asarray(m, dtype=np.float64), (len(pos),))
    kernels.kernel_id(kernel)
    values = _kernel_sum(pos, mass[:, None], lengths, flags, float(h), n, kernel)[..., 0]
    return GridField(values, lengths, flags, float(h))


def interpolate_field(
    x: ArrayLike, m: ArrayLike, rho: ArrayLike, A: ArrayLike, h: float, box: ArrayLike,
    periodic: Sequence[bool] | bool, cells: int | Sequence[int], kernel: str = "lucy",
) -> GridField:
    """A(x) = sum_j (m_j / rho_j) A_j W(|x - x_j|, h) on a grid over the box.

    ``rho`` are the particle densities (shape (N,)), ``A`` the particle values,
    shape (N,) or (N, k) for a k-component field (the result then has a
    trailing axis of length k).  Other arguments as for :func:`density_field`.
    """
    pos, lengths, flags, n = _check_common(x, box, periodic, h, cells)
    mass = np.broadcast_to(np.asarray(m, dtype=np.float64), (len(pos),))
    dens = np.asarray(rho, dtype=np.float64)
    if dens.shape != (len(pos),) or not np.all(dens > 0):
        raise ValueError(f"rho must hold {len(pos)} positive particle densities")
    values = np.asarray(A, dtype=np.float64)
    scalar = values.ndim == 1
    if values.shape[:1] != (len(pos),) or values.ndim > 2:
        raise ValueError(f"A must have shape ({len(pos)},) or ({len(pos)}, k), got {values.shape}")
    weights = (mass / dens)[:, None] * (values[:, None] if scalar else values)
    kernels.kernel_id(kernel)
    out = _kernel_sum(pos, weights, lengths, flags, float(h), n, kernel)
    return GridField(out[..., 0] if scalar else out, lengths, flags, float(h))
