"""Cython backend: the compiled neighbour search and pair passes of docs/engine.md.

:class:`CythonBackend` brings the checked inputs of
:mod:`vdwsph.backends._checks` into the form the compiled loops take and
calls them:

- ``vdwsph._neighbours``: all-pairs and cell-linked neighbour search;
- ``vdwsph._pairs``: the kernels and the pair passes (the pair formulas are
  those of ``_pair_physics.pxd``);
- the per-particle passes are Cython too
  (:class:`~vdwsph.backends.particle_passes.CompiledParticlePasses`).

The loops always work on three components.  A 2D system is handed to them
with a zero z column on a wall axis: every z term is then an exact zero and
the x, y results are those of a 2D computation; the backend drops the z
parts again.  Optional inputs that are ``None`` become one-element dummies
and the loops are told by flags to do none of that work.

An instance holds its thread count, which it passes to every loop, and its
work arrays (accumulator slices, per-particle factors, list and close-pair
buffers), one set per Python thread that calls it: two instances, with the
same or different thread counts, alternating or in two Python threads, each
give the bits they give alone.  Each thread adds into its own accumulator
slice and the slices are summed in thread order, so a given thread count
gives the same bits on every run.

Formulas and units are those of the NumPy reference,
:mod:`vdwsph.backends.numpy_backend`, which this backend agrees with to
round-off.
"""

from __future__ import annotations

import sys
import threading

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import _neighbours, _pairs
from vdwsph.backends import _checks as chk
from vdwsph.backends.base import Backend, Densities, Shifts
from vdwsph.backends.pair_store import PairStore
from vdwsph.backends.particle_passes import CompiledParticlePasses

__all__ = ["CythonBackend", "default_threads"]

Array = NDArray[np.float64]

# Stand-ins for optional arrays the loops are told not to touch (never read or
# written, so every instance and thread may share them).
_NO_SCALAR = np.zeros(1)
_NO_VECTOR = np.zeros((1, 3))
_NO_TENSOR = np.zeros((1, 3, 3))


def default_threads() -> int:
    """OpenMP's default thread count (OMP_NUM_THREADS or the cores); 1 without OpenMP."""
    return max(1, int(_pairs.default_threads()))


# ---------------------------------------------------------------- three components


def _vectors3(a: Array) -> Array:
    """(n, d) -> (n, 3) with zero z components when d = 2 (no copy when d = 3)."""
    if a.shape[1] == 3:
        return a
    out = np.zeros((a.shape[0], 3))
    out[:, : a.shape[1]] = a
    return out


def _tensors3(t: Array) -> Array:
    """(n, d, d) -> (n, 3, 3) with zero z rows and columns when d = 2."""
    if t.shape[1] == 3:
        return t
    out = np.zeros((t.shape[0], 3, 3))
    out[:, : t.shape[1], : t.shape[2]] = t
    return out


def _make_box3(box: Array, periodic: NDArray[np.bool_], z_length: float
               ) -> tuple[Array, NDArray[np.int32]]:
    """Lengths (3,) and 0/1 periodic flags (3,); a 2D box gains a z wall of ``z_length``."""
    box3 = np.full(3, z_length)
    per3 = np.zeros(3, dtype=np.int32)
    box3[: box.size] = box
    per3[: box.size] = periodic
    box3.flags.writeable = per3.flags.writeable = False
    return box3, per3


# ---------------------------------------------------------------- neighbours


class _Slot:
    """One reusable buffer and its reference count when nothing else holds it."""

    __slots__ = ("array", "free_refs")

    def __init__(self, size: int) -> None:
        self.array = np.empty(size, dtype=np.int32)
        self.free_refs = sys.getrefcount(self.array)

    def in_use(self) -> bool:
        """Whether some array made from the buffer (the caller's nbrs) is still alive."""
        return sys.getrefcount(self.array) > self.free_refs


class _ListBuffer:
    """Storage for ``nbrs``, reused between builds while no caller still holds it.

    The returned ``nbrs`` is a view of a buffer kept here.  A buffer is filled
    again only when no array made from it is alive any more, so a list the
    caller keeps is never overwritten; two buffers cover the usual pattern of
    keeping the old list while the new one is built.  Capacity grows with
    headroom, so small changes in the pair count do not reallocate.
    """

    HEADROOM = 1.25
    KEEP = 2

    def __init__(self) -> None:
        self._pool: list[_Slot] = []

    def get(self, size: int) -> NDArray[np.int32]:
        """A free int32 buffer of at least ``size`` entries."""
        for slot in self._pool:
            if slot.array.size >= size and not slot.in_use():
                return slot.array
        # Forget the oldest buffer (its holder, if any, keeps it alive).
        self._pool = self._pool[-(self.KEEP - 1):] + [_Slot(int(self.HEADROOM * size) + 16)]
        return self._pool[-1].array


