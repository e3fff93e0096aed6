"""Fortran backend: neighbour search and pair passes compiled with f2py and OpenMP.

The functions and their arguments are those of docs/engine.md (and of the
NumPy reference, :mod:`vdwsph.backends.numpy_backend`, which this backend
agrees with to round-off).  The loops live in ``fortran/neighbours.f90``
and ``fortran/pairs.f90``.

Arrays cross into Fortran without copies: an (N, d) C-ordered float64 array
is passed as its transpose, a (d, N) Fortran-ordered array; (N, d, d)
tensors likewise as (d, d, N).  Outputs are allocated here in the same way
and filled in place.  Optional inputs that are ``None`` become size-1
dummies with an integer flag, so the compiled code skips that work.

Scaled units throughout: length 2.81 nm, mass 1.247e-23 kg, temperature
562 K, time 1 ns.
"""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import _fortran, kernels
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


def kernel(r: ArrayLike, h: float, dim: int) -> tuple[Array, Array]:
    """Lucy kernel W(r, h) (1/length^d) and dW/dr (1/length^(d+1)) for separations ``r``."""
    r = chk.as_f64("r", r, (None,))
    kernels.normalisation(h, dim)  # rejects h <= 0 and dimensions other than 1, 2, 3
    if np.any(r < 0):
        raise ValueError("kernel distances must be non-negative")
    w, dwdr = _fortran.kernels.lucy_kernel(r, float(h), int(dim))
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
    """CSR half neighbour list of all pairs with minimum-image r_ij < cutoff.

    Returns ``(offsets, nbrs)``: row i, ``nbrs[offsets[i]:offsets[i + 1]]``,
    holds every j > i in ascending order.  ``method`` is ``"verlet"`` (all
    pairs, O(N^2)) or ``"cells"`` (cell-linked list, O(N)); both give
    identical arrays.  The test is ``r_ij^2 < cutoff^2``.

    The arrays are views of buffers that later calls reuse once no view of
    them is left, and that grow (with headroom) when the list outgrows them.
    """
    x, n, dim = chk.positions(x)
    chk.check_method(method)
    box, periodic = chk.check_box(box, periodic, cutoff, dim)
    chk.check_inside(x, box)
    per = periodic.astype(np.int32)
    bufs = _buffers.take(n)
    while True:
        offsets, nbrs = bufs
        npairs = int(_fortran.neighbours.build_list(
            x.T, box, per, float(cutoff), _METHOD_CODES[method], offsets, nbrs
        ))
        _buffers.last_pairs = npairs
        if npairs <= nbrs.size:
            return offsets, nbrs[:npairs]
        bufs[1] = np.empty(int(_HEADROOM * npairs) + 1, np.int32)


# ---------------------------------------------------------------- passes


def _flag(on: bool) -> int:
    return 1 if on else 0


def _dummy(*shape: int) -> Array:
    """Stand-in for an optional array that is not used (size 1 along the particle axis)."""
    return np.zeros(shape, order="F")


def _nonempty(nbrs: NDArray[np.int32]) -> NDArray[np.int32]:
    """The list's neighbour array, or a never-read stand-in if it is empty (f2py rejects size 0)."""
    return nbrs if nbrs.size else np.zeros(1, np.int32)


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
    uses_H = long_range or square_gradient
    h, H = chk.check_lengths(h, H, uses_H)
    box, periodic = chk.check_box(box, periodic, max(h, H), dim)
    offsets, nbrs = chk.check_neighbour_list(offsets, nbrs, n)

    rho = np.empty(n)
    rho_long = np.empty(n) if long_range else None
    grad = np.empty((n, dim)) if square_gradient else None
    lap = np.empty(n) if square_gradient else None
    if n == 0:
        return rho, rho_long, grad, lap
    _fortran.pairs.densities(
        x.T, m, box, periodic.astype(np.int32), offsets, _nonempty(nbrs), h, H,
        _flag(long_range), _flag(square_gradient), rho,
        _dummy(1) if rho_long is None else rho_long,
        _dummy(dim, 1) if grad is None else grad.T,
        _dummy(1) if lap is None else lap,
    )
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

    grad_v = np.empty((n, dim, dim)) if velocity else None
    grad_T = np.empty((n, dim)) if temperature else None
    if n == 0:
        return grad_v, grad_T
    _fortran.pairs.gradients(
        # Without velocities the (unused) velocity slot takes the positions.
        x.T, x.T if v is None else v.T, m, rho, _dummy(1) if T is None else T,
        box, periodic.astype(np.int32), offsets, _nonempty(nbrs), h,
        _flag(velocity), _flag(temperature),
        _dummy(dim, dim, 1) if grad_v is None else grad_v.T,
        _dummy(dim, 1) if grad_T is None else grad_T.T,
    )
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
    plus an optional tensor part ``tau`` (``None`` = zero).  The short scale
    (kernel h, densities ``rho``) always runs and carries the heat flux
    ``heat_flux`` (energy/(length^(d-1) time)) and Monaghan's artificial
    viscosity; the long scale (kernel H, densities ``rho_long``) runs when
    ``p_long`` is given.  Per pair, with g = F(r, h) dx and v_ij = v_i - v_j:

        f = (p_i/rho_i^2 + p_j/rho_j^2) g + (tau_i/rho_i^2 + tau_j/rho_j^2).g [+ Pi g]
        acc_i -= m_j f,   acc_j += m_i f
        dudt_i += m_j e,  dudt_j += m_i e,   e = v_ij.f / 2
        s = (J_i/rho_i^2 + J_j/rho_j^2).g:   dudt_i -= m_j s,  dudt_j += m_i s

    where (B.g)_a = sum_b B[a, b] g_b.  Pi (only for approaching pairs) is
    (-av_alpha cbar mu + av_beta mu^2)/rhobar, mu = h v_ij.dx/(r^2 + 0.01 h^2),
    with the mean signal speed cbar of ``sound_speed`` and the mean density
    rhobar.  Total momentum and sum_i m_i (v_i^2/2 + u_i) are conserved by
    the sums.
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

    acc = np.empty((n, dim))
    dudt = np.empty(n)
    if n == 0:
        return acc, dudt
    _fortran.pairs.rates(
        x.T, v.T, m, rho,
        rho_long if long_range else _dummy(1),
        p_short,
        _dummy(dim, dim, 1) if tau_short is None else tau_short.T,
        _dummy(1) if p_long is None else p_long,
        _dummy(dim, dim, 1) if tau_long is None else tau_long.T,
        _dummy(dim, 1) if heat_flux is None else heat_flux.T,
        _dummy(1) if sound_speed is None else sound_speed,
        box, periodic.astype(np.int32), offsets, _nonempty(nbrs), h, H, av_alpha, av_beta,
        _flag(tau_short is not None), _flag(long_range), _flag(tau_long is not None),
        _flag(heat_flux is not None), acc.T, dudt,
    )
    return acc, dudt


class _PairBuffer:
    """Capacity of the close-pair output, kept between calls (close pairs are few)."""

    capacity = 64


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
        return np.empty(0, np.int32), np.empty(0, np.int32)
    per = periodic.astype(np.int32)
    while True:
        cap = _PairBuffer.capacity
        pi = np.empty(cap, np.int32)
        pj = np.empty(cap, np.int32)
        count = int(_fortran.pairs.close_pairs(
            x.T, v.T, box, per, offsets, _nonempty(nbrs), float(distance), pi, pj
        ))
        if count <= cap:
            return pi[:count], pj[:count]
        _PairBuffer.capacity = int(_HEADROOM * count) + 1
