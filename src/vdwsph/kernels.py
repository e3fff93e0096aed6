"""Smoothing kernels in one, two and three dimensions (NumPy reference).

Every kernel has compact support ``h`` (q = r / h < 1, zero beyond) and is
normalised to integrate to one over its dimension; W has units 1/length^d.
The choice is the scene key ``numerics.kernel``:

========== =============================================== =========================
name       W(r, h) / C_d                                   C_1, C_2, C_3 (times h^d)
========== =============================================== =========================
lucy       (1 + 3q)(1 - q)^3                               5/4, 5/pi, 105/(16 pi)
wendland_c2 (1 - q)^4 (1 + 4q)                             3/2, 7/pi, 21/(2 pi)
wendland_c4 (1 - q)^6 (1 + 6q + 35 q^2 / 3)                27/16, 9/pi, 495/(32 pi)
wendland_c6 (1 - q)^8 (1 + 8q + 25 q^2 + 32 q^3)           15/8, 78/(7 pi), 1365/(64 pi)
========== =============================================== =========================

Lucy's quartic is the paper's (and the default).  The Wendland functions
(Wendland 1995; Dehnen & Aly 2012, MNRAS 425, 1068) are the three-dimensional
ones psi_{3,k}; they are positive definite in 1, 2 and 3 dimensions, so their
Fourier transforms are non-negative and they have no pairing instability.
Lucy's kernel (Wendland's psi_{1,2}) is positive definite in 1D only.  In 1D
the 3D functions are used as well (normalised there), not the 1D Wendland
family.  :func:`fourier_transform` gives the transform hat W(k) (dimensionless,
1 at k = 0) of any of them.

Derivatives, all of the form used by the pair loops (q < 1, zero beyond):

    F(r, h)  = (dW/dr) / r = (C_d / h^2) a (1 - q)^k P_F(q)       (grad_i W_ij = F dx_ij)
    d2W/dr2  = (C_d / h^2) a (1 - q)^(k-1) P_2(q)
    lap W    = d2W/dr2 + (d - 1) F
             = (C_d / h^2) a (1 - q)^(k-1) [P_2(q) + (d - 1)(1 - q) P_F(q)]

========== ====== === ============== ==============================
name       a      k   P_F            P_2
========== ====== === ============== ==============================
lucy       -12    2   1              1 - 3q
wendland_c2 -20   3   1              1 - 4q
wendland_c4 -56/3 5   1 + 5q         1 + 4q - 35 q^2
wendland_c6 -22   7   1 + 7q + 16q^2 1 + 6q - 15 q^2 - 160 q^3
========== ====== === ============== ==============================

F and lap W are finite at r = 0: F(0) = a C_d / h^2 and lap W(0) = d F(0).
The compiled backends implement the same formulas and take the kernel as its
index in :data:`KERNELS` (:func:`kernel_id`); this module is what they are
tested against.  The functions ``lucy*`` are the Lucy kernel's own, kept for
callers that need no choice.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "KERNELS",
    "kernel_id",
    "kernel_name",
    "normalisation",
    "value",
    "dwdr",
    "grad_factor",
    "d2wdr2",
    "laplacian",
    "second_moment",
    "width_ratio",
    "fourier_transform",
    "lucy",
    "lucy_dwdr",
    "lucy_d2wdr2",
    "lucy_laplacian",
]


KERNELS: tuple[str, ...] = ("lucy", "wendland_c2", "wendland_c4", "wendland_c6")
"""Kernel names; a kernel's index here is its id in the compiled backends."""

Kernel = str | int

# Per kernel: C_d h^d for d = 1, 2, 3; and a, k of F = (C/h^2) a (1 - q)^k P_F(q).
_NORMS = {
    1: (1.5, 7.0 / np.pi, 21.0 / (2.0 * np.pi)),
    2: (27.0 / 16.0, 9.0 / np.pi, 495.0 / (32.0 * np.pi)),
    3: (15.0 / 8.0, 78.0 / (7.0 * np.pi), 1365.0 / (64.0 * np.pi)),
}
_A = {0: -12.0, 1: -20.0, 2: -56.0 / 3.0, 3: -22.0}
_K = {0: 2, 1: 3, 2: 5, 3: 7}


def kernel_id(kernel: Kernel) -> int:
    """The index of ``kernel`` (a name of :data:`KERNELS` or an index) in :data:`KERNELS`."""
    if isinstance(kernel, bool):
        raise ValueError(f"unknown kernel {kernel!r}; expected one of {', '.join(KERNELS)}")
    if isinstance(kernel, int | np.integer):
        if 0 <= int(kernel) < len(KERNELS):
            return int(kernel)
        raise ValueError(f"kernel id must be 0 to {len(KERNELS) - 1}, got {kernel}")
    if isinstance(kernel, str) and kernel in KERNELS:
        return KERNELS.index(kernel)
    raise ValueError(f"unknown kernel {kernel!r}; expected one of {', '.join(KERNELS)}")