class _PairBuffers:
    """Per-thread output storage for close_pairs, enlarged (with headroom) when too small."""

    def __init__(self) -> None:
        self.grow(1, 256)

    def grow(self, threads: int, size: int) -> None:
        self.i = np.empty((threads, int(1.25 * size) + 16), dtype=np.int32)
        self.j = np.empty_like(self.i)


class _Work(threading.local):
    """One Python thread's work arrays of one backend instance."""

    def __init__(self) -> None:
        self.arrays: dict = {}  # the compiled passes' work arrays (vdwsph._pairs.work_array)
        self.lists = _ListBuffer()
        self.pairs = _PairBuffers()
        self.boxes: dict[tuple[bytes, bytes, float], tuple[Array, NDArray[np.int32]]] = {}


class CythonBackend(CompiledParticlePasses, Backend):
    """The Cython loops on ``threads`` OpenMP threads, with work arrays of its own.

    Args:
        threads: OpenMP threads of every pass (>= 1).
    """

    name = "cython"
    compiled = True

    def __init__(self, threads: int = 1) -> None:
        super().__init__(threads)
        self._work = _Work()

    def release_workspace(self) -> None:
        """Free the work arrays of this instance kept for the calling Python thread."""
        self._work.__init__()

    def __getstate__(self) -> dict:
        """A copy or pickle carries the thread count, not the work arrays."""
        return {"_threads": self._threads}

    def __setstate__(self, state: dict) -> None:
        self._threads = state["_threads"]
        self._work = _Work()

    def _box3(self, box: Array, periodic: NDArray[np.bool_], z_length: float
              ) -> tuple[Array, NDArray[np.int32]]:
        """:func:`_make_box3`, kept for the last few boxes (a run passes the same box each call)."""
        boxes = self._work.boxes
        key = (box.tobytes(), periodic.tobytes(), z_length)
        found = boxes.get(key)
        if found is None:
            if len(boxes) >= 16:
                boxes.clear()
            found = boxes[key] = _make_box3(box, periodic, z_length)
        return found

    # ------------------------------------------------------------ pair passes

    def kernel(self, r: ArrayLike, h: float, dim: int, kind: int | str = 0
               ) -> tuple[Array, Array]:
        """Kernel W and dW/dr, as NumpyBackend.kernel (docs/engine.md)."""
        r = chk.kernel_inputs(r, h, dim)
        kid = chk.kernel_id(kind)
        if kid == 0:
            return _pairs.lucy_kernel(r, float(h), int(dim))
        return _pairs.kernel_values(r, float(h), int(dim), kid)

    def neighbours(self, a: chk.NeighbourInputs
                   ) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
        """CSR half list of pairs within ``a.cutoff`` (docs/engine.md).

        ``nbrs`` is a view of a buffer of this instance, filled again only
        once no array made from it is alive.
        """
        # A 2D system's z wall as long as the cutoff: one cell along z.
        box3, per3 = self._box3(a.box, a.periodic, a.cutoff)
        return _neighbours.build(_vectors3(a.x), box3, per3, a.cutoff, a.method == "cells",
                                 self.threads, self._work.lists.get)

    def densities(self, a: chk.DensityInputs, store: PairStore | None = None) -> Densities:
        """Densities and long-density derivatives (docs/engine.md).

        With a ``store`` (see :mod:`vdwsph.backends.pair_store`) the pairs found
        are kept in it for the rate pass at the same positions.
        """
        return self._densities(a, store, (a.x, a.nbrs, a.h, a.H, a.uses_H))

    def _densities(self, a: chk.DensityInputs, store: PairStore | None,
                   filled_for: tuple) -> Densities:
        """:meth:`densities`; a store filled is recorded as filled for ``filled_for``."""
        n, dim = a.n, a.dim
        fill = store is not None and store.begin_fill(n, a.offsets[-1])
        rho = np.empty(n)
        rho_long = np.empty(n) if a.long_range else None
        grad = np.empty((n, 3)) if a.square_gradient else None
        lap = np.empty(n) if a.square_gradient else None
        if n > 0:
            box3, per3 = self._box3(a.box, a.periodic, 1.0)
            _pairs.densities(
                _vectors3(a.x), a.m, box3, per3, a.offsets, a.nbrs, a.h, a.H, dim,
                a.long_range, a.square_gradient,
                rho, _NO_SCALAR if rho_long is None else rho_long,
                _NO_VECTOR if grad is None else grad, _NO_SCALAR if lap is None else lap,
                self.threads, fill, *(_store_arrays(store) if fill else ()),
                kernel=a.kernel, work=self._work.arrays,
            )
            if fill:
                store.record(*filled_for)
        if grad is not None:
            grad = np.ascontiguousarray(grad[:, :dim])
        return Densities(rho, rho_long, grad, lap)

    def gradients(self, a: chk.GradientInputs) -> tuple[Array | None, Array | None]:
        """Velocity and temperature gradients (docs/engine.md)."""
        n, dim = a.n, a.dim
        if not (a.velocity or a.temperature):
            return None, None
        grad_v = np.empty((n, 3, 3)) if a.velocity else None
        grad_T = np.empty((n, 3)) if a.temperature else None
        if n > 0:
            box3, per3 = self._box3(a.box, a.periodic, 1.0)
            _pairs.gradients(
                _vectors3(a.x), _NO_VECTOR if a.v is None else _vectors3(a.v), a.m, a.rho,
                _NO_SCALAR if a.T is None else a.T, box3, per3, a.offsets, a.nbrs, a.h, dim,
                a.velocity, a.temperature,
                _NO_TENSOR if grad_v is None else grad_v,
                _NO_VECTOR if grad_T is None else grad_T,
                self.threads, a.kernel, work=self._work.arrays,
            )
        if grad_v is not None:
            grad_v = np.ascontiguousarray(grad_v[:, :dim, :dim])
        if grad_T is not None:
            grad_T = np.ascontiguousarray(grad_T[:, :dim])
        return grad_v, grad_T

    def rates(self, a: chk.RateInputs, store: PairStore | None = None
              ) -> tuple[Array, Array]:
        """Acceleration and du/dt from the pair sums (docs/engine.md).

        A ``store`` that :meth:`densities` filled with these positions and this
        list (and the same h and H) replaces the gathering of the listed pairs.
        """
        use = store is not None and store.holds(a.x, a.nbrs, a.h, a.H, a.long_range)
        return self._rates(a, store if use else None)

    def _rates(self, a: chk.RateInputs, store: PairStore | None) -> tuple[Array, Array]:
        """:meth:`rates` reading the pairs from ``store`` if one is given."""
        use = store is not None
        n, dim = a.n, a.dim
        acc = np.empty((n, 3))
        dudt = np.empty(n)
        if n > 0:
            box3, per3 = self._box3(a.box, a.periodic, 1.0)
            _pairs.rates(
                _vectors3(a.x), _vectors3(a.v), a.m, a.rho,
                _NO_SCALAR if a.rho_long is None else a.rho_long,
                a.p_short, _NO_TENSOR if a.tau_short is None else _tensors3(a.tau_short),
                _NO_SCALAR if a.p_long is None else a.p_long,
                _NO_VECTOR if a.tau_long_root is None else _vectors3(a.tau_long_root),
                _NO_VECTOR if a.heat_flux is None else _vectors3(a.heat_flux),
                _NO_SCALAR if a.sound_speed is None else a.sound_speed,
                box3, per3, a.offsets, a.nbrs, a.h, a.H, dim, a.coefficients,
                a.long_range, a.tau_short is not None, a.tau_long_root is not None,
                a.heat_flux is not None, acc, dudt, self.threads, use,
                *(_store_arrays(store) if use else ()), kernel=a.kernel,
                work=self._work.arrays,
            )
        return np.ascontiguousarray(acc[:, :dim]), dudt

    def shifts(self, a: chk.ShiftInputs) -> Shifts:
        """Particle-shifting displacements and switch (vdwsph.shifting) on this instance's threads.

        A list reaching beyond h (the model's) serves: listed pairs beyond h are skipped.
        """
        n, dim = a.n, a.dim
        dr = np.zeros((n, 3))
        switch = np.ones(n)
        if n > 0:
            box3, per3 = self._box3(a.box, a.periodic, 1.0)
            _pairs.shifts(_vectors3(a.x), a.m, box3, per3, a.offsets, a.nbrs, a.h, dim,
                          a.strength, a.on, a.off, a.min_density, dr, switch, self.threads,
                          a.kernel, work=self._work.arrays)
        return Shifts(np.ascontiguousarray(dr[:, :dim]), switch)

    def close_pairs(self, a: chk.ClosePairInputs
                    ) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
        """Close approaching pairs, in list order (docs/engine.md)."""
        if a.n == 0:
            return np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int32)
        box3, per3 = self._box3(a.box, a.periodic, 1.0)
        args = (_vectors3(a.x), _vectors3(a.v), box3, per3, a.offsets, a.nbrs, a.distance)
        threads = self.threads
        counts = np.zeros(threads, dtype=np.int64)
        buf = self._work.pairs
        if buf.i.shape[0] != threads:
            buf.grow(threads, buf.i.shape[1])
        _pairs.close_pairs(*args, buf.i, buf.j, counts)
        if counts.max() > buf.i.shape[1]:
            buf.grow(threads, int(counts.max()))
            _pairs.close_pairs(*args, buf.i, buf.j, counts)
        return (np.concatenate([buf.i[t, :c] for t, c in enumerate(counts)]),
                np.concatenate([buf.j[t, :c] for t, c in enumerate(counts)]))


def _store_arrays(store: PairStore) -> tuple[NDArray[np.int32], NDArray[np.int32], Array]:
    return store.counts, store.j, store.geometry
