! Variable smoothing length (grad-h) passes: the loops of src/vdwsph/adaptive.py.
!
! Every particle has its own kernel support; each listed pair (i, j) of the CSR
! half list (0-based offsets and partners from Python) is visited once and each
! particle's half is computed with its own support (gather and scatter).  Arrays
! are Fortran views of the C-ordered Python arrays: positions x(d, n), tensors
! t(d, d, n).  Outputs are intent(inout) arrays the caller allocates, so nothing
! is copied at the boundary.  One thread.  Every pass takes the kernel `kind` (an id
! of vdwsph.kernels.KERNELS), q = r/h < 1, C = C_d(h):  W = C w(q),
!   F = (dW/dr)/r = (C/h^2) a (1 - q)^k P_F(q),  dW/dh = -(d W + r^2 F)/h,
!   lapW = (C/h^2) a (1 - q)^(k-1) [P_2(q) + (d - 1)(1 - q) P_F(q)].
!
! What one pair contributes (the kernel factors of each half, the force halves,
! heat, viscosity and gradient terms) is in fortran/pair_physics.f90, included
! at the end of this module so that the loops inline it.
module adaptive
  use kernels, only: kernel_norm, kernel_slope
  implicit none
  private
  public :: adaptive_sums, adaptive_long_derivatives, adaptive_gradients, adaptive_rates
  integer, parameter :: dp = kind(1.0d0)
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

  ! rho_i = sum_j m_j W(r_ij, h_i), drho_i = sum_j m_j dW(r_ij, h_i)/dh_i (self included).
  subroutine adaptive_sums(x, d, n, m, box, periodic, offsets, nbrs, npairs, h, derivative, &
                           kind, rho, drho)
    integer(4), intent(in) :: d, n, derivative, kind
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
      c = kernel_norm(h(i), d, kind)
      rho(i) = m(i) * c * kshape(kind, 0.0_dp)
      drho(i) = -d * rho(i) / h(i)
    end do
    do i = 1, n
      do k = offsets(i) + 1, offsets(i + 1)
        j = nbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        r = sqrt(r2)
        call value_and_dh(r, h(i), d, kind, w, dw)
        rho(i) = rho(i) + density_term(m(j), w)
        drho(i) = drho(i) + density_term(m(j), dw)
        call value_and_dh(r, h(j), d, kind, w, dw)
        rho(j) = rho(j) + density_term(m(i), w)
        drho(j) = drho(j) + density_term(m(i), dw)
      end do
    end do
    if (derivative == 0) drho = 0.0_dp
  end subroutine adaptive_sums

  ! grad rho_L and lap rho_L, each particle with its own H_i (self term in lap).
  subroutine adaptive_long_derivatives(x, d, n, m, box, periodic, offsets, nbrs, npairs, hl, &
                                       kind, grad, lap)
    integer(4), intent(in) :: d, n, kind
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
      lap(i) = m(i) * laplacian(0.0_dp, hl(i), d, kind)
    end do
    do i = 1, n
      do k = offsets(i) + 1, offsets(i + 1)
        j = nbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        r = sqrt(r2)
        fi = grad_factor(r, hl(i), d, kind)
        fj = grad_factor(r, hl(j), d, kind)
        grad(:, i) = grad(:, i) + half_density_gradient(m(j), fi, dx(1:d))
        grad(:, j) = grad(:, j) - half_density_gradient(m(i), fj, dx(1:d))
        lap(i) = lap(i) + density_term(m(j), laplacian(r, hl(i), d, kind))
        lap(j) = lap(j) + density_term(m(i), laplacian(r, hl(j), d, kind))
      end do
    end do
  end subroutine adaptive_long_derivatives

  ! grad_v_i = 1/(Omega_i rho_i) sum_j m_j g_i (v_j - v_i); grad_T_i = sum_j m_j/rho_j (T_j - T_i) g_i.
  subroutine adaptive_gradients(x, v, d, n, m, rho, omega, t, nt, box, periodic, offsets, nbrs, &
                                npairs, h, velocity, temperature, kind, grad_v, nv, grad_t, ngt)
    integer(4), intent(in) :: d, n, nt, nv, ngt, velocity, temperature, kind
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
        fi = grad_factor(r, h(i), d, kind)
        fj = grad_factor(r, h(j), d, kind)
        if (velocity /= 0) then
          do b = 1, d
            do a = 1, d
              grad_v(b, a, i) = grad_v(b, a, i) &
                                + half_velocity_gradient(m(j), fi, dx(a), v(b, j) - v(b, i))
              grad_v(b, a, j) = grad_v(b, a, j) &
                                + half_velocity_gradient(m(i), fj, dx(a), v(b, j) - v(b, i))
            end do
          end do
        end if
        if (temperature /= 0) then
          dt = t(j) - t(i)
          grad_t(:, i) = grad_t(:, i) + half_temperature_gradient(m(j), rho(j), dt, fi, dx(1:d))
          grad_t(:, j) = grad_t(:, j) + half_temperature_gradient(m(i), rho(i), dt, fj, dx(1:d))
        end if
      end do
    end do
    if (velocity /= 0) then
      do i = 1, n
        grad_v(:, :, i) = grad_v(:, :, i) / (omega(i) * rho(i))
      end do
    end if
  end subroutine adaptive_gradients

  ! Grad-h pair sums from per-particle factors (see src/vdwsph/adaptive_passes.py):
  ! a_s = p/(Omega rho^2), b_s = tau/(Omega rho^2), jq = J/(Omega rho^2),
  ! a_l = p_L/(Omega_L rho_L^2), w_l = sqrt(M) grad rho_L / rho_L.
  subroutine adaptive_rates(x, v, d, n, m, box, periodic, offsets, nbrs, npairs, rho, omega, h, &
                            a_s, b_s, nbs, has_tensor, jq, njq, has_heat, sound, nsound, &
                            alpha, beta, has_long, omega_l, hl, a_l, nl, w_l, nw, has_root, &
                            kind, acc, dudt)
    integer(4), intent(in) :: d, n, nbs, njq, nsound, nl, nw, kind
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
    real(dp) :: r2, r, ei, ej, s, vdx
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
          gi = grad_factor(r, h(i), d, kind) * dx
          gj = grad_factor(r, h(j), d, kind) * dx
          bi = merge(i, 1, tensor)
          bj = merge(j, 1, tensor)
          call halves(d, gi, gj, a_s(i), a_s(j), b_s(:, :, bi), b_s(:, :, bj), tensor, &
                      w_l(:, 1), w_l(:, 1), 1.0_dp, 1.0_dp, .false., fi, fj)
          f = fi + fj
          acc(:, i) = acc(:, i) - m(j) * f(1:d)
          acc(:, j) = acc(:, j) + m(i) * f(1:d)
          ei = half_work(vij, fi)
          ej = half_work(vij, fj)
          dudt(i) = dudt(i) + m(j) * ei
          dudt(j) = dudt(j) + m(i) * ej
          if (heat) then
            s = half_heat(d, jq(:, i), jq(:, j), gi, gj)
            dudt(i) = dudt(i) - m(j) * s
            dudt(j) = dudt(j) + m(i) * s
          end if
          if (av) then
            vdx = sum(vij * dx)
            if (vdx < 0.0_dp) then
              call half_viscosity(vdx, r2, h(i), h(j), alpha, beta, sound, i, j, rho(i), rho(j), &
                                  gi, gj, f)
              acc(:, i) = acc(:, i) - m(j) * f(1:d)
              acc(:, j) = acc(:, j) + m(i) * f(1:d)
              ei = half_work(vij, f)
              dudt(i) = dudt(i) + 0.5_dp * m(j) * ei
              dudt(j) = dudt(j) + 0.5_dp * m(i) * ei
            end if
          end if
        end if
        if (long) then
          if (r2 < hl(i) * hl(i) .or. r2 < hl(j) * hl(j)) then
            if (r < 0.0_dp) r = sqrt(r2)
            gi = grad_factor(r, hl(i), d, kind) * dx
            gj = grad_factor(r, hl(j), d, kind) * dx
            wi = merge(i, 1, root)
            wj = merge(j, 1, root)
            call halves(d, gi, gj, a_l(i), a_l(j), b_s(:, :, 1), b_s(:, :, 1), .false., &
                        w_l(:, wi), w_l(:, wj), omega_l(i), omega_l(j), root, fi, fj)
            f = fi + fj
            acc(:, i) = acc(:, i) - m(j) * f(1:d)
            acc(:, j) = acc(:, j) + m(i) * f(1:d)
            ei = half_work(vij, fi)
            ej = half_work(vij, fj)
            dudt(i) = dudt(i) + m(j) * ei
            dudt(j) = dudt(j) + m(i) * ej
          end if
        end if
      end do
    end do
  end subroutine adaptive_rates

  include 'pair_physics.f90'

end module adaptive
