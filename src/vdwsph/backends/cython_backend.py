"""Cython backend: the compiled neighbour search and pair passes of docs/engine.md.

This module checks the arguments (with the checks every backend shares),
brings them into the form the compiled loops take and calls them:

- ``vdwsph._neighbours``: all-pairs and cell-linked neighbour search;
- ``vdwsph._pairs``: the Lucy kernel and the pair passes.

The loops always work on three components.  A 2D system is handed to them
with a zero z column on a wall axis: every z term is then an exact zero and
the x, y results are those of a 2D computation; the wrapper drops the z
parts again.  Optional inputs that are ``None`` become one-element dummies
and the loops are told by flags to do none of that work.

The loops run on OpenMP threads (``set_threads``), each adding into its own
accumulator slice; the slices are summed in thread order, so a given thread
count gives the same bits on every run.

Formulas and units are those of the NumPy reference,
:mod:`vdwsph.backends.numpy_backend`, which this backend agrees with to
round-off.
"""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import _neighbours, _pairs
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

_threads = max(1, int(_pairs.default_threads()))

# Stand-ins for optional arrays the loops are told not to read.
_NO_SCALAR = np.zeros(1)
_NO_VECTOR = np.zeros((1, 3))
_NO_TENSOR = np.zeros((1, 3, 3))


def set_threads(n: int) -> None:
    """Number of OpenMP threads for the neighbour search and the pair passes (>= 1)."""
    global _threads
    _threads = chk.check_threads(n)


def get_threads() -> int:
    """Number of threads the compiled loops use (OpenMP's default at import)."""
    return _threads


def release_workspace() -> None:
    """Free the work arrays the passes keep between calls (this Python thread's)."""
    _pairs.release_workspace()


def kernel(r: ArrayLike, h: float, dim: int, kind: int | str = 0) -> tuple[Array, Array]:
    """Kernel W and dW/dr, as numpy_backend.kernel (docs/engine.md)."""
    r = chk.kernel_inputs(r, h, dim)
    kid = chk.kernel_id(kind)
    if kid == 0:
        return _pairs.lucy_kernel(r, float(h), int(dim))
    return _pairs.kernel_values(r, float(h), int(dim), kid)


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


def _box3(
    box: Array, periodic: NDArray[np.bool_], z_length: float
) -> tuple[Array, NDArray[np.int32]]:
    """Lengths (3,) and 0/1 periodic flags (3,); a 2D box gains a z wall of ``z_length``.

    Read-only arrays, kept for the last few boxes (a run passes the same box
    on every call).
    """
    key = (box.tobytes(), periodic.tobytes(), z_length)
    found = _boxes3.get(key)
    if found is None:
        box3 = np.full(3, z_length)
        per3 = np.zeros(3, dtype=np.int32)
        box3[: box.size] = box
        per3[: box.size] = periodic
        box3.flags.writeable = per3.flags.writeable = False
        if len(_boxes3) >= 16:
            _boxes3.clear()
        found = _boxes3[key] = (box3, per3)
    return found


_boxes3: dict[tuple[bytes, bytes, float], tuple[Array, NDArray[np.int32]]] = {}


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


_list_buffer = _ListBuffer()


