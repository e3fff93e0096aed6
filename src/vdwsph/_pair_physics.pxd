# cython: language_level=3
# The physics of one pair, for the Cython pair loops (_pairs.pyx, fixed
# smoothing lengths, and _adaptive.pyx, each particle with its own support).
#
# Every pair formula of the Cython passes is written here once, as an inline
# function of one pair's values; the loop drivers gather the pairs, call
# these and scatter the results to both particles, and know nothing of the
# physics.  The formulas are those of docs/engine.md and vdwsph.kernels (the
# NumPy reference, vdwsph.backends.numpy_backend, and vdwsph.adaptive for the
# grad-h forms).  Their floating-point operations are written in the order
# the results depend on: changing an association changes the bits of every
# run, so keep it.
#
# Vectors have three components (a 2D system has exact zeros in z) in the
# fixed-h passes and ``dim`` in the grad-h ones.
#
# Two formulas have a fixed-h and a grad-h form, each written once: Monaghan's
# viscosity (monaghan_pi: one fraction with the pair's h; gradh_monaghan_pi:
# hbar and the mean of both gradients) and Lucy's kernel, whose fixed-h
# column loops apply C first (lucy_norm, lucy_w, lucy_f, lucy_lap) where the
# grad-h passes multiply C_d / h^d by the shape (kernel_constant, kernel_w,
# kernel_f, kernel_lap): the association differs, and with it the rounding,
# so each keeps the one its results were made with.
#
# Kernel (Lucy's, kind 0; the Wendland C2, C4, C6 kernels are kinds 1, 2, 3,
# the indices of vdwsph.kernels.KERNELS), q = r/h < 1, C = C_d / h^d:
#
#     W     = C w(q)
#     F     = (dW/dr)/r = (C/h^2) a (1 - q)^k P_F(q)    (grad_i W_ij = F dx_ij)
#     lapW  = (C/h^2) a (1 - q)^(k-1) [P_2(q) + (d - 1)(1 - q) P_F(q)]
#
# Lucy: w = (1 + 3q)(1 - q)^3, a = -12, P_F = 1, k = 2, P_2 = 1 - 3q.

from libc.math cimport M_PI, fabs


# ---------------------------------------------------------------------------
# Kernel factors

cdef enum:
    LUCY = 0
    WENDLAND_C2 = 1
    WENDLAND_C4 = 2
    WENDLAND_C6 = 3


cdef inline double hpow(double h, int dim) noexcept nogil:
    """h^d."""
    if dim == 3:
        return h * h * h
    if dim == 2:
        return h * h
    return h


cdef inline double kernel_constant(int dim, int kind) noexcept nogil:
    """C_d = C h^d of kernel ``kind``."""
    if kind == WENDLAND_C2:
        return 1.5 if dim == 1 else (7.0 / M_PI if dim == 2 else 21.0 / (2.0 * M_PI))
    if kind == WENDLAND_C4:
        return 27.0 / 16.0 if dim == 1 else (9.0 / M_PI if dim == 2 else 495.0 / (32.0 * M_PI))
    if kind == WENDLAND_C6:
        return 15.0 / 8.0 if dim == 1 else (78.0 / (7.0 * M_PI) if dim == 2
                                            else 1365.0 / (64.0 * M_PI))
    return 1.25 if dim == 1 else (5.0 / M_PI if dim == 2 else 105.0 / (16.0 * M_PI))


cdef inline double lucy_norm(double h, int dim) noexcept nogil:
    """C of Lucy's kernel as the fixed-h passes form it (C_d over h^d in one division)."""
    if dim == 1:
        return 5.0 / (4.0 * h)
    if dim == 2:
        return 5.0 / (M_PI * h * h)
    return 105.0 / (16.0 * M_PI * h * h * h)


cdef inline double kernel_norm(double h, int dim, int kind) noexcept nogil:
    """C of kernel ``kind`` in the fixed-h passes (the grad-h ones take C_d / h^d)."""
    if kind == LUCY:
        return lucy_norm(h, dim)
    return kernel_constant(dim, kind) / hpow(h, dim)


