"""Variable smoothing length ("grad-h" SPH): the NumPy reference of its passes.

Each particle carries its own kernel support, solved together with its
summation density (Springel & Hernquist 2002; Price 2012, J. Comput. Phys.
231, 759, sections 2.2-2.4):

    h_i = eta (m_i / rho_i)^(1/d),   rho_i = sum_j m_j W(r_ij, h_i)   (self included)

clamped to ``[h_min, h_max]``.  The correction factor

    Omega_i = 1 - (dh_i/drho_i) sum_j m_j dW(r_ij, h_i)/dh_i
            = 1 + h_i / (d rho_i) sum_j m_j dW(r_ij, h_i)/dh_i     (1 when h_i is clamped)

makes the pair forces the exact gradient of the total energy.  The cohesive
(long) scale is the same construction with its own length
``H_i = eta_L (m_i / rho_Li)^(1/d)`` and its own ``Omega_Li`` (docs/variable_h.md
says why).  Every pair term uses both particles' own kernels, a gather and a
scatter half: with ``g_i = grad_i W(r_ij, h_i)``, ``g_j = grad_i W(r_ij, h_j)``
(both ``F(r, h) dx_ij``, dx_ij = x_i - x_j) and ``A_k = p_k / (Omega_k rho_k^2)``,
``B_k = tau_k / (Omega_k rho_k^2)``:

    f_ij     = A_i g_i + A_j g_j + B_i.g_i + B_j.g_j
    acc_i   -= m_j f_ij,                       acc_j += m_i f_ij
    dudt_i  += m_j v_ij.(A_i g_i + B_i.g_i),   dudt_j += m_i v_ij.(A_j g_j + B_j.g_j)

so ``du_i/dt = (p_i / rho_i^2) drho_i/dt`` for an isotropic part, and the
attractive part obeys ``du_i/dt = -a drho_Li/dt`` exactly.  Heat flux, with
``J_k / (Omega_k rho_k^2)`` in place of A, is antisymmetric in the pair;
Monaghan's viscosity uses the pair means ``(h_i + h_j)/2`` and ``(g_i + g_j)/2``.
With every h_i equal and every Omega_i = 1 the passes reduce to the fixed-h
ones of :mod:`vdwsph.backends.numpy_backend`, except that the energy of each
pair is split by particle (above) instead of in halves; both conserve
sum_i m_i (v_i^2/2 + u_i).

Scaled units: lengths 2.81 nm, masses 1.247e-23 kg, time 1 ns.  Every pass
takes the kernel (``kernel``, an id of :data:`vdwsph.kernels.KERNELS`; Lucy's
by default) with a per-particle support: W(r, h) = W(r/h, 1) / h^d.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vdwsph import kernels
from vdwsph.backends.numpy_backend import _minimum_image, _Pairs, _scatter

__all__ = [
    "Smoothing",
    "listed_pairs",
    "kernel_constant",
    "w_value",
    "w_grad_factor",
    "w_dh",
    "w_laplacian",
    "solve_smoothing",
    "long_derivatives",
    "gradients",
    "rates",
    "eta_for_neighbours",
]

Array = NDArray[np.float64]
SumsFunction = Callable[[Array, bool], tuple[Array, Array | None]]

_C = {1: 5.0 / 4.0, 2: 5.0 / np.pi, 3: 105.0 / (16.0 * np.pi)}


def kernel_constant(dim: int) -> float:
    """c_d of Lucy's kernel, C_d(h) = c_d / h^d."""
    if dim not in _C:
        raise ValueError(f"dimension must be 1, 2 or 3, got {dim}")
    return _C[dim]


def eta_for_neighbours(neighbours: float, dim: int) -> float:
    """eta giving ``neighbours`` particles inside the support: N = V_d eta^d (V_3 = 4 pi / 3)."""
    volume = {1: 2.0, 2: np.pi, 3: 4.0 * np.pi / 3.0}[dim]
    return float((neighbours / volume) ** (1.0 / dim))


# ------------------------------------------------------------ kernel, array h


def _hd(h: Array, dim: int) -> Array:
    return h * h * h if dim == 3 else h**dim


def w_value(r: Array, h: Array, dim: int, kernel: int = 0) -> Array:
    """W(r, h) for arrays r and h of one shape (1/length^d); ``kernel`` an id of
    :data:`vdwsph.kernels.KERNELS`: W(r, h) = W(r/h, 1) / h^d."""
    return kernels.value(r / h, 1.0, dim, kernel) / _hd(h, dim)


