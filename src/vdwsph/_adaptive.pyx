# cython: language_level=3
"""Cython loops of the variable smoothing length (grad-h) passes.

The formulas are those of :mod:`vdwsph.adaptive` (the NumPy reference these
loops are tested against, to round-off), written as functions of one pair
in _pair_physics.pxd with those of the fixed-h loops: every particle has its
own kernel support, each listed pair (i, j) of the CSR half list is visited once and
each particle's half is computed with its own support (gather and scatter).
Positions and vectors are (N, d) C-ordered, tensors (N, d, d); ``box`` (d,),
``periodic`` (d,) int32 (1 = periodic).  The smoothing-length solve
(``distances``, ``solve``) and ``gather_long_derivatives``,
``gather_gradients`` are gathers over the full list (every pair in both rows;
a pass's row i is entries gstart[i] .. gend[i] - 1, for the short scale the
row's first part, the partners within the short reach) on ``nthreads`` threads, each particle's sums in list order on one thread, so
their bits do not depend on the thread count; the half-list loops (``sums``,
``long_derivatives``, ``gradients``, ``rates``) run on one thread.

Every pass takes the kernel ``kind`` (an id of vdwsph.kernels.KERNELS: Lucy,
Wendland C2, C4, C6), with q = r/h < 1 and C = c_d / h^d:

    W     = C w(q)
    F     = (dW/dr)/r = (C/h^2) a (1 - q)^k P_F(q)
    dW/dh = -(d W + r^2 F) / h
    lapW  = (C/h^2) a (1 - q)^(k-1) [P_2(q) + (d - 1)(1 - q) P_F(q)]

(the tables of vdwsph.kernels).
"""

from cython.parallel cimport prange
from libc.math cimport sqrt
from libc.stdint cimport int64_t

import numpy as np

from ._pair_physics cimport (
    gradh_density, gradh_dwdh, gradh_gradient_pair, gradh_heat, gradh_laplacian, gradh_monaghan_pi,
    gradh_pressure, gradh_temperature_gradient_pair, gradh_velocity_gradient_pair,
    gradh_viscous_force, gradient_factor, hpow, kernel_constant as kernel_c,
    kernel_f as fpoly, kernel_lap as lappoly, kernel_slope as slope, kernel_w as shape,
)


cdef inline double sep(const double[:, ::1] x, Py_ssize_t i, Py_ssize_t j,
                       const double[::1] box, const int[::1] per, int dim,
                       double* dx) noexcept nogil:
    cdef int a
    cdef double d, r2 = 0.0
    for a in range(dim):
        d = x[i, a] - x[j, a]
        if per[a]:
            d -= box[a] * ((d / box[a] + 6755399441055744.0) - 6755399441055744.0)
        dx[a] = d
        r2 += d * d
    return r2


cdef inline double sep2(const double[:, ::1] x, Py_ssize_t i, Py_ssize_t j,
                        const double[::1] box, const int[::1] per, int dim) noexcept nogil:
    """r_ij^2, minimum image (as sep, without the separation vector)."""
    cdef int a
    cdef double d, r2 = 0.0
    for a in range(dim):
        d = x[i, a] - x[j, a]
        if per[a]:
            d -= box[a] * ((d / box[a] + 6755399441055744.0) - 6755399441055744.0)
        r2 += d * d
    return r2