cdef inline double kernel_slope(int kind) noexcept nogil:
    """a of F = (C/h^2) a (1 - q)^k P_F(q)."""
    if kind == WENDLAND_C2:
        return -20.0
    if kind == WENDLAND_C4:
        return -56.0 / 3.0
    if kind == WENDLAND_C6:
        return -22.0
    return -12.0


cdef inline double wendland_w(int kind, double q) noexcept nogil:
    """w(q) = W / C of a Wendland kernel (kind 1, 2 or 3) at q < 1."""
    cdef double omq = 1.0 - q, o2 = omq * omq
    if kind == WENDLAND_C2:
        return o2 * o2 * (1.0 + 4.0 * q)
    if kind == WENDLAND_C4:
        return o2 * o2 * o2 * (1.0 + q * (6.0 + q * (35.0 / 3.0)))
    return o2 * o2 * o2 * o2 * (1.0 + q * (8.0 + q * (25.0 + 32.0 * q)))


cdef inline double wendland_f(int kind, double q) noexcept nogil:
    """(1 - q)^k P_F(q) = F h^2 / (a C) of a Wendland kernel (kind 1, 2 or 3) at q < 1."""
    cdef double omq = 1.0 - q, o2 = omq * omq
    if kind == WENDLAND_C2:
        return o2 * omq
    if kind == WENDLAND_C4:
        return o2 * o2 * omq * (1.0 + 5.0 * q)
    return o2 * o2 * o2 * omq * (1.0 + q * (7.0 + 16.0 * q))


cdef inline double wendland_lap(int kind, double q, double dim1) noexcept nogil:
    """lapW h^2 / (a C) of a Wendland kernel (kind 1, 2 or 3) at q < 1; dim1 = d - 1."""
    cdef double omq = 1.0 - q, o2 = omq * omq
    if kind == WENDLAND_C2:
        return o2 * ((1.0 - 4.0 * q) + dim1 * omq)
    if kind == WENDLAND_C4:
        return o2 * o2 * ((1.0 + q * (4.0 - 35.0 * q)) + dim1 * omq * (1.0 + 5.0 * q))
    return o2 * o2 * o2 * ((1.0 + q * (6.0 - q * (15.0 + 160.0 * q)))
                           + dim1 * omq * (1.0 + q * (7.0 + 16.0 * q)))


cdef inline double kernel_w(int kind, double q) noexcept nogil:
    """w(q) = W / C of kernel ``kind`` at q < 1 (Lucy: (1 + 3q)(1 - q)^3)."""
    cdef double omq
    if kind == LUCY:
        omq = 1.0 - q
        return (1.0 + 3.0 * q) * (omq * omq) * omq
    return wendland_w(kind, q)


cdef inline double kernel_f(int kind, double q) noexcept nogil:
    """(1 - q)^k P_F(q) = F h^2 / (a C) of kernel ``kind`` at q < 1 (Lucy: (1 - q)^2)."""
    cdef double omq
    if kind == LUCY:
        omq = 1.0 - q
        return omq * omq
    return wendland_f(kind, q)


cdef inline double kernel_lap(int kind, double q, double dim1) noexcept nogil:
    """lapW h^2 / (a C) of kernel ``kind`` at q < 1; dim1 = d - 1."""
    cdef double omq
    if kind == LUCY:
        omq = 1.0 - q
        return omq * ((1.0 - 3.0 * q) + dim1 * omq)
    return wendland_lap(kind, q, dim1)


# Lucy's W, F and lapW with C (w0) and a C / h^2 (f0) applied, as the fixed-h
# passes evaluate them in loops the compiler vectorises (the constant first).

cdef inline double lucy_w(double w0, double q) noexcept nogil:
    """W = C (1 + 3q)(1 - q)^3; w0 = C."""
    cdef double omq = 1.0 - q
    return w0 * (1.0 + 3.0 * q) * omq * omq * omq


cdef inline double lucy_f(double f0, double q) noexcept nogil:
    """F = (-12 C / h^2)(1 - q)^2; f0 = -12 C / h^2."""
    cdef double omq = 1.0 - q
    return f0 * omq * omq


cdef inline double lucy_lap(double f0, double q, double dim1) noexcept nogil:
    """lapW = (-12 C / h^2)(1 - q)[(1 - 3q) + (d - 1)(1 - q)]; f0 = -12 C / h^2."""
    cdef double omq = 1.0 - q
    return f0 * omq * ((1.0 - 3.0 * q) + dim1 * omq)