def w_grad_factor(r: Array, h: Array, dim: int, kernel: int = 0) -> Array:
    """F(r, h) = (dW/dr)/r = F(r/h, 1) / h^(d+2), so grad_i W = F dx_ij."""
    return kernels.grad_factor(r / h, 1.0, dim, kernel) / (_hd(h, dim) * h * h)


def w_dh(r: Array, h: Array, dim: int, kernel: int = 0) -> Array:
    """dW/dh = -(d W + r dW/dr)/h = -(d W + r^2 F)/h (any kernel of the form h^-d w(r/h))."""
    return _value_and_dh(r, h, dim, kernel)[1]


def _value_and_dh(r: Array, h: Array, dim: int, kernel: int = 0) -> tuple[Array, Array]:
    """W(r, h) and dW/dh together (the smoothing-length solve needs both)."""
    w = w_value(r, h, dim, kernel)
    return w, -(dim * w + r * r * w_grad_factor(r, h, dim, kernel)) / h


def w_laplacian(r: Array, h: Array, dim: int, kernel: int = 0) -> Array:
    """Laplacian of W in ``dim`` dimensions, finite at r = 0 (1/length^(d+2))."""
    return kernels.laplacian(r / h, 1.0, dim, kernel) / (_hd(h, dim) * h * h)


# ------------------------------------------------------------ pairs


def listed_pairs(x: Array, box: Array, periodic: NDArray[np.bool_],
                 offsets: NDArray[np.int64], nbrs: NDArray[np.int32]) -> _Pairs:
    """Listed pairs (i < j) of a CSR half list with their minimum-image separations."""
    return _Pairs.listed(np.ascontiguousarray(x, dtype=np.float64),
                         np.asarray(box, dtype=np.float64), np.asarray(periodic, dtype=bool),
                         offsets, nbrs)


def pairs_within(p: _Pairs, support: Array) -> _Pairs:
    """The pairs with r < max(support_i, support_j): those either particle's kernel reaches."""
    keep = p.r < np.maximum(support[p.i], support[p.j])
    return _Pairs(p.i[keep], p.j[keep], p.dx[keep], p.r[keep])


# ------------------------------------------------------------ smoothing length


@dataclass
class Smoothing:
    """A solved smoothing length per particle and what comes with it.

    ``h`` (length), ``rho`` (mass/length^d) the summation density with it,
    ``omega`` the grad-h factor (1 where clamped), ``clamped`` -1 at h_min, +1
    at h_max, 0 free; ``capped`` marks particles whose solution reached the
    largest support their neighbour list is valid for (below h_max): the
    list must be rebuilt with a larger radius for them.  ``iterations`` is
    the number of Newton-Raphson / bisection rounds taken.
    """

    h: Array
    rho: Array
    omega: Array
    clamped: NDArray[np.int8]
    capped: NDArray[np.bool_]
    iterations: int


def _sums(p: _Pairs, m: Array, h: Array, dim: int, derivative: bool = True, kernel: int = 0
          ) -> tuple[Array, Array | None]:
    """rho_i = sum_j m_j W(r_ij, h_i) and sum_j m_j dW(r_ij, h_i)/dh_i, self included."""
    n = m.shape[0]
    c = float(kernels.value(0.0, 1.0, dim, kernel))  # W(0, h) h^d
    hi, hj = h[p.i], h[p.j]
    if not derivative:
        rho = m * c / h**dim + _scatter(n, p, m[p.j] * w_value(p.r, hi, dim, kernel),
                                        m[p.i] * w_value(p.r, hj, dim, kernel))
        return rho, None
    wi, dwi = _value_and_dh(p.r, hi, dim, kernel)
    wj, dwj = _value_and_dh(p.r, hj, dim, kernel)
    mi, mj = m[p.i], m[p.j]
    both = _scatter(n, p, np.stack([mj * wi, mj * dwi], axis=1),
                    np.stack([mi * wj, mi * dwj], axis=1))
    rho = m * c / h**dim + both[:, 0]
    drho = -dim * m * c / h ** (dim + 1) + both[:, 1]
    return rho, drho


