"""NumPy backend: the readable reference of the SPH engine (docs/engine.md).

Every pass expands the CSR half list into pair index arrays ``i < j``,
computes the minimum-image separations ``dx = x_i - x_j`` once, keeps the
pairs inside the support of the kernel in use, and scatters each pair's
contribution to both particles with ``np.bincount``.  Vectorised over pairs,
it suits a few hundred to a few thousand particles; the compiled backends
are tested against it.

Scaled units throughout: length 2.81 nm, mass 1.247e-23 kg, temperature
562 K, time 1 ns.  Kernels are those of :mod:`vdwsph.kernels`: every pass
takes ``kernel``, an id of :data:`vdwsph.kernels.KERNELS` (0, Lucy's quartic,
by default) or a name.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import kernels
from vdwsph.backends import _checks as chk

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

# Pairs examined at once by the all-pairs search: bounds its memory to
# about _BLOCK * d * 8 bytes (24 MB in 3D) whatever N is.
_BLOCK = 1 << 20


def set_threads(n: int) -> None:
    """Accepted for interface compatibility; NumPy runs its pair passes on one thread."""
    chk.check_threads(n)


def get_threads() -> int:
    """Always 1."""
    return 1


def release_workspace() -> None:
    """Accepted for interface compatibility; the NumPy passes keep no work arrays."""


def kernel(r: ArrayLike, h: float, dim: int, kind: int | str = 0) -> tuple[Array, Array]:
    """Kernel W(r, h) (1/length^d) and dW/dr (1/length^(d+1)) for separations ``r``.

    ``kind`` is a kernel id or name (:data:`vdwsph.kernels.KERNELS`; 0 = Lucy).
    """
    r = chk.as_f64("r", r, (None,))
    kid = chk.kernel_id(kind)
    if kid == 0:
        return kernels.lucy(r, h, dim), kernels.lucy_dwdr(r, h, dim)
    return kernels.value(r, h, dim, kid), kernels.dwdr(r, h, dim, kid)


def _grad_factor(r: Array, h: float, dim: int, kid: int = 0) -> Array:
    """F(r, h) = (dW/dr) / r (-12 C_d (1 - q)^2 / h^2 for Lucy), finite at r = 0, 0 for q >= 1.

    ``grad_i W(r_ij, h) = F(r_ij, h) dx_ij`` then needs no division by r.
    """
    if kid != 0:
        return kernels.grad_factor(r, h, dim, kid)
    q = r / h
    return np.where(q < 1.0, -12.0 * kernels.normalisation(h, dim) * (1.0 - q) ** 2 / h**2, 0.0)


# ---------------------------------------------------------------- geometry


def _minimum_image(dx: Array, box: Array, periodic: NDArray[np.bool_]) -> Array:
    """Reduce separations on periodic axes to the nearest image, in place.

    np.rint rounds halves to even where Fortran's nint rounds them away from
    zero; the two differ only at |dx| = L/2, never inside a support <= L/2.
    """
    for a in np.flatnonzero(periodic):
        dx[:, a] -= box[a] * np.rint(dx[:, a] / box[a])
    return dx


@dataclass
class _Pairs:
    """Listed pairs (i < j) with their minimum-image separations."""

    i: NDArray[np.int64]
    j: NDArray[np.int64]
    dx: Array
    r: Array

    @classmethod
    def listed(
        cls, x: Array, box: Array, periodic: NDArray[np.bool_],
        offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    ) -> _Pairs:
        i = np.repeat(np.arange(x.shape[0], dtype=np.int64), np.diff(offsets))
        j = nbrs.astype(np.int64)
        dx = _minimum_image(x[i] - x[j], box, periodic)
        return cls(i, j, dx, np.sqrt(np.einsum("pa,pa->p", dx, dx)))

    def within(self, support: float) -> _Pairs:
        """The pairs with r < support; listed pairs beyond it contribute nothing."""
        keep = self.r < support
        return _Pairs(self.i[keep], self.j[keep], self.dx[keep], self.r[keep])


def _scatter(n: int, p: _Pairs, to_i: Array, to_j: Array) -> Array:
    """Per-particle sums of pair values: ``to_i`` added to particle i, ``to_j`` to j.

    Values may carry trailing axes (vectors, tensors); the result has shape
    (n, *trailing).
    """
    tail = to_i.shape[1:]
    width = int(np.prod(tail))
    to_i = to_i.reshape(len(p.i), width)
    to_j = to_j.reshape(len(p.j), width)
    out = np.empty((n, width))
    for c in range(width):
        out[:, c] = np.bincount(p.i, to_i[:, c], n) + np.bincount(p.j, to_j[:, c], n)
    return out.reshape((n, *tail))


# ---------------------------------------------------------------- neighbours


def neighbours(
    x: Array, box: Array, periodic: NDArray[np.bool_], cutoff: float, method: str
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """CSR half neighbour list of all pairs with minimum-image r_ij < cutoff.

    Returns ``(offsets, nbrs)``: row i, ``nbrs[offsets[i]:offsets[i + 1]]``,
    holds every j > i in ascending order.  ``method`` is ``"verlet"`` (all
    pairs, O(N^2)) or ``"cells"`` (cell-linked list, O(N)); both give
    identical arrays.  The test is ``r_ij^2 < cutoff^2``.
    """
    a = chk.neighbour_inputs(x, box, periodic, cutoff, method)
    search = _all_pairs if a.method == "verlet" else _cell_pairs
    i, j = search(a.x, a.box, a.periodic, a.cutoff)
    return _csr(i, j, a.n)


def _all_pairs(
    x: Array, box: Array, periodic: NDArray[np.bool_], cutoff: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Every pair j > i within the cutoff, by broadcasting a block of rows at a time."""
    n = x.shape[0]
    rows = max(1, _BLOCK // max(n, 1))
    found_i, found_j = [], []
    for start in range(0, n, rows):
        stop = min(start + rows, n)
        ii, jj = np.nonzero(np.arange(start, stop)[:, None] < np.arange(n)[None, :])
        ii += start
        keep = _close(x, box, periodic, ii, jj, cutoff)
        found_i.append(ii[keep])
        found_j.append(jj[keep])
    return _concat(found_i), _concat(found_j)


def _cell_pairs(
    x: Array, box: Array, periodic: NDArray[np.bool_], cutoff: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Every pair j > i within the cutoff, searching only the neighbouring cells.

    Cells are at least ``cutoff`` wide, so partners lie in the 3^d cells
    around a particle's own.  On a periodic axis with two cells the shifts
    -1 and +1 name the same cell, so only one of them is searched.
    """
    n, dim = x.shape
    ncell = np.maximum(1, np.floor(box / cutoff).astype(np.int64))
    # A coordinate equal to L (allowed on walls) belongs to the last cell.
    coord = np.minimum((x / box * ncell).astype(np.int64), ncell - 1)
    flat = np.ravel_multi_index(tuple(coord.T), tuple(ncell))
    order = np.argsort(flat, kind="stable")
    count = np.bincount(flat, minlength=int(np.prod(ncell)))
    start = np.cumsum(count) - count

    shifts = []
    for a in range(dim):
        if periodic[a] and ncell[a] < 3:
            shifts.append(range(ncell[a]))
        else:
            shifts.append(range(-1, 2))

    everyone = np.arange(n, dtype=np.int64)
    found_i, found_j = [], []
    for shift in itertools.product(*shifts):
        other = coord + np.array(shift, dtype=np.int64)
        ok = np.ones(n, dtype=bool)
        for a in range(dim):
            if periodic[a]:
                other[:, a] %= ncell[a]
            else:
                ok &= (other[:, a] >= 0) & (other[:, a] < ncell[a])
        cell = np.ravel_multi_index(tuple(other[ok].T), tuple(ncell))
        k = count[cell]
        ii = np.repeat(everyone[ok], k)
        # position of each candidate inside its cell's run of the sorted order
        first = np.repeat(start[cell] - (np.cumsum(k) - k), k) + np.arange(k.sum())
        jj = order[first]
        upper = jj > ii
        ii, jj = ii[upper], jj[upper]
        keep = _close(x, box, periodic, ii, jj, cutoff)
        found_i.append(ii[keep])
        found_j.append(jj[keep])
    return _concat(found_i), _concat(found_j)


def _close(
    x: Array, box: Array, periodic: NDArray[np.bool_],
    i: NDArray[np.int64], j: NDArray[np.int64], cutoff: float,
) -> NDArray[np.bool_]:
    dx = _minimum_image(x[i] - x[j], box, periodic)
    return np.einsum("pa,pa->p", dx, dx) < cutoff * cutoff


def _concat(parts: list[NDArray[np.int64]]) -> NDArray[np.int64]:
    return np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)


def _csr(
    i: NDArray[np.int64], j: NDArray[np.int64], n: int
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    order = np.argsort(i * n + j, kind="stable")
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(i, minlength=n), out=offsets[1:])
    return offsets, j[order].astype(np.int32)


# ---------------------------------------------------------------- passes


def densities(
    x: Array, m: Array, box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, H: float, long_range: bool, square_gradient: bool,
    store: object | None = None, kernel: int | str = 0,
) -> tuple[Array, Array | None, Array | None, Array | None]:
    """Summation densities (mass/length^d) and, on request, the long density's derivatives.

    ``store`` (a :class:`~vdwsph.backends.pair_store.PairStore`) is accepted and
    ignored: the reference computes every pass from the list.  ``kernel``: the
    kernel id or name of both scales (0 = Lucy).

    Returns ``(rho, rho_long, grad_rho_long, lap_rho_long)``:

        rho_i           = m_i W(0, h) + sum_j m_j W(r_ij, h)
        rho_long_i      = m_i W(0, H) + sum_j m_j W(r_ij, H)       if long_range
        grad_rho_long_i = sum_j m_j F(r_ij, H) dx_ij               if square_gradient
        lap_rho_long_i  = m_i lapW(0, H) + sum_j m_j lapW(r_ij, H) if square_gradient

    ``lap_rho_long`` is the exact Laplacian of the summation density field
    at x_i, hence the self term.  Outputs not asked for are ``None``.
    """
    a = chk.density_inputs(x, m, box, periodic, offsets, nbrs, h, H, long_range, square_gradient)
    n, dim, m, h, H = a.n, a.dim, a.m, a.h, a.H
    kid = chk.kernel_id(kernel)

    listed = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs)
    short = listed.within(h)
    w = kernels.value(short.r, h, dim, kid)
    rho = m * kernels.value(0.0, h, dim, kid) + _scatter(n, short, m[short.j] * w, m[short.i] * w)

    rho_long = grad_rho_long = lap_rho_long = None
    if a.uses_H:
        long = listed.within(H)
        mi, mj = m[long.i], m[long.j]
        if a.long_range:
            w = kernels.value(long.r, H, dim, kid)
            rho_long = m * kernels.value(0.0, H, dim, kid) + _scatter(n, long, mj * w, mi * w)
        if a.square_gradient:
            g = _grad_factor(long.r, H, dim, kid)[:, None] * long.dx
            # grad_j W_ji = -grad_i W_ij
            grad_rho_long = _scatter(n, long, mj[:, None] * g, -mi[:, None] * g)
            lap = kernels.laplacian(long.r, H, dim, kid)
            lap_rho_long = m * kernels.laplacian(0.0, H, dim, kid) + _scatter(
                n, long, mj * lap, mi * lap
            )
    return rho, rho_long, grad_rho_long, lap_rho_long


def gradients(
    x: Array, v: Array | None, m: Array, rho: Array, T: Array | None,
    box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, velocity: bool, temperature: bool, kernel: int | str = 0,
) -> tuple[Array | None, Array | None]:
    """SPH velocity gradient (1/time) and temperature gradient (temperature/length), kernel h.

    ``kernel``: the kernel id or name (0 = Lucy).

    Returns ``(grad_v, grad_T)``, with g = F(r_ij, h) dx_ij = grad_i W_ij:

        grad_v_i[a, b] = (1/rho_i) sum_j m_j g_a (v_j - v_i)_b     if velocity
        grad_T_i[a]    = sum_j (m_j/rho_j) (T_j - T_i) g_a         if temperature

    Both summands are even under i <-> j.  Outputs not asked for are ``None``;
    ``v`` resp. ``T`` may then be ``None``.
    """
    a = chk.gradient_inputs(
        x, v, m, rho, T, box, periodic, offsets, nbrs, h, velocity, temperature
    )
    n, v, m, rho, T = a.n, a.v, a.m, a.rho, a.T

    grad_v = grad_T = None
    if not (a.velocity or a.temperature):
        return grad_v, grad_T
    p = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs).within(a.h)
    g = _grad_factor(p.r, a.h, a.dim, chk.kernel_id(kernel))[:, None] * p.dx
    if a.velocity:
        outer = g[:, :, None] * (v[p.j] - v[p.i])[:, None, :]
        summed = _scatter(n, p, m[p.j, None, None] * outer, m[p.i, None, None] * outer)
        grad_v = summed / rho[:, None, None]
    if a.temperature:
        dTg = (T[p.j] - T[p.i])[:, None] * g
        grad_T = _scatter(
            n, p, (m[p.j] / rho[p.j])[:, None] * dTg, (m[p.i] / rho[p.i])[:, None] * dTg
        )
    return grad_v, grad_T


def rates(
    x: Array, v: Array, m: Array, rho: Array, rho_long: Array | None,
    p_short: Array, tau_short: Array | None, p_long: Array | None,
    tau_long_root: Array | None,
    heat_flux: Array | None, sound_speed: Array | None,
    box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32],
    h: float, H: float, av_alpha: float, av_beta: float,
    store: object | None = None, kernel: int | str = 0,
) -> tuple[Array, Array]:
    """Acceleration (length/time^2) and du/dt (energy/(mass time)) from the pair sums.

    ``store`` is accepted and ignored, as in :func:`densities`; ``kernel`` as there.

    Pressures (energy/length^d) are a scalar part ``p`` times the unit tensor
    plus an optional tensor part ``tau`` (``None`` = zero, no tensor work).
    The short scale (kernel h, densities ``rho``) always runs and carries the
    heat flux ``heat_flux`` (energy/(length^(d-1) time)) and Monaghan's
    artificial viscosity (on when ``av_alpha`` or ``av_beta`` > 0;
    ``av_alpha`` needs ``sound_speed``); the long scale (kernel H, densities
    ``rho_long``) runs when ``p_long`` is given (``tau_long_root`` without it
    is an error).  The long tensor part is rank one, as the square-gradient
    term's M grad rho_long grad rho_long is: ``tau_long_root`` (N, d) holds w
    with tau_long = w w^T (``None`` = zero).  Per pair, with g = F(r, h) dx
    and v_ij = v_i - v_j:

        f = (p_i/rho_i^2 + p_j/rho_j^2) g + (tau_i/rho_i^2 + tau_j/rho_j^2).g [+ Pi g]
        acc_i -= m_j f,   acc_j += m_i f
        dudt_i += m_j e,  dudt_j += m_i e,   e = v_ij.f / 2
        s = (J_i/rho_i^2 + J_j/rho_j^2).g:   dudt_i -= m_j s,  dudt_j += m_i s

    where (B.g)_a = sum_b B[a, b] g_b.  Pi (only for approaching pairs) is
    (-av_alpha cbar mu + av_beta mu^2)/rhobar, mu = h v_ij.dx/(r^2 + 0.01 h^2),
    with the mean signal speed cbar of ``sound_speed`` and the mean density
    rhobar.  Every pair term is antisymmetric, so total momentum and
    sum_i m_i (v_i^2/2 + u_i) are conserved by the sums.
    """
    a = chk.rate_inputs(
        x, v, m, rho, rho_long, p_short, tau_short, p_long, tau_long_root, heat_flux, sound_speed,
        box, periodic, offsets, nbrs, h, H, av_alpha, av_beta,
    )
    n, dim, v, m, rho, h = a.n, a.dim, a.v, a.m, a.rho, a.h
    kid = chk.kernel_id(kernel)

    listed = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs)
    acc = np.zeros((n, dim))
    dudt = np.zeros(n)

    short = listed.within(h)
    g = _grad_factor(short.r, h, dim, kid)[:, None] * short.dx
    vij = v[short.i] - v[short.j]
    f = _pressure_force(short, g, rho, a.p_short, a.tau_short)
    if a.av_alpha > 0 or a.av_beta > 0:
        f += _monaghan(short, g, vij, h, rho, a.sound_speed, a.av_alpha, a.av_beta)[:, None] * g
    _add_pair_work(acc, dudt, short, m, f, vij)
    if a.heat_flux is not None:
        jq = a.heat_flux / rho[:, None] ** 2
        s = np.einsum("pa,pa->p", jq[short.i] + jq[short.j], g)
        dudt -= np.bincount(short.i, m[short.j] * s, n)
        dudt += np.bincount(short.j, m[short.i] * s, n)

    if a.long_range:
        long = listed.within(a.H)
        g = _grad_factor(long.r, a.H, dim, kid)[:, None] * long.dx
        w = a.tau_long_root
        tau_long = None if w is None else w[:, :, None] * w[:, None, :]
        f = _pressure_force(long, g, a.rho_long, a.p_long, tau_long)
        _add_pair_work(acc, dudt, long, m, f, v[long.i] - v[long.j])
    return acc, dudt


def _pressure_force(
    p: _Pairs, g: Array, rho: Array, pressure: Array, tau: Array | None
) -> Array:
    """Per pair (p_i/rho_i^2 + p_j/rho_j^2) g + (tau_i/rho_i^2 + tau_j/rho_j^2).g."""
    a = pressure / rho**2
    f = (a[p.i] + a[p.j])[:, None] * g
    if tau is not None:
        b = tau / (rho**2)[:, None, None]
        f += np.einsum("pab,pb->pa", b[p.i] + b[p.j], g)
    return f


def _monaghan(
    p: _Pairs, g: Array, vij: Array, h: float, rho: Array, c: Array | None,
    alpha: float, beta: float,
) -> Array:
    """Monaghan's viscous pressure Pi per pair (zero for receding pairs)."""
    vdx = np.einsum("pa,pa->p", vij, p.dx)
    mu = np.where(vdx < 0.0, h * vdx / (p.r**2 + 0.01 * h * h), 0.0)
    pi = beta * mu**2
    if alpha > 0:
        pi -= alpha * 0.5 * (c[p.i] + c[p.j]) * mu
    return pi / (0.5 * (rho[p.i] + rho[p.j]))


def _add_pair_work(
    acc: Array, dudt: Array, p: _Pairs, m: Array, f: Array, vij: Array
) -> None:
    """acc_i -= m_j f, acc_j += m_i f; dudt_i += m_j e, dudt_j += m_i e with e = v_ij.f / 2."""
    n = acc.shape[0]
    mi, mj = m[p.i], m[p.j]
    acc += _scatter(n, p, -mj[:, None] * f, mi[:, None] * f)
    e = 0.5 * np.einsum("pa,pa->p", vij, f)
    dudt += _scatter(n, p, mj * e, mi * e)


def close_pairs(
    x: Array, v: Array, box: Array, periodic: NDArray[np.bool_],
    offsets: NDArray[np.int64], nbrs: NDArray[np.int32], distance: float,
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Listed pairs closer than ``distance`` (r^2 < distance^2) and approaching (v_ij.dx < 0).

    Returns ``(i, j)`` int32 arrays in list order (ascending i, then j).
    """
    a = chk.close_pair_inputs(x, v, box, periodic, offsets, nbrs, distance)
    p = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs)
    approaching = np.einsum("pa,pa->p", a.v[p.i] - a.v[p.j], p.dx) < 0.0
    hit = (np.einsum("pa,pa->p", p.dx, p.dx) < a.distance * a.distance) & approaching
    return p.i[hit].astype(np.int32), p.j[hit].astype(np.int32)