def sums(const double[:, ::1] x, const double[::1] m, const double[::1] box,
         const int[::1] per, const int64_t[::1] offsets, const int[::1] nbrs,
         const double[::1] h, int dim, double[::1] rho, double[::1] drho, bint derivative,
         int kind):
    """rho_i = sum_j m_j W(r_ij, h_i) and sum_j m_j dW(r_ij, h_i)/dh_i (self included),
    dW/dh = -(d W + r^2 F)/h."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef double c = kernel_c(dim, kind), a = slope(kind), dx[3], r, w, ck, hh, f = 0.0
    cdef int side
    with nogil:
        for i in range(n):
            ck = c / hpow(h[i], dim)
            rho[i] = m[i] * ck * shape(kind, 0.0)
            if derivative:
                drho[i] = -dim * rho[i] / h[i]
        for i in range(n):
            for k in range(offsets[i], offsets[i + 1]):
                j = nbrs[k]
                r = sqrt(sep(x, i, j, box, per, dim, dx))
                for side in range(2):
                    hh = h[i] if side == 0 else h[j]
                    if r / hh >= 1.0:
                        continue
                    w = gradh_density(r, hh, c, a, dim, kind, derivative, &f)
                    if side == 0:
                        rho[i] += m[j] * w
                        if derivative:
                            drho[i] += m[j] * gradh_dwdh(dim, w, r, f, hh)
                    else:
                        rho[j] += m[i] * w
                        if derivative:
                            drho[j] += m[i] * gradh_dwdh(dim, w, r, f, hh)


def long_derivatives(const double[:, ::1] x, const double[::1] m, const double[::1] box,
                     const int[::1] per, const int64_t[::1] offsets, const int[::1] nbrs,
                     const double[::1] H, int dim, double[:, ::1] grad, double[::1] lap,
                     int kind):
    """grad rho_L and lap rho_L, each particle with its own H_i (self term in lap)."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a
    cdef double c = kernel_c(dim, kind), sl = slope(kind), dx[3], r, fi, fj
    with nogil:
        for i in range(n):
            lap[i] = m[i] * sl * c / hpow(H[i], dim) * lappoly(kind, 0.0, dim - 1) / (H[i] * H[i])
            for a in range(dim):
                grad[i, a] = 0.0
        for i in range(n):
            for k in range(offsets[i], offsets[i + 1]):
                j = nbrs[k]
                r = sqrt(sep(x, i, j, box, per, dim, dx))
                fi = gradient_factor(r, H[i], c, dim, kind)
                fj = gradient_factor(r, H[j], c, dim, kind)
                gradh_gradient_pair(dim, m[i], m[j], fi, fj, dx, &grad[i, 0], &grad[j, 0])
                if r / H[i] < 1.0:
                    lap[i] += gradh_laplacian(m[j], r, H[i], c, sl, dim, kind)
                if r / H[j] < 1.0:
                    lap[j] += gradh_laplacian(m[i], r, H[j], c, sl, dim, kind)