cdef inline double gradient_factor(double r, double h, double c, int dim, int kind) noexcept nogil:
    """F(r, h), zero beyond the support; c = C_d (the grad-h passes)."""
    cdef double q = r / h
    if q >= 1.0:
        return 0.0
    return kernel_slope(kind) * c / hpow(h, dim) * kernel_f(kind, q) / (h * h)


cdef inline void kernel_gradient(double F, double dx, double dy, double dz,
                                 double* g) noexcept nogil:
    """g = grad_i W_ij = F dx_ij."""
    g[0] = F * dx
    g[1] = F * dy
    g[2] = F * dz


# ---------------------------------------------------------------------------
# Densities: rho_i = sum_j m_j W_ij (self term apart), the long density's
# gradient grad rho_i = sum_j m_j F_ij dx_ij and Laplacian sum_j m_j lapW_ij.
# Each pair adds to i (into a sum the loop keeps) and to j (its accumulator).

cdef inline void kernel_sum_pair(double mi, double mj, double value, double* sum_i,
                                 double* acc_j) noexcept nogil:
    """A kernel sum's pair: sum_i += m_j X_ij, acc_j += m_i X_ij (X = W or lapW, symmetric)."""
    sum_i[0] += mj * value
    acc_j[0] += mi * value


cdef inline void density_gradient_pair(double mi, double mj, double F, double dx, double dy,
                                       double dz, double* grad_i, double* acc_j) noexcept nogil:
    """grad rho's pair: grad_i += m_j F dx_ij, acc_j -= m_i F dx_ij (dx_ji = -dx_ij)."""
    grad_i[0] += mj * F * dx
    grad_i[1] += mj * F * dy
    grad_i[2] += mj * F * dz
    acc_j[0] -= mi * F * dx
    acc_j[1] -= mi * F * dy
    acc_j[2] -= mi * F * dz


cdef inline double shift_factor(double rho_i, double rho_j, double F) noexcept nogil:
    """Particle shifting's pair factor 2 F / (rho_i + rho_j) (vdwsph.shifting): the raw shift
    of i gets -A h^2 m_j of it times dx_ij, that of j +A h^2 m_i of it."""
    return 2.0 / (rho_i + rho_j) * F


# ---------------------------------------------------------------------------
# Gradients: grad_v_i = (1/rho_i) sum_j m_j g_ij (v_j - v_i)  (the 1/rho_i by
# the driver), grad_T_i = sum_j (m_j/rho_j)(T_j - T_i) g_ij; g_ji = -g_ij.

cdef inline void velocity_gradient_pair(double mi, double mj, const double* g,
                                        const double* vi, const double* vj, double* sum_i,
                                        double* acc_j) noexcept nogil:
    """sum_i[3a + b] += m_j g_a (v_j - v_i)_b and acc_j likewise with m_i (3 x 3, row-major)."""
    cdef double dv[3]
    cdef int a, b
    for b in range(3):
        dv[b] = vj[b] - vi[b]
    for a in range(3):
        for b in range(3):
            sum_i[3 * a + b] += mj * g[a] * dv[b]
            acc_j[3 * a + b] += mi * g[a] * dv[b]


cdef inline void temperature_gradient_pair(double dT, double vol_i, double vol_j,
                                           const double* g, double* sum_i,
                                           double* acc_j) noexcept nogil:
    """sum_i += (m_j/rho_j) dT g, acc_j += (m_i/rho_i) dT g; dT = T_j - T_i, vol = m/rho."""
    cdef double wj = vol_j * dT, wi = vol_i * dT
    cdef int a
    for a in range(3):
        sum_i[a] += wj * g[a]
        acc_j[a] += wi * g[a]


# ---------------------------------------------------------------------------
# Rates.  A pair gives the force per unit m_i m_j, f_ij (particle i gets
# -m_j f_ij, particle j +m_i f_ij), and the work e_ij and heat s_ij:
# du_i/dt gets m_j (e_ij - s_ij), du_j/dt gets m_i (e_ij + s_ij).
#
# Short scale (kernel h): f = (A_i + A_j + Pi_ij) g + (B_i + B_j).g,
# A = p/rho^2, B = tau/rho^2; e = v_ij.f / 2; s = (Q_i + Q_j).g, Q = J/rho^2.
# Long scale (kernel H): f = (A_i + A_j) g + (b_i b_i^T + b_j b_j^T).g,
# A = p_long/rho_long^2, b = w/rho_long (tau_long = w w^T); e = v_ij.f / 2.

