# cython: language_level=3
"""The kicks and drift of the kick-drift-kick step, one pass each (Cython).

Reference: the NumPy expressions in vdwsph.integrate.KickDriftKick, which
these follow operation for operation (v + (dt/2) a, then x + dt v).
"""


def kick_drift(const double[:, ::1] x, const double[:, ::1] v, const double[::1] u,
               const double[:, ::1] acc, const double[::1] dudt, double dt,
               double[:, ::1] x_out, double[:, ::1] v_out, double[::1] u_out):
    """v_out = v + dt/2 acc, x_out = x + dt v_out, u_out = u + dt/2 dudt.

    x, v, acc: (N, d); u, dudt: (N,).  Scaled units (length, time).
    """
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], i, c
    cdef double half = 0.5 * dt, vh
    with nogil:
        for i in range(n):
            for c in range(dim):
                vh = v[i, c] + half * acc[i, c]
                v_out[i, c] = vh
                x_out[i, c] = x[i, c] + dt * vh
            u_out[i] = u[i] + half * dudt[i]


def kick(const double[:, ::1] v, const double[::1] u, const double[:, ::1] acc,
         const double[::1] dudt, double half, double[:, ::1] v_out, double[::1] u_out):
    """v_out = v + half acc, u_out = u + half dudt (half: half the time step)."""
    cdef Py_ssize_t n = v.shape[0], dim = v.shape[1], i, c
    with nogil:
        for i in range(n):
            for c in range(dim):
                v_out[i, c] = v[i, c] + half * acc[i, c]
            u_out[i] = u[i] + half * dudt[i]
