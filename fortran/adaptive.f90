! Variable smoothing length (grad-h) passes: the loops of src/vdwsph/adaptive.py.
!
! Every particle has its own kernel support; each listed pair (i, j) of the CSR
! half list (0-based offsets and partners from Python) is visited once and each
! particle's half is computed with its own support (gather and scatter).  Arrays
! are Fortran views of the C-ordered Python arrays: positions x(d, n), tensors
! t(d, d, n).  Outputs are intent(inout) arrays the caller allocates, so nothing
! is copied at the boundary.  One thread.  Lucy's kernel, q = r/h < 1, C = c_d/h^d:
!   W = C (1 + 3q)(1 - q)^3,   F = (dW/dr)/r = -12 C (1 - q)^2 / h^2,
!   dW/dh = -(C/h) [d (1 + 3q)(1 - q)^3 - 12 q^2 (1 - q)^2],
!   lapW = -12 C (1 - q) [(1 - 3q) + (d - 1)(1 - q)] / h^2.
module adaptive
  use kernels, only: lucy_norm
  implicit none
  integer, parameter, private :: dp = kind(1.0d0)
contains

  pure subroutine separation(xi, xj, box, periodic, d, dx, r2)
    integer(4), intent(in) :: d, periodic(d)
    real(dp), intent(in) :: xi(d), xj(d), box(d)
    real(dp), intent(out) :: dx(3), r2
    integer :: a
    r2 = 0.0_dp
    dx = 0.0_dp
    do a = 1, d
      dx(a) = xi(a) - xj(a)
      if (periodic(a) /= 0) dx(a) = dx(a) - box(a) * anint(dx(a) / box(a))
      r2 = r2 + dx(a) * dx(a)
    end do
  end subroutine separation

  pure function grad_factor(r, h, d) result(f)
    real(dp), intent(in) :: r, h
    integer(4), intent(in) :: d
    real(dp) :: f, q
    q = r / h
    if (q < 1.0_dp) then
      f = -12.0_dp * lucy_norm(h, d) * (1.0_dp - q)**2 / (h * h)
    else
      f = 0.0_dp
    end if
  end function grad_factor

  ! m_j W(r, h) and m_j dW/dh(r, h) for one half of a pair.
  pure subroutine value_and_dh(r, h, d, w, dwdh)
    real(dp), intent(in) :: r, h
    integer(4), intent(in) :: d
    real(dp), intent(out) :: w, dwdh
    real(dp) :: q, omq, c, shape
    q = r / h
    if (q >= 1.0_dp) then
      w = 0.0_dp
      dwdh = 0.0_dp
      return
    end if
    omq = 1.0_dp - q
    c = lucy_norm(h, d)
    shape = (1.0_dp + 3.0_dp * q) * omq * omq * omq
    w = c * shape
    dwdh = -(c / h) * (d * shape - 12.0_dp * q * q * omq * omq)
  end subroutine value_and_dh

  pure function laplacian(r, h, d) result(l)
    real(dp), intent(in) :: r, h
    integer(4), intent(in) :: d
    real(dp) :: l, q, omq
    q = r / h
    if (q < 1.0_dp) then
      omq = 1.0_dp - q
      l = -12.0_dp * lucy_norm(h, d) * omq * ((1.0_dp - 3.0_dp * q) + (d - 1) * omq) / (h * h)
    else
      l = 0.0_dp
    end if
  end function laplacian

  ! rho_i = sum_j m_j W(r_ij, h_i), drho_i = sum_j m_j dW(r_ij, h_i)/dh_i (self included).
  subroutine adaptive_sums(x, d, n, m, box, periodic, offsets, nbrs, npairs, h, derivative, &
                           rho, drho)
    integer(4), intent(in) :: d, n, derivative
    integer(8), intent(in) :: npairs
    real(8), intent(in) :: x(d, n), m(n), box(d), h(n)
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: rho(n), drho(n)
    !f2py intent(hide) :: d, n, npairs
    integer :: i, j
    integer(8) :: k
    real(dp) :: dx(3), r2, r, w, dw, c
    do i = 1, n
      c = lucy_norm(h(i), d)
      rho(i) = m(i) * c
      drho(i) = -d * m(i) * c / h(i)
    end do
    do i = 1, n
      do k = offsets(i) + 1, offsets(i + 1)
        j = nbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        r = sqrt(r2)
        call value_and_dh(r, h(i), d, w, dw)
        rho(i) = rho(i) + m(j) * w
        drho(i) = drho(i) + m(j) * dw
        call value_and_dh(r, h(j), d, w, dw)
        rho(j) = rho(j) + m(i) * w
        drho(j) = drho(j) + m(i) * dw
      end do
    end do
    if (derivative == 0) drho = 0.0_dp
  end subroutine adaptive_sums

  ! grad rho_L and lap rho_L, each particle with its own H_i (self term in lap).
  subroutine adaptive_long_derivatives(x, d, n, m, box, periodic, offsets, nbrs, npairs, hl, &
                                       grad, lap)
    integer(4), intent(in) :: d, n
    integer(8), intent(in) :: npairs
    real(8), intent(in) :: x(d, n), m(n), box(d), hl(n)
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: grad(d, n), lap(n)
    !f2py intent(hide) :: d, n, npairs
    integer :: i, j
    integer(8) :: k
    real(dp) :: dx(3), r2, r, fi, fj
    grad = 0.0_dp
    do i = 1, n
      lap(i) = m(i) * laplacian(0.0_dp, hl(i), d)
    end do
    do i = 1, n
      do k = offsets(i) + 1, offsets(i + 1)
        j = nbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        r = sqrt(r2)
        fi = grad_factor(r, hl(i), d)
        fj = grad_factor(r, hl(j), d)
        grad(:, i) = grad(:, i) + m(j) * fi * dx(1:d)
        grad(:, j) = grad(:, j) - m(i) * fj * dx(1:d)
        lap(i) = lap(i) + m(j) * laplacian(r, hl(i), d)
        lap(j) = lap(j) + m(i) * laplacian(r, hl(j), d)
      end do
    end do
  end subroutine adaptive_long_derivatives

  ! grad_v_i = 1/(Omega_i rho_i) sum_j m_j g_i (v_j - v_i); grad_T_i = sum_j m_j/rho_j (T_j - T_i) g_i.
  subroutine adaptive_gradients(x, v, d, n, m, rho, omega, t, nt, box, periodic, offsets, nbrs, &
                                npairs, h, velocity, temperature, grad_v, nv, grad_t, ngt)
    integer(4), intent(in) :: d, n, nt, nv, ngt, velocity, temperature
    integer(8), intent(in) :: npairs
    real(8), intent(in) :: x(d, n), v(d, n), m(n), rho(n), omega(n), t(nt), box(d), h(n)
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: grad_v(d, d, nv), grad_t(d, ngt)
    !f2py intent(hide) :: d, n, npairs, nt, nv, ngt
    integer :: i, j, a, b
    integer(8) :: k
    real(dp) :: dx(3), r2, r, fi, fj, dt
    if (velocity /= 0) grad_v = 0.0_dp
    if (temperature /= 0) grad_t = 0.0_dp
    do i = 1, n
      do k = offsets(i) + 1, offsets(i + 1)
        j = nbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        if (r2 >= h(i) * h(i) .and. r2 >= h(j) * h(j)) cycle
        r = sqrt(r2)
        fi = grad_factor(r, h(i), d)
        fj = grad_factor(r, h(j), d)
        if (velocity /= 0) then
          do b = 1, d
            do a = 1, d
              grad_v(b, a, i) = grad_v(b, a, i) + m(j) * fi * dx(a) * (v(b, j) - v(b, i))
              grad_v(b, a, j) = grad_v(b, a, j) + m(i) * fj * dx(a) * (v(b, j) - v(b, i))
            end do
          end do
        end if
        if (temperature /= 0) then
          dt = t(j) - t(i)
          grad_t(:, i) = grad_t(:, i) + m(j) / rho(j) * dt * fi * dx(1:d)
          grad_t(:, j) = grad_t(:, j) + m(i) / rho(i) * dt * fj * dx(1:d)
        end if
      end do
    end do
    if (velocity /= 0) then
      do i = 1, n
        grad_v(:, :, i) = grad_v(:, :, i) / (omega(i) * rho(i))
      end do
    end if
  end subroutine adaptive_gradients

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

  ! Grad-h pair sums from per-particle factors (see src/vdwsph/adaptive_passes.py):
  ! a_s = p/(Omega rho^2), b_s = tau/(Omega rho^2), jq = J/(Omega rho^2),
  ! a_l = p_L/(Omega_L rho_L^2), w_l = sqrt(M) grad rho_L / rho_L.
  subroutine adaptive_rates(x, v, d, n, m, box, periodic, offsets, nbrs, npairs, rho, omega, h, &
                            a_s, b_s, nbs, has_tensor, jq, njq, has_heat, sound, nsound, &
                            alpha, beta, has_long, omega_l, hl, a_l, nl, w_l, nw, has_root, &
                            acc, dudt)
    integer(4), intent(in) :: d, n, nbs, njq, nsound, nl, nw
    integer(4), intent(in) :: has_tensor, has_heat, has_long, has_root
    integer(8), intent(in) :: npairs
    real(8), intent(in) :: x(d, n), v(d, n), m(n), box(d), rho(n), omega(n), h(n)
    real(8), intent(in) :: a_s(n), b_s(d, d, nbs), jq(d, njq), sound(nsound), alpha, beta
    real(8), intent(in) :: omega_l(nl), hl(nl), a_l(nl), w_l(d, nw)
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: acc(d, n), dudt(n)
    !f2py intent(hide) :: d, n, npairs, nbs, njq, nsound, nl, nw
    integer :: i, j, bi, bj, wi, wj
    integer(8) :: k
    real(dp) :: dx(3), vij(3), gi(3), gj(3), fi(3), fj(3), f(3)
    real(dp) :: r2, r, ei, ej, s, hbar, vdx, mu, piv
    logical :: tensor, heat, long, root, av
    tensor = has_tensor /= 0
    heat = has_heat /= 0
    long = has_long /= 0
    root = has_root /= 0
    av = alpha > 0.0_dp .or. beta > 0.0_dp
    acc = 0.0_dp
    dudt = 0.0_dp
    do i = 1, n
      do k = offsets(i) + 1, offsets(i + 1)
        j = nbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        vij = 0.0_dp
        vij(1:d) = v(:, i) - v(:, j)
        r = -1.0_dp
        if (r2 < h(i) * h(i) .or. r2 < h(j) * h(j)) then
          r = sqrt(r2)
          gi = grad_factor(r, h(i), d) * dx
          gj = grad_factor(r, h(j), d) * dx
          bi = merge(i, 1, tensor)
          bj = merge(j, 1, tensor)
          call halves(d, gi, gj, a_s(i), a_s(j), b_s(:, :, bi), b_s(:, :, bj), tensor, &
                      w_l(:, 1), w_l(:, 1), 1.0_dp, 1.0_dp, .false., fi, fj)
          f = fi + fj
          acc(:, i) = acc(:, i) - m(j) * f(1:d)
          acc(:, j) = acc(:, j) + m(i) * f(1:d)
          ei = sum(vij * fi)
          ej = sum(vij * fj)
          dudt(i) = dudt(i) + m(j) * ei
          dudt(j) = dudt(j) + m(i) * ej
          if (heat) then
            s = sum(jq(:, i) * gi(1:d)) + sum(jq(:, j) * gj(1:d))
            dudt(i) = dudt(i) - m(j) * s
            dudt(j) = dudt(j) + m(i) * s
          end if
          if (av) then
            vdx = sum(vij * dx)
            if (vdx < 0.0_dp) then
              hbar = 0.5_dp * (h(i) + h(j))
              mu = hbar * vdx / (r2 + 0.01_dp * hbar * hbar)
              piv = beta * mu * mu
              if (alpha > 0.0_dp) piv = piv - alpha * 0.5_dp * (sound(i) + sound(j)) * mu
              piv = piv / (0.5_dp * (rho(i) + rho(j)))
              f = piv * 0.5_dp * (gi + gj)
              acc(:, i) = acc(:, i) - m(j) * f(1:d)
              acc(:, j) = acc(:, j) + m(i) * f(1:d)
              ei = sum(vij * f)
              dudt(i) = dudt(i) + 0.5_dp * m(j) * ei
              dudt(j) = dudt(j) + 0.5_dp * m(i) * ei
            end if
          end if
        end if
        if (long) then
          if (r2 < hl(i) * hl(i) .or. r2 < hl(j) * hl(j)) then
            if (r < 0.0_dp) r = sqrt(r2)
            gi = grad_factor(r, hl(i), d) * dx
            gj = grad_factor(r, hl(j), d) * dx
            wi = merge(i, 1, root)
            wj = merge(j, 1, root)
            call halves(d, gi, gj, a_l(i), a_l(j), b_s(:, :, 1), b_s(:, :, 1), .false., &
                        w_l(:, wi), w_l(:, wj), omega_l(i), omega_l(j), root, fi, fj)
            f = fi + fj
            acc(:, i) = acc(:, i) - m(j) * f(1:d)
            acc(:, j) = acc(:, j) + m(i) * f(1:d)
            ei = sum(vij * fi)
            ej = sum(vij * fj)
            dudt(i) = dudt(i) + m(j) * ei
            dudt(j) = dudt(j) + m(i) * ej
          end if
        end if
      end do
    end do
  end subroutine adaptive_rates

end module adaptive
