"""Fortran backend: neighbour search and pair passes compiled with f2py and OpenMP.

:class:`FortranBackend` runs the passes of docs/engine.md with the units
and formulas of the NumPy reference (:mod:`vdwsph.backends.numpy_backend`,
which it agrees with to round-off).  The loops live in
``fortran/neighbours.f90`` and ``fortran/pairs.f90``, what one pair
contributes in ``fortran/pair_physics.f90``; the per-particle passes are the
Cython ones of :class:`~vdwsph.backends.particle_passes.CompiledParticlePasses`.

An instance owns everything a call reuses: its thread count, passed to
every compiled call (the Fortran module keeps no state), the work array the
pair passes carve their scratch from, the neighbour-list buffers and the
close-pair capacity.  Two instances with different thread counts, used in
turns or from two Python threads, each give the bits they give alone.

Arrays cross into Fortran without copies: an (N, d) C-ordered float64 array
is passed as its transpose, a (d, N) Fortran-ordered array; (N, d, d)
tensors likewise as (d, d, N).  Outputs are allocated here in the same way
and filled in place.  Optional inputs that are ``None`` become size-1
dummies with an integer flag, so the compiled code skips that work.
"""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import _fortran
from vdwsph.backends import _checks as chk
from vdwsph.backends.base import Backend, Densities, Shifts
from vdwsph.backends.pair_store import PairStore
from vdwsph.backends.particle_passes import CompiledParticlePasses

__all__ = ["FortranBackend"]

Array = NDArray[np.float64]

# The neighbour methods' codes in fortran/neighbours.f90 ("verlet" is the old
# name of "all_pairs").
_METHOD_CODES = {"all_pairs": 0, "verlet": 0, "cells": 1}
# Spare room when a buffer grows, so that a slowly growing pair count does
# not reallocate at every rebuild.
_HEADROOM = 1.25


class _ListBuffers:
    """CSR buffers reused from one neighbour search to the next.

    A buffer is reused only when no caller still holds it or a view of it
    (a NumPy view keeps a reference to its base, so the base's reference
    count tells), so a list already returned is never overwritten.  Two sets
    cover the usual pattern of replacing the previous list by the new one;
    if both are held, a fresh set is made for that call.
    """

    _KEEP = 2

    def __init__(self) -> None:
        self._sets: list[list[NDArray]] = []
        self._free_refs = self._refcount_when_free()
        self.last_pairs = 0

    @staticmethod
    def _refs(a: NDArray) -> int:
        return sys.getrefcount(a)

    def _refcount_when_free(self) -> int:
        probe = [np.empty(1)]
        return self._refs(probe[0])

    def _is_free(self, bufs: list[NDArray]) -> bool:
        return all(self._refs(bufs[k]) == self._free_refs for k in range(2))

    def take(self, n: int) -> list[NDArray]:
        """A set [offsets (n+1,) int64, nbrs (capacity,) int32] no caller holds."""
        bufs = next((b for b in self._sets if self._is_free(b)), None)
        if bufs is None:
            bufs = [np.empty(0, np.int64), np.empty(0, np.int32)]
            if len(self._sets) < self._KEEP:
                self._sets.append(bufs)
        if bufs[0].shape != (n + 1,):
            bufs[0] = np.empty(n + 1, np.int64)
        want = int(_HEADROOM * self.last_pairs) + 1
        if bufs[1].size < want:
            bufs[1] = np.empty(want, np.int32)
        return bufs


# ------------------------------------------------------------ immutable caches


def _flag(on: bool) -> int:
    return 1 if on else 0


def _flags(periodic: NDArray[np.bool_]) -> NDArray[np.int32]:
    """Periodic axes as the 0/1 int32 flags the passes take (read-only, kept per pattern)."""
    key = periodic.tobytes()
    flags = _FLAGS.get(key)
    if flags is None:
        flags = periodic.astype(np.int32)
        flags.flags.writeable = False
        flags = _FLAGS.setdefault(key, flags)
    return flags


# Read-only (their arguments are intent(in)), so shared by every instance.
_FLAGS: dict[bytes, NDArray[np.int32]] = {}


class _Dummies:
    """Stand-ins for optional arrays that are not used (size 1 along the particle axis).

    The passes never write one (their flags keep them off it), but some are
    passed for intent(inout) arguments, which f2py takes writeable only; so
    each instance has its own, made on first use.
    """

    def __init__(self) -> None:
        self._arrays: dict[tuple[int, ...], Array] = {}
        self.no_store = (np.zeros(1, np.int32), np.zeros(1, np.int32),
                         np.zeros((1, 4), order="F"))

    def __call__(self, *shape: int) -> Array:
        d = self._arrays.get(shape)
        if d is None:
            d = self._arrays[shape] = np.zeros(shape, order="F")
        return d

    def store(self, store: PairStore | None
              ) -> tuple[NDArray[np.int32], NDArray[np.int32], Array]:
        """The store's counts, partners and geometry as the passes take them (or stand-ins)."""
        if store is None:
            return self.no_store
        return store.counts, store.j, store.geometry.T


