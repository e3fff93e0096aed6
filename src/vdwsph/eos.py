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
``pressure_parts`` (reference ``pressure_parts_numpy``) adds the viscous and
square-gradient parts of the pressures from the gradients.  A model calls
them through its backend (``backend.eos``, ``backend.pressure_parts``): the
NumPy backend runs the references, which import no compiled module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["EOSState", "update", "update_numpy", "pressure_parts", "pressure_parts_numpy"]

Array = NDArray[np.float64]


@dataclass
class EOSState:
    """Per-particle EOS outputs, shape (N,) each; ``bad`` is the first bad particle or -1."""

    temperature: Array
    p_rep: Array
    p_coh: Array
    sound_speed: Array
    bad: int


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
    threads: int = 1,
) -> EOSState:
    """Per-particle EOS update in Cython on ``threads`` threads, into new arrays."""
    from vdwsph import _eos

    n = rho.shape[0]
    out = EOSState(np.empty(n), np.empty(n), np.empty(n), np.empty(n), -1)
    out.bad = _eos.update(
        rho, rho_long, u, a, b, k_b, c_v, out.temperature, out.p_rep, out.p_coh, out.sound_speed,
        threads,
    )
    return out


Parts = tuple[Array, Array | None, Array | None, Array | None]


def pressure_parts_numpy(
    p_rep: Array, p_coh: Array | None, rho_long: Array, grad_v: Array | None,
    grad_long: Array | None, lap_long: Array | None,
    eta: float, eta_v: float, M: float, long_range: bool,
) -> Parts:
    """Scalar and tensor parts of both pressures (energy/length^d), NumPy reference.

    Returns ``(p_short, tau_short, p_long, tau_long_root)``:

        p_short = p_rep - eta_v div v                       (p_rep itself if eta_v = 0)
        tau_short = -2 eta (grad v)^os, the symmetric traceless part   (None if eta = 0)
        p_long = p_coh - M (rho_L lap rho_L + |grad rho_L|^2 / 2)
                                                  (p_coh itself if M = 0; None if not long_range)
        tau_long_root = sqrt(M) grad rho_L, so that tau_L = M grad rho_L grad rho_L
                                                  is its outer product (None if M = 0)

    ``grad_v`` (N, d, d) is needed when eta or eta_v != 0, ``grad_long`` and
    ``lap_long`` when M != 0.
    """
    p_short, tau_short = p_rep, None
    if grad_v is not None and (eta != 0 or eta_v != 0):
        dim = grad_v.shape[1]
        div_v = np.trace(grad_v, axis1=1, axis2=2)
        if eta_v != 0:
            p_short = p_rep - eta_v * div_v
        if eta != 0:
            sym = 0.5 * (grad_v + grad_v.transpose(0, 2, 1))
            sym[:, range(dim), range(dim)] -= div_v[:, None] / dim
            tau_short = -2.0 * eta * sym
    p_long, tau_long_root = None, None
    if long_range:
        p_long = p_coh
        if M != 0:
            g2 = np.einsum("ij,ij->i", grad_long, grad_long)
            p_long = p_coh - M * (rho_long * lap_long + 0.5 * g2)
            tau_long_root = np.sqrt(M) * grad_long
    return p_short, tau_short, p_long, tau_long_root


def pressure_parts(
    p_rep: Array, p_coh: Array | None, rho_long: Array, grad_v: Array | None,
    grad_long: Array | None, lap_long: Array | None,
    eta: float, eta_v: float, M: float, long_range: bool,
) -> Parts:
    """:func:`pressure_parts_numpy` in one Cython loop (arguments and results the same)."""
    from vdwsph import _eos

    n = p_rep.shape[0]
    shear = grad_v is not None and eta != 0
    bulk = grad_v is not None and eta_v != 0
    sg = long_range and M != 0
    p_short = np.empty(n) if bulk else p_rep
    tau_short = np.empty_like(grad_v) if shear else None
    p_long = (np.empty(n) if sg else p_coh) if long_range else None
    tau_long_root = np.empty_like(grad_long) if sg else None
    _eos.pressure_parts(
        grad_v, p_rep, p_coh, rho_long, grad_long if sg else None, lap_long if sg else None,
        eta, eta_v, M, shear, bulk, sg, p_short if bulk else None, tau_short,
        p_long if sg else None, tau_long_root,
    )
    return p_short, tau_short, p_long, tau_long_root
