"""Fortran backend: neighbour search and pair passes compiled with f2py and OpenMP.

The functions, their arguments and units are those of docs/engine.md and
of the NumPy reference, :mod:`vdwsph.backends.numpy_backend` (which this
backend agrees with to round-off, and whose docstrings give the formulas).
The loops live in ``fortran/neighbours.f90`` and ``fortran/pairs.f90``.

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
from vdwsph.backends.pair_store import PairStore

__all__ = [
    "set_threads",
    "get_threads",
    "release_workspace",
    "kernel",
    "neighbours",
    "densities",
    "gradients",
    "rates",
    "close_pairs",
]

Array = NDArray[np.float64]

_METHOD_CODES = {"verlet": 0, "cells": 1}
# Spare room when a buffer grows, so that a slowly growing pair count does
# not reallocate at every rebuild.
_HEADROOM = 1.25


def set_threads(n: int) -> None:
    """Number of OpenMP threads for the neighbour search and pair passes (>= 1)."""
    _fortran.pairs.set_threads(chk.check_threads(n))


def get_threads() -> int:
    """Number of OpenMP threads in use (1 if the module was built without OpenMP)."""
    return int(_fortran.pairs.get_threads())


def release_workspace() -> None:
    """Free the work arrays the passes keep between calls (fortran/workspace.f90)."""
    _fortran.pairs.release_workspace()


def kernel(r: ArrayLike, h: float, dim: int, kind: int | str = 0) -> tuple[Array, Array]:
    """Kernel W and dW/dr, as numpy_backend.kernel (docs/engine.md)."""
    r = chk.kernel_inputs(r, h, dim)
    kid = chk.kernel_id(kind)
    if kid == 0:
        w, dwdr = _fortran.kernels.lucy_kernel(r, float(h), int(dim))
    else:
        w, dwdr = _fortran.kernels.kernel_values(r, float(h), int(dim), kid)
    return w, dwdr


# ---------------------------------------------------------------- neighbours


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


_buffers = _ListBuffers()


def neighbours(
    x: Array, box: Array, periodic: NDArray[np.bool_], cutoff: float, method: str
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """CSR half list of pairs within ``cutoff``, as numpy_backend.neighbours (docs/engine.md).

    The arrays are views of buffers that later calls reuse once no view of
    them is left, and that grow (with headroom) when the list outgrows them.
    """
    a = chk.neighbour_inputs(x, box, periodic, cutoff, method)
    per = _flags(a.periodic)
    bufs = _buffers.take(a.n)
    while True:
        offsets, nbrs = bufs
        npairs = int(_fortran.neighbours.build_list(
            a.x.T, a.box, per, a.cutoff, _METHOD_CODES[a.method], offsets, nbrs
        ))
        _buffers.last_pairs = npairs
        if npairs <= nbrs.size:
            return offsets, nbrs[:npairs]
        bufs[1] = np.empty(int(_HEADROOM * npairs) + 1, np.int32)


# ---------------------------------------------------------------- passes


def _flag(on: bool) -> int:
    return 1 if on else 0


def _flags(periodic: NDArray[np.bool_]) -> NDArray[np.int32]:
    """Periodic axes as the 0/1 int32 flags the passes take (read-only, kept per pattern)."""
    key = periodic.tobytes()
    flags = _FLAGS.get(key)
    if flags is None:
        flags = _FLAGS[key] = periodic.astype(np.int32)
        flags.flags.writeable = False
    return flags


_FLAGS: dict[bytes, NDArray[np.int32]] = {}
_DUMMIES: dict[tuple[int, ...], Array] = {}


def _dummy(*shape: int) -> Array:
    """Stand-in for an optional array that is not used (size 1 along the particle axis).

    The passes never write one (their flags keep them off it), so each shape
    has one, made on first use.
    """
    d = _DUMMIES.get(shape)
    if d is None:
        d = _DUMMIES[shape] = np.zeros(shape, order="F")
    return d


def _nonempty(nbrs: NDArray[np.int32]) -> NDArray[np.int32]:
    """The list's neighbour array, or a never-read stand-in if it is empty (f2py rejects size 0)."""
    return nbrs if nbrs.size else np.zeros(1, np.int32)


def densities(
    x: Array, m: Array, box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, H: float, long_range: bool, square_gradient: bool,
    store: PairStore | None = None, kernel: int | str = 0,
) -> tuple[Array, Array | None, Array | None, Array | None]:
    """Densities and long-density derivatives, as numpy_backend.densities (docs/engine.md).

    With a ``store`` (see :mod:`vdwsph.backends.pair_store`) the pairs found
    are kept in it for the rate pass at the same positions.
    """
    a = chk.density_inputs(x, m, box, periodic, offsets, nbrs, h, H, long_range, square_gradient)
    n, dim = a.n, a.dim
    kid = chk.kernel_id(kernel)
    fill = store is not None and store.begin_fill(n, a.offsets[-1])

    rho = np.empty(n)
    rho_long = np.empty(n) if a.long_range else None
    grad = np.empty((n, dim)) if a.square_gradient else None
    lap = np.empty(n) if a.square_gradient else None
    if n == 0:
        return rho, rho_long, grad, lap
    _fortran.pairs.densities(
        a.x.T, a.m, a.box, _flags(a.periodic), a.offsets, _nonempty(a.nbrs), a.h, a.H,
        _flag(a.long_range), _flag(a.square_gradient), rho,
        _dummy(1) if rho_long is None else rho_long,
        _dummy(dim, 1) if grad is None else grad.T,
        _dummy(1) if lap is None else lap,
        _flag(fill), *_store_arrays(store if fill else None), kid,
    )
    if fill:
        store.record(x, nbrs, h, H, long_range or square_gradient)
    return rho, rho_long, grad, lap


