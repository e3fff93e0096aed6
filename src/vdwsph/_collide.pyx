# cython: language_level=3
"""Elastic hard collisions of close pairs, in order (Cython).

Reference: vdwsph.integrate.bounce_numpy, which this loop follows operation
for operation.
"""

from libc.math cimport sqrt

from ._geometry cimport nearest_integer


def bounce(const double[:, ::1] x, double[:, ::1] v, const double[::1] m,
           const double[::1] box, const int[::1] periodic, const int[::1] pi,
           const int[::1] pj, int[::1] applied, double[:, ::1] d_out,
           double[:, ::1] dp_out):
    """Bounce the pairs (pi[k], pj[k]) in order; return how many bounced.

    For each pair, n = r_ij / |r_ij| with the minimum image r_ij = x_i - x_j;
    if v_ij . n < 0 (still approaching: an earlier bounce may have separated
    them) the normal relative velocity is reversed with the impulse
    2 m_i m_j / (m_i + m_j) (v_ij . n), which conserves momentum and kinetic
    energy.  v is changed in place.  Bounce b's pair index k, r_ij and the
    momentum given to i go to applied[b], d_out[b] and dp_out[b] (j receives
    -dp).  x, v: (N, d); box, periodic: (d,).
    """
    cdef Py_ssize_t npairs = pi.shape[0], dim = x.shape[1], k, c, count = 0
    cdef int a, b
    cdef double d[3]
    cdef double r2, r, vn, impulse, ma, mb
    with nogil:
        for k in range(npairs):
            a = pi[k]
            b = pj[k]
            r2 = 0.0
            for c in range(dim):
                d[c] = x[a, c] - x[b, c]
                if periodic[c]:
                    d[c] = d[c] - box[c] * nearest_integer(d[c] / box[c])
                r2 = r2 + d[c] * d[c]
            r = sqrt(r2)
            if r == 0.0:
                continue
            vn = 0.0
            for c in range(dim):
                vn = vn + (v[a, c] - v[b, c]) * (d[c] / r)
            if vn >= 0.0:
                continue
            ma = m[a]
            mb = m[b]
            impulse = 2.0 * ma * mb / (ma + mb) * vn
            for c in range(dim):
                v[a, c] = v[a, c] - impulse / ma * (d[c] / r)
                v[b, c] = v[b, c] + impulse / mb * (d[c] / r)
                d_out[count, c] = d[c]
                dp_out[count, c] = -impulse * (d[c] / r)
            applied[count] = <int>k
            count += 1
    return count
