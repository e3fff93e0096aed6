"""Simple cubic (2D: square) lattice states for tests, benchmarks and validation (scaled units).

A lattice of ``counts`` sites per axis and spacing s fills the periodic box
counts * s; its sites are at (i + 1/2) s on each axis
(:func:`vdwsph.initial.lattice_positions`, the scene's ``init = "lattice"``).
With particles of mass m the mass density is m / s^d, so a density rho
needs s = (m / rho)^(1/d) (:func:`spacing`).  The states are at rest with
u = 0: set the energy from a temperature with the model
(u = c_v T - a rho_L).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from vdwsph.initial import lattice_positions
from vdwsph.state import State

__all__ = ["spacing", "sites", "lattice_state"]


def spacing(mass: float, density: float, dim: int) -> float:
    """Lattice spacing (length) at which particles of ``mass`` have mass per volume ``density``."""
    return (mass / density) ** (1 / dim)


def sites(counts: Sequence[int], spacing: float) -> NDArray[np.float64]:
    """Sites (i + 1/2) ``spacing`` of ``counts`` per axis, shape (prod(counts), len(counts)).

    The last axis varies fastest (C order of the index tuple).
    """
    box = np.asarray(counts, dtype=np.float64) * spacing
    return lattice_positions(box, counts)


def lattice_state(counts: Sequence[int], spacing: float, mass: float, jitter: float = 0.0,
                  seed: int | None = None) -> State:
    """Particles of ``mass`` at rest on a periodic lattice; the box is counts * spacing.

    With ``jitter`` > 0 every coordinate moves by a uniform random amount in
    [-jitter, jitter) (``numpy.random.default_rng(seed)``), wrapped into the box.
    The specific energy u is 0.
    """
    box = np.asarray(counts, dtype=np.float64) * spacing
    x = lattice_positions(box, counts)
    if jitter > 0:
        x += np.random.default_rng(seed).uniform(-jitter, jitter, x.shape)
        x %= box
        x[x >= box] = 0.0  # mod can round up to L itself
    n = len(x)
    return State(x, np.zeros_like(x), np.zeros(n), np.full(n, float(mass)), box,
                 np.ones(len(box), dtype=bool))