cdef inline double approach(double vi0, double vi1, double vi2, const double* vj, double dx,
                            double dy, double dz) noexcept nogil:
    """v_ij.dx_ij (negative when the pair approaches)."""
    return (vi0 - vj[0]) * dx + (vi1 - vj[1]) * dy + (vi2 - vj[2]) * dz


cdef inline double monaghan_pi(double vdx, double r2, double h, double eps2, double alpha,
                               double beta, double c_sum, double rho_sum) noexcept nogil:
    """Monaghan's Pi_ij, which enters the force exactly like an extra p/rho^2.

    Pi = (beta mu - alpha cbar) mu / rhobar with mu = h vdx / den,
    den = r^2 + eps^2, eps^2 = 0.01 h^2 (``eps2``), zero for receding pairs;
    as one fraction it costs one division:
        Pi = 2 h vdx (beta h vdx - alpha cbar den) / (den^2 (rho_i + rho_j)).
    ``c_sum`` = c_i + c_j (read only with alpha > 0), ``rho_sum`` = rho_i + rho_j.
    """
    # vdx = 0 for receding pairs without a branch: (vdx - |vdx|)/2 is vdx
    # (exactly) when negative and 0 otherwise.
    cdef double hv = 0.5 * h * (vdx - fabs(vdx)), den = r2 + eps2, s = beta * hv
    if alpha > 0.0:
        s -= alpha * 0.5 * c_sum * den
    return 2.0 * hv * s / (den * den * rho_sum)


cdef inline double short_pressure(double A, double F, double vdx, const double* g,
                                  double* f) noexcept nogil:
    """f = A g, A = A_i + A_j + Pi_ij; returns e = A F v_ij.dx_ij / 2 (= v_ij.f / 2)."""
    cdef int a
    for a in range(3):
        f[a] = A * g[a]
    return 0.5 * A * F * vdx


cdef inline void tensor_g(const double* bi, const double* bj, const double* g,
                          double* bg) noexcept nogil:
    """bg = (B_i + B_j).g, bg_a = sum_b B_ab g_b, for 3 x 3 row-major B."""
    cdef int a
    for a in range(3):
        bg[a] = ((bi[3 * a] + bj[3 * a]) * g[0] + (bi[3 * a + 1] + bj[3 * a + 1]) * g[1]
                 + (bi[3 * a + 2] + bj[3 * a + 2]) * g[2])


# The short tensor part writes (B_i + B_j).g to ``bg``, storage of the
# caller's.  Where that array lives decides how the C compiler pairs the
# operations of the loop into vector and fused multiply-add instructions
# (-ffp-contract=fast), and so the rounding of the results: with the array in
# the rates loop's frame the loop compiles to the instructions, and the bits,
# it had before these functions were apart from it (the long tensor part
# keeps its own, as it had then).

cdef inline double short_tensor(const double* bi, const double* bj, const double* g,
                                const double* vij, double* f, double* bg) noexcept nogil:
    """f += bg = (B_i + B_j).g (the short tensor part); returns its work v_ij.bg / 2."""
    cdef int a
    tensor_g(bi, bj, g, bg)
    for a in range(3):
        f[a] += bg[a]
    return 0.5 * (vij[0] * bg[0] + vij[1] * bg[1] + vij[2] * bg[2])


cdef inline double heat_conduction(const double* qi, const double* qj,
                                   const double* g) noexcept nogil:
    """s = (Q_i + Q_j).g, Q = J/rho^2 (the conducted heat of the pair)."""
    cdef double s = 0.0
    cdef int a
    for a in range(3):
        s += (qi[a] + qj[a]) * g[a]
    return s


# ---------------------------------------------------------------------------
# The coefficient block of the fixed-h rate pass
#
# ``coef`` is the coefficient block, in the order of
# vdwsph.terms.pair_coefficients, as a struct of its named slots (passed by
# value, so that the compiler keeps them in registers).  rates_row
# (_pairs.pyx) calls short_factor per short pair: a new pair term with a
# coefficient that acts as a scalar factor of g (as Monaghan's Pi does) adds
# its slot to Coefficients and to PAIR_SLOTS, writes its formula above, adds
# it to short_factor and is on when its slot is non-zero.

