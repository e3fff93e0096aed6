"""Glass starts: disordered, uniform particle arrangements without lattice memory.

A lattice start leaves its order in a liquid that is not given the time to
forget it (layered slabs, a static shear stress).  A *glass* is the usual SPH
remedy: particles placed at random (seeded) and then relaxed by a purely
repulsive, density-equalising interaction until the density is uniform.

The relaxation minimises the energy

    E = sum_{i<j} W(r_ij, r_c),   W = Wendland C2 (vdwsph.kernels), r_c = 2.5 s,

with s = (V / N)^(1/d) the mean spacing of the region, by steepest descent
with a displacement cap that falls geometrically from 0.2 s to 0.002 s.
-grad_i E is the SPH gradient of the summation density (times a constant):
particles are pushed from dense to sparse places, which is a damped run of
a constant-pressure repulsion.  The Wendland kernel has a non-negative
Fourier transform, so the minimisation cannot pair particles up; started
from random positions it ends in a disordered arrangement whose summation
density is uniform to about 1% (see tests/test_glass.py), not in the lattice.

Each region is relaxed in its own periodic box: the whole box for a lattice
scene; for a slab scene the liquid slab (periodic along the normal with its
own width) and the vapour (periodic over the rest of the axis, which wraps
across the box face), so each phase keeps its density and particle count.
Only fully periodic boxes are supported.  The arrangement depends on the
seed alone: the same seed gives the same bits.

Scaled units (lengths 2.81 nm).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from vdwsph import kernels

__all__ = ["glass_positions", "GLASS_ITERATIONS"]

Array = NDArray[np.float64]

GLASS_ITERATIONS = 100
"""Steepest-descent iterations of :func:`glass_positions`."""

_RANGE = 2.5  # interaction range r_c in mean spacings (about 65 neighbours in 3D)
_CAP_START, _CAP_END = 0.2, 0.002  # displacement cap per iteration, in mean spacings


def glass_positions(box: Sequence[float], count: int, rng: np.random.Generator,
                    iterations: int = GLASS_ITERATIONS) -> Array:
    """``count`` positions in the periodic ``box`` relaxed to a uniform glass; (count, d).

    Args:
        box: lengths of the periodic box (scaled length).
        count: number of particles (>= 1).
        rng: the random generator of the scene (its seed fixes the result).
        iterations: steepest-descent iterations.
    """
    lengths = np.asarray(box, dtype=np.float64)
    dim = lengths.size
    if count < 1:
        raise ValueError(f"a glass needs at least one particle, got {count}")
    x = rng.uniform(0.0, 1.0, (count, dim)) * lengths
    if count == 1:
        return x
    spacing = float(np.prod(lengths) / count) ** (1.0 / dim)
    cutoff = min(_RANGE * spacing, 0.499 * float(lengths.min()))
    caps = spacing * np.geomspace(_CAP_START, _CAP_END, iterations)
    for cap in caps:
        force = _repulsion(x, lengths, cutoff)
        size = np.sqrt(np.einsum("ia,ia->i", force, force))
        biggest = float(size.max())
        if biggest == 0.0:
            break
        x += force * (cap / biggest)
        np.mod(x, lengths, out=x)
        x[x >= lengths] = 0.0  # mod can round up to L itself
    return x


def _repulsion(x: Array, lengths: Array, cutoff: float) -> Array:
    """-grad_i sum_{j} W(r_ij, cutoff) per particle (minimum image), pairs in sorted order."""
    tree = cKDTree(x, boxsize=lengths)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    n, dim = x.shape
    if len(pairs) == 0:
        return np.zeros_like(x)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]  # a fixed order: the same bits
    i, j = pairs[:, 0], pairs[:, 1]
    dx = x[i] - x[j]
    dx -= lengths * np.rint(dx / lengths)
    r = np.sqrt(np.einsum("pa,pa->p", dx, dx))
    f = -kernels.grad_factor(r, cutoff, dim, "wendland_c2")[:, None] * dx  # > 0 along dx
    out = np.zeros_like(x)
    for a in range(dim):
        out[:, a] = np.bincount(i, f[:, a], n) - np.bincount(j, f[:, a], n)
    return out
