# cython: language_level=3
"""The kicks and drift of the kick-drift-kick step and the boundaries, one pass each (Cython).

References: the NumPy expressions in vdwsph.integrate.KickDriftKick, which
the kicks follow operation for operation (v + (dt/2) a, then x + dt v), and
vdwsph.integrate.apply_boundaries_numpy.
"""

from libc.math cimport fmod, isfinite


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


def boundaries(double[:, ::1] x, double[:, ::1] v, const double[::1] box,
               const unsigned char[::1] periodic):
    """Wrap periodic axes into [0, L), reflect at walls, in place; find escapes.

    A periodic coordinate outside [0, L) becomes np.mod(x, L) (the same bits:
    fmod, then + L below 0 and +0 for a zero), and 0 if that rounds to L.  A
    wall coordinate below 0 or above L is mirrored, and that velocity
    component reversed.  Returns the first flat index i * dim + a of a
    coordinate that is then not finite or outside [0, L], or -1.
    """
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], i, a, bad = -1
    cdef double c, length, r
    cdef double lengths[3]
    cdef int inside
    for a in range(dim):
        lengths[a] = box[a]
    with nogil:
        for i in range(n):
            # Every coordinate inside [0, L) is the usual case: tested without a
            # branch per coordinate (a NaN fails it).
            inside = 1
            for a in range(dim):
                c = x[i, a]
                inside = inside & (c >= 0.0) & (c < lengths[a])
            if inside:
                continue
            for a in range(dim):
                c = x[i, a]
                length = lengths[a]
                if c >= 0.0 and c < length:
                    continue
                if periodic[a]:
                    r = fmod(c, length)
                    if r != 0.0:  # (a NaN too)
                        if r < 0.0:
                            r = r + length
                    else:
                        r = 0.0
                    if r >= length:
                        r = 0.0
                    c = r
                elif c < 0.0:
                    c = -c
                    v[i, a] = -v[i, a]
                elif c > length:
                    c = 2.0 * length - c
                    v[i, a] = -v[i, a]
                x[i, a] = c
                if bad < 0 and not (isfinite(c) and c >= 0.0 and c <= length):
                    bad = i * dim + a
    return bad
