# cython: language_level=3
"""Cython loops of the variable smoothing length (grad-h) passes.

The formulas are those of :mod:`vdwsph.adaptive` (the NumPy reference these
loops are tested against, to round-off): every particle has its own kernel
support, each listed pair (i, j) of the CSR half list is visited once and
each particle's half is computed with its own support (gather and scatter).
Positions and vectors are (N, d) C-ordered, tensors (N, d, d); ``box`` (d,),
``periodic`` (d,) int32 (1 = periodic).  The loops run on one thread.

Every pass takes the kernel ``kind`` (an id of vdwsph.kernels.KERNELS: Lucy,
Wendland C2, C4, C6), with q = r/h < 1 and C = c_d / h^d:

    W     = C w(q)
    F     = (dW/dr)/r = (C/h^2) a (1 - q)^k P_F(q)
    dW/dh = -(d W + r^2 F) / h
    lapW  = (C/h^2) a (1 - q)^(k-1) [P_2(q) + (d - 1)(1 - q) P_F(q)]

(the tables of vdwsph.kernels).
"""

from libc.math cimport M_PI, sqrt
from libc.stdint cimport int64_t

import numpy as np


cdef inline double kernel_c(int dim, int kind) noexcept nogil:
    """C_d h^d of kernel ``kind`` (an id of vdwsph.kernels.KERNELS)."""
    if kind == 1:
        return 1.5 if dim == 1 else (7.0 / M_PI if dim == 2 else 21.0 / (2.0 * M_PI))
    if kind == 2:
        return 27.0 / 16.0 if dim == 1 else (9.0 / M_PI if dim == 2 else 495.0 / (32.0 * M_PI))
    if kind == 3:
        return 15.0 / 8.0 if dim == 1 else (78.0 / (7.0 * M_PI) if dim == 2
                                            else 1365.0 / (64.0 * M_PI))
    return 1.25 if dim == 1 else (5.0 / M_PI if dim == 2 else 105.0 / (16.0 * M_PI))


cdef inline double slope(int kind) noexcept nogil:
    """a of F = (C/h^2) a (1 - q)^k P_F(q)."""
    if kind == 1:
        return -20.0
    if kind == 2:
        return -56.0 / 3.0
    if kind == 3:
        return -22.0
    return -12.0


cdef inline double shape(int kind, double q) noexcept nogil:
    """W / C at q < 1."""
    cdef double omq = 1.0 - q, o2 = omq * omq
    if kind == 1:
        return o2 * o2 * (1.0 + 4.0 * q)
    if kind == 2:
        return o2 * o2 * o2 * (1.0 + q * (6.0 + q * (35.0 / 3.0)))
    if kind == 3:
        return o2 * o2 * o2 * o2 * (1.0 + q * (8.0 + q * (25.0 + 32.0 * q)))
    return (1.0 + 3.0 * q) * o2 * omq


cdef inline double fpoly(int kind, double q) noexcept nogil:
    """F h^2 / (a C) = (1 - q)^k P_F(q) at q < 1."""
    cdef double omq = 1.0 - q, o2 = omq * omq
    if kind == 1:
        return o2 * omq
    if kind == 2:
        return o2 * o2 * omq * (1.0 + 5.0 * q)
    if kind == 3:
        return o2 * o2 * o2 * omq * (1.0 + q * (7.0 + 16.0 * q))
    return o2


cdef inline double lappoly(int kind, double q, double dim1) noexcept nogil:
    """lapW h^2 / (a C) at q < 1, dim1 = d - 1."""
    cdef double omq = 1.0 - q, o2 = omq * omq
    if kind == 1:
        return o2 * ((1.0 - 4.0 * q) + dim1 * omq)
    if kind == 2:
        return o2 * o2 * ((1.0 + q * (4.0 - 35.0 * q)) + dim1 * omq * (1.0 + 5.0 * q))
    if kind == 3:
        return o2 * o2 * o2 * ((1.0 + q * (6.0 - q * (15.0 + 160.0 * q)))
                               + dim1 * omq * (1.0 + q * (7.0 + 16.0 * q)))
    return omq * ((1.0 - 3.0 * q) + dim1 * omq)


