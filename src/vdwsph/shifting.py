"""Particle shifting: an updater that keeps the liquid's particles disordered and uniform.

A disordered SPH liquid whose particles carry no thermal motion is a glass:
after a shear it keeps part of its stress (the arrangement is a local
minimum of the kernel errors) and next to an interface it orders in layers
(validation case ``flow`` and ``layering``; docs/kernels.md).  Particle
shifting (Lind et al. 2012, J. Comput. Phys. 231, 1499; Skillen et al. 2013)
moves each particle a small step down the gradient of the particle
concentration C_i = sum_j (m_j / rho_j) W(r_ij, h), which is 1 for a uniform
arrangement at any density.  Here:

    s_i = -A h^2 sum_j (2 m_j / (rho_i + rho_j)) grad_i W(r_ij, h)
    dr_i = w_i (s_i - <s>_i),   <s>_i = sum_j (m_j / rho_j) W_ij s_j  (j = i included)

with rho the summation density over h and A (``strength``) per application.
The part of s coherent over h, <s>, is taken out: next to a liquid-vapour
interface the truncated kernels give every particle the same outward pull
(up to 100 times the bulk's shift within h of the interface), which would
move mass into the vapour; the disorder's part averages out in <s> and is
kept, so layers (a modulation at the spacing, much shorter than h) are
smoothed as in the bulk.  w_i switches the shift off inside interfaces and
in the vapour: with the relative density gradient smoothed the same way,
g_i = h |<grad rho>_i| / rho_i (grad rho_i = sum_j m_j grad_i W_ij),
w_i = 1 for g_i <= ``on`` (0.05), 0 for g_i >= ``off`` (0.1), linear between.
In a settled 3D liquid at the recommended settings g is below 0.01; across a
liquid-vapour interface it is 0.2-3.  Also off below ``min_density``.

What it changes: positions only; velocities and energies are untouched, so
momentum is conserved exactly.  The centre of mass is not (the pair sum s
alone would keep it; taking out <s> and the switch do not), nor the total
energy (the move changes the configuration energy; under a thermostat this
is absorbed).  It is a numerical regularisation of the particle
arrangement, not physics: in a settled liquid an application moves a
particle by about 1.5e-3 h^2 A of a length unit (3e-4 at A = 0.02, h = 2.2).

Use: ``sim.operations.add(shifting_updater(sim, strength=0.02, every=5))``.
Each application is the ``shifts`` pass of the run's backend
(:meth:`vdwsph.backends.base.Backend.shifts`): three sweeps over the pairs
within h (densities and their gradient; the smoothed gradient and the raw
shift; the raw shift's smoothing), compiled in the Fortran and Cython
backends on the backend's threads, NumPy in the reference
(:func:`vdwsph.backends.numpy_backend.shifts_of_pairs`, the formula's one
NumPy home, which :func:`shift_displacements` also calls over the pairs of
a k-d tree).  The pairs are the model's neighbour list when it is valid
(its part within h + skin), else a cell list within h (:func:`shift_pairs`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from vdwsph import kernels
from vdwsph.backends import _checks as chk
from vdwsph.backends.base import Backend
from vdwsph.backends.numpy_backend import NumpyBackend, csr_list, shifts_of_pairs
from vdwsph.neighbours import NeighbourList

__all__ = ["ParticleShifting", "shifting_updater", "shift_displacements", "shift_pairs"]

Array = NDArray[np.float64]


def _pairs(x: Array, box: Array, h: float) -> tuple[Array, Array, Array]:
    """Pairs i < j closer than h in the periodic box: (i, j, x_i - x_j minimum image)."""
    wrapped = np.mod(x, box)
    tree = cKDTree(wrapped, boxsize=box)
    ij = tree.query_pairs(h, output_type="ndarray")
    i, j = ij[:, 0], ij[:, 1]
    d = wrapped[i] - wrapped[j]
    d -= box * np.round(d / box)
    return i, j, d


def shift_displacements(x: Array, m: Array, box: Array, h: float, kernel: str = "lucy",
                        strength: float = 0.02, on: float = 0.05, off: float = 0.1,
                        min_density: float = 0.0) -> tuple[Array, Array]:
    """The displacements dr_i of one shifting application and the switch w_i (module doc).

    The NumPy formula (:func:`vdwsph.backends.numpy_backend.shifts_of_pairs`)
    over the pairs of a periodic k-d tree; no neighbour list needed.
    """
    i, j, d = _pairs(x, box, h)
    r = np.sqrt(np.einsum("ij,ij->i", d, d))
    dr, switch = shifts_of_pairs(x.shape[0], i, j, d, r, m, h, kernel, strength, on, off,
                                 min_density)
    return dr, switch


def shift_pairs(sim, backend: Backend, h: float
                ) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """A CSR half list holding every pair of ``sim.state`` closer than ``h``.

    The model's own list when it is valid at these positions (no particle has
    moved half its skin since it was built) and reaches h: its part within
    h + skin (:meth:`vdwsph.neighbours.NeighbourList.sublist`, kept until the
    next rebuild).  Otherwise a list within h of its own: the compiled
    backend's cell list, or for NumPy the pairs of a periodic k-d tree (a few
    times faster than NumPy's cell search).  The model's list is left alone,
    so shifting does not change when it is rebuilt.
    """
    s = sim.state
    nl = getattr(getattr(sim, "model", None), "neighbours", None)
    if (isinstance(nl, NeighbourList) and h <= nl.cutoff
            and not nl.needs_rebuild(s.x, s.box, s.periodic)):
        return nl.sublist(h)
    if backend.compiled:
        return backend.neighbours(chk.neighbour_inputs(s.x, s.box, s.periodic, h, "cells"))
    i, j, _ = _pairs(s.x, s.box, h)
    return csr_list(i.astype(np.int64), j.astype(np.int64), s.n)


@dataclass
class ParticleShifting:
    """The shifting step as a simulation action (see :func:`shifting_updater`).

    Runs the ``shifts`` pass of the simulation's backend (``sim.model.backend``:
    Fortran, Cython or NumPy as the run's) over the pairs of :func:`shift_pairs`;
    a ``sim`` without a model gets the NumPy backend.

    ``applied``: applications so far; ``moved``: the mean |dr| of the last one.
    """

    h: float
    kernel: str = "lucy"
    strength: float = 0.02
    on: float = 0.05
    off: float = 0.1
    min_density: float = 0.0
    applied: int = 0
    moved: float = 0.0

    def __call__(self, sim) -> bool:
        s = sim.state
        backend = getattr(getattr(sim, "model", None), "backend", None)
        if backend is None:
            backend = NumpyBackend()
        offsets, nbrs = shift_pairs(sim, backend, self.h)
        dr, _ = backend.shifts(chk.shift_inputs(
            s.x, s.m, s.box, s.periodic, offsets, nbrs, self.h, self.strength, self.on,
            self.off, self.min_density, self.kernel))
        s.x += dr
        periodic = np.asarray(s.periodic, dtype=bool)
        s.x[:, periodic] = np.mod(s.x[:, periodic], s.box[periodic])
        self.applied += 1
        self.moved = float(np.sqrt(np.einsum("ij,ij->i", dr, dr)).mean())
        return True


def shifting_updater(sim, strength: float = 0.02, every: int = 5, on: float = 0.05,
                     off: float = 0.1, min_density: float = 0.0):
    """An :class:`vdwsph.simulation.Updater` shifting ``sim``'s particles every ``every``
    steps (before the step), with the simulation's h, kernel and backend."""
    from vdwsph.simulation import Periodic, Updater

    model = sim.model
    action = ParticleShifting(model.h, kernels.kernel_name(model.kernel_id), strength, on,
                              off, min_density)
    return Updater(action, Periodic(every), hook="before_step", name="shifting")
