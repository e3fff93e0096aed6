! The interaction of one pair: every pair formula of the Fortran passes, once.
!
! The row loops of pairs.f90 (fixed h) and adaptive.f90 (variable h) know
! which pairs to visit and where to add; what one pair contributes is
! written here, as pure (mostly elemental) procedures of the pair's own
! values.  The loops call them once per pair and particle side.
!
! This file is not a module of its own: it is included into the `contains`
! part of module pairs and of module adaptive (fortran/meson.build compiles
! it only through them), so that each loop and the procedures it calls are
! one compilation unit and gfortran inlines the calls.  A separate module
! would be a call per pair (gfortran does not inline across modules without
! -flto), and the kernel columns would no longer vectorise.
!
! Every expression keeps the order of operations the loops had when the
! formulas were written inline (a + b + c is (a + b) + c, and gfortran may
! fuse a * b + c), so the passes give the same bits.  Vectors have three
! slots, the third zero in 2D.  The host module supplies `dp`.
!
! Conventions (docs/engine.md): dx = x_i - x_j, r^2 = dx.dx, F = (dW/dr)/r,
! g = F dx = grad_i W_ij, v_ij = v_i - v_j.

  ! ------------------------------------------------------ kernel factors
  ! Lucy's quartic with q = r/h < 1, C its normalisation and f = F(0, h) =
  ! -12 C / h^2, from r^2 and ih = 1/h (the Wendland kernels are the loops
  ! wendland_w, wendland_f, wendland_lap of module kernels).

  ! W = C (1 + 3q)(1 - q)^3.
  elemental real(dp) function lucy_w(c, ih, r2) result(w)
    real(dp), intent(in) :: c, ih, r2
    real(dp) :: q, omq
    q = sqrt(r2) * ih
    omq = 1.0_dp - q
    w = c * (1.0_dp + 3.0_dp * q) * omq * omq * omq
  end function lucy_w

  ! F = (dW/dr)/r = f (1 - q)^2.
  elemental real(dp) function lucy_f(f, ih, r2) result(fr)
    real(dp), intent(in) :: f, ih, r2
    real(dp) :: omq
    omq = 1.0_dp - sqrt(r2) * ih
    fr = f * omq * omq
  end function lucy_f

  ! lap W = f (1 - q) [(1 - 3q) + (d - 1)(1 - q)], dm1 = d - 1.
  elemental real(dp) function lucy_lap(f, ih, dm1, r2) result(l)
    real(dp), intent(in) :: f, ih, dm1, r2
    real(dp) :: q, omq
    q = sqrt(r2) * ih
    omq = 1.0_dp - q
    l = f * omq * ((1.0_dp - 3.0_dp * q) + dm1 * omq)
  end function lucy_lap

  ! --------------------------------------------- densities and gradients

  ! What particle b adds to a's kernel sum (rho, rho_long, lap rho_long):
  ! m_b W, m_b lapW.
  elemental real(dp) function density_term(mb, w) result(s)
    real(dp), intent(in) :: mb, w
    s = mb * w
  end function density_term

  ! What b adds to component c of grad rho_long of a: m_b F dx_c (the other
  ! side subtracts its own term).
  elemental real(dp) function density_gradient_term(mb, f, dxc) result(s)
    real(dp), intent(in) :: mb, f, dxc
    s = mb * f * dxc
  end function density_gradient_term

  ! Particle shifting (src/vdwsph/shifting.py): 2 F / (rho_a + rho_b); the raw
  ! shift of a gets -A h^2 m_b of it times dx, that of b +A h^2 m_a of it.
  elemental real(dp) function shift_factor(rhoa, rhob, f) result(s)
    real(dp), intent(in) :: rhoa, rhob, f
    s = 2.0_dp / (rhoa + rhob) * f
  end function shift_factor

  ! What b adds to rho_a grad v of a: s(:, c) = (m_b g_c) (v_j - v_i),
  ! i.e. grad_v[a, c, e] += m_b g_c dv_e with dv = v_j - v_i.
  pure function velocity_gradient_term(mb, g, dv) result(s)
    real(dp), intent(in) :: mb, g(3), dv(3)
    real(dp) :: s(3, 3)
    integer :: c
    do c = 1, 3
      s(:, c) = (mb * g(c)) * dv
    end do
  end function velocity_gradient_term

  ! What b adds to grad T of a: (m_b / rho_b) (T_j - T_i) g, mrb = m_b/rho_b.
  pure function temperature_gradient_term(mrb, dt, g) result(s)
    real(dp), intent(in) :: mrb, dt, g(3)
    real(dp) :: s(3)
    s = (mrb * dt) * g
  end function temperature_gradient_term

  ! ------------------------------------------------------------- rates

  ! v_ij . dx (negative for an approaching pair).
  pure real(dp) function approach(vi, vj, dx) result(vdx)
    real(dp), intent(in) :: vi(3), vj(3), dx(3)
    vdx = (vi(1) - vj(1)) * dx(1) + (vi(2) - vj(2)) * dx(2) + (vi(3) - vj(3)) * dx(3)
  end function approach

  ! Monaghan's artificial viscosity Pi_ij, the term it adds to the pair's
  ! scalar pressure factor A: with mu = h vdx / den, den = r^2 + eps^2 and
  ! vdx = v_ij.dx if the pair approaches (0 otherwise, so no branch),
  ! Pi = (beta mu - alpha cbar) mu / rhobar, formed as one fraction
  !   2 h vdx (beta h vdx - alpha cbar den) / (den^2 (rho_i + rho_j)).
  ! linear: alpha > 0; then ci and c(j) are the signal speeds (c is read
  ! only then: without it, it may be a size-1 stand-in).
  pure real(dp) function monaghan(vdx, r2, eps2, h, alpha, beta, linear, ci, c, j, rhoi, rhoj) &
      result(piv)
    real(dp), intent(in) :: vdx, r2, eps2, h, alpha, beta, ci, c(*), rhoi, rhoj
    logical, intent(in) :: linear
    integer, intent(in) :: j
    real(dp) :: hv, den, s
    hv = h * min(vdx, 0.0_dp)
    den = r2 + eps2
    s = beta * hv
    if (linear) s = s - alpha * 0.5_dp * (ci + c(j)) * den
    piv = 2.0_dp * hv * s / (den * den * (rhoi + rhoj))
  end function monaghan

  ! The scalar pressure force of a pair, A g (A = p_i/rho_i^2 + p_j/rho_j^2
  ! of either scale, plus Pi on the short one), and its work
  ! (1/2) A F v_ij.dx, the share of each side's du/dt.
  pure function scalar_force(a, g) result(fv)
    real(dp), intent(in) :: a, g(3)
    real(dp) :: fv(3)
    fv = a * g
  end function scalar_force

  pure real(dp) function scalar_work(a, f, vdx) result(e)
    real(dp), intent(in) :: a, f, vdx
    e = 0.5_dp * a * f * vdx
  end function scalar_work

  ! The tensor part of the short force (the viscous and short square-gradient
  ! stress): (B_i + B_j).g with B(b, a) = tau[a, b] / rho^2, so that
  ! (B.g)_a = sum_b B[a, b] g_b.
  pure function tensor_force(bi, bj, g) result(tg)
    real(dp), intent(in) :: bi(3, 3), bj(3, 3), g(3)
    real(dp) :: tg(3)
    integer :: a
    tg = 0.0_dp
    do a = 1, 3
      tg(a) = tg(a) + sum((bi(:, a) + bj(:, a)) * g)
    end do
  end function tensor_force

  ! The work of a force f on a pair, the share of each side's du/dt:
  ! (1/2) v_ij.f.
  pure real(dp) function pair_work(vij, f) result(e)
    real(dp), intent(in) :: vij(3), f(3)
    e = 0.5_dp * (vij(1) * f(1) + vij(2) * f(2) + vij(3) * f(3))
  end function pair_work

  ! Heat conduction: (J_i/rho_i^2 + J_j/rho_j^2).g; i loses it, j gains it.
  pure real(dp) function heat_term(ji, jj, g) result(sq)
    real(dp), intent(in) :: ji(3), jj(3), g(3)
    sq = (ji(1) + jj(1)) * g(1) + (ji(2) + jj(2)) * g(2) + (ji(3) + jj(3)) * g(3)
  end function heat_term

  ! The long square-gradient tensor through its root: tau_L / rho_L^2 =
  ! b b^T, so (b_i b_i^T + b_j b_j^T).g = (b_i.g) b_i + (b_j.g) b_j, added
  ! to the long scalar force fv.
  pure subroutine add_root_force(bi, bj, g, fv)
    real(dp), intent(in) :: bi(3), bj(3), g(3)
    real(dp), intent(inout) :: fv(3)
    fv = fv + (bi(1) * g(1) + bi(2) * g(2) + bi(3) * g(3)) * bi &
         + (bj(1) * g(1) + bj(2) * g(2) + bj(3) * g(3)) * bj
  end subroutine add_root_force

  ! ------------------------- the coefficient block of the fixed-h rate pass
  ! coef is the coefficient block, in the order of
  ! vdwsph.terms.pair_coefficients (1 av_alpha, 2 av_beta).  The row loop
  ! of the fixed-h rate pass (rate_rows in pairs.f90) calls short_factor per
  ! short pair: a new pair term with a coefficient that acts as a scalar
  ! factor of g (as Monaghan's Pi does) writes its formula above, adds it
  ! there and reads its slot of coef (on when that slot is non-zero).

  ! Whether Monaghan's viscosity is on (visc: alpha or beta > 0) and its
  ! linear term (linear: alpha > 0 and the signal speeds given, have_c).
  pure subroutine coefficient_switches(coef, have_c, visc, linear)
    real(dp), intent(in) :: coef(:)
    logical, intent(in) :: have_c
    logical, intent(out) :: visc, linear
    integer, parameter :: alpha = 1, beta = 2
    linear = coef(alpha) > 0.0_dp .and. have_c
    visc = linear .or. coef(beta) > 0.0_dp
  end subroutine coefficient_switches

  ! The scalar factor A of a short pair: psum = p_i/rho_i^2 + p_j/rho_j^2
  ! and, if visc, Monaghan's Pi (arguments as monaghan's).
  pure real(dp) function short_factor(coef, visc, linear, psum, vdx, r2, eps2, h, ci, c, j, &
                                      rhoi, rhoj) result(a)
    real(dp), intent(in) :: coef(:), psum, vdx, r2, eps2, h, ci, c(*), rhoi, rhoj
    logical, intent(in) :: visc, linear
    integer, intent(in) :: j
    integer, parameter :: alpha = 1, beta = 2
    a = psum
    if (visc) a = a + monaghan(vdx, r2, eps2, h, coef(alpha), coef(beta), linear, ci, c, j, &
                               rhoi, rhoj)
  end function short_factor

  ! ================================================= variable h (adaptive.f90)
  ! Each particle's half of a pair with its own support, for the grad-h
  ! loops.  These are the terms above in the order of operations those loops
  ! have always had (so their bits stay); written the way of the fixed-h
  ! terms they would differ in the last bits.

  ! -------------------------------------------- kernel factors, any kernel
  ! With q = r/h < 1: W = C kshape, F = (a C / h^2) fpoly,
  ! lapW = (a C / h^2) lappoly (C = kernel_norm, a = kernel_slope).

  ! W / C at q < 1 of kernel kind (0 Lucy, 1-3 Wendland C2, C4, C6).
  pure function kshape(kind, q) result(w)
    integer(4), intent(in) :: kind
    real(dp), intent(in) :: q
    real(dp) :: w, omq, o2
    omq = 1.0_dp - q
    o2 = omq * omq
    select case (kind)
    case (1)
      w = o2 * o2 * (1.0_dp + 4.0_dp * q)
    case (2)
      w = o2 * o2 * o2 * (1.0_dp + q * (6.0_dp + q * (35.0_dp / 3.0_dp)))
    case (3)
      w = o2 * o2 * o2 * o2 * (1.0_dp + q * (8.0_dp + q * (25.0_dp + 32.0_dp * q)))
    case default
      w = (1.0_dp + 3.0_dp * q) * o2 * omq
    end select
  end function kshape

  ! F h^2 / (a C) = (1 - q)^k P_F(q) at q < 1.
  pure function fpoly(kind, q) result(p)
    integer(4), intent(in) :: kind
    real(dp), intent(in) :: q
    real(dp) :: p, omq, o2
    omq = 1.0_dp - q
    o2 = omq * omq
    select case (kind)
    case (1)
      p = o2 * omq
    case (2)
      p = o2 * o2 * omq * (1.0_dp + 5.0_dp * q)
    case (3)
      p = o2 * o2 * o2 * omq * (1.0_dp + q * (7.0_dp + 16.0_dp * q))
    case default
      p = o2
    end select
  end function fpoly

  ! lapW h^2 / (a C) at q < 1, dm1 = d - 1.
  pure function lappoly(kind, q, dm1) result(p)
    integer(4), intent(in) :: kind
    real(dp), intent(in) :: q, dm1
    real(dp) :: p, omq, o2
    omq = 1.0_dp - q
    o2 = omq * omq
    select case (kind)
    case (1)
      p = o2 * ((1.0_dp - 4.0_dp * q) + dm1 * omq)
    case (2)
      p = o2 * o2 * ((1.0_dp + q * (4.0_dp - 35.0_dp * q)) + dm1 * omq * (1.0_dp + 5.0_dp * q))
    case (3)
      p = o2 * o2 * o2 * ((1.0_dp + q * (6.0_dp - q * (15.0_dp + 160.0_dp * q))) &
                          + dm1 * omq * (1.0_dp + q * (7.0_dp + 16.0_dp * q)))
    case default
      p = omq * ((1.0_dp - 3.0_dp * q) + dm1 * omq)
    end select
  end function lappoly

  ! F(r, h) = (dW/dr)/r of one half (0 beyond the support).
  pure function grad_factor(r, h, d, kind) result(f)
    real(dp), intent(in) :: r, h
    integer(4), intent(in) :: d, kind
    real(dp) :: f, q
    q = r / h
    if (q < 1.0_dp) then
      f = kernel_slope(kind) * kernel_norm(h, d, kind) * fpoly(kind, q) / (h * h)
    else
      f = 0.0_dp
    end if
  end function grad_factor

  ! W(r, h) and dW/dh = -(d W + r^2 F)/h for one half of a pair.
  pure subroutine value_and_dh(r, h, d, kind, w, dwdh)
    real(dp), intent(in) :: r, h
    integer(4), intent(in) :: d, kind
    real(dp), intent(out) :: w, dwdh
    real(dp) :: q
    q = r / h
    if (q >= 1.0_dp) then
      w = 0.0_dp
      dwdh = 0.0_dp
      return
    end if
    w = kernel_norm(h, d, kind) * kshape(kind, q)
    dwdh = -(d * w + r * r * grad_factor(r, h, d, kind)) / h
  end subroutine value_and_dh

  ! lapW(r, h) of one half (0 beyond the support).
  pure function laplacian(r, h, d, kind) result(l)
    real(dp), intent(in) :: r, h
    integer(4), intent(in) :: d, kind
    real(dp) :: l, q
    q = r / h
    if (q < 1.0_dp) then
      l = kernel_slope(kind) * kernel_norm(h, d, kind) * lappoly(kind, q, real(d - 1, dp)) &
          / (h * h)
    else
      l = 0.0_dp
    end if
  end function laplacian

  ! ------------------------------------------------------ pair terms

  ! What b adds to grad rho_L of a, one component: m_b F_a dx_c.
  elemental real(dp) function half_density_gradient(mb, f, dxc) result(s)
    real(dp), intent(in) :: mb, f, dxc
    s = mb * f * dxc
  end function half_density_gradient

  ! What b adds to grad_v[a, c, e] of a (before the 1/(Omega rho) factor):
  ! m_b F_a dx_c (v_j - v_i)_e.
  elemental real(dp) function half_velocity_gradient(mb, f, dxc, dve) result(s)
    real(dp), intent(in) :: mb, f, dxc, dve
    s = mb * f * dxc * dve
  end function half_velocity_gradient

  ! What b adds to grad T of a, one component: m_b / rho_b (T_j - T_i) F_a dx_c.
  elemental real(dp) function half_temperature_gradient(mb, rhob, dt, f, dxc) result(s)
    real(dp), intent(in) :: mb, rhob, dt, f, dxc
    s = mb / rhob * dt * f * dxc
  end function half_temperature_gradient

  ! Each particle's own half of a pair's pressure force, f_i = A_i g_i + B_i.g_i (+ rank one).
  pure subroutine halves(d, gi, gj, ai, aj, bi, bj, tensor, wi, wj, oi, oj, root, fi, fj)
    integer(4), intent(in) :: d
    real(dp), intent(in) :: gi(3), gj(3), ai, aj, bi(d, d), bj(d, d), wi(d), wj(d), oi, oj
    logical, intent(in) :: tensor, root
    real(dp), intent(out) :: fi(3), fj(3)
    integer :: a
    fi = ai * gi
    fj = aj * gj
    if (tensor) then
      do a = 1, d
        ! (B.g)_a = sum_b B[a, b] g_b, and B[a, b] of the C array is b_s(b, a, i) here
        fi(a) = fi(a) + sum(bi(:, a) * gi(1:d))
        fj(a) = fj(a) + sum(bj(:, a) * gj(1:d))
      end do
    end if
    if (root) then
      fi(1:d) = fi(1:d) + (sum(wi * gi(1:d)) / oi) * wi
      fj(1:d) = fj(1:d) + (sum(wj * gj(1:d)) / oj) * wj
    end if
  end subroutine halves

  ! The work of one half's force f on the pair: v_ij.f (three slots).
  pure real(dp) function half_work(vij, f) result(e)
    real(dp), intent(in) :: vij(3), f(3)
    e = sum(vij * f)
  end function half_work

  ! Heat conduction of a pair with each side's own gradient:
  ! jq_i.g_i + jq_j.g_j (jq = J/Omega; the loop divides by rho_i rho_j);
  ! i loses it, j gains it.
  pure real(dp) function half_heat(d, jqi, jqj, gi, gj) result(s)
    integer(4), intent(in) :: d
    real(dp), intent(in) :: jqi(d), jqj(d), gi(3), gj(3)
    s = sum(jqi * gi(1:d)) + sum(jqj * gj(1:d))
  end function half_heat

  ! Monaghan's viscosity of an approaching pair with the mean support
  ! hbar: mu = hbar vdx / (r^2 + 0.01 hbar^2), Pi = (beta mu - alpha cbar) mu
  ! / rhobar, and its force Pi (g_i + g_j)/2.  c(i), c(j) are read only if
  ! alpha > 0 (without it c may be a size-1 stand-in).
  pure subroutine half_viscosity(vdx, r2, hi, hj, alpha, beta, c, i, j, rhoi, rhoj, gi, gj, f)
    real(dp), intent(in) :: vdx, r2, hi, hj, alpha, beta, c(*), rhoi, rhoj, gi(3), gj(3)
    integer, intent(in) :: i, j
    real(dp), intent(out) :: f(3)
    real(dp) :: hbar, mu, piv
    hbar = 0.5_dp * (hi + hj)
    mu = hbar * vdx / (r2 + 0.01_dp * hbar * hbar)
    piv = beta * mu * mu
    if (alpha > 0.0_dp) piv = piv - alpha * 0.5_dp * (c(i) + c(j)) * mu
    piv = piv / (0.5_dp * (rhoi + rhoj))
    f = piv * 0.5_dp * (gi + gj)
  end subroutine half_viscosity
