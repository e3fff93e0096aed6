# cython: language_level=3
"""Per-particle equation-of-state update (Cython); reference: vdwsph.eos.update_numpy."""

from cython.parallel cimport prange
from libc.float cimport DBL_MAX
from libc.math cimport NAN, fabs, isfinite, sqrt

import numpy as np

from ._blocks cimport block_start, first_found, threads_for


cdef Py_ssize_t update_block(const double* rho, const double* rho_long, const double* u,
                             double a, double b, double k_b, double c_v, double* T,
                             double* p_rep, double* p_coh, double* c, Py_ssize_t lo,
                             Py_ssize_t hi) noexcept nogil:
    """:func:`update` over particles [lo, hi); the first bad one or -1."""
    cdef Py_ssize_t i, bad = -1
    cdef double gamma = 1.0 + k_b / c_v, free, t
    cdef int ok = 1
    # Every particle as if good, in loops without branches that vectorise
    # (few arrays each, so that the compiler's overlap checks stay few; a NaN
    # or inf fails the comparisons); the bad ones, if any, are found and
    # given NaN outputs afterwards.
    for i in range(lo, hi):
        T[i] = (u[i] + a * rho_long[i]) / c_v
        p_coh[i] = -a * rho_long[i] * rho_long[i]
    for i in range(lo, hi):
        free = 1.0 - rho[i] * b
        p_rep[i] = rho[i] * k_b * T[i] / free
        c[i] = sqrt(gamma * k_b * T[i]) / free
    for i in range(lo, hi):
        t = T[i]
        ok = ok & (1.0 - rho[i] * b > 0.0) & (t > 0.0) & (t <= DBL_MAX) & (fabs(rho[i]) <= DBL_MAX)
    if ok:
        return -1
    for i in range(lo, hi):
        t = T[i]
        if not (1.0 - rho[i] * b > 0.0 and t > 0.0 and isfinite(t) and isfinite(rho[i])):
            p_rep[i] = NAN
            c[i] = NAN
            if bad < 0:
                bad = i
    return bad


def update(const double[::1] rho, const double[::1] rho_long, const double[::1] u,
           double a, double b, double k_b, double c_v,
           double[::1] T, double[::1] p_rep, double[::1] p_coh, double[::1] c,
           int nthreads=1):
    """Fill T, p_rep, p_coh and c in place; return the first bad particle or -1.

    A particle is bad when rho b >= 1 (repulsion diverges), its temperature is
    not positive, or any input is not finite.  Bad particles get NaN outputs.
    Runs on ``nthreads`` threads for large systems (see _blocks.pxd).
    """
    cdef Py_ssize_t n = rho.shape[0], k
    cdef int nt = threads_for(n, nthreads)
    if n == 0:
        return -1
    if nt == 1:
        return update_block(&rho[0], &rho_long[0], &u[0], a, b, k_b, c_v, &T[0], &p_rep[0],
                            &p_coh[0], &c[0], 0, n)
    found_arr = np.empty(nt, dtype=np.intp)
    cdef Py_ssize_t[::1] found = found_arr
    for k in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        found[k] = update_block(&rho[0], &rho_long[0], &u[0], a, b, k_b, c_v, &T[0],
                                &p_rep[0], &p_coh[0], &c[0], block_start(n, nt, k),
                                block_start(n, nt, k + 1))
    return first_found(found)


def pressure_parts(const double[:, :, ::1] grad_v, const double[::1] p_rep,
                   const double[::1] p_coh, const double[::1] rho_long,
                   const double[:, ::1] grad_long, const double[::1] lap_long,
                   double eta, double eta_v, double M, bint shear, bint bulk, bint sg,
                   double[::1] p_short, double[:, :, ::1] tau_short, double[::1] p_long,
                   double[:, ::1] tau_long_root):
    """The pressures of vdwsph.eos.pressure_parts_numpy, filled in place.

    p_short = p_rep - eta_v div v (if bulk), tau_short = -2 eta (grad v)^os (if
    shear), p_long = p_coh - M (rho_L lap rho_L + |grad rho_L|^2 / 2) and
    tau_long_root = sqrt(M) grad rho_L (if sg).  Inputs and outputs of terms
    that are off are not touched (they may be None).
    """
    cdef Py_ssize_t n = p_rep.shape[0], dim, i, a, b
    cdef double div, mean, s, g2, root_m = sqrt(M), minus_2eta = -2.0 * eta
    cdef double g[9]
    if shear or bulk:
        dim = grad_v.shape[1]
    elif sg:
        dim = grad_long.shape[1]
    else:
        return
    with nogil:
        for i in range(n):
            if shear or bulk:
                # grad v of particle i in locals first: the stores to tau_short
                # could alias it, and reloading it costs more than the arithmetic.
                div = 0.0
                for a in range(dim):
                    for b in range(dim):
                        g[3 * a + b] = grad_v[i, a, b]
                    div = div + g[4 * a]
                if bulk:
                    p_short[i] = p_rep[i] - eta_v * div
                if shear:
                    mean = div / dim
                    for a in range(dim):
                        for b in range(dim):
                            s = 0.5 * (g[3 * a + b] + g[3 * b + a])
                            if a == b:
                                s = s - mean
                            tau_short[i, a, b] = minus_2eta * s
            if sg:
                g2 = 0.0
                for a in range(dim):
                    g2 = g2 + grad_long[i, a] * grad_long[i, a]
                p_long[i] = p_coh[i] - M * (rho_long[i] * lap_long[i] + 0.5 * g2)
                for a in range(dim):
                    tau_long_root[i, a] = root_m * grad_long[i, a]