def solve_smoothing(
    p: _Pairs | None, m: Array, eta: float, dim: int, h_min: float, h_max: float | Array,
    guess: Array | None = None, cap: Array | None = None, tol: float = 1e-13,
    max_iter: int = 100, sums: SumsFunction | None = None, kernel: int = 0,
) -> Smoothing:
    """Solve h_i = eta (m_i / rho_i(h_i))^(1/d) for every particle, clamped to [h_min, h_max].

    Newton-Raphson on f(h) = rho_sum(h) - m (eta/h)^d, from ``guess`` (the
    previous step's h; the middle of the interval without one), inside a
    bracket [a, b] that every evaluation narrows (f(a) < 0 < f(b)).  A step
    that leaves the bracket (or a non-positive f') goes to the interval's end
    if the bracket still reaches it (to test for a clamp: f(h_min) >= 0 clamps
    at h_min, f(h_max) <= 0 at h_max), else bisects.  Converged when the
    Newton step is below ``tol`` h; the last kernel sums then belong to the
    final h, so a warm start costs about three passes.  ``p`` must hold every
    pair each particle's support can reach up to ``min(h_max, cap)``;
    ``cap`` (per particle) is the largest support the neighbour list is
    valid for.  All particles iterate together (vectorised).  ``sums(h,
    derivative)``, when given, computes the kernel sums instead of the NumPy
    pairs ``p`` (the compiled passes: :mod:`vdwsph.adaptive_passes`).
    """
    if sums is None:
        def sums(h: Array, derivative: bool = True) -> tuple[Array, Array | None]:
            return _sums(p, m, h, dim, derivative, kernel)

    n = m.shape[0]
    hi = np.broadcast_to(np.asarray(h_max, dtype=np.float64), (n,)).copy()
    limit = hi.copy()
    if cap is not None:
        hi = np.minimum(hi, cap)
    lo = np.full(n, float(h_min))
    if np.any(hi < lo):
        k = int(np.argmin(hi - lo))
        raise ValueError(f"particle {k}: the largest support its neighbour list allows, "
                         f"{hi[k]:.4g}, is below h_min = {h_min}")
    h = np.clip(guess, lo, hi) if guess is not None else 0.5 * (lo + hi)
    a, b = lo.copy(), hi.copy()
    a_seen = np.zeros(n, bool)  # whether f(a) < 0 was evaluated (else a is only h_min)
    b_seen = np.zeros(n, bool)
    clamped = np.zeros(n, np.int8)
    rho, drho = np.empty(n), np.empty(n)
    active = np.ones(n, bool)
    iterations = 0
    while active.any():
        if iterations == max_iter:
            k = int(np.flatnonzero(active)[0])
            raise RuntimeError(f"particle {k}: the smoothing length did not converge in "
                               f"{max_iter} iterations (h = {h[k]:.6g})")
        iterations += 1
        r, d = sums(h, True)
        rho[active], drho[active] = r[active], d[active]
        target = m * (eta / h) ** dim
        f = r - target
        fp = d + dim * target / h
        low = active & (h <= lo) & (f >= 0.0)
        high = active & (h >= hi) & (f <= 0.0)
        clamped[low], clamped[high] = -1, 1
        active &= ~(low | high)
        neg, pos = active & (f < 0.0), active & (f > 0.0)
        a[neg], a_seen[neg] = h[neg], True
        b[pos], b_seen[pos] = h[pos], True
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            step = np.where(fp > 0.0, f / fp, np.inf * np.sign(f))
        done = active & (np.abs(step) <= tol * h)
        new = h - step
        below, above = ~(new > a), ~(new < b)
        new = np.where(below & ~a_seen, lo, new)     # probe h_min: is it a clamp?
        new = np.where(above & ~b_seen, hi, new)     # probe the upper end likewise
        outside = (below & a_seen) | (above & b_seen)
        new = np.where(outside, 0.5 * (a + b), new)
        move = active & ~done
        h[move] = new[move]
        active &= ~done
    free = clamped == 0
    omega = np.where(free, 1.0 + h / (dim * rho) * drho, 1.0)
    capped = (clamped == 1) & (hi < limit * (1.0 - 1e-12))
    return Smoothing(h, rho, omega, clamped, capped, iterations)


# ------------------------------------------------------------ long-scale derivatives


