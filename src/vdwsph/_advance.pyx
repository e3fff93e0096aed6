# cython: language_level=3
"""The kicks and drift of the kick-drift-kick step and the boundaries (Cython).

References: the NumPy expressions in vdwsph.integrate.KickDriftKick, which
the kicks follow operation for operation (v + (dt/2) a, then x + dt v), and
vdwsph.integrate.apply_boundaries_numpy.  Each is a pass of its own; the
step itself runs them fused, :func:`drift_step` (kick, drift, boundaries and
the predictor kick) and :func:`end_step` (the last kick and the new
positions), one pass over the particles each, with the same bits.  Every
pass runs on ``nthreads`` OpenMP threads for large systems (see
_blocks.pxd); the results are the same bits for any thread count.
"""

from cython.parallel cimport prange
from libc.float cimport DBL_MAX
from libc.math cimport fabs, fmod, isfinite

import numpy as np

from ._blocks cimport block_start, first_found, threads_for


cdef void kick_drift_block(const double* x, const double* v, const double* u,
                           const double* acc, const double* dudt, double dt, double* x_out,
                           double* v_out, double* u_out, Py_ssize_t dim, Py_ssize_t lo,
                           Py_ssize_t hi) noexcept nogil:
    """:func:`kick_drift` of particles [lo, hi), over flat components (they vectorise)."""
    cdef Py_ssize_t k
    cdef double half = 0.5 * dt, vh
    for k in range(lo * dim, hi * dim):
        vh = v[k] + half * acc[k]
        v_out[k] = vh
        x_out[k] = x[k] + dt * vh
    for k in range(lo, hi):
        u_out[k] = u[k] + half * dudt[k]


cdef void kick_block(const double* v, const double* u, const double* acc, const double* dudt,
                     double half, double* v_out, double* u_out, Py_ssize_t dim, Py_ssize_t lo,
                     Py_ssize_t hi) noexcept nogil:
    """:func:`kick` of particles [lo, hi)."""
    cdef Py_ssize_t k
    for k in range(lo * dim, hi * dim):
        v_out[k] = v[k] + half * acc[k]
    for k in range(lo, hi):
        u_out[k] = u[k] + half * dudt[k]


def kick_drift(const double[:, ::1] x, const double[:, ::1] v, const double[::1] u,
               const double[:, ::1] acc, const double[::1] dudt, double dt,
               double[:, ::1] x_out, double[:, ::1] v_out, double[::1] u_out,
               int nthreads=1):
    """v_out = v + dt/2 acc, x_out = x + dt v_out, u_out = u + dt/2 dudt.

    x, v, acc: (N, d); u, dudt: (N,).  Scaled units (length, time).
    """
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], b
    cdef int nt = threads_for(n, nthreads)
    if n == 0:
        return
    if nt == 1:  # no parallel region at all for a small system
        kick_drift_block(&x[0, 0], &v[0, 0], &u[0], &acc[0, 0], &dudt[0], dt, &x_out[0, 0],
                         &v_out[0, 0], &u_out[0], dim, 0, n)
        return
    for b in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        kick_drift_block(&x[0, 0], &v[0, 0], &u[0], &acc[0, 0], &dudt[0], dt, &x_out[0, 0],
                         &v_out[0, 0], &u_out[0], dim, block_start(n, nt, b),
                         block_start(n, nt, b + 1))


def kick(const double[:, ::1] v, const double[::1] u, const double[:, ::1] acc,
         const double[::1] dudt, double half, double[:, ::1] v_out, double[::1] u_out,
         int nthreads=1):
    """v_out = v + half acc, u_out = u + half dudt (half: half the time step)."""
    cdef Py_ssize_t n = v.shape[0], dim = v.shape[1], b
    cdef int nt = threads_for(n, nthreads)
    if n == 0:
        return
    if nt == 1:
        kick_block(&v[0, 0], &u[0], &acc[0, 0], &dudt[0], half, &v_out[0, 0], &u_out[0], dim,
                   0, n)
        return
    for b in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        kick_block(&v[0, 0], &u[0], &acc[0, 0], &dudt[0], half, &v_out[0, 0], &u_out[0], dim,
                   block_start(n, nt, b), block_start(n, nt, b + 1))