cdef inline double hpow(double h, int dim) noexcept nogil:
    if dim == 3:
        return h * h * h
    if dim == 2:
        return h * h
    return h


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


cdef inline double grad_factor(double r, double h, double c, int dim, int kind) noexcept nogil:
    """F(r, h); c = C_d h^d of the kernel."""
    cdef double q = r / h
    if q >= 1.0:
        return 0.0
    return slope(kind) * c / hpow(h, dim) * fpoly(kind, q) / (h * h)


def sums(const double[:, ::1] x, const double[::1] m, const double[::1] box,
         const int[::1] per, const int64_t[::1] offsets, const int[::1] nbrs,
         const double[::1] h, int dim, double[::1] rho, double[::1] drho, bint derivative,
         int kind):
    """rho_i = sum_j m_j W(r_ij, h_i) and sum_j m_j dW(r_ij, h_i)/dh_i (self included),
    dW/dh = -(d W + r^2 F)/h."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef double c = kernel_c(dim, kind), a = slope(kind), dx[3], r, q, w, ck, hh, f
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
                    q = r / hh
                    if q >= 1.0:
                        continue
                    ck = c / hpow(hh, dim)
                    w = ck * shape(kind, q)
                    if derivative:
                        f = a * ck * fpoly(kind, q) / (hh * hh)
                    if side == 0:
                        rho[i] += m[j] * w
                        if derivative:
                            drho[i] += m[j] * (-(dim * w + r * r * f) / hh)
                    else:
                        rho[j] += m[i] * w
                        if derivative:
                            drho[j] += m[i] * (-(dim * w + r * r * f) / hh)


def long_derivatives(const double[:, ::1] x, const double[::1] m, const double[::1] box,
                     const int[::1] per, const int64_t[::1] offsets, const int[::1] nbrs,
                     const double[::1] H, int dim, double[:, ::1] grad, double[::1] lap,
                     int kind):
    """grad rho_L and lap rho_L, each particle with its own H_i (self term in lap)."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a
    cdef double c = kernel_c(dim, kind), sl = slope(kind), dx[3], r, q, fi, fj, hh
    with nogil:
        for i in range(n):
            lap[i] = m[i] * sl * c / hpow(H[i], dim) * lappoly(kind, 0.0, dim - 1) / (H[i] * H[i])
            for a in range(dim):
                grad[i, a] = 0.0
        for i in range(n):
            for k in range(offsets[i], offsets[i + 1]):
                j = nbrs[k]
                r = sqrt(sep(x, i, j, box, per, dim, dx))
                fi = grad_factor(r, H[i], c, dim, kind)
                fj = grad_factor(r, H[j], c, dim, kind)
                for a in range(dim):
                    grad[i, a] += m[j] * fi * dx[a]
                    grad[j, a] -= m[i] * fj * dx[a]
                hh = H[i]
                q = r / hh
                if q < 1.0:
                    lap[i] += m[j] * sl * c / hpow(hh, dim) * lappoly(kind, q, dim - 1) / (hh * hh)
                hh = H[j]
                q = r / hh
                if q < 1.0:
                    lap[j] += m[i] * sl * c / hpow(hh, dim) * lappoly(kind, q, dim - 1) / (hh * hh)