def long_derivatives(p: _Pairs, m: Array, H: Array, dim: int, kernel: int = 0
                     ) -> tuple[Array, Array]:
    """grad rho_L (mass/length^(d+1)) and lap rho_L (mass/length^(d+2)), each with H_i.

        grad_i = sum_j m_j F(r_ij, H_i) dx_ij
        lap_i  = m_i lapW(0, H_i) + sum_j m_j lapW(r_ij, H_i)

    (particle j gathers with its own H_j; grad_j W_ji = -grad_i W_ij).
    """
    n = m.shape[0]
    Hi, Hj = H[p.i], H[p.j]
    gi = w_grad_factor(p.r, Hi, dim, kernel)[:, None] * p.dx
    gj = w_grad_factor(p.r, Hj, dim, kernel)[:, None] * p.dx
    grad = _scatter(n, p, m[p.j, None] * gi, -m[p.i, None] * gj)
    lap = m * w_laplacian(np.zeros(n), H, dim, kernel) + _scatter(
        n, p, m[p.j] * w_laplacian(p.r, Hi, dim, kernel),
        m[p.i] * w_laplacian(p.r, Hj, dim, kernel))
    return grad, lap


# ------------------------------------------------------------ gradients


def gradients(
    p: _Pairs, v: Array | None, m: Array, rho: Array, omega: Array, T: Array | None,
    h: Array, dim: int, velocity: bool, temperature: bool, kernel: int = 0,
) -> tuple[Array | None, Array | None]:
    """Velocity gradient (1/time) and temperature gradient, each particle with its own h.

        grad_v_i[a, b] = 1/(Omega_i rho_i) sum_j m_j g_i,a (v_j - v_i)_b
        grad_T_i[a]    = sum_j (m_j/rho_j) (T_j - T_i) g_i,a

    with g_i = F(r_ij, h_i) dx_ij (the trace of grad_v is then minus the
    exact drho_i/dt / rho_i of the grad-h density).
    """
    n = m.shape[0]
    grad_v = grad_T = None
    if not (velocity or temperature):
        return grad_v, grad_T
    gi = w_grad_factor(p.r, h[p.i], dim, kernel)[:, None] * p.dx
    gj = w_grad_factor(p.r, h[p.j], dim, kernel)[:, None] * p.dx
    if velocity:
        dv = (v[p.j] - v[p.i])[:, None, :]
        summed = _scatter(n, p, m[p.j, None, None] * gi[:, :, None] * dv,
                          m[p.i, None, None] * gj[:, :, None] * dv)
        grad_v = summed / (omega * rho)[:, None, None]
    if temperature:
        dT = (T[p.j] - T[p.i])[:, None]
        grad_T = _scatter(n, p, (m[p.j] / rho[p.j])[:, None] * dT * gi,
                          (m[p.i] / rho[p.i])[:, None] * dT * gj)
    return grad_v, grad_T


# ------------------------------------------------------------ rates


def _scale_terms(
    p: _Pairs, v: Array, m: Array, rho: Array, omega: Array, h: Array, dim: int,
    pressure: Array, tau: Array | None, root: Array | None,
    acc: Array, dudt: Array, kernel: int = 0,
) -> tuple[Array, Array]:
    """One scale's pressure pair terms (grad-h form) added to acc and dudt.

    ``tau`` (N, d, d) is a full tensor part, ``root`` (N, d) a rank-one one
    (tau = w w^T); at most one is given.  Returns (g_i, g_j) for reuse.
    """
    n = m.shape[0]
    gi = w_grad_factor(p.r, h[p.i], dim, kernel)[:, None] * p.dx
    gj = w_grad_factor(p.r, h[p.j], dim, kernel)[:, None] * p.dx
    scale = 1.0 / (omega * rho**2)
    A = pressure * scale
    fi = A[p.i, None] * gi   # particle i's own half
    fj = A[p.j, None] * gj   # particle j's own half
    if tau is not None:
        B = tau * scale[:, None, None]
        fi = fi + np.einsum("pab,pb->pa", B[p.i], gi)
        fj = fj + np.einsum("pab,pb->pa", B[p.j], gj)
    if root is not None:
        b = root / rho[:, None]
        bi, bj = b[p.i], b[p.j]
        fi = fi + (np.einsum("pa,pa->p", bi, gi) / omega[p.i])[:, None] * bi
        fj = fj + (np.einsum("pa,pa->p", bj, gj) / omega[p.j])[:, None] * bj
    f = fi + fj
    acc += _scatter(n, p, -m[p.j, None] * f, m[p.i, None] * f)
    vij = v[p.i] - v[p.j]
    dudt += _scatter(n, p, m[p.j] * np.einsum("pa,pa->p", vij, fi),
                     m[p.i] * np.einsum("pa,pa->p", vij, fj))
    return gi, gj