def kernel_name(kernel: Kernel) -> str:
    """The name of ``kernel`` (a name or an id)."""
    return KERNELS[kernel_id(kernel)]


def normalisation(h: float, dim: int, kernel: Kernel = "lucy") -> float:
    """The constant C_d of ``kernel`` for support radius ``h`` (units 1/length^d)."""
    if h <= 0:
        raise ValueError(f"kernel support radius h must be positive, got {h}")
    kid = kernel_id(kernel)
    if kid != 0:
        if dim not in (1, 2, 3):
            raise ValueError(f"dimension must be 1, 2 or 3, got {dim}")
        return _NORMS[kid][dim - 1] / h**dim
    if dim == 1:
        return 5.0 / (4.0 * h)
    if dim == 2:
        return 5.0 / (np.pi * h**2)
    if dim == 3:
        return 105.0 / (16.0 * np.pi * h**3)
    raise ValueError(f"dimension must be 1, 2 or 3, got {dim}")


def _q(r: ArrayLike, h: float) -> NDArray[np.float64]:
    q = np.asarray(r, dtype=np.float64) / h
    if np.any(q < 0):
        raise ValueError("kernel distances must be non-negative")
    return q


def lucy(r: ArrayLike, h: float, dim: int) -> NDArray[np.float64]:
    """Kernel value W(r, h) for separations ``r`` >= 0."""
    c = normalisation(h, dim)
    q = _q(r, h)
    return np.where(q < 1.0, c * (1.0 + 3.0 * q) * (1.0 - q) ** 3, 0.0)


def lucy_dwdr(r: ArrayLike, h: float, dim: int) -> NDArray[np.float64]:
    """Radial derivative dW/dr (units 1/length^(d+1)); zero at r = 0 and r >= h."""
    c = normalisation(h, dim)
    q = _q(r, h)
    return np.where(q < 1.0, -12.0 * c * q * (1.0 - q) ** 2 / h, 0.0)


def lucy_d2wdr2(r: ArrayLike, h: float, dim: int) -> NDArray[np.float64]:
    """Second radial derivative d2W/dr2 (units 1/length^(d+2))."""
    c = normalisation(h, dim)
    q = _q(r, h)
    return np.where(q < 1.0, -12.0 * c * (1.0 - q) * (1.0 - 3.0 * q) / h**2, 0.0)


def lucy_laplacian(r: ArrayLike, h: float, dim: int) -> NDArray[np.float64]:
    """Laplacian of W in ``dim`` dimensions, finite at r = 0 (units 1/length^(d+2))."""
    c = normalisation(h, dim)
    q = _q(r, h)
    bracket = (1.0 - 3.0 * q) + (dim - 1) * (1.0 - q)
    return np.where(q < 1.0, -12.0 * c * (1.0 - q) * bracket / h**2, 0.0)


# ---------------------------------------------------------------- any kernel