cdef Py_ssize_t first_nonfinite_in(const double* acc, const double* dudt, Py_ssize_t dim,
                                   Py_ssize_t lo, Py_ssize_t hi) noexcept nogil:
    """First particle in [lo, hi) with a non-finite acc or dudt entry, or -1."""
    cdef Py_ssize_t i, a
    cdef int finite = 1
    # One comparison per entry (a NaN fails it, as does an inf) and an integer
    # AND that vectorises: the search below runs only for a block that fails.
    for i in range(lo * dim, hi * dim):
        finite = finite & (fabs(acc[i]) <= DBL_MAX)
    for i in range(lo, hi):
        finite = finite & (fabs(dudt[i]) <= DBL_MAX)
    if finite:
        return -1
    for i in range(lo, hi):
        if not isfinite(dudt[i]):
            return i
        for a in range(dim):
            if not isfinite(acc[i * dim + a]):
                return i
    return -1


def first_nonfinite(const double[:, ::1] acc, const double[::1] dudt, int nthreads=1):
    """Index of the first particle whose acc (N, d) or dudt (N,) is not finite, or -1."""
    cdef Py_ssize_t n = acc.shape[0], dim = acc.shape[1], b
    cdef int nt = threads_for(n, nthreads)
    if n == 0:
        return -1
    if nt == 1:
        return first_nonfinite_in(&acc[0, 0], &dudt[0], dim, 0, n)
    found_arr = np.empty(nt, dtype=np.intp)
    cdef Py_ssize_t[::1] found = found_arr
    for b in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        found[b] = first_nonfinite_in(&acc[0, 0], &dudt[0], dim, block_start(n, nt, b),
                                      block_start(n, nt, b + 1))
    return first_found(found)


cdef Py_ssize_t boundaries_in(double* x, double* v, const double* lengths,
                              const unsigned char* periodic, Py_ssize_t dim,
                              Py_ssize_t lo, Py_ssize_t hi) noexcept nogil:
    """The boundary pass of :func:`boundaries` over particles [lo, hi); its first escape or -1."""
    cdef Py_ssize_t i, a, bad = -1
    cdef double c, length, r
    cdef double lx[3]
    cdef double* xi
    cdef int inside
    for a in range(dim):
        lx[a] = lengths[a]  # a local copy: the stores to x could alias lengths
    for i in range(lo, hi):
        xi = x + i * dim
        # Every coordinate inside [0, L) is the usual case: tested without a
        # branch per coordinate (a NaN fails it).
        inside = 1
        for a in range(dim):
            c = xi[a]
            inside = inside & (c >= 0.0) & (c < lx[a])
        if inside:
            continue
        for a in range(dim):
            c = xi[a]
            length = lx[a]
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
                v[i * dim + a] = -v[i * dim + a]
            elif c > length:
                c = 2.0 * length - c
                v[i * dim + a] = -v[i * dim + a]
            xi[a] = c
            if bad < 0 and not (isfinite(c) and c >= 0.0 and c <= length):
                bad = i * dim + a
    return bad


def boundaries(double[:, ::1] x, double[:, ::1] v, const double[::1] box,
               const unsigned char[::1] periodic, int nthreads=1):
    """Wrap periodic axes into [0, L), reflect at walls, in place; find escapes.

    A periodic coordinate outside [0, L) becomes np.mod(x, L) (the same bits:
    fmod, then + L below 0 and +0 for a zero), and 0 if that rounds to L.  A
    wall coordinate below 0 or above L is mirrored, and that velocity
    component reversed.  Returns the first flat index i * dim + a of a
    coordinate that is then not finite or outside [0, L], or -1.
    """
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], a, b
    cdef int nt = threads_for(n, nthreads)
    cdef double lengths[3]
    if n == 0:
        return -1
    for a in range(dim):
        lengths[a] = box[a]
    if nt == 1:
        return boundaries_in(&x[0, 0], &v[0, 0], lengths, &periodic[0], dim, 0, n)
    found_arr = np.empty(nt, dtype=np.intp)
    cdef Py_ssize_t[::1] found = found_arr
    for b in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        found[b] = boundaries_in(&x[0, 0], &v[0, 0], lengths, &periodic[0], dim,
                                 block_start(n, nt, b), block_start(n, nt, b + 1))
    return first_found(found)


cdef enum:
    SUB_BLOCK = 512  # particles a fused pass takes through all its stages at a time (in L1/L2)