def gradients(const double[:, ::1] x, const double[:, ::1] v, const double[::1] m,
              const double[::1] rho, const double[::1] omega, const double[::1] T,
              const double[::1] box, const int[::1] per, const int64_t[::1] offsets,
              const int[::1] nbrs, const double[::1] h, int dim, bint velocity,
              bint temperature, double[:, :, ::1] grad_v, double[:, ::1] grad_T, int kind):
    """grad_v_i = 1/(Omega_i rho_i) sum_j m_j g_i (v_j - v_i); grad_T_i = sum_j m_j/rho_j (T_j - T_i) g_i."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a, b
    cdef double c = kernel_c(dim, kind), dx[3], r2, r, fi, fj
    with nogil:
        for i in range(n):
            for a in range(dim):
                if temperature:
                    grad_T[i, a] = 0.0
                if velocity:
                    for b in range(dim):
                        grad_v[i, a, b] = 0.0
        for i in range(n):
            for k in range(offsets[i], offsets[i + 1]):
                j = nbrs[k]
                r2 = sep(x, i, j, box, per, dim, dx)
                if r2 >= h[i] * h[i] and r2 >= h[j] * h[j]:
                    continue
                r = sqrt(r2)
                fi = gradient_factor(r, h[i], c, dim, kind)
                fj = gradient_factor(r, h[j], c, dim, kind)
                if velocity:
                    gradh_velocity_gradient_pair(dim, m[i], m[j], fi, fj, dx, &v[i, 0], &v[j, 0],
                                                 &grad_v[i, 0, 0], &grad_v[j, 0, 0])
                if temperature:
                    gradh_temperature_gradient_pair(dim, m[i], m[j], rho[i], rho[j], T[j] - T[i],
                                                    fi, fj, dx, &grad_T[i, 0], &grad_T[j, 0])
        if velocity:
            for i in range(n):
                for a in range(dim):
                    for b in range(dim):
                        grad_v[i, a, b] /= omega[i] * rho[i]


cdef inline double factor(int kind, double r, double f, double ih) noexcept nogil:
    """F(r, h) = f P_F(r/h), zero beyond the support; f = a C / h^2, ih = 1/h."""
    cdef double q = r * ih
    if q >= 1.0:
        return 0.0
    return f * fpoly(kind, q)


def rates(const double[:, ::1] x, const double[:, ::1] v, const double[::1] m,
          const double[::1] box, const int[::1] per, const int64_t[::1] offsets,
          const int[::1] nbrs, int dim,
          const double[::1] rho, const double[::1] omega, const double[::1] h,
          const double[::1] A_s, const double[:, :, ::1] B_s, bint has_tensor,
          const double[:, ::1] jq, bint has_heat,
          const double[::1] sound, double alpha, double beta,
          bint has_long, const double[::1] omega_l, const double[::1] H,
          const double[::1] A_l, const double[:, ::1] b_l, bint has_root,
          double[:, ::1] acc, double[::1] dudt, int kind):
    """Grad-h pair sums (see vdwsph.adaptive.rates) from per-particle factors.

    ``A_s`` = p_short / (Omega rho^2), ``B_s`` = tau_short / (Omega rho^2),
    ``jq`` = J / Omega (the pair's heat is divided by rho_i rho_j), ``A_l`` = p_long / (Omega_L rho_L^2),
    ``b_l`` = w / rho_L (rank-one long tensor root); flags say which are given.
    """
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a
    cdef double c = kernel_c(dim, kind), dx[3], gi[3], gj[3], fi[3], fj[3], vij[3], fv[3]
    cdef double r2, r, Fi, Fj, ei, ej, s, vdx, pi, f, sl = slope(kind)
    cdef bint av = alpha > 0 or beta > 0
    # F(r, h_i) = fs[i] P_F(r / h_i), fs = a C(h_i) / h_i^2 (fl, ihl likewise for H_i)
    cdef double[::1] fs = np.empty(n), ihs = np.empty(n)
    cdef double[::1] fl = np.empty(n if has_long else 1), ihl = np.empty(n if has_long else 1)
    with nogil:
        for i in range(n):
            ihs[i] = 1.0 / h[i]
            fs[i] = sl * (c / hpow(h[i], dim)) * ihs[i] * ihs[i]
            if has_long:
                ihl[i] = 1.0 / H[i]
                fl[i] = sl * (c / hpow(H[i], dim)) * ihl[i] * ihl[i]
        for i in range(n):
            dudt[i] = 0.0
            for a in range(dim):
                acc[i, a] = 0.0
        for i in range(n):
            for k in range(offsets[i], offsets[i + 1]):
                j = nbrs[k]
                r2 = sep(x, i, j, box, per, dim, dx)
                for a in range(dim):
                    vij[a] = v[i, a] - v[j, a]
                r = -1.0
                if r2 < h[i] * h[i] or r2 < h[j] * h[j]:
                    r = sqrt(r2)
                    Fi = factor(kind, r, fs[i], ihs[i])
                    Fj = factor(kind, r, fs[j], ihs[j])
                    for a in range(dim):
                        gi[a] = Fi * dx[a]
                        gj[a] = Fj * dx[a]
                    gradh_pressure(dim, gi, gj, fi, fj, A_s[i], A_s[j],
                                   &B_s[i, 0, 0] if has_tensor else NULL,
                                   &B_s[j, 0, 0] if has_tensor else NULL, has_tensor,
                                   NULL, NULL, omega[i], omega[j], False)
                    ei = 0.0
                    ej = 0.0
                    for a in range(dim):
                        f = fi[a] + fj[a]
                        acc[i, a] -= m[j] * f
                        acc[j, a] += m[i] * f
                        ei += vij[a] * fi[a]
                        ej += vij[a] * fj[a]
                    dudt[i] += m[j] * ei
                    dudt[j] += m[i] * ej
                    if has_heat:
                        s = gradh_heat(dim, &jq[i, 0], &jq[j, 0], gi, gj) / (rho[i] * rho[j])
                        dudt[i] -= m[j] * s
                        dudt[j] += m[i] * s
                    if av:
                        vdx = 0.0
                        for a in range(dim):
                            vdx += vij[a] * dx[a]
                        if vdx < 0.0:
                            pi = gradh_monaghan_pi(vdx, r2, h[i], h[j], alpha, beta,
                                                   sound[i] + sound[j] if alpha > 0 else 0.0,
                                                   rho[i], rho[j])
                            ei = gradh_viscous_force(dim, pi, gi, gj, vij, fv)
                            for a in range(dim):
                                acc[i, a] -= m[j] * fv[a]
                                acc[j, a] += m[i] * fv[a]
                            dudt[i] += 0.5 * m[j] * ei
                            dudt[j] += 0.5 * m[i] * ei
                if has_long and (r2 < H[i] * H[i] or r2 < H[j] * H[j]):
                    if r < 0.0:
                        r = sqrt(r2)
                    Fi = factor(kind, r, fl[i], ihl[i])
                    Fj = factor(kind, r, fl[j], ihl[j])
                    for a in range(dim):
                        gi[a] = Fi * dx[a]
                        gj[a] = Fj * dx[a]
                    gradh_pressure(dim, gi, gj, fi, fj, A_l[i], A_l[j], NULL, NULL, False,
                                   &b_l[i, 0] if has_root else NULL,
                                   &b_l[j, 0] if has_root else NULL,
                                   omega_l[i], omega_l[j], has_root)
                    ei = 0.0
                    ej = 0.0
                    for a in range(dim):
                        f = fi[a] + fj[a]
                        acc[i, a] -= m[j] * f
                        acc[j, a] += m[i] * f
                        ei += vij[a] * fi[a]
                        ej += vij[a] * fj[a]
                    dudt[i] += m[j] * ei
                    dudt[j] += m[i] * ej


def distances(const double[:, ::1] x, const double[::1] box, const int[::1] per,
              const int64_t[::1] goffsets, const int[::1] gnbrs, int dim, double[::1] r,
              int nthreads):
    """r[k] = |x_i - x_j| (minimum image) for every entry k of the full list."""
    cdef Py_ssize_t n = x.shape[0], i, k
    for i in prange(n, nogil=True, schedule="dynamic", chunksize=64, num_threads=nthreads):
        for k in range(goffsets[i], goffsets[i + 1]):
            r[k] = sqrt(sep2(x, i, gnbrs[k], box, per, dim))


cdef inline void row_sums(int dim, int kind, double c, double a, double mi,
                          const double[::1] m, const int[::1] gnbrs, const double[::1] r,
                          int64_t k0, int64_t k1, double h, double* rho,
                          double* drho) noexcept nogil:
    """rho(h) and drho/dh over one row of the full list, self term included:
    W = C w(q), dW/dh = -(d W + r^2 F)/h, F = (a C / h^2) P_F(q), C = c / h^d."""
    cdef int64_t k
    cdef double ck = c / hpow(h, dim), ih = 1.0 / h, q, sw = 0.0, sf = 0.0, mj
    for k in range(k0, k1):
        q = r[k] * ih
        if q < 1.0:
            mj = m[gnbrs[k]]
            sw = sw + mj * shape(kind, q)
            sf = sf + mj * (q * q) * fpoly(kind, q)
    rho[0] = ck * (mi * shape(kind, 0.0) + sw)
    drho[0] = -(dim * rho[0] + a * ck * sf) * ih


cdef inline void solve_one(int dim, int kind, double c, double sl, double mi,
                           const double[::1] m, const int[::1] gnbrs, const double[::1] r,
                           int64_t k0, int64_t k1, double eta, double lo, double hi,
                           double guess, double tol, int max_iter, double* h_out,
                           double* rho_out, double* omega_out, int* clamped_out,
                           int* iters_out) noexcept nogil:
    """One particle's h to convergence (the rules of vdwsph.adaptive.solve_smoothing)."""
    cdef double h = guess, a = lo, b = hi, rr = 0.0, dd = 0.0, target, f, fp, step, new
    cdef bint a_seen = False, b_seen = False, below, above
    cdef int clamped = 0, it = 0, e
    if h < lo:
        h = lo
    if h > hi:
        h = hi
    while True:
        if it == max_iter:
            it = max_iter + 1
            break
        it = it + 1
        row_sums(dim, kind, c, sl, mi, m, gnbrs, r, k0, k1, h, &rr, &dd)
        target = eta / h
        f = target
        for e in range(dim - 1):
            f = f * target
        target = mi * f
        f = rr - target
        fp = dd + dim * target / h
        if h <= lo and f >= 0.0:
            clamped = -1
            break
        if h >= hi and f <= 0.0:
            clamped = 1
            break
        if f < 0.0:
            a = h
            a_seen = True
        if f > 0.0:
            b = h
            b_seen = True
        if fp > 0.0:
            step = f / fp
            if (step if step >= 0.0 else -step) <= tol * h:
                break
            new = h - step
            below = not (new > a)
            above = not (new < b)
        else:  # the step is -inf, +inf (undefined at f = 0): off the bracket's end
            new = h
            below = f >= 0.0
            above = f <= 0.0
        if below and not a_seen:
            new = lo
        if above and not b_seen:
            new = hi
        if (below and a_seen) or (above and b_seen):
            new = 0.5 * (a + b)
        h = new
    h_out[0] = h
    rho_out[0] = rr
    omega_out[0] = 1.0 + h / (dim * rr) * dd if clamped == 0 else 1.0
    clamped_out[0] = clamped
    iters_out[0] = it


def solve(const double[::1] m, const int64_t[::1] gstart, const int64_t[::1] gend,
          const int[::1] gnbrs,
          const double[::1] r, int dim, double eta, double lo, const double[::1] hi,
          const double[::1] guess, double tol, int max_iter, int kind, int nthreads,
          double[::1] h, double[::1] rho, double[::1] omega, int[::1] clamped, int[::1] iters):
    """Each particle's h solved over its own row of the full list (``r`` from
    :func:`distances`): the rules of vdwsph.adaptive.solve_smoothing, with
    hi[i] = min(h_max, cap_i).  ``iters[i]`` = max_iter + 1: not converged."""
    cdef Py_ssize_t n = m.shape[0], i
    cdef double c = kernel_c(dim, kind), sl = slope(kind)
    for i in prange(n, nogil=True, schedule="dynamic", chunksize=16, num_threads=nthreads):
        solve_one(dim, kind, c, sl, m[i], m, gnbrs, r, gstart[i], gend[i], eta, lo,
                  hi[i], guess[i], tol, max_iter, &h[i], &rho[i], &omega[i], &clamped[i],
                  &iters[i])


cdef inline double image(double d, double L, int per) noexcept nogil:
    """The minimum-image component of a separation (as sep)."""
    if per:
        d -= L * ((d / L + 6755399441055744.0) - 6755399441055744.0)
    return d


def gather_long_derivatives(const double[:, ::1] x, const double[::1] m,
                            const double[::1] box, const int[::1] per,
                            const int64_t[::1] gstart, const int64_t[::1] gend,
                            const int[::1] gnbrs, const double[::1] rk, const double[::1] H, int dim, double[:, ::1] grad,
                            double[::1] lap, int kind, int nthreads):
    """grad rho_L and lap rho_L as gathers over the full list, rows on ``nthreads`` threads
    (each row's sums in list order on one thread: bits independent of the threads)."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef double c = kernel_c(dim, kind), sl = slope(kind), d0, d1, d2, r2, q, ih, h2, fa, fi
    cdef double g0, g1, g2, l, dm1 = dim - 1
    for i in prange(n, nogil=True, schedule="dynamic", chunksize=32, num_threads=nthreads):
        ih = 1.0 / H[i]
        h2 = H[i] * H[i]
        fa = sl * (c / hpow(H[i], dim)) * ih * ih
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        l = 0.0
        for k in range(gstart[i], gend[i]):
            if rk[k] >= H[i]:  # the distances of ``distances``: no separation
                continue
            j = gnbrs[k]
            d0 = image(x[i, 0] - x[j, 0], box[0], per[0])
            d1 = image(x[i, 1] - x[j, 1], box[1], per[1]) if dim > 1 else 0.0
            d2 = image(x[i, 2] - x[j, 2], box[2], per[2]) if dim > 2 else 0.0
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 >= h2:
                continue
            q = sqrt(r2) * ih
            fi = m[j] * fpoly(kind, q)
            g0 = g0 + fi * d0
            g1 = g1 + fi * d1
            g2 = g2 + fi * d2
            l = l + m[j] * lappoly(kind, q, dm1)
        grad[i, 0] = fa * g0
        if dim > 1:
            grad[i, 1] = fa * g1
        if dim > 2:
            grad[i, 2] = fa * g2
        lap[i] = fa * (m[i] * lappoly(kind, 0.0, dm1) + l)


def gather_gradients(const double[:, ::1] x, const double[:, ::1] v, const double[::1] m,
                     const double[::1] rho, const double[::1] omega, const double[::1] T,
                     const double[::1] box, const int[::1] per, const int64_t[::1] gstart,
                     const int64_t[::1] gend, const int[::1] gnbrs, const double[::1] rk,
                     const double[::1] h, int dim, bint velocity,
                     bint temperature, double[:, :, ::1] grad_v, double[:, ::1] grad_T, int kind,
                     int nthreads):
    """grad_v and grad_T as gathers over the full list, rows on ``nthreads`` threads
    (each particle's row written by one thread, in list order)."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a, b
    cdef double c = kernel_c(dim, kind), sl = slope(kind), d0, d1, d2, r2, ih, h2, fa, fi
    cdef double w, dvb, dx_a
    for i in prange(n, nogil=True, schedule="dynamic", chunksize=32, num_threads=nthreads):
        ih = 1.0 / h[i]
        h2 = h[i] * h[i]
        fa = sl * (c / hpow(h[i], dim)) * ih * ih
        for a in range(dim):
            if temperature:
                grad_T[i, a] = 0.0
            if velocity:
                for b in range(dim):
                    grad_v[i, a, b] = 0.0
        for k in range(gstart[i], gend[i]):
            if rk[k] >= h[i]:  # the distances of ``distances``: no separation
                continue
            j = gnbrs[k]
            d0 = image(x[i, 0] - x[j, 0], box[0], per[0])
            d1 = image(x[i, 1] - x[j, 1], box[1], per[1]) if dim > 1 else 0.0
            d2 = image(x[i, 2] - x[j, 2], box[2], per[2]) if dim > 2 else 0.0
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 >= h2:
                continue
            fi = fpoly(kind, sqrt(r2) * ih)
            if velocity:
                w = m[j] * fi
                for a in range(dim):
                    dx_a = d0 if a == 0 else (d1 if a == 1 else d2)
                    for b in range(dim):
                        dvb = v[j, b] - v[i, b]
                        grad_v[i, a, b] += dx_a * (w * dvb)
            if temperature:
                w = (m[j] / rho[j]) * (T[j] - T[i]) * fi
                grad_T[i, 0] += w * d0
                if dim > 1:
                    grad_T[i, 1] += w * d1
                if dim > 2:
                    grad_T[i, 2] += w * d2
        if velocity:
            w = fa / (omega[i] * rho[i])
            for a in range(dim):
                for b in range(dim):
                    grad_v[i, a, b] *= w
        if temperature:
            for a in range(dim):
                grad_T[i, a] *= fa
