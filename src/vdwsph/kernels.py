"""Lucy's quartic smoothing kernel in one, two and three dimensions (NumPy reference).

    W(r, h) = C_d (1 + 3q)(1 - q)^3,   q = r / h < 1,   else 0

with ``h`` the support radius (scaled length units) and the normalisation
C_1 = 5/(4h), C_2 = 5/(pi h^2), C_3 = 105/(16 pi h^3), so that W integrates to
one over its dimension.  W has units of 1/length^d.

Derivatives used by the pair loops:

    dW/dr         = -12 C_d q (1 - q)^2 / h
    d2W/dr2       = -12 C_d (1 - q)(1 - 3q) / h^2
    lap W (d dims) = d2W/dr2 + (d - 1)/r dW/dr
                  = -12 C_d (1 - q) [(1 - 3q) + (d - 1)(1 - q)] / h^2

The compiled backends implement the same formulas; this module is what they
are tested against.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "normalisation",
    "lucy",
    "lucy_dwdr",
    "lucy_d2wdr2",
    "lucy_laplacian",
]


def normalisation(h: float, dim: int) -> float:
    """The constant C_d of Lucy's kernel for support radius ``h`` (units 1/length^d)."""
    if h <= 0:
        raise ValueError(f"kernel support radius h must be positive, got {h}")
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