def _poly_f(kid: int, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """P_F(q) of the module docstring."""
    if kid == 2:
        return 1.0 + 5.0 * q
    if kid == 3:
        return 1.0 + q * (7.0 + 16.0 * q)
    return np.ones_like(q)


def _poly_2(kid: int, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """P_2(q) of the module docstring."""
    if kid == 0:
        return 1.0 - 3.0 * q
    if kid == 1:
        return 1.0 - 4.0 * q
    if kid == 2:
        return 1.0 + q * (4.0 - 35.0 * q)
    return 1.0 + q * (6.0 - q * (15.0 + 160.0 * q))


def value(r: ArrayLike, h: float, dim: int, kernel: Kernel = "lucy") -> NDArray[np.float64]:
    """Kernel value W(r, h) (1/length^d) for separations ``r`` >= 0."""
    kid = kernel_id(kernel)
    if kid == 0:
        return lucy(r, h, dim)
    c = normalisation(h, dim, kid)
    q = _q(r, h)
    omq = np.clip(1.0 - q, 0.0, None)
    if kid == 1:
        shape = omq**4 * (1.0 + 4.0 * q)
    elif kid == 2:
        shape = omq**6 * (1.0 + q * (6.0 + q * (35.0 / 3.0)))
    else:
        shape = omq**8 * (1.0 + q * (8.0 + q * (25.0 + 32.0 * q)))
    return np.where(q < 1.0, c * shape, 0.0)


def grad_factor(r: ArrayLike, h: float, dim: int, kernel: Kernel = "lucy") -> NDArray[np.float64]:
    """F(r, h) = (dW/dr) / r (1/length^(d+2)), finite at r = 0, zero for q >= 1.

    ``grad_i W(r_ij, h) = F(r_ij, h) dx_ij`` then needs no division by r.
    """
    kid = kernel_id(kernel)
    c = normalisation(h, dim, kid)
    q = _q(r, h)
    if kid == 0:
        return np.where(q < 1.0, -12.0 * c * (1.0 - q) ** 2 / h**2, 0.0)
    omq = np.clip(1.0 - q, 0.0, None)
    return np.where(q < 1.0, _A[kid] * c / h**2 * omq ** _K[kid] * _poly_f(kid, q), 0.0)


def dwdr(r: ArrayLike, h: float, dim: int, kernel: Kernel = "lucy") -> NDArray[np.float64]:
    """Radial derivative dW/dr (units 1/length^(d+1)); zero at r = 0 and r >= h."""
    kid = kernel_id(kernel)
    if kid == 0:
        return lucy_dwdr(r, h, dim)
    return np.asarray(r, dtype=np.float64) * grad_factor(r, h, dim, kid)


def d2wdr2(r: ArrayLike, h: float, dim: int, kernel: Kernel = "lucy") -> NDArray[np.float64]:
    """Second radial derivative d2W/dr2 (units 1/length^(d+2))."""
    kid = kernel_id(kernel)
    if kid == 0:
        return lucy_d2wdr2(r, h, dim)
    c = normalisation(h, dim, kid)
    q = _q(r, h)
    omq = np.clip(1.0 - q, 0.0, None)
    return np.where(q < 1.0, _A[kid] * c / h**2 * omq ** (_K[kid] - 1) * _poly_2(kid, q), 0.0)


def laplacian(r: ArrayLike, h: float, dim: int, kernel: Kernel = "lucy") -> NDArray[np.float64]:
    """Laplacian of W in ``dim`` dimensions, finite at r = 0 (units 1/length^(d+2))."""
    kid = kernel_id(kernel)
    if kid == 0:
        return lucy_laplacian(r, h, dim)
    c = normalisation(h, dim, kid)
    q = _q(r, h)
    omq = np.clip(1.0 - q, 0.0, None)
    bracket = _poly_2(kid, q) + (dim - 1) * omq * _poly_f(kid, q)
    return np.where(q < 1.0, _A[kid] * c / h**2 * omq ** (_K[kid] - 1) * bracket, 0.0)


def second_moment(h: float, dim: int, kernel: Kernel = "lucy") -> float:
    """<r^2> = int r^2 W(r, h) d^d r (length^2), by Gauss-Legendre quadrature (exact here).

    In 3D: h^2/4 (Lucy), h^2/5 (C2), 2 h^2/13 (C4), h^2/8 (C6).
    """
    t, w = np.polynomial.legendre.leggauss(24)
    r = 0.5 * h * (t + 1.0)
    shell = {1: 2.0 * np.ones_like(r), 2: 2.0 * np.pi * r, 3: 4.0 * np.pi * r * r}[dim]
    return float(np.sum(0.5 * h * w * r * r * shell * value(r, h, dim, kernel)))


@functools.cache
def _gauss_legendre(nodes: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.polynomial.legendre.leggauss(nodes)


def fourier_transform(k: ArrayLike, h: float, dim: int, kernel: Kernel = "lucy",
                      nodes: int = 512) -> NDArray[np.float64] | float:
    """Fourier transform hat W(k) = int W(|r|, h) exp(-i k.r) d^d r of ``kernel``.

    ``k`` is a wavenumber |k| (1/length, any shape); the transform is
    dimensionless, 1 at k = 0, with 1 - hat W = k^2 <r^2> / (2 d) + O(k^4)
    (:func:`second_moment`).  It is radial: 2 int W cos(k r) dr in 1D,
    2 pi int r W J0(k r) dr in 2D, 4 pi int r^2 W sin(k r)/(k r) dr in 3D, by
    Gauss-Legendre quadrature with ``nodes`` nodes over the support (the
    integrands are smooth there: exact to round-off for k h up to a few
    hundred).  It is also the transform of the kernel projected on one axis,
    which planar problems use.  A float for a scalar ``k``, else an array of
    its shape.
    """
    kk = np.asarray(k, dtype=np.float64).ravel()
    t, w = _gauss_legendre(nodes)
    r = 0.5 * h * (t + 1)
    w = 0.5 * h * w * value(r, h, dim, kernel)
    kr = kk[:, None] * r[None, :]
    if dim == 1:
        radial = 2.0 * np.cos(kr)
    elif dim == 2:
        from scipy.special import j0

        radial = 2 * np.pi * r * j0(kr)
    elif dim == 3:
        radial = 4 * np.pi * r * r * np.sinc(kr / np.pi)
    else:
        raise ValueError(f"dimension must be 1, 2 or 3, got {dim}")
    out = (radial * w).sum(axis=1).reshape(np.shape(k))
    return float(out) if out.ndim == 0 else out


@functools.cache  # the time-step limits ask for it at every evaluation
def width_ratio(kernel: Kernel, dim: int) -> float:
    """sqrt(<r^2>_kernel / <r^2>_Lucy) at the same support: the kernel's resolution length
    relative to Lucy's (exactly 1 for Lucy; 0.894, 0.784, 0.707 for C2, C4, C6 in 3D).

    The stability limits of :meth:`vdwsph.model.Model.stable_time_step` scale h by it.
    """
    if kernel_id(kernel) == 0:
        return 1.0
    return float(np.sqrt(second_moment(1.0, dim, kernel) / second_moment(1.0, dim, "lucy")))