def rates(
    p: _Pairs, v: Array, m: Array, dim: int,
    rho: Array, omega: Array, h: Array, p_short: Array, tau_short: Array | None,
    rho_long: Array | None = None, omega_long: Array | None = None, H: Array | None = None,
    p_long: Array | None = None, tau_long_root: Array | None = None,
    heat_flux: Array | None = None, sound_speed: Array | None = None,
    av_alpha: float = 0.0, av_beta: float = 0.0, kernel: int = 0,
) -> tuple[Array, Array]:
    """Acceleration (length/time^2) and du/dt (energy/(mass time)), grad-h pair sums.

    The short scale (``rho``, ``omega``, ``h``) carries ``p_short``, the
    optional tensor ``tau_short`` (N, d, d), the heat flux ``heat_flux``
    (N, d) and Monaghan's viscosity; the long scale runs when ``p_long`` is
    given, with ``rho_long``, ``omega_long``, ``H`` and the optional rank-one
    tensor root ``tau_long_root`` (N, d).  ``p`` must hold every pair within
    max(H_i, H_j) (max(h_i, h_j) without the long scale).  ``kernel`` is an
    id of :data:`vdwsph.kernels.KERNELS`.  See the module docstring for the
    pair terms.
    """
    n = m.shape[0]
    acc = np.zeros((n, dim))
    dudt = np.zeros(n)
    short = pairs_within(p, h)
    gi, gj = _scale_terms(short, v, m, rho, omega, h, dim, p_short, tau_short, None, acc, dudt,
                          kernel)
    if heat_flux is not None:
        # (J_i.g_i / Omega_i + J_j.g_j / Omega_j) / (rho_i rho_j): the volume-weighted pair
        # form, whose error at a density step is J.grad(sum_j V_j W), not J.grad(rho)/rho^2
        jq = heat_flux / omega[:, None]
        s = (np.einsum("pa,pa->p", jq[short.i], gi) + np.einsum("pa,pa->p", jq[short.j], gj)
             ) / (rho[short.i] * rho[short.j])
        dudt -= np.bincount(short.i, m[short.j] * s, n)
        dudt += np.bincount(short.j, m[short.i] * s, n)
    if av_alpha > 0 or av_beta > 0:
        _monaghan(short, v, m, rho, h, sound_speed, av_alpha, av_beta, 0.5 * (gi + gj), acc, dudt)
    if p_long is not None:
        long = pairs_within(p, H)
        _scale_terms(long, v, m, rho_long, omega_long, H, dim, p_long, None, tau_long_root,
                     acc, dudt, kernel)
    return acc, dudt


def _monaghan(p: _Pairs, v: Array, m: Array, rho: Array, h: Array, c: Array | None,
              alpha: float, beta: float, g: Array, acc: Array, dudt: Array) -> None:
    """Monaghan's viscosity with the pair means of h and of the two kernel gradients."""
    n = m.shape[0]
    vij = v[p.i] - v[p.j]
    hbar = 0.5 * (h[p.i] + h[p.j])
    vdx = np.einsum("pa,pa->p", vij, p.dx)
    mu = np.where(vdx < 0.0, hbar * vdx / (p.r**2 + 0.01 * hbar * hbar), 0.0)
    pi = beta * mu**2
    if alpha > 0:
        pi -= alpha * 0.5 * (c[p.i] + c[p.j]) * mu
    pi /= 0.5 * (rho[p.i] + rho[p.j])
    f = pi[:, None] * g
    acc += _scatter(n, p, -m[p.j, None] * f, m[p.i, None] * f)
    e = 0.5 * np.einsum("pa,pa->p", vij, f)
    dudt += _scatter(n, p, m[p.j] * e, m[p.i] * e)


def minimum_image(dx: Array, box: Array, periodic: NDArray[np.bool_]) -> Array:
    """Minimum-image separations (in place), as the fixed-h reference does."""
    return _minimum_image(dx, box, periodic)
