"""NumPy backend: the readable reference of the SPH engine (docs/engine.md).

:class:`NumpyBackend` implements every pass of
:class:`vdwsph.backends.base.Backend` in NumPy alone, so ``backend =
"numpy"`` runs a whole scene without importing compiled code.  Every pair
pass expands the CSR half list into pair index arrays ``i < j``, computes
the minimum-image separations ``dx = x_i - x_j`` once, keeps the pairs
inside the support of the kernel in use, evaluates what each pair
contributes with the functions of :mod:`vdwsph.backends.pair_physics` and
scatters it to both particles with ``np.bincount``.  Vectorised over pairs,
it suits a few hundred to a few thousand particles; the compiled backends
are tested against it (tests/test_backend_contract.py).

Scaled units throughout: length 2.81 nm, mass 1.247e-23 kg, temperature
562 K, time 1 ns.  Kernels are those of :mod:`vdwsph.kernels`: every pass
reads the kernel id of its inputs (0, Lucy's quartic, by default).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import eos, kernels
from vdwsph.backends import _checks as chk
from vdwsph.backends import pair_physics as pp
from vdwsph.backends.base import Backend, Densities, Shifts
from vdwsph.backends.pair_store import PairStore

__all__ = ["NumpyBackend", "csr_list", "shifts_of_pairs"]

Array = NDArray[np.float64]

# Pairs examined at once by the all-pairs search: bounds its memory to
# about _BLOCK * d * 8 bytes (24 MB in 3D) whatever N is.
_BLOCK = 1 << 20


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


def csr_list(
    i: NDArray[np.int64], j: NDArray[np.int64], n: int
) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """The CSR half list (offsets, nbrs) of pairs (i[k], j[k]) with i < j, rows ascending in j."""
    order = np.argsort(i * n + j, kind="stable")
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(i, minlength=n), out=offsets[1:])
    return offsets, j[order].astype(np.int32)


# ---------------------------------------------------------------- the backend


def _escaped(x: Array, box: Array) -> int:
    """First flat index i * dim + a of a coordinate not finite or outside [0, L], or -1."""
    bad = ~(np.isfinite(x) & (x >= 0.0) & (x <= box))
    return int(np.argmax(bad.ravel())) if bad.any() else -1


class NumpyBackend(Backend):
    """Every pass in NumPy: the reference the compiled backends are tested against.

    ``threads`` is kept (and reported) like any backend's, but the passes run
    on one thread; the instance keeps no work arrays.
    """

    name = "numpy"
    compiled = False

    # ------------------------------------------------------------ pair passes

    def kernel(self, r: ArrayLike, h: float, dim: int, kind: int | str = 0
               ) -> tuple[Array, Array]:
        """Kernel W(r, h) (1/length^d) and dW/dr (1/length^(d+1)) for separations ``r``.

        ``kind`` is a kernel id or name (:data:`vdwsph.kernels.KERNELS`; 0 = Lucy).
        """
        r = chk.as_f64("r", r, (None,))
        kid = chk.kernel_id(kind)
        if kid == 0:
            return kernels.lucy(r, h, dim), kernels.lucy_dwdr(r, h, dim)
        return kernels.value(r, h, dim, kid), kernels.dwdr(r, h, dim, kid)

    def neighbours(self, a: chk.NeighbourInputs
                   ) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
        """CSR half neighbour list of all pairs with minimum-image r_ij < ``a.cutoff``.

        Returns ``(offsets, nbrs)``: row i, ``nbrs[offsets[i]:offsets[i + 1]]``,
        holds every j > i in ascending order.  ``a.method`` is ``"all_pairs"``
        (O(N^2)) or ``"cells"`` (cell-linked list, O(N)); both give identical
        arrays.  The test is ``r_ij^2 < cutoff^2``.
        """
        search = _cell_pairs if a.method == "cells" else _all_pairs
        i, j = search(a.x, a.box, a.periodic, a.cutoff)
        return csr_list(i, j, a.n)

    def max_displacement2(self, x: Array, x_ref: Array, box: Array) -> float:
        """max_i |x_i - x_ref_i|^2, each component to its nearest image (a wrap is no move)."""
        if x.shape[0] == 0:
            return 0.0
        d = x - x_ref
        d -= box * np.rint(d / box)
        s = np.einsum("pa,pa->p", d, d)
        return float(np.nan) if np.isnan(s).any() else float(s.max())

    def densities(self, a: chk.DensityInputs, store: PairStore | None = None) -> Densities:
        """Summation densities (mass/length^d) and, on request, the long density's derivatives.

        ``store`` is accepted and ignored: the reference computes every pass
        from the list.

            rho_i           = m_i W(0, h) + sum_j m_j W(r_ij, h)
            rho_long_i      = m_i W(0, H) + sum_j m_j W(r_ij, H)       if long_range
            grad_rho_long_i = sum_j m_j F(r_ij, H) dx_ij               if square_gradient
            lap_rho_long_i  = m_i lapW(0, H) + sum_j m_j lapW(r_ij, H) if square_gradient

        ``lap_rho_long`` is the exact Laplacian of the summation density field
        at x_i, hence the self term.  Outputs not asked for are ``None``.
        """
        n, dim, m, h, H, kid = a.n, a.dim, a.m, a.h, a.H, a.kernel
        listed = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs)
        short = listed.within(h)
        w = pp.density_term(short.r, h, dim, kid)
        rho = m * pp.density_term(0.0, h, dim, kid) + _scatter(
            n, short, m[short.j] * w, m[short.i] * w)

        rho_long = grad_rho_long = lap_rho_long = None
        if a.uses_H:
            long = listed.within(H)
            mi, mj = m[long.i], m[long.j]
            if a.long_range:
                w = pp.density_term(long.r, H, dim, kid)
                rho_long = m * pp.density_term(0.0, H, dim, kid) + _scatter(
                    n, long, mj * w, mi * w)
            if a.square_gradient:
                g = pp.gradient_term(long.r, long.dx, H, dim, kid)
                # grad_j W_ji = -grad_i W_ij
                grad_rho_long = _scatter(n, long, mj[:, None] * g, -mi[:, None] * g)
                lap = pp.laplacian_term(long.r, H, dim, kid)
                lap_rho_long = m * pp.laplacian_term(0.0, H, dim, kid) + _scatter(
                    n, long, mj * lap, mi * lap)
        return Densities(rho, rho_long, grad_rho_long, lap_rho_long)

    def gradients(self, a: chk.GradientInputs) -> tuple[Array | None, Array | None]:
        """SPH velocity gradient (1/time) and temperature gradient (temperature/length), kernel h.

        Returns ``(grad_v, grad_T)``, with g = F(r_ij, h) dx_ij = grad_i W_ij:

            grad_v_i[a, b] = (1/rho_i) sum_j m_j g_a (v_j - v_i)_b     if velocity
            grad_T_i[a]    = sum_j (m_j/rho_j) (T_j - T_i) g_a         if temperature

        Both summands are even under i <-> j.  Outputs not asked for are ``None``.
        """
        n, v, m, rho, T = a.n, a.v, a.m, a.rho, a.T
        grad_v = grad_T = None
        if not (a.velocity or a.temperature):
            return grad_v, grad_T
        p = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs).within(a.h)
        g = pp.gradient_term(p.r, p.dx, a.h, a.dim, a.kernel)
        if a.velocity:
            outer = pp.velocity_gradient_term(g, v[p.j] - v[p.i])
            summed = _scatter(n, p, m[p.j, None, None] * outer, m[p.i, None, None] * outer)
            grad_v = summed / rho[:, None, None]
        if a.temperature:
            dTg = pp.temperature_gradient_term(g, T[p.j] - T[p.i])
            grad_T = _scatter(
                n, p, (m[p.j] / rho[p.j])[:, None] * dTg, (m[p.i] / rho[p.i])[:, None] * dTg)
        return grad_v, grad_T

    def rates(self, a: chk.RateInputs, store: PairStore | None = None
              ) -> tuple[Array, Array]:
        """Acceleration (length/time^2) and du/dt (energy/(mass time)) from the pair sums.

        ``store`` is accepted and ignored, as in :meth:`densities`.

        Pressures (energy/length^d) are a scalar part ``p`` times the unit
        tensor plus an optional tensor part ``tau`` (``None`` = zero).  The
        short scale (kernel h, densities ``rho``) always runs and carries the
        heat flux and the terms of the coefficient block (Monaghan's artificial
        viscosity, on when ``av_alpha`` or ``av_beta`` > 0); the long scale
        (kernel H, densities ``rho_long``) runs when ``p_long`` is given.  The
        long tensor part is rank one: ``tau_long_root`` (N, d) holds w with
        tau_long = w w^T.  Per pair, with
        g = F(r, h) dx and v_ij = v_i - v_j (formulas in
        :mod:`vdwsph.backends.pair_physics`):

            f = (p_i/rho_i^2 + p_j/rho_j^2) g + (tau_i/rho_i^2 + tau_j/rho_j^2).g [+ Pi g]
            acc_i -= m_j f,   acc_j += m_i f
            dudt_i += m_j e,  dudt_j += m_i e,   e = v_ij.f / 2
            s = (J_i/rho_i^2 + J_j/rho_j^2).g:   dudt_i -= m_j s,  dudt_j += m_i s

        Every pair term is antisymmetric, so total momentum and
        sum_i m_i (v_i^2/2 + u_i) are conserved by the sums.
        """
        n, dim, v, m, rho, h, kid = a.n, a.dim, a.v, a.m, a.rho, a.h, a.kernel
        listed = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs)
        acc = np.zeros((n, dim))
        dudt = np.zeros(n)

        short = listed.within(h)
        g = pp.gradient_term(short.r, short.dx, h, dim, kid)
        vij = v[short.i] - v[short.j]
        f = pp.short_pair_force(short.i, short.j, short.dx, short.r, g, vij, h, rho, a.p_short,
                                a.tau_short, a.sound_speed, a.coefficients)
        _add_pair_work(acc, dudt, short, m, f, vij)
        if a.heat_flux is not None:
            s = pp.heat(short.i, short.j, g, rho, a.heat_flux)
            dudt -= np.bincount(short.i, m[short.j] * s, n)
            dudt += np.bincount(short.j, m[short.i] * s, n)

        if a.long_range:
            long = listed.within(a.H)
            g = pp.gradient_term(long.r, long.dx, a.H, dim, kid)
            f = pp.pressure_force(long.i, long.j, g, a.rho_long, a.p_long)
            if a.tau_long_root is not None:
                f += pp.root_tensor_force(long.i, long.j, g, a.rho_long, a.tau_long_root)
            _add_pair_work(acc, dudt, long, m, f, v[long.i] - v[long.j])
        return acc, dudt

    def close_pairs(self, a: chk.ClosePairInputs
                    ) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
        """Listed pairs closer than ``a.distance`` (r^2 < d^2) and approaching (v_ij.dx < 0).

        Returns ``(i, j)`` int32 arrays in list order (ascending i, then j).
        """
        p = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs)
        approaching = np.einsum("pa,pa->p", a.v[p.i] - a.v[p.j], p.dx) < 0.0
        hit = (np.einsum("pa,pa->p", p.dx, p.dx) < a.distance * a.distance) & approaching
        return p.i[hit].astype(np.int32), p.j[hit].astype(np.int32)

    def shifts(self, a: chk.ShiftInputs) -> Shifts:
        """Particle-shifting displacements (length) and switch over the listed pairs within h.

        The formulas of :mod:`vdwsph.shifting`, computed by :func:`shifts_of_pairs`.
        """
        p = _Pairs.listed(a.x, a.box, a.periodic, a.offsets, a.nbrs).within(a.h)
        return shifts_of_pairs(a.n, p.i, p.j, p.dx, p.r, a.m, a.h, a.kernel, a.strength, a.on,
                               a.off, a.min_density)

    # ------------------------------------------------------ per-particle passes

    def eos(self, rho: Array, rho_long: Array, u: Array, a: float, b: float, k_b: float,
            c_v: float) -> eos.EOSState:
        """Temperature, pressures and signal speed (:func:`vdwsph.eos.update_numpy`)."""
        return eos.update_numpy(rho, rho_long, u, a, b, k_b, c_v)

    def pressure_parts(self, p_rep: Array, p_coh: Array | None, rho_long: Array,
                       grad_v: Array | None, grad_long: Array | None,
                       lap_long: Array | None, eta: float, eta_v: float, M: float,
                       long_range: bool
                       ) -> tuple[Array, Array | None, Array | None, Array | None]:
        """Scalar and tensor parts of both pressures (:func:`vdwsph.eos.pressure_parts_numpy`)."""
        return eos.pressure_parts_numpy(p_rep, p_coh, rho_long, grad_v, grad_long, lap_long,
                                        eta, eta_v, M, long_range)

    def boundaries(self, x: Array, v: Array, box: Array, periodic: NDArray[np.bool_]) -> int:
        """Wrap periodic axes into [0, L), reflect at walls, in place; first escape or -1.

        :func:`vdwsph.integrate.apply_boundaries_numpy`, then the search for a
        coordinate that is not finite or outside [0, L] (flat index i * dim + a).
        """
        from vdwsph.integrate import apply_boundaries_numpy

        apply_boundaries_numpy(x, v, box, periodic)
        return _escaped(x, box)

    def first_nonfinite(self, acc: Array, dudt: Array) -> int:
        """First particle whose acc (N, d) or dudt (N,) is not finite, or -1."""
        bad = ~(np.isfinite(acc).all(axis=1) & np.isfinite(dudt))
        return int(np.argmax(bad)) if bad.any() else -1

    def drift_step(self, x: Array, v: Array, u: Array, acc: Array, dudt: Array, dt: float,
                   box: Array, periodic: NDArray[np.bool_], x_new: Array, v_new: Array,
                   u_new: Array, v_pred: Array, u_pred: Array) -> int:
        """Half kick, drift, boundaries and the predictor kick, in turn.

        v_new = v + dt/2 acc, x_new = x + dt v_new, u_new = u + dt/2 dudt; the
        boundaries on (x_new, v_new); v_pred = v_new + dt/2 acc, u_pred =
        u_new + dt/2 dudt (the operations of vdwsph._advance.drift_step).
        Returns the first escape, as :meth:`boundaries`.
        """
        half = 0.5 * dt
        np.add(v, half * acc, out=v_new)
        np.add(x, dt * v_new, out=x_new)
        np.add(u, half * dudt, out=u_new)
        escaped = self.boundaries(x_new, v_new, box, periodic)
        self.kick(v_new, u_new, acc, dudt, half, v_pred, u_pred)
        return escaped

    def kick(self, v: Array, u: Array, acc: Array, dudt: Array, dt: float,
             v_out: Array, u_out: Array) -> None:
        """v_out = v + dt acc, u_out = u + dt dudt (``dt`` is the kick's own, e.g. half a step)."""
        np.add(v, dt * acc, out=v_out)
        np.add(u, dt * dudt, out=u_out)

    def end_step(self, x_new: Array, v_new: Array, u_new: Array, acc: Array, dudt: Array,
                 half: float, x: Array, v: Array, u: Array) -> None:
        """x = x_new, v = v_new + half acc, u = u_new + half dudt, into the given arrays."""
        x[...] = x_new
        self.kick(v_new, u_new, acc, dudt, half, v, u)

    def bounce(self, x: Array, v: Array, m: Array, box: Array, periodic: NDArray[np.bool_],
               i: NDArray[np.int32], j: NDArray[np.int32]
               ) -> tuple[NDArray[np.int32], Array, Array]:
        """Elastic bounce of pairs (i[k], j[k]) in order (:func:`vdwsph.integrate.bounce_numpy`)."""
        from vdwsph.integrate import bounce_numpy

        return bounce_numpy(x, v, m, box, np.asarray(periodic, dtype=bool), i, j)

    def variable_h_passes(self):
        """The variable-h pass set of this backend (:class:`vdwsph.adaptive_passes.NumpyPasses`)."""
        from vdwsph.adaptive_passes import NumpyPasses

        return NumpyPasses


def shifts_of_pairs(n: int, i: NDArray[np.int64], j: NDArray[np.int64], dx: Array, r: Array,
                    m: Array, h: float, kernel: int | str, strength: float, on: float,
                    off: float, min_density: float) -> Shifts:
    """One particle-shifting application from the pairs (i, j) with r_ij < h.

    ``dx`` (P, d) holds the minimum-image x_i - x_j and ``r`` their lengths,
    each pair once.  The formulas (module doc of :mod:`vdwsph.shifting`):

        rho_i  = m_i W(0) + sum_j m_j W_ij,   grad rho_i = sum_j m_j F_ij dx_ij
        <q>_i  = V_i W(0) q_i + sum_j V_j W_ij q_j    (V = m / rho: Shepard smoothing)
        w_i    = clip((off - h |<grad rho>_i| / rho_i) / (off - on), 0, 1), 0 if rho_i < min_density
        s_i    = -A h^2 sum_j m_j (2 / (rho_i + rho_j)) F_ij dx_ij
        dr_i   = w_i (s_i - <s>_i)

    This is the one NumPy home of the formula: :meth:`NumpyBackend.shifts` and
    :func:`vdwsph.shifting.shift_displacements` both call it; the compiled
    passes are tested against it.
    """
    dim = dx.shape[1]
    kid = chk.kernel_id(kernel)
    w = pp.density_term(r, h, dim, kid)
    w0 = float(pp.density_term(0.0, h, dim, kid))
    rho = m * w0
    rho = rho + np.bincount(i, m[j] * w, n) + np.bincount(j, m[i] * w, n)
    f = pp.grad_factor(r, h, dim, kid)  # (dW/dr)/r: grad_i W_ij = f dx_ij
    grad = np.empty((n, dim))
    for k in range(dim):
        g = f * dx[:, k]
        grad[:, k] = np.bincount(i, m[j] * g, n) - np.bincount(j, m[i] * g, n)
    # the gradient smoothed over h (Shepard weights): the random part of a
    # disordered arrangement averages out, an interface's gradient stays
    vol = m / rho
    smooth = grad * (vol * w0)[:, None]
    for k in range(dim):
        smooth[:, k] += np.bincount(i, vol[j] * w * grad[j, k], n)
        smooth[:, k] += np.bincount(j, vol[i] * w * grad[i, k], n)
    rel = h * np.sqrt(np.einsum("ij,ij->i", smooth, smooth)) / rho
    switch = np.clip((off - rel) / (off - on), 0.0, 1.0)
    switch[rho < min_density] = 0.0
    coef = (-strength * h * h) * pp.shift_factor(rho[i], rho[j], f)  # times dx_ij
    raw = np.zeros((n, dim))
    for k in range(dim):
        g = coef * dx[:, k]
        raw[:, k] = np.bincount(i, m[j] * g, n) - np.bincount(j, m[i] * g, n)
    # less its part coherent over h (an interface's pull), the same Shepard smoothing
    dr = raw * (1.0 - vol * w0)[:, None]
    for k in range(dim):
        dr[:, k] -= np.bincount(i, vol[j] * w * raw[j, k], n)
        dr[:, k] -= np.bincount(j, vol[i] * w * raw[i, k], n)
    dr *= switch[:, None]
    return Shifts(dr, switch)


def _add_pair_work(acc: Array, dudt: Array, p: _Pairs, m: Array, f: Array, vij: Array) -> None:
    """acc_i -= m_j f, acc_j += m_i f; dudt_i += m_j e, dudt_j += m_i e with e = v_ij.f / 2."""
    n = acc.shape[0]
    mi, mj = m[p.i], m[p.j]
    acc += _scatter(n, p, -mj[:, None] * f, mi[:, None] * f)
    e = pp.pair_work(vij, f)
    dudt += _scatter(n, p, mj * e, mi * e)
