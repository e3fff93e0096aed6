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

Scaled units throughout: length 2.81 nm, mass 1.247e-23 kg, temperature
562 K, time 1 ns.
"""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import _neighbours, _pairs, kernels
from vdwsph.backends import _checks as chk

__all__ = [
    "set_threads",
    "get_threads",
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


def kernel(r: ArrayLike, h: float, dim: int) -> tuple[Array, Array]:
    """Lucy kernel W(r, h) (1/length^d) and dW/dr (1/length^(d+1)) for separations ``r``."""
    r = chk.as_f64("r", r, (None,))
    kernels.normalisation(h, dim)  # rejects h <= 0 and dimensions other than 1, 2, 3
    if np.any(r < 0):
        raise ValueError("kernel distances must be non-negative")
    return _pairs.lucy_kernel(r, float(h), int(dim))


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
    """Lengths (3,) and 0/1 periodic flags (3,); a 2D box gains a z wall of ``z_length``."""
    box3 = np.full(3, z_length)
    per3 = np.zeros(3, dtype=np.int32)
    box3[: box.size] = box
    per3[: box.size] = periodic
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


_list_buffer = _ListBuffer()


def neighbours(
    x: Array, box: Array, periodic: NDArray[np.bool_], cutoff: float, method: str
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """CSR half neighbour list of all pairs with minimum-image r_ij < cutoff.

    Returns ``(offsets, nbrs)``: row i, ``nbrs[offsets[i]:offsets[i + 1]]``,
    holds every j > i in ascending order.  ``method`` is ``"verlet"`` (all
    pairs, O(N^2)) or ``"cells"`` (cell-linked list, O(N)); both give
    identical arrays.  The test is ``r_ij^2 < cutoff^2``.
    """
    x, n, dim = chk.positions(x)
    chk.check_method(method)
    box, periodic = chk.check_box(box, periodic, cutoff, dim)
    chk.check_inside(x, box)
    # A 2D system's z wall as long as the cutoff: one cell along z.
    box3, per3 = _box3(box, periodic, float(cutoff))
    return _neighbours.build(
        _vectors3(x), box3, per3, float(cutoff), method == "cells", _threads, _list_buffer.get
    )


# ---------------------------------------------------------------- passes


def densities(
    x: Array, m: Array, box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, H: float, long_range: bool, square_gradient: bool,
) -> tuple[Array, Array | None, Array | None, Array | None]:
    """Summation densities (mass/length^d) and, on request, the long density's derivatives.

    Returns ``(rho, rho_long, grad_rho_long, lap_rho_long)``:

        rho_i           = m_i W(0, h) + sum_j m_j W(r_ij, h)
        rho_long_i      = m_i W(0, H) + sum_j m_j W(r_ij, H)       if long_range
        grad_rho_long_i = sum_j m_j F(r_ij, H) dx_ij               if square_gradient
        lap_rho_long_i  = m_i lapW(0, H) + sum_j m_j lapW(r_ij, H) if square_gradient

    Outputs not asked for are ``None``.
    """
    x, n, dim = chk.positions(x)
    m = chk.as_f64("m", m, (n,))
    uses_H = bool(long_range or square_gradient)
    h, H = chk.check_lengths(h, H, uses_H)
    box, periodic = chk.check_box(box, periodic, max(h, H), dim)
    offsets, nbrs = chk.check_neighbour_list(offsets, nbrs, n)

    rho = np.empty(n)
    rho_long = np.empty(n) if long_range else None
    grad = np.empty((n, 3)) if square_gradient else None
    lap = np.empty(n) if square_gradient else None
    if n > 0:
        box3, per3 = _box3(box, periodic, 1.0)
        _pairs.densities(
            _vectors3(x), m, box3, per3, offsets, nbrs, h, H, dim,
            bool(long_range), bool(square_gradient),
            rho, _NO_SCALAR if rho_long is None else rho_long,
            _NO_VECTOR if grad is None else grad, _NO_SCALAR if lap is None else lap,
            _threads,
        )
    if grad is not None:
        grad = np.ascontiguousarray(grad[:, :dim])
    return rho, rho_long, grad, lap


def gradients(
    x: Array, v: Array | None, m: Array, rho: Array, T: Array | None,
    box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, velocity: bool, temperature: bool,
) -> tuple[Array | None, Array | None]:
    """SPH velocity gradient (1/time) and temperature gradient (temperature/length), kernel h.

    Returns ``(grad_v, grad_T)``, with g = F(r_ij, h) dx_ij = grad_i W_ij:

        grad_v_i[a, b] = (1/rho_i) sum_j m_j g_a (v_j - v_i)_b     if velocity
        grad_T_i[a]    = sum_j (m_j/rho_j) (T_j - T_i) g_a         if temperature

    Outputs not asked for are ``None``; ``v`` resp. ``T`` may then be ``None``.
    """
    x, n, dim = chk.positions(x)
    m = chk.as_f64("m", m, (n,))
    rho = chk.as_f64("rho", rho, (n,))
    chk.check_positive("rho", rho)
    v = chk.as_f64("v", v, (n, dim)) if velocity else None
    T = chk.as_f64("T", T, (n,)) if temperature else None
    h, _ = chk.check_lengths(h, None, False)
    box, periodic = chk.check_box(box, periodic, h, dim)
    offsets, nbrs = chk.check_neighbour_list(offsets, nbrs, n)

    if not (velocity or temperature):
        return None, None
    grad_v = np.empty((n, 3, 3)) if velocity else None
    grad_T = np.empty((n, 3)) if temperature else None
    if n > 0:
        box3, per3 = _box3(box, periodic, 1.0)
        _pairs.gradients(
            _vectors3(x), _NO_VECTOR if v is None else _vectors3(v), m, rho,
            _NO_SCALAR if T is None else T, box3, per3, offsets, nbrs, h, dim,
            bool(velocity), bool(temperature),
            _NO_TENSOR if grad_v is None else grad_v, _NO_VECTOR if grad_T is None else grad_T,
            _threads,
        )
    if grad_v is not None:
        grad_v = np.ascontiguousarray(grad_v[:, :dim, :dim])
    if grad_T is not None:
        grad_T = np.ascontiguousarray(grad_T[:, :dim])
    return grad_v, grad_T


def rates(
    x: Array, v: Array, m: Array, rho: Array, rho_long: Array | None,
    p_short: Array, tau_short: Array | None, p_long: Array | None, tau_long: Array | None,
    heat_flux: Array | None, sound_speed: Array | None,
    box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, H: float, av_alpha: float, av_beta: float,
) -> tuple[Array, Array]:
    """Acceleration (length/time^2) and du/dt (energy/(mass time)) from the pair sums.

    Pressures (energy/length^d) are a scalar part ``p`` times the unit tensor
    plus an optional tensor part ``tau`` (``None`` = zero, no tensor work).
    The short scale (kernel h, densities ``rho``) always runs and carries the
    heat flux ``heat_flux`` and Monaghan's artificial viscosity (on when
    ``av_alpha`` or ``av_beta`` > 0; ``av_alpha`` needs ``sound_speed``); the
    long scale (kernel H, densities ``rho_long``) runs when ``p_long`` is
    given.  The pair terms are those of docs/engine.md, (B.g)_a = sum_b
    B[a, b] g_b; they conserve momentum and sum_i m_i (v_i^2/2 + u_i).
    """
    x, n, dim = chk.positions(x)
    v = chk.as_f64("v", v, (n, dim))
    m = chk.as_f64("m", m, (n,))
    rho = chk.as_f64("rho", rho, (n,))
    chk.check_positive("rho", rho)
    p_short = chk.as_f64("p_short", p_short, (n,))
    tau_short = chk.as_optional_f64("tau_short", tau_short, (n, dim, dim))
    heat_flux = chk.as_optional_f64("heat_flux", heat_flux, (n, dim))
    sound_speed = chk.as_optional_f64("sound_speed", sound_speed, (n,))
    av_alpha, av_beta = chk.check_viscosity(av_alpha, av_beta, sound_speed)
    long_range = p_long is not None
    if long_range:
        p_long = chk.as_f64("p_long", p_long, (n,))
        tau_long = chk.as_optional_f64("tau_long", tau_long, (n, dim, dim))
        rho_long = chk.as_f64("rho_long", rho_long, (n,))
        chk.check_positive("rho_long", rho_long)
    elif tau_long is not None:
        raise ValueError("tau_long was given without p_long; the long-range pass needs both")
    h, H = chk.check_lengths(h, H, long_range)
    box, periodic = chk.check_box(box, periodic, max(h, H), dim)
    offsets, nbrs = chk.check_neighbour_list(offsets, nbrs, n)

    acc = np.empty((n, 3))
    dudt = np.empty(n)
    if n > 0:
        box3, per3 = _box3(box, periodic, 1.0)
        _pairs.rates(
            _vectors3(x), _vectors3(v), m, rho,
            _NO_SCALAR if rho_long is None else rho_long,
            p_short, _NO_TENSOR if tau_short is None else _tensors3(tau_short),
            _NO_SCALAR if p_long is None else p_long,
            _NO_TENSOR if tau_long is None else _tensors3(tau_long),
            _NO_VECTOR if heat_flux is None else _vectors3(heat_flux),
            _NO_SCALAR if sound_speed is None else sound_speed,
            box3, per3, offsets, nbrs, h, H, dim, av_alpha, av_beta,
            long_range, tau_short is not None, tau_long is not None, heat_flux is not None,
            acc, dudt, _threads,
        )
    return np.ascontiguousarray(acc[:, :dim]), dudt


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
    """Listed pairs closer than ``distance`` (r^2 < distance^2) and approaching (v_ij.dx < 0).

    Returns ``(i, j)`` int32 arrays in list order (ascending i, then j).
    """
    x, n, dim = chk.positions(x)
    v = chk.as_f64("v", v, (n, dim))
    box, periodic = chk.check_box(box, periodic, distance, dim)
    offsets, nbrs = chk.check_neighbour_list(offsets, nbrs, n)
    if n == 0:
        return np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int32)
    box3, per3 = _box3(box, periodic, 1.0)
    args = (_vectors3(x), _vectors3(v), box3, per3, offsets, nbrs, float(distance))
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