cdef struct Coefficients:
    double av_alpha
    double av_beta

cdef enum:
    PAIR_SLOTS = 2  # the fields of Coefficients


cdef inline bint monaghan_on(Coefficients coef) noexcept nogil:
    """Whether Monaghan's viscosity is on: alpha or beta > 0."""
    return coef.av_alpha > 0.0 or coef.av_beta > 0.0


cdef inline double short_factor(Coefficients coef, bint viscosity, double psum, double vdx,
                                double r2, double h, double eps2, double c_i, const double* c,
                                Py_ssize_t j, double rho_i, double rho_j) noexcept nogil:
    """The scalar factor A of a short pair: psum = A_i + A_j (p/rho^2 of both) and, with
    ``viscosity``, Monaghan's Pi (``c`` is read only with alpha > 0)."""
    cdef double A = psum
    if viscosity:
        A += monaghan_pi(vdx, r2, h, eps2, coef.av_alpha, coef.av_beta,
                         c_i + c[j] if coef.av_alpha > 0.0 else 0.0, rho_i + rho_j)
    return A


cdef inline double long_pressure(double A, const double* g, const double* vij,
                                 double* f) noexcept nogil:
    """f = A g, A = A_i + A_j of the long scale; returns e = A v_ij.g / 2."""
    cdef int a
    for a in range(3):
        f[a] = A * g[a]
    return 0.5 * A * (vij[0] * g[0] + vij[1] * g[1] + vij[2] * g[2])


cdef inline double long_tensor(const double* bi, const double* bj, const double* g,
                               const double* vij, double* f) noexcept nogil:
    """f += bg = (b_i b_i^T + b_j b_j^T).g (the rank-one long tensor by its root b); returns its work."""
    cdef double bg[3]
    cdef double bgi = bi[0] * g[0] + bi[1] * g[1] + bi[2] * g[2]
    cdef double bgj = bj[0] * g[0] + bj[1] * g[1] + bj[2] * g[2]
    cdef int a
    for a in range(3):
        bg[a] = bgi * bi[a] + bgj * bj[a]
        f[a] += bg[a]
    return 0.5 * (vij[0] * bg[0] + vij[1] * bg[1] + vij[2] * bg[2])


# ---------------------------------------------------------------------------
# The grad-h forms (vdwsph.adaptive): each particle's half of a pair with its
# own support, g_i = F(r, h_i) dx, g_j = F(r, h_j) dx, and Omega the grad-h
# factors; ``dim`` components.

cdef inline void gradh_pressure(int dim, const double* gi, const double* gj, double* fi,
                                double* fj, double Ai, double Aj, const double* Bi,
                                const double* Bj, bint has_tensor, const double* bi,
                                const double* bj, double omega_i, double omega_j,
                                bint has_root) noexcept nogil:
    """Each particle's half of the pressure force: f_i = A_i g_i + B_i.g_i (+ (b_i.g_i / Omega_i) b_i).

    B (dim x dim, row-major) and b (dim) are read only with their flags.
    """
    cdef int a, b
    cdef double si, sj
    for a in range(dim):
        fi[a] = Ai * gi[a]
        fj[a] = Aj * gj[a]
    if has_tensor:
        for a in range(dim):
            for b in range(dim):
                fi[a] += Bi[dim * a + b] * gi[b]
                fj[a] += Bj[dim * a + b] * gj[b]
    if has_root:
        si = 0.0
        sj = 0.0
        for a in range(dim):
            si += bi[a] * gi[a]
            sj += bj[a] * gj[a]
        si /= omega_i
        sj /= omega_j
        for a in range(dim):
            fi[a] += si * bi[a]
            fj[a] += sj * bj[a]


cdef inline double gradh_heat(int dim, const double* qi, const double* qj, const double* gi,
                              const double* gj) noexcept nogil:
    """s = Q_i.g_i + Q_j.g_j, Q = J/Omega (the loop divides by rho_i rho_j)."""
    cdef double s = 0.0
    cdef int a
    for a in range(dim):
        s += qi[a] * gi[a] + qj[a] * gj[a]
    return s


