# cython: language_level=3
"""Cython loops of the variable smoothing length (grad-h) passes.

The formulas are those of :mod:`vdwsph.adaptive` (the NumPy reference these
loops are tested against, to round-off): every particle has its own kernel
support, each listed pair (i, j) of the CSR half list is visited once and
each particle's half is computed with its own support (gather and scatter).
Positions and vectors are (N, d) C-ordered, tensors (N, d, d); ``box`` (d,),
``periodic`` (d,) int32 (1 = periodic).  The loops run on one thread.

Lucy's kernel with q = r/h < 1, C = c_d / h^d:

    W     = C (1 + 3q)(1 - q)^3
    F     = (dW/dr)/r = -12 C (1 - q)^2 / h^2
    dW/dh = -(C/h) [d (1 + 3q)(1 - q)^3 - 12 q^2 (1 - q)^2]
    lapW  = -12 C (1 - q) [(1 - 3q) + (d - 1)(1 - q)] / h^2
"""

from libc.math cimport M_PI, sqrt
from libc.stdint cimport int64_t

import numpy as np


cdef inline double kernel_c(int dim) noexcept nogil:
    if dim == 3:
        return 105.0 / (16.0 * M_PI)
    if dim == 2:
        return 5.0 / M_PI
    return 1.25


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


cdef inline double grad_factor(double r, double h, double c, int dim) noexcept nogil:
    cdef double q = r / h, omq
    if q >= 1.0:
        return 0.0
    omq = 1.0 - q
    return -12.0 * c / hpow(h, dim) * omq * omq / (h * h)


def sums(const double[:, ::1] x, const double[::1] m, const double[::1] box,
         const int[::1] per, const int64_t[::1] offsets, const int[::1] nbrs,
         const double[::1] h, int dim, double[::1] rho, double[::1] drho, bint derivative):
    """rho_i = sum_j m_j W(r_ij, h_i) and sum_j m_j dW(r_ij, h_i)/dh_i (self included)."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef double c = kernel_c(dim), dx[3], r, q, omq, omq2, w, ck, hh
    cdef int side
    with nogil:
        for i in range(n):
            ck = c / hpow(h[i], dim)
            rho[i] = m[i] * ck
            if derivative:
                drho[i] = -dim * m[i] * ck / h[i]
        for i in range(n):
            for k in range(offsets[i], offsets[i + 1]):
                j = nbrs[k]
                r = sqrt(sep(x, i, j, box, per, dim, dx))
                for side in range(2):
                    hh = h[i] if side == 0 else h[j]
                    q = r / hh
                    if q >= 1.0:
                        continue
                    omq = 1.0 - q
                    omq2 = omq * omq
                    ck = c / hpow(hh, dim)
                    w = (1.0 + 3.0 * q) * omq2 * omq
                    if side == 0:
                        rho[i] += m[j] * ck * w
                        if derivative:
                            drho[i] += m[j] * (-(ck / hh) * (dim * w - 12.0 * q * q * omq2))
                    else:
                        rho[j] += m[i] * ck * w
                        if derivative:
                            drho[j] += m[i] * (-(ck / hh) * (dim * w - 12.0 * q * q * omq2))


def long_derivatives(const double[:, ::1] x, const double[::1] m, const double[::1] box,
                     const int[::1] per, const int64_t[::1] offsets, const int[::1] nbrs,
                     const double[::1] H, int dim, double[:, ::1] grad, double[::1] lap):
    """grad rho_L and lap rho_L, each particle with its own H_i (self term in lap)."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a
    cdef double c = kernel_c(dim), dx[3], r, q, omq, ck, fi, fj, hh
    with nogil:
        for i in range(n):
            ck = c / hpow(H[i], dim)
            lap[i] = m[i] * (-12.0 * ck * dim / (H[i] * H[i]))
            for a in range(dim):
                grad[i, a] = 0.0
        for i in range(n):
            for k in range(offsets[i], offsets[i + 1]):
                j = nbrs[k]
                r = sqrt(sep(x, i, j, box, per, dim, dx))
                fi = grad_factor(r, H[i], c, dim)
                fj = grad_factor(r, H[j], c, dim)
                for a in range(dim):
                    grad[i, a] += m[j] * fi * dx[a]
                    grad[j, a] -= m[i] * fj * dx[a]
                hh = H[i]
                q = r / hh
                if q < 1.0:
                    omq = 1.0 - q
                    lap[i] += m[j] * (-12.0 * c / hpow(hh, dim) * omq
                                      * ((1.0 - 3.0 * q) + (dim - 1) * omq) / (hh * hh))
                hh = H[j]
                q = r / hh
                if q < 1.0:
                    omq = 1.0 - q
                    lap[j] += m[i] * (-12.0 * c / hpow(hh, dim) * omq
                                      * ((1.0 - 3.0 * q) + (dim - 1) * omq) / (hh * hh))


def gradients(const double[:, ::1] x, const double[:, ::1] v, const double[::1] m,
              const double[::1] rho, const double[::1] omega, const double[::1] T,
              const double[::1] box, const int[::1] per, const int64_t[::1] offsets,
              const int[::1] nbrs, const double[::1] h, int dim, bint velocity,
              bint temperature, double[:, :, ::1] grad_v, double[:, ::1] grad_T):
    """grad_v_i = 1/(Omega_i rho_i) sum_j m_j g_i (v_j - v_i); grad_T_i = sum_j m_j/rho_j (T_j - T_i) g_i."""
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a, b
    cdef double c = kernel_c(dim), dx[3], r2, r, fi, fj, dT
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
                fi = grad_factor(r, h[i], c, dim)
                fj = grad_factor(r, h[j], c, dim)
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
          double[:, ::1] acc, double[::1] dudt):
    """Grad-h pair sums (see vdwsph.adaptive.rates) from per-particle factors.

    ``A_s`` = p_short / (Omega rho^2), ``B_s`` = tau_short / (Omega rho^2),
    ``jq`` = J / (Omega rho^2), ``A_l`` = p_long / (Omega_L rho_L^2),
    ``b_l`` = w / rho_L (rank-one long tensor root); flags say which are given.
    """
    cdef Py_ssize_t n = x.shape[0], i, j, k
    cdef int a
    cdef double c = kernel_c(dim), dx[3], gi[3], gj[3], fi[3], fj[3], vij[3]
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
                    Fi = grad_factor(r, h[i], c, dim)
                    Fj = grad_factor(r, h[j], c, dim)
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
                    Fi = grad_factor(r, H[i], c, dim)
                    Fj = grad_factor(r, H[j], c, dim)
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