_EMPTY_NBRS = np.zeros(1, np.int32)
_EMPTY_NBRS.flags.writeable = False


def _nonempty(nbrs: NDArray[np.int32]) -> NDArray[np.int32]:
    """The list's neighbour array, or a never-read stand-in if it is empty (f2py rejects size 0)."""
    return nbrs if nbrs.size else _EMPTY_NBRS


# ------------------------------------------------------------------ backend


class FortranBackend(CompiledParticlePasses, Backend):
    """The f2py/OpenMP pair passes and neighbour search on this instance's threads.

    Args:
        threads: OpenMP threads of every compiled pass (>= 1); 1 if the
            extension was built without OpenMP.
    """

    name = "fortran"
    compiled = True

    def __init__(self, threads: int = 1) -> None:
        super().__init__(threads)
        self._buffers = _ListBuffers()
        self._work = np.empty(1)
        self._close_capacity = 64
        self._dummy = _Dummies()

    def release_workspace(self) -> None:
        """Free the work array and list buffers (the memory of the largest system so far)."""
        self._work = np.empty(1)
        self._buffers = _ListBuffers()

    @property
    def work_size(self) -> int:
        """Length (float64 elements) of the work array the pair passes share."""
        return int(self._work.size)

    def _call(self, routine, *args, **kwargs):
        """Call a pair pass with this instance's work array and threads.

        The pass returns the work length it needs (last of its outputs) and
        computes nothing if the array is shorter; then the array grows to
        that length and the pass runs again.  A negative length is a refusal
        (the rate pass keeps at most max_coef pair coefficients).  f2py holds the GIL for the
        whole call, so a call never sees its work array replaced.
        """
        while True:
            out = routine(*args, self._work, self.threads, **kwargs)
            need = int(out[-1] if isinstance(out, tuple) else out)
            if need < 0:
                raise ValueError(f"{routine.__name__}: more pair coefficients than the "
                                 "compiled pass keeps (max_coef in fortran/pairs.f90)")
            if need <= self._work.size:
                return out
            self._work = np.empty(need)

    # ------------------------------------------------------------ pair passes

    def kernel(self, r: ArrayLike, h: float, dim: int, kind: int | str = 0
               ) -> tuple[Array, Array]:
        """Kernel W and dW/dr, as numpy_backend.kernel (docs/engine.md)."""
        r = chk.kernel_inputs(r, h, dim)
        kid = chk.kernel_id(kind)
        if kid == 0:
            return _fortran.kernels.lucy_kernel(r, float(h), int(dim))
        return _fortran.kernels.kernel_values(r, float(h), int(dim), kid)

    def neighbours(self, a: chk.NeighbourInputs
                   ) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
        """CSR half list of pairs within ``a.cutoff`` (docs/engine.md).

        The arrays are views of buffers that later calls reuse once no view
        of them is left, and that grow (with headroom) when the list
        outgrows them.
        """
        per = _flags(a.periodic)
        buffers = self._buffers
        bufs = buffers.take(a.n)
        while True:
            offsets, nbrs = bufs
            npairs = int(_fortran.neighbours.build_list(
                a.x.T, a.box, per, a.cutoff, _METHOD_CODES[a.method], offsets, nbrs,
                self.threads))
            buffers.last_pairs = npairs
            if npairs <= nbrs.size:
                return offsets, nbrs[:npairs]
            bufs[1] = np.empty(int(_HEADROOM * npairs) + 1, np.int32)

    def densities(self, a: chk.DensityInputs, store: PairStore | None = None) -> Densities:
        """Densities and long-density derivatives (docs/engine.md, pass 1).

        With a ``store`` (see :mod:`vdwsph.backends.pair_store`) the pairs
        found are kept in it for the rate pass at the same positions.
        """
        n, dim = a.n, a.dim
        fill = store is not None and store.begin_fill(n, a.offsets[-1])
        rho = np.empty(n)
        rho_long = np.empty(n) if a.long_range else None
        grad = np.empty((n, dim)) if a.square_gradient else None
        lap = np.empty(n) if a.square_gradient else None
        if n == 0:
            return Densities(rho, rho_long, grad, lap)
        self._call(
            _fortran.pairs.densities,
            a.x.T, a.m, a.box, _flags(a.periodic), a.offsets, _nonempty(a.nbrs), a.h, a.H,
            _flag(a.long_range), _flag(a.square_gradient), rho,
            self._dummy(1) if rho_long is None else rho_long,
            self._dummy(dim, 1) if grad is None else grad.T,
            self._dummy(1) if lap is None else lap,
            _flag(fill), *self._dummy.store(store if fill else None), kernel=a.kernel,
        )
        if fill:
            store.record(a.x, a.nbrs, a.h, a.H, a.uses_H)
        return Densities(rho, rho_long, grad, lap)

    def gradients(self, a: chk.GradientInputs) -> tuple[Array | None, Array | None]:
        """Velocity and temperature gradients (docs/engine.md, pass 2)."""
        n, dim = a.n, a.dim
        if not (a.velocity or a.temperature):
            return None, None
        grad_v = np.empty((n, dim, dim)) if a.velocity else None
        grad_T = np.empty((n, dim)) if a.temperature else None
        if n == 0:
            return grad_v, grad_T
        self._call(
            _fortran.pairs.gradients,
            # Without velocities the (unused) velocity slot takes the positions.
            a.x.T, a.x.T if a.v is None else a.v.T, a.m, a.rho,
            self._dummy(1) if a.T is None else a.T,
            a.box, _flags(a.periodic), a.offsets, _nonempty(a.nbrs), a.h,
            _flag(a.velocity), _flag(a.temperature),
            self._dummy(dim, dim, 1) if grad_v is None else grad_v.T,
            self._dummy(dim, 1) if grad_T is None else grad_T.T, kernel=a.kernel,
        )
        return grad_v, grad_T

    def rates(self, a: chk.RateInputs, store: PairStore | None = None
              ) -> tuple[Array, Array]:
        """Acceleration and du/dt from the pair sums (docs/engine.md, pass 3).

        A ``store`` that :meth:`densities` filled with these positions and
        this list (and the same h and H) replaces the gathering of the
        listed pairs.
        """
        use = store is not None and store.holds(a.x, a.nbrs, a.h, a.H, a.long_range)
        n, dim = a.n, a.dim
        acc = np.empty((n, dim))
        dudt = np.empty(n)
        if n == 0:
            return acc, dudt
        self._call(
            _fortran.pairs.rates,
            a.x.T, a.v.T, a.m, a.rho,
            a.rho_long if a.long_range else self._dummy(1),
            a.p_short,
            self._dummy(dim, dim, 1) if a.tau_short is None else a.tau_short.T,
            self._dummy(1) if a.p_long is None else a.p_long,
            self._dummy(dim, 1) if a.tau_long_root is None else a.tau_long_root.T,
            self._dummy(dim, 1) if a.heat_flux is None else a.heat_flux.T,
            self._dummy(1) if a.sound_speed is None else a.sound_speed,
            a.box, _flags(a.periodic), a.offsets, _nonempty(a.nbrs), a.h, a.H, a.coefficients,
            _flag(a.tau_short is not None), _flag(a.long_range),
            _flag(a.tau_long_root is not None), _flag(a.heat_flux is not None), acc.T, dudt,
            _flag(use), *self._dummy.store(store if use else None), kernel=a.kernel,
        )
        return acc, dudt

    def shifts(self, a: chk.ShiftInputs) -> Shifts:
        """Particle-shifting displacements and switch (vdwsph.shifting) on this instance's threads.

        A list reaching beyond h (the model's) serves: listed pairs beyond h are skipped.
        """
        dr = np.zeros((a.n, a.dim))
        switch = np.ones(a.n)
        if a.n == 0:
            return Shifts(dr, switch)
        self._call(
            _fortran.pairs.shifts,
            a.x.T, a.m, a.box, _flags(a.periodic), a.offsets, _nonempty(a.nbrs), a.h,
            a.strength, a.on, a.off, a.min_density, dr.T, switch, kernel=a.kernel,
        )
        return Shifts(dr, switch)

    def close_pairs(self, a: chk.ClosePairInputs
                    ) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
        """Close approaching pairs in list order (docs/engine.md)."""
        if a.n == 0:
            return np.empty(0, np.int32), np.empty(0, np.int32)
        per = _flags(a.periodic)
        while True:
            cap = self._close_capacity
            pi = np.empty(cap, np.int32)
            pj = np.empty(cap, np.int32)
            count, _ = self._call(
                _fortran.pairs.close_pairs,
                a.x.T, a.v.T, a.box, per, a.offsets, _nonempty(a.nbrs), a.distance, pi, pj,
            )
            count = int(count)
            if count <= cap:
                return pi[:count], pj[:count]
            self._close_capacity = int(_HEADROOM * count) + 1