def neighbours(
    x: Array, box: Array, periodic: NDArray[np.bool_], cutoff: float, method: str
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """CSR half list of pairs within ``cutoff``, as numpy_backend.neighbours (docs/engine.md)."""
    a = chk.neighbour_inputs(x, box, periodic, cutoff, method)
    # A 2D system's z wall as long as the cutoff: one cell along z.
    box3, per3 = _box3(a.box, a.periodic, a.cutoff)
    return _neighbours.build(
        _vectors3(a.x), box3, per3, a.cutoff, a.method == "cells", _threads, _list_buffer.get
    )


# ---------------------------------------------------------------- passes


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
    fill = store is not None and store.begin_fill(n, a.offsets[-1])

    rho = np.empty(n)
    rho_long = np.empty(n) if a.long_range else None
    grad = np.empty((n, 3)) if a.square_gradient else None
    lap = np.empty(n) if a.square_gradient else None
    if n > 0:
        box3, per3 = _box3(a.box, a.periodic, 1.0)
        _pairs.densities(
            _vectors3(a.x), a.m, box3, per3, a.offsets, a.nbrs, a.h, a.H, dim,
            a.long_range, a.square_gradient,
            rho, _NO_SCALAR if rho_long is None else rho_long,
            _NO_VECTOR if grad is None else grad, _NO_SCALAR if lap is None else lap,
            _threads, fill, *(_store_arrays(store) if fill else ()),
            kernel=chk.kernel_id(kernel),
        )
        if fill:
            store.record(x, nbrs, h, H, long_range or square_gradient)
    if grad is not None:
        grad = np.ascontiguousarray(grad[:, :dim])
    return rho, rho_long, grad, lap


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
    grad_v = np.empty((n, 3, 3)) if a.velocity else None
    grad_T = np.empty((n, 3)) if a.temperature else None
    if n > 0:
        box3, per3 = _box3(a.box, a.periodic, 1.0)
        _pairs.gradients(
            _vectors3(a.x), _NO_VECTOR if a.v is None else _vectors3(a.v), a.m, a.rho,
            _NO_SCALAR if a.T is None else a.T, box3, per3, a.offsets, a.nbrs, a.h, dim,
            a.velocity, a.temperature,
            _NO_TENSOR if grad_v is None else grad_v, _NO_VECTOR if grad_T is None else grad_T,
            _threads, chk.kernel_id(kernel),
        )
    if grad_v is not None:
        grad_v = np.ascontiguousarray(grad_v[:, :dim, :dim])
    if grad_T is not None:
        grad_T = np.ascontiguousarray(grad_T[:, :dim])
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

    acc = np.empty((n, 3))
    dudt = np.empty(n)
    if n > 0:
        box3, per3 = _box3(a.box, a.periodic, 1.0)
        _pairs.rates(
            _vectors3(a.x), _vectors3(a.v), a.m, a.rho,
            _NO_SCALAR if a.rho_long is None else a.rho_long,
            a.p_short, _NO_TENSOR if a.tau_short is None else _tensors3(a.tau_short),
            _NO_SCALAR if a.p_long is None else a.p_long,
            _NO_VECTOR if a.tau_long_root is None else _vectors3(a.tau_long_root),
            _NO_VECTOR if a.heat_flux is None else _vectors3(a.heat_flux),
            _NO_SCALAR if a.sound_speed is None else a.sound_speed,
            box3, per3, a.offsets, a.nbrs, a.h, a.H, dim, a.av_alpha, a.av_beta,
            a.long_range, a.tau_short is not None, a.tau_long_root is not None,
            a.heat_flux is not None, acc, dudt, _threads, use,
            *(_store_arrays(store) if use else ()), kernel=chk.kernel_id(kernel),
        )
    return np.ascontiguousarray(acc[:, :dim]), dudt


def _store_arrays(store: PairStore) -> tuple[NDArray[np.int32], NDArray[np.int32], Array]:
    return store.counts, store.j, store.geometry


class _PairBuffers:
    """Per-thread output storage for close_pairs, enlarged (with headroom) when too small."""

    def __init__(self) -> None:
        self.grow(1, 256)

    def grow(self, threads: int, size: int) -> None:
        self.i = np.empty((threads, int(1.25 * size) + 16), dtype=np.int32)
        self.j = np.empty_like(self.i)


_pair_buffers = _PairBuffers()


def close_pairs(
    x: Array, v: Array, box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32], distance: float,
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Close approaching pairs, as numpy_backend.close_pairs (docs/engine.md)."""
    a = chk.close_pair_inputs(x, v, box, periodic, offsets, nbrs, distance)
    if a.n == 0:
        return np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int32)
    box3, per3 = _box3(a.box, a.periodic, 1.0)
    args = (_vectors3(a.x), _vectors3(a.v), box3, per3, a.offsets, a.nbrs, a.distance)
    counts = np.zeros(_threads, dtype=np.int64)
    buf = _pair_buffers
    if buf.i.shape[0] != _threads:
        buf.grow(_threads, buf.i.shape[1])
    _pairs.close_pairs(*args, buf.i, buf.j, counts)
    if counts.max() > buf.i.shape[1]:
        buf.grow(_threads, int(counts.max()))
        _pairs.close_pairs(*args, buf.i, buf.j, counts)
    return (np.concatenate([buf.i[t, :c] for t, c in enumerate(counts)]),
            np.concatenate([buf.j[t, :c] for t, c in enumerate(counts)]))