_NO_STORE = (np.zeros(1, np.int32), np.zeros(1, np.int32), np.zeros((1, 4), order="F"))


def _store_arrays(store: PairStore | None) -> tuple[NDArray[np.int32], NDArray[np.int32], Array]:
    """The store's counts, partners and geometry as the Fortran passes take them."""
    if store is None:
        return _NO_STORE
    return store.counts, store.j, store.geometry.T


def gradients(
    x: Array, v: Array | None, m: Array, rho: Array, T: Array | None,
    box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, velocity: bool, temperature: bool, kernel: int | str = 0,
) -> tuple[Array | None, Array | None]:
    """Velocity and temperature gradients, as numpy_backend.gradients (docs/engine.md)."""
    a = chk.gradient_inputs(
        x, v, m, rho, T, box, periodic, offsets, nbrs, h, velocity, temperature
    )
    n, dim = a.n, a.dim
    if not (a.velocity or a.temperature):
        return None, None

    grad_v = np.empty((n, dim, dim)) if a.velocity else None
    grad_T = np.empty((n, dim)) if a.temperature else None
    if n == 0:
        return grad_v, grad_T
    _fortran.pairs.gradients(
        # Without velocities the (unused) velocity slot takes the positions.
        a.x.T, a.x.T if a.v is None else a.v.T, a.m, a.rho, _dummy(1) if a.T is None else a.T,
        a.box, _flags(a.periodic), a.offsets, _nonempty(a.nbrs), a.h,
        _flag(a.velocity), _flag(a.temperature),
        _dummy(dim, dim, 1) if grad_v is None else grad_v.T,
        _dummy(dim, 1) if grad_T is None else grad_T.T, chk.kernel_id(kernel),
    )
    return grad_v, grad_T


def rates(
    x: Array, v: Array, m: Array, rho: Array, rho_long: Array | None,
    p_short: Array, tau_short: Array | None, p_long: Array | None, tau_long_root: Array | None,
    heat_flux: Array | None, sound_speed: Array | None,
    box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, H: float, av_alpha: float, av_beta: float,
    store: PairStore | None = None, kernel: int | str = 0,
) -> tuple[Array, Array]:
    """Acceleration and du/dt from the pair sums, as numpy_backend.rates (docs/engine.md).

    A ``store`` that :func:`densities` filled with these positions and this
    list (and the same h and H) replaces the gathering of the listed pairs.
    """
    use = store is not None and store.holds(x, nbrs, h, H, p_long is not None)
    a = chk.rate_inputs(
        x, v, m, rho, rho_long, p_short, tau_short, p_long, tau_long_root, heat_flux, sound_speed,
        box, periodic, offsets, nbrs, h, H, av_alpha, av_beta,
    )
    n, dim = a.n, a.dim

    acc = np.empty((n, dim))
    dudt = np.empty(n)
    if n == 0:
        return acc, dudt
    _fortran.pairs.rates(
        a.x.T, a.v.T, a.m, a.rho,
        a.rho_long if a.long_range else _dummy(1),
        a.p_short,
        _dummy(dim, dim, 1) if a.tau_short is None else a.tau_short.T,
        _dummy(1) if a.p_long is None else a.p_long,
        _dummy(dim, 1) if a.tau_long_root is None else a.tau_long_root.T,
        _dummy(dim, 1) if a.heat_flux is None else a.heat_flux.T,
        _dummy(1) if a.sound_speed is None else a.sound_speed,
        a.box, _flags(a.periodic), a.offsets, _nonempty(a.nbrs), a.h, a.H,
        a.av_alpha, a.av_beta,
        _flag(a.tau_short is not None), _flag(a.long_range), _flag(a.tau_long_root is not None),
        _flag(a.heat_flux is not None), acc.T, dudt,
        _flag(use), *_store_arrays(store if use else None), chk.kernel_id(kernel),
    )
    return acc, dudt


class _PairBuffer:
    """Capacity of the close-pair output, kept between calls (close pairs are few)."""

    capacity = 64


def close_pairs(
    x: Array, v: Array, box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32], distance: float,
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Close approaching pairs, as numpy_backend.close_pairs (docs/engine.md)."""
    a = chk.close_pair_inputs(x, v, box, periodic, offsets, nbrs, distance)
    if a.n == 0:
        return np.empty(0, np.int32), np.empty(0, np.int32)
    per = _flags(a.periodic)
    while True:
        cap = _PairBuffer.capacity
        pi = np.empty(cap, np.int32)
        pj = np.empty(cap, np.int32)
        count = int(_fortran.pairs.close_pairs(
            a.x.T, a.v.T, a.box, per, a.offsets, _nonempty(a.nbrs), a.distance, pi, pj
        ))
        if count <= cap:
            return pi[:count], pj[:count]
        _PairBuffer.capacity = int(_HEADROOM * count) + 1
