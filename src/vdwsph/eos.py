"""Per-particle equation-of-state update: temperature, pressures, signal speed.

For every particle, from its short density rho, long density rho_L and
specific internal energy u (scaled units):

    T     = (u + a rho_L) / c_v
    p_rep = rho k_b T / (1 - rho b)          repulsive (short-range) pressure
    p_coh = -a rho_L^2                       cohesive (long-range) pressure
    c     = sqrt(gamma k_b T) / (1 - rho b), gamma = 1 + k_b / c_v

``c`` is the adiabatic sound speed of the repulsive part alone.  The full
van der Waals sound speed, c^2 = gamma k_b T/(1 - rho b)^2 - 2 a rho, is
imaginary inside the spinodal; ``c`` bounds it from above, is real
everywhere, and is the speed the short-range force actually propagates, so
it is the safe choice for artificial viscosity and time-step limits.

``update`` runs the Cython loop; ``update_numpy`` is its reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vdwsph import _eos

__all__ = ["EOSState", "update", "update_numpy"]

Array = NDArray[np.float64]


@dataclass
class EOSState:
    """Per-particle EOS outputs, shape (N,) each; ``bad`` is the first bad particle or -1."""

    temperature: Array
    p_rep: Array
    p_coh: Array
    sound_speed: Array
    bad: int


def _empty(n: int) -> EOSState:
    return EOSState(np.empty(n), np.empty(n), np.empty(n), np.empty(n), -1)


def update_numpy(
    rho: Array, rho_long: Array, u: Array, a: float, b: float, k_b: float, c_v: float
) -> EOSState:
    """NumPy reference of :func:`update`."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (u + a * rho_long) / c_v
        free = 1.0 - rho * b
        ok = (free > 0) & (t > 0) & np.isfinite(t) & np.isfinite(rho)
        p_rep = np.where(ok, rho * k_b * t / free, np.nan)
        c = np.where(ok, np.sqrt(np.where(ok, (1.0 + k_b / c_v) * k_b * t, 0.0)) / free, np.nan)
    bad = -1 if ok.all() else int(np.argmin(ok))
    return EOSState(t, p_rep, -a * rho_long**2, c, bad)


def update(
    rho: Array,
    rho_long: Array,
    u: Array,
    a: float,
    b: float,
    k_b: float,
    c_v: float,
    out: EOSState | None = None,
) -> EOSState:
    """Per-particle EOS update in Cython, reusing ``out``'s arrays when given."""
    if out is None or out.temperature.shape[0] != rho.shape[0]:
        out = _empty(rho.shape[0])
    out.bad = _eos.update(
        rho, rho_long, u, a, b, k_b, c_v, out.temperature, out.p_rep, out.p_coh, out.sound_speed
    )
    return out
