# cython: language_level=3
"""Cython loops of the variable smoothing length (grad-h) passes.

The formulas are those of :mod:`vdwsph.adaptive` (the NumPy reference these
loops are tested against, to round-off), written as functions of one pair
in _pair_physics.pxd with those of the fixed-h loops: every particle has its
own kernel support, each listed pair (i, j) of the CSR half list is visited once and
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

from libc.math cimport sqrt
from libc.stdint cimport int64_t

import numpy as np

from ._pair_physics cimport (
    gradh_density, gradh_dwdh, gradh_gradient_pair, gradh_heat, gradh_laplacian, gradh_monaghan_pi,
    gradh_pressure, gradh_temperature_gradient_pair, gradh_velocity_gradient_pair,
    gradh_viscous_force, gradient_factor, hpow, kernel_constant as kernel_c,
    kernel_lap as lappoly, kernel_slope as slope, kernel_w as shape,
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
    cdef double c = kernel_c(dim, kind), dx[3], gi[3], gj[3], fi[3], fj[3], vij[3], fv[3]
    cdef double r2, r, Fi, Fj, ei, ej, s, vdx, pi, f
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
                    Fi = gradient_factor(r, h[i], c, dim, kind)
                    Fj = gradient_factor(r, h[j], c, dim, kind)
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
                        s = gradh_heat(dim, &jq[i, 0], &jq[j, 0], gi, gj)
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
                    Fi = gradient_factor(r, H[i], c, dim, kind)
                    Fj = gradient_factor(r, H[j], c, dim, kind)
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