cdef inline double gradh_monaghan_pi(double vdx, double r2, double hi, double hj,
                                     double alpha, double beta, double c_sum, double rho_i,
                                     double rho_j) noexcept nogil:
    """Monaghan's Pi for an approaching pair (vdx < 0) with hbar = (h_i + h_j)/2.

    Pi = (beta mu - alpha cbar) mu / rhobar, mu = hbar vdx / (r^2 + 0.01 hbar^2);
    ``c_sum`` = c_i + c_j (read only with alpha > 0).
    """
    cdef double hbar = 0.5 * (hi + hj)
    cdef double mu = hbar * vdx / (r2 + 0.01 * hbar * hbar)
    cdef double pi = beta * mu * mu
    if alpha > 0:
        pi -= alpha * 0.5 * c_sum * mu
    pi /= 0.5 * (rho_i + rho_j)
    return pi


cdef inline double gradh_density(double r, double hh, double c, double a, int dim, int kind,
                                 bint derivative, double* F) noexcept nogil:
    """W(r, hh) for r < hh and, with ``derivative``, F(r, hh) into ``F``; c = C_d, a the slope."""
    cdef double q = r / hh, ck = c / hpow(hh, dim)
    cdef double w = ck * kernel_w(kind, q)
    if derivative:
        F[0] = a * ck * kernel_f(kind, q) / (hh * hh)
    return w


cdef inline double gradh_dwdh(int dim, double w, double r, double F, double hh) noexcept nogil:
    """dW/dh = -(d W + r^2 F)/h, from W and F at (r, h)."""
    return -(dim * w + r * r * F) / hh


cdef inline double gradh_laplacian(double mj, double r, double hh, double c, double a, int dim,
                                   int kind) noexcept nogil:
    """m_j lapW(r, hh) for r < hh; c = C_d, a the kernel's slope."""
    cdef double q = r / hh
    return mj * a * c / hpow(hh, dim) * kernel_lap(kind, q, dim - 1) / (hh * hh)


cdef inline void gradh_gradient_pair(int dim, double mi, double mj, double fi, double fj,
                                     const double* dx, double* grad_i,
                                     double* grad_j) noexcept nogil:
    """grad_i += m_j F(r, h_i) dx, grad_j -= m_i F(r, h_j) dx (a density gradient's pair)."""
    cdef int a
    for a in range(dim):
        grad_i[a] += mj * fi * dx[a]
        grad_j[a] -= mi * fj * dx[a]


cdef inline void gradh_velocity_gradient_pair(int dim, double mi, double mj, double fi,
                                              double fj, const double* dx, const double* vi,
                                              const double* vj, double* sum_i,
                                              double* sum_j) noexcept nogil:
    """sum_i[a, b] += m_j F_i dx_a (v_j - v_i)_b and sum_j with m_i F_j (dim x dim, row-major)."""
    cdef int a, b
    for a in range(dim):
        for b in range(dim):
            sum_i[dim * a + b] += mj * fi * dx[a] * (vj[b] - vi[b])
            sum_j[dim * a + b] += mi * fj * dx[a] * (vj[b] - vi[b])


cdef inline void gradh_temperature_gradient_pair(int dim, double mi, double mj, double rho_i,
                                                 double rho_j, double dT, double fi, double fj,
                                                 const double* dx, double* grad_i,
                                                 double* grad_j) noexcept nogil:
    """grad_i += (m_j/rho_j) dT F_i dx and grad_j += (m_i/rho_i) dT F_j dx; dT = T_j - T_i."""
    cdef int a
    for a in range(dim):
        grad_i[a] += mj / rho_j * dT * fi * dx[a]
        grad_j[a] += mi / rho_i * dT * fj * dx[a]


cdef inline double gradh_viscous_force(int dim, double pi, const double* gi, const double* gj,
                                       const double* vij, double* f) noexcept nogil:
    """f = Pi (g_i + g_j)/2 (the viscous force per m_i m_j); returns v_ij.f."""
    cdef double e = 0.0
    cdef int a
    for a in range(dim):
        f[a] = pi * 0.5 * (gi[a] + gj[a])
        e += vij[a] * f[a]
    return e