def gradients(const double[:, ::1] x, const double[:, ::1] v, const double[::1] m,
              const double[::1] rho, const double[::1] omega, const double[::1] T,
              const double[::1] box, const int[::1] per, const int64_t[::1] offsets,
              const int[::1] nbrs, const double[::1] h, int dim, bint velocity,
              bint temperature, double[:, :, ::1] grad_v, double[:, ::1] grad_T, int kind):
    """grad_v_i = 1/(Omega_i rho_i) sum_j m_j g_i (v_j - v_i); grad_T_i = sum_j m_j/rho_j (T_j - T_i) g_i."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a, b
    cdef double c = kernel_c(dim, kind), dx[3], r2, r, fi, fj, dT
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
                fi = grad_factor(r, h[i], c, dim, kind)
                fj = grad_factor(r, h[j], c, dim, kind)
                if velocity:
                    for a in range(dim):
                        for b in range(dim):
                            grad_v[i, a, b] += m[j] * fi * dx[a] * (v[j, b] - v[i, b])
                            grad_v[j, a, b] += m[i] * fj * dx[a] * (v[j, b] - v[i, b])
                if temperature:
                    dT = T[j] - T[i]
                    for a in range(dim):
                        grad_T[i, a] += m[j] / rho[j] * dT * fi * dx[a]
                        grad_T[j, a] += m[i] / rho[i] * dT * fj * dx[a]
        if velocity:
            for i in range(n):
                for a in range(dim):
                    for b in range(dim):
                        grad_v[i, a, b] /= omega[i] * rho[i]


cdef inline void pair_halves(
    int dim, double* dx, double* gi, double* gj, double* fi, double* fj,
    Py_ssize_t i, Py_ssize_t j, const double[::1] A,
    const double[:, :, ::1] B, bint has_tensor,
    const double[:, ::1] bvec, const double[::1] omega, bint has_root,
) noexcept nogil:
    """Each particle's own half of a pair's pressure force: f_i = A_i g_i + B_i.g_i (+ rank one)."""
    cdef int a, b
    cdef double si, sj
    for a in range(dim):
        fi[a] = A[i] * gi[a]
        fj[a] = A[j] * gj[a]
    if has_tensor:
        for a in range(dim):
            for b in range(dim):
                fi[a] += B[i, a, b] * gi[b]
                fj[a] += B[j, a, b] * gj[b]
    if has_root:
        si = 0.0
        sj = 0.0
        for a in range(dim):
            si += bvec[i, a] * gi[a]
            sj += bvec[j, a] * gj[a]
        si /= omega[i]
        sj /= omega[j]
        for a in range(dim):
            fi[a] += si * bvec[i, a]
            fj[a] += sj * bvec[j, a]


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
    ``jq`` = J / (Omega rho^2), ``A_l`` = p_long / (Omega_L rho_L^2),
    ``b_l`` = w / rho_L (rank-one long tensor root); flags say which are given.
    """
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a
    cdef double c = kernel_c(dim, kind), dx[3], gi[3], gj[3], fi[3], fj[3], vij[3]
    cdef double r2, r, Fi, Fj, ei, ej, s, hbar, vdx, mu, pi, f
    cdef bint av = alpha > 0 or beta > 0
    with nogil:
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
                    Fi = grad_factor(r, h[i], c, dim, kind)
                    Fj = grad_factor(r, h[j], c, dim, kind)
                    for a in range(dim):
                        gi[a] = Fi * dx[a]
                        gj[a] = Fj * dx[a]
                    pair_halves(dim, dx, gi, gj, fi, fj, i, j, A_s, B_s, has_tensor,
                                b_l, omega, False)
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
                        s = 0.0
                        for a in range(dim):
                            s += jq[i, a] * gi[a] + jq[j, a] * gj[a]
                        dudt[i] -= m[j] * s
                        dudt[j] += m[i] * s
                    if av:
                        vdx = 0.0
                        for a in range(dim):
                            vdx += vij[a] * dx[a]
                        if vdx < 0.0:
                            hbar = 0.5 * (h[i] + h[j])
                            mu = hbar * vdx / (r2 + 0.01 * hbar * hbar)
                            pi = beta * mu * mu
                            if alpha > 0:
                                pi -= alpha * 0.5 * (sound[i] + sound[j]) * mu
                            pi /= 0.5 * (rho[i] + rho[j])
                            ei = 0.0
                            for a in range(dim):
                                f = pi * 0.5 * (gi[a] + gj[a])
                                acc[i, a] -= m[j] * f
                                acc[j, a] += m[i] * f
                                ei += vij[a] * f
                            dudt[i] += 0.5 * m[j] * ei
                            dudt[j] += 0.5 * m[i] * ei
                if has_long and (r2 < H[i] * H[i] or r2 < H[j] * H[j]):
                    if r < 0.0:
                        r = sqrt(r2)
                    Fi = grad_factor(r, H[i], c, dim, kind)
                    Fj = grad_factor(r, H[j], c, dim, kind)
                    for a in range(dim):
                        gi[a] = Fi * dx[a]
                        gj[a] = Fj * dx[a]
                    pair_halves(dim, dx, gi, gj, fi, fj, i, j, A_l, B_s, False,
                                b_l, omega_l, has_root)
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
