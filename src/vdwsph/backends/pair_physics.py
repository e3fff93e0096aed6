"""What one pair contributes, in NumPy: each pair formula of the engine, once.

Pure functions on arrays of pairs (index arrays ``i``, ``j`` with the
minimum-image separations ``dx = x_i - x_j`` and distances ``r``), with no
loop machinery: :class:`vdwsph.backends.numpy_backend.NumpyBackend` gathers
the pairs and scatters what these return, and :mod:`vdwsph.stress` builds the
pair forces of the virial from the same functions.  The compiled languages
keep the same formulas once each: ``fortran/pair_physics.f90`` (pure
elemental procedures) and ``src/vdwsph/_pair_physics.pxd`` (``cdef inline``).

Per pair, with g = F(r, h) dx = grad_i W(r_ij, h) and v_ij = v_i - v_j:

- density terms: m_j W(r, h); the long density's gradient m_j F(r, H) dx and
  Laplacian m_j lapW(r, H) (:func:`density_term`, :func:`gradient_term`,
  :func:`laplacian_term`);
- pressure force (repulsion, cohesion, viscosity, square gradient):
  (p_i/rho_i^2 + p_j/rho_j^2) g + (tau_i/rho_i^2 + tau_j/rho_j^2).g
  (:func:`pressure_force`); the long tensor part tau = w w^T from its root w,
  (w_i (w_i.g))/rho_i^2 + (w_j (w_j.g))/rho_j^2 (:func:`root_tensor_force`);
- Monaghan's viscous pressure Pi_ij (:func:`monaghan`), which adds Pi g;
- the short-scale pair force of the rate pass, the pressure force and every
  term of the coefficient block that is on (:func:`short_pair_force`: a new
  pair term with a coefficient adds its formula here and in the compiled
  languages' ``short_factor``, and its coefficient in :mod:`vdwsph.terms`);
- work: e = v_ij.f / 2 for each particle of the pair (:func:`pair_work`);
- heat conduction: s = (J_i/rho_i^2 + J_j/rho_j^2).g (:func:`heat`);
- particle shifting (:mod:`vdwsph.shifting`): 2 F / (rho_i + rho_j), which
  times -A h^2 m_j dx is what j adds to i's raw shift (:func:`shift_factor`).

Scaled units throughout (docs/engine.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vdwsph import kernels
from vdwsph.terms import PAIR_SLOTS

__all__ = [
    "grad_factor",
    "density_term",
    "gradient_term",
    "laplacian_term",
    "velocity_gradient_term",
    "temperature_gradient_term",
    "pressure_force",
    "root_tensor_force",
    "monaghan",
    "short_pair_force",
    "pair_work",
    "heat",
    "shift_factor",
]

Array = NDArray[np.float64]
Index = NDArray[np.int64]


def grad_factor(r: ArrayLike, h: float, dim: int, kernel: int = 0) -> Array:
    """F(r, h) = (dW/dr) / r, finite at r = 0 and 0 for r >= h: grad_i W(r_ij, h) = F dx_ij.

    For Lucy's kernel (id 0) F = -12 C_d (1 - q)^2 / h^2 with q = r / h.
    """
    return kernels.grad_factor(r, h, dim, kernel)


def density_term(r: ArrayLike, h: float, dim: int, kernel: int = 0) -> Array:
    """W(r, h): a pair adds m_j W to rho_i and m_i W to rho_j (the self term is W(0, h))."""
    return kernels.value(r, h, dim, kernel)


def gradient_term(r: Array, dx: Array, H: float, dim: int, kernel: int = 0) -> Array:
    """grad_i W(r_ij, H) = F(r, H) dx per pair, (P, d): m_j of it to i, -m_i of it to j."""
    return grad_factor(r, H, dim, kernel)[:, None] * dx


def laplacian_term(r: ArrayLike, H: float, dim: int, kernel: int = 0) -> Array:
    """lapW(r, H): a pair adds m_j lapW to i's Laplacian and m_i lapW to j's."""
    return kernels.laplacian(r, H, dim, kernel)


def velocity_gradient_term(g: Array, v_j_minus_i: Array) -> Array:
    """g_a (v_j - v_i)_b per pair, (P, d, d); even under i <-> j (m_j to i, m_i to j)."""
    return g[:, :, None] * v_j_minus_i[:, None, :]


def temperature_gradient_term(g: Array, t_j_minus_i: Array) -> Array:
    """(T_j - T_i) g per pair, (P, d); even under i <-> j ((m/rho)_j to i, (m/rho)_i to j)."""
    return t_j_minus_i[:, None] * g


def pressure_force(i: Index, j: Index, g: Array, rho: Array, pressure: Array,
                   tau: Array | None = None) -> Array:
    """(p_i/rho_i^2 + p_j/rho_j^2) g + (tau_i/rho_i^2 + tau_j/rho_j^2).g per pair, (P, d).

    ``pressure`` (N,) is the scalar part, ``tau`` (N, d, d) the optional tensor
    part of each particle's pressure; acc_i -= m_j f, acc_j += m_i f.
    """
    a = pressure / rho**2
    f = (a[i] + a[j])[:, None] * g
    if tau is not None:
        b = tau / (rho**2)[:, None, None]
        f += np.einsum("pab,pb->pa", b[i] + b[j], g)
    return f


def root_tensor_force(i: Index, j: Index, g: Array, rho: Array, root: Array) -> Array:
    """(tau_i/rho_i^2 + tau_j/rho_j^2).g per pair for a rank-one tau = w w^T, from w (N, d).

    The square-gradient tensor M grad rho_L grad rho_L is such a tensor, with
    w = sqrt(M) grad rho_L: w (w.g) costs 2d products where the tensor costs d^2.
    """
    b = root / rho[:, None]  # tau / rho^2 = (w / rho)(w / rho)^T
    bi, bj = b[i], b[j]
    return (bi * np.einsum("pa,pa->p", bi, g)[:, None]
            + bj * np.einsum("pa,pa->p", bj, g)[:, None])


def monaghan(i: Index, j: Index, dx: Array, r: Array, vij: Array, h: float, rho: Array,
             sound_speed: Array | None, alpha: float, beta: float) -> Array:
    """Monaghan's viscous pressure Pi_ij per pair (zero for receding pairs); it adds Pi g.

    Pi = (-alpha cbar mu + beta mu^2) / rhobar with mu = h v_ij.dx / (r^2 + 0.01 h^2)
    for v_ij.dx < 0, the mean signal speed cbar and the mean density rhobar.
    """
    vdx = np.einsum("pa,pa->p", vij, dx)
    mu = np.where(vdx < 0.0, h * vdx / (r**2 + 0.01 * h * h), 0.0)
    pi = beta * mu**2
    if alpha > 0:
        pi -= alpha * 0.5 * (sound_speed[i] + sound_speed[j]) * mu
    return pi / (0.5 * (rho[i] + rho[j]))


def short_pair_force(i: Index, j: Index, dx: Array, r: Array, g: Array, vij: Array, h: float,
                     rho: Array, p_short: Array, tau_short: Array | None,
                     sound_speed: Array | None, coefficients: Array) -> Array:
    """The short-scale pair force f per pair, (P, d): acc_i -= m_j f, acc_j += m_i f.

    The pressure force (:func:`pressure_force`) and the pair terms of the
    coefficient block ``coefficients`` (:data:`vdwsph.terms.PAIR_SLOTS`)
    that are on: Monaghan's Pi g when av_alpha or av_beta > 0.
    """
    f = pressure_force(i, j, g, rho, p_short, tau_short)
    alpha = coefficients[PAIR_SLOTS["av_alpha"]]
    beta = coefficients[PAIR_SLOTS["av_beta"]]
    if alpha > 0 or beta > 0:
        f += monaghan(i, j, dx, r, vij, h, rho, sound_speed, alpha, beta)[:, None] * g
    return f


def pair_work(vij: Array, f: Array) -> Array:
    """e = v_ij.f / 2 per pair: dudt_i += m_j e, dudt_j += m_i e."""
    return 0.5 * np.einsum("pa,pa->p", vij, f)


def heat(i: Index, j: Index, g: Array, rho: Array, heat_flux: Array) -> Array:
    """s = (J_i/rho_i^2 + J_j/rho_j^2).g per pair: dudt_i -= m_j s, dudt_j += m_i s."""
    jq = heat_flux / rho[:, None] ** 2
    return np.einsum("pa,pa->p", jq[i] + jq[j], g)


def shift_factor(rho_i: Array, rho_j: Array, F: Array) -> Array:
    """2 F / (rho_i + rho_j) per pair: the raw shift s_i gets -A h^2 m_j of it times dx_ij,
    s_j gets +A h^2 m_i of it times dx_ij (particle shifting, :mod:`vdwsph.shifting`)."""
    return 2.0 / (rho_i + rho_j) * F