cdef Py_ssize_t drift_step_block(const double* x, const double* v, const double* u,
                                 const double* acc, const double* dudt, double dt,
                                 const double* lengths, const unsigned char* periodic,
                                 double* x_out, double* v_out, double* u_out, double* v_pred,
                                 double* u_pred, Py_ssize_t dim, Py_ssize_t lo,
                                 Py_ssize_t hi) noexcept nogil:
    """:func:`drift_step` of particles [lo, hi), SUB_BLOCK at a time; the first escape or -1."""
    cdef Py_ssize_t a, e, bad = -1, found
    cdef double half = 0.5 * dt
    a = lo
    while a < hi:
        e = min(a + <Py_ssize_t>SUB_BLOCK, hi)
        kick_drift_block(x, v, u, acc, dudt, dt, x_out, v_out, u_out, dim, a, e)
        found = boundaries_in(x_out, v_out, lengths, periodic, dim, a, e)
        if bad < 0:
            bad = found
        kick_block(v_out, u_out, acc, dudt, half, v_pred, u_pred, dim, a, e)
        a = e
    return bad


def drift_step(const double[:, ::1] x, const double[:, ::1] v, const double[::1] u,
               const double[:, ::1] acc, const double[::1] dudt, double dt,
               const double[::1] box, const unsigned char[::1] periodic,
               double[:, ::1] x_out, double[:, ::1] v_out, double[::1] u_out,
               double[:, ::1] v_pred, double[::1] u_pred, int nthreads=1):
    """The first half of a kick-drift-kick step in one pass over the particles.

    :func:`kick_drift` into (x_out, v_out, u_out), then :func:`boundaries`
    on (x_out, v_out), then the predictor :func:`kick` with dt/2:
    v_pred = v_out + dt/2 acc, u_pred = u_out + dt/2 dudt.  The same bits as
    the three passes in turn.  Returns the first escape as :func:`boundaries`
    does, or -1.
    """
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], a, b
    cdef int nt = threads_for(n, nthreads)
    cdef double lengths[3]
    if n == 0:
        return -1
    for a in range(dim):
        lengths[a] = box[a]
    if nt == 1:
        return drift_step_block(&x[0, 0], &v[0, 0], &u[0], &acc[0, 0], &dudt[0], dt, lengths,
                                &periodic[0], &x_out[0, 0], &v_out[0, 0], &u_out[0],
                                &v_pred[0, 0], &u_pred[0], dim, 0, n)
    found_arr = np.empty(nt, dtype=np.intp)
    cdef Py_ssize_t[::1] found = found_arr
    for b in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        found[b] = drift_step_block(&x[0, 0], &v[0, 0], &u[0], &acc[0, 0], &dudt[0], dt,
                                    lengths, &periodic[0], &x_out[0, 0], &v_out[0, 0],
                                    &u_out[0], &v_pred[0, 0], &u_pred[0], dim,
                                    block_start(n, nt, b), block_start(n, nt, b + 1))
    return first_found(found)


cdef void end_step_block(const double* x, const double* v, const double* u, const double* acc,
                         const double* dudt, double half, double* x_out, double* v_out,
                         double* u_out, Py_ssize_t dim, Py_ssize_t lo,
                         Py_ssize_t hi) noexcept nogil:
    """:func:`end_step` of particles [lo, hi)."""
    cdef Py_ssize_t k
    for k in range(lo * dim, hi * dim):
        x_out[k] = x[k]
    kick_block(v, u, acc, dudt, half, v_out, u_out, dim, lo, hi)


def end_step(const double[:, ::1] x, const double[:, ::1] v, const double[::1] u,
             const double[:, ::1] acc, const double[::1] dudt, double half,
             double[:, ::1] x_out, double[:, ::1] v_out, double[::1] u_out, int nthreads=1):
    """x_out = x, and :func:`kick`: v_out = v + half acc, u_out = u + half dudt, in one pass."""
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], b
    cdef int nt = threads_for(n, nthreads)
    if n == 0:
        return
    if nt == 1:
        end_step_block(&x[0, 0], &v[0, 0], &u[0], &acc[0, 0], &dudt[0], half, &x_out[0, 0],
                       &v_out[0, 0], &u_out[0], dim, 0, n)
        return
    for b in prange(nt, nogil=True, schedule="static", chunksize=1, num_threads=nt):
        end_step_block(&x[0, 0], &v[0, 0], &u[0], &acc[0, 0], &dudt[0], half, &x_out[0, 0],
                       &v_out[0, 0], &u_out[0], dim, block_start(n, nt, b),
                       block_start(n, nt, b + 1))
