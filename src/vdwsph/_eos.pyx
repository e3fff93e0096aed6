# cython: language_level=3
"""Per-particle equation-of-state update (Cython); reference: vdwsph.eos.update_numpy."""

from libc.math cimport NAN, isfinite, sqrt


def update(const double[::1] rho, const double[::1] rho_long, const double[::1] u,
           double a, double b, double k_b, double c_v,
           double[::1] T, double[::1] p_rep, double[::1] p_coh, double[::1] c):
    """Fill T, p_rep, p_coh and c in place; return the first bad particle or -1.

    A particle is bad when rho b >= 1 (repulsion diverges), its temperature is
    not positive, or any input is not finite.  Bad particles get NaN outputs.
    """
    cdef Py_ssize_t n = rho.shape[0], i, bad = -1
    cdef double gamma = 1.0 + k_b / c_v, free, t
    with nogil:
        for i in range(n):
            free = 1.0 - rho[i] * b
            t = (u[i] + a * rho_long[i]) / c_v
            T[i] = t
            p_coh[i] = -a * rho_long[i] * rho_long[i]
            if free > 0.0 and t > 0.0 and isfinite(t) and isfinite(rho[i]):
                p_rep[i] = rho[i] * k_b * t / free
                c[i] = sqrt(gamma * k_b * t) / free
            else:
                p_rep[i] = NAN
                c[i] = NAN
                if bad < 0:
                    bad = i
    return bad
