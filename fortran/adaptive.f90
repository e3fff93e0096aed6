! Variable smoothing length (grad-h) passes: the loops of src/vdwsph/adaptive.py.
!
! Every particle has its own kernel support; each listed pair (i, j) of the CSR
! half list (0-based offsets and partners from Python) is visited once and each
! particle's half is computed with its own support (gather and scatter).  Arrays
! are Fortran views of the C-ordered Python arrays: positions x(d, n), tensors
! t(d, d, n).  Outputs are intent(inout) arrays the caller allocates, so nothing
! is copied at the boundary.  Every pass takes the kernel `kind` (an id
! of vdwsph.kernels.KERNELS), q = r/h < 1, C = C_d(h):  W = C w(q),
!   F = (dW/dr)/r = (C/h^2) a (1 - q)^k P_F(q),  dW/dh = -(d W + r^2 F)/h,
!   lapW = (C/h^2) a (1 - q)^(k-1) [P_2(q) + (d - 1)(1 - q) P_F(q)].
!
! What one pair contributes (the kernel factors of each half, the force halves,
! heat, viscosity and gradient terms) is in fortran/pair_physics.f90, included
! at the end of this module so that the loops inline it.
!
! Threads.  Every threaded routine takes nthreads (OpenMP threads of the call;
! the module keeps no state).  The smoothing-length solve, the long density's
! derivatives and the gradients are gathers over the full list (gnbrs: every
! pair in both rows, built once per list build; row i of a pass is entries
! gstart(i) + 1 .. gend(i), which for the short scale is the row's first part,
! the partners within the short reach): each particle's
! sums are formed by one thread in list order, so their bits do not depend on
! the thread count.  The rates scatter over the half list: rows are cut into
! pieces of about equal pair counts dealt out in turn to nthreads accumulator
! slices (in the caller's work array), summed in slice order afterwards, so a
! given thread count gives the same bits on every run, and one thread the bits
! of the unthreaded loop (the design of fortran/pairs.f90).
module adaptive
  use kernels, only: kernel_norm, kernel_slope
  implicit none
  private
  public :: adaptive_sums, adaptive_long_derivatives, adaptive_gradients, adaptive_rates
  public :: adaptive_distances, adaptive_solve, adaptive_gather_long_derivatives
  public :: adaptive_gather_gradients
  integer, parameter :: dp = kind(1.0d0)
contains

  ! Threads of a call: nthreads, 1 without OpenMP.
  pure integer function nparts(nthreads)
    integer(4), intent(in) :: nthreads
    nparts = 1
    !$ nparts = max(1, nthreads)
  end function nparts

  ! r(k) = |x_i - x_j| (minimum image) for every entry k of the full list.
  subroutine adaptive_distances(x, d, n, box, periodic, goffsets, gnbrs, ng, nthreads, r)
    integer(4), intent(in) :: d, n, nthreads
    integer(8), intent(in) :: ng
    real(8), intent(in) :: x(d, n), box(d)
    integer(4), intent(in) :: periodic(d), gnbrs(ng)
    integer(8), intent(in) :: goffsets(n + 1)
    real(8), intent(inout) :: r(ng)
    !f2py intent(hide) :: d, n, ng
    integer :: i
    integer(8) :: k
    real(dp) :: dx(3), r2
    !$omp parallel do schedule(dynamic, 64) private(k, dx, r2) num_threads(nparts(nthreads))
    do i = 1, n
      do k = goffsets(i) + 1, goffsets(i + 1)
        call separation(x(:, i), x(:, gnbrs(k) + 1), box, periodic, d, dx, r2)
        r(k) = sqrt(r2)
      end do
    end do
    !$omp end parallel do
  end subroutine adaptive_distances

  ! rho(h) = sum_j m_j W(r_j, h) and drho = sum_j m_j dW(r_j, h)/dh over one row of
  ! the full list (entries k0 + 1 .. k1), self term included: W = C w(q),
  ! dW/dh = -(d W + r^2 F)/h with F = (a C / h^2) P_F(q).
  pure subroutine row_sums(d, kind, mi, m, gnbrs, r, k0, k1, h, rho, drho)
    integer(4), intent(in) :: d, kind, gnbrs(*)
    integer(8), intent(in) :: k0, k1
    real(dp), intent(in) :: mi, m(*), r(*), h
    real(dp), intent(out) :: rho, drho
    integer(8) :: k
    real(dp) :: c, ih, q, sw, sf, mj
    c = kernel_norm(h, d, kind)
    ih = 1.0_dp / h
    sw = 0.0_dp
    sf = 0.0_dp
    do k = k0 + 1, k1
      q = r(k) * ih
      if (q < 1.0_dp) then
        mj = m(gnbrs(k) + 1)
        sw = sw + mj * kshape(kind, q)
        sf = sf + mj * (q * q) * fpoly(kind, q)
      end if
    end do
    rho = c * (mi * kshape(kind, 0.0_dp) + sw)
    drho = -(d * rho + kernel_slope(kind) * c * sf) * ih
  end subroutine row_sums

  ! Each particle's h solved to convergence over its own row: the rules of
  ! vdwsph.adaptive.solve_smoothing (Newton on f(h) = rho(h) - m (eta/h)^d in
  ! a bracket [a, b] narrowed by every evaluation, probes of the interval's
  ! ends for the clamps, bisection when a step leaves the bracket, converged
  ! when the step is below tol h).  lo = h_min, hi(i) = min(h_max, cap_i),
  ! guess(i) the start.  Outputs h, rho, omega (1 where clamped), clamped
  ! (-1 at lo, +1 at hi, 0 free) and iters(i) the evaluations taken
  ! (max_iter + 1: did not converge).
  subroutine adaptive_solve(d, n, m, gstart, gend, gnbrs, ng, r, eta, lo, hi, guess, tol, &
                            max_iter, kind, nthreads, h, rho, omega, clamped, iters)
    integer(4), intent(in) :: d, n, max_iter, kind, nthreads
    integer(8), intent(in) :: ng
    real(8), intent(in) :: m(n), r(ng), eta, lo, hi(n), guess(n), tol
    integer(4), intent(in) :: gnbrs(ng)
    integer(8), intent(in) :: gstart(n), gend(n)
    real(8), intent(inout) :: h(n), rho(n), omega(n)
    integer(4), intent(inout) :: clamped(n), iters(n)
    !f2py intent(hide) :: n, ng
    integer :: i
    !$omp parallel do schedule(dynamic, 16) num_threads(nparts(nthreads))
    do i = 1, n
      call solve_one(d, kind, m(i), m, gnbrs, r, gstart(i), gend(i), eta, lo, hi(i), &
                     guess(i), tol, max_iter, h(i), rho(i), omega(i), clamped(i), iters(i))
    end do
    !$omp end parallel do
  end subroutine adaptive_solve

  pure subroutine solve_one(d, kind, mi, m, gnbrs, r, k0, k1, eta, lo, hi, guess, tol, &
                            max_iter, h, rho, omega, clamped, iters)
    integer(4), intent(in) :: d, kind, gnbrs(*), max_iter
    integer(8), intent(in) :: k0, k1
    real(dp), intent(in) :: mi, m(*), r(*), eta, lo, hi, guess, tol
    real(dp), intent(out) :: h, rho, omega
    integer(4), intent(out) :: clamped, iters
    real(dp) :: a, b, rr, dd, target, f, fp, step, new
    logical :: a_seen, b_seen, below, above
    h = min(max(guess, lo), hi)
    a = lo
    b = hi
    a_seen = .false.
    b_seen = .false.
    clamped = 0
    iters = 0
    rho = 0.0_dp
    dd = 0.0_dp
    do
      if (iters == max_iter) then
        iters = max_iter + 1
        exit
      end if
      iters = iters + 1
      call row_sums(d, kind, mi, m, gnbrs, r, k0, k1, h, rr, dd)
      rho = rr
      target = mi * (eta / h)**d
      f = rr - target
      fp = dd + d * target / h
      if (h <= lo .and. f >= 0.0_dp) then
        clamped = -1
        exit
      end if
      if (h >= hi .and. f <= 0.0_dp) then
        clamped = 1
        exit
      end if
      if (f < 0.0_dp) then
        a = h
        a_seen = .true.
      end if
      if (f > 0.0_dp) then
        b = h
        b_seen = .true.
      end if
      if (fp > 0.0_dp) then
        step = f / fp
        if (abs(step) <= tol * h) exit
        new = h - step
        below = .not. (new > a)
        above = .not. (new < b)
      else  ! the step is -inf, +inf (or undefined at f = 0): off the bracket's end
        new = h
        below = f >= 0.0_dp
        above = f <= 0.0_dp
      end if
      if (below .and. .not. a_seen) new = lo
      if (above .and. .not. b_seen) new = hi
      if ((below .and. a_seen) .or. (above .and. b_seen)) new = 0.5_dp * (a + b)
      h = new
    end do
    if (clamped == 0) then
      omega = 1.0_dp + h / (d * rho) * dd
    else
      omega = 1.0_dp
    end if
  end subroutine solve_one

  ! grad rho_L and lap rho_L, each particle with its own H_i, as gathers over
  ! the full list (see adaptive_long_derivatives; rows on nthreads threads).
  subroutine adaptive_gather_long_derivatives(x, d, n, m, box, periodic, gstart, gend, gnbrs, &
                                              ng, rk, hl, kind, nthreads, grad, lap)
    integer(4), intent(in) :: d, n, kind, nthreads
    integer(8), intent(in) :: ng
    real(8), intent(in) :: x(d, n), m(n), box(d), hl(n), rk(ng)
    integer(4), intent(in) :: periodic(d), gnbrs(ng)
    integer(8), intent(in) :: gstart(n), gend(n)
    real(8), intent(inout) :: grad(d, n), lap(n)
    !f2py intent(hide) :: d, n, ng
    integer :: i, j
    integer(8) :: k
    real(dp) :: dx(3), r2, q, fi, g(3), l, fa, ih, h2, dm1
    dm1 = real(d - 1, dp)
    !$omp parallel do schedule(dynamic, 32) private(j, k, dx, r2, q, fi, g, l, fa, ih, h2) &
    !$omp num_threads(nparts(nthreads))
    do i = 1, n
      ! F = fa P_F(q), lapW = fa P_2(q) with fa = a C / H^2 (this row's H_i)
      ih = 1.0_dp / hl(i)
      h2 = hl(i) * hl(i)
      fa = kernel_slope(kind) * kernel_norm(hl(i), d, kind) * ih * ih
      g = 0.0_dp
      l = 0.0_dp
      do k = gstart(i) + 1, gend(i)
        if (rk(k) >= hl(i)) cycle  ! the distances of adaptive_distances: no separation
        j = gnbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        if (r2 >= h2) cycle
        q = sqrt(r2) * ih
        fi = m(j) * fpoly(kind, q)
        g = g + fi * dx
        l = l + m(j) * lappoly(kind, q, dm1)
      end do
      grad(:, i) = fa * g(1:d)
      lap(i) = fa * (m(i) * lappoly(kind, 0.0_dp, dm1) + l)
    end do
    !$omp end parallel do
  end subroutine adaptive_gather_long_derivatives

  ! grad_v_i = 1/(Omega_i rho_i) sum_j m_j g_i (v_j - v_i), grad_T_i = sum_j m_j/rho_j
  ! (T_j - T_i) g_i, as gathers over the full list (rows on nthreads threads).
  subroutine adaptive_gather_gradients(x, v, d, n, m, rho, omega, t, nt, box, periodic, &
                                       gstart, gend, gnbrs, ng, rk, h, velocity, temperature, &
                                       kind, nthreads, grad_v, nv, grad_t, ngt)
    integer(4), intent(in) :: d, n, nt, nv, ngt, velocity, temperature, kind, nthreads
    integer(8), intent(in) :: ng
    real(8), intent(in) :: x(d, n), v(d, n), m(n), rho(n), omega(n), t(nt), box(d), h(n)
    real(8), intent(in) :: rk(ng)
    integer(4), intent(in) :: periodic(d), gnbrs(ng)
    integer(8), intent(in) :: gstart(n), gend(n)
    real(8), intent(inout) :: grad_v(d, d, nv), grad_t(d, ngt)
    !f2py intent(hide) :: d, n, ng, nt, nv, ngt
    integer :: i, j, a, b
    integer(8) :: k
    real(dp) :: dx(3), r2, fi, dt, gv(3, 3), gt(3), fa, ih, h2, dv(3)
    logical :: vel, tem
    vel = velocity /= 0
    tem = temperature /= 0
    !$omp parallel do schedule(dynamic, 32) &
    !$omp private(j, a, b, k, dx, r2, fi, dt, gv, gt, fa, ih, h2, dv) num_threads(nparts(nthreads))
    do i = 1, n
      ! g_i = fa P_F(q) dx with fa = a C / h^2 (this row's h_i)
      ih = 1.0_dp / h(i)
      h2 = h(i) * h(i)
      fa = kernel_slope(kind) * kernel_norm(h(i), d, kind) * ih * ih
      gv = 0.0_dp
      gt = 0.0_dp
      dv = 0.0_dp
      do k = gstart(i) + 1, gend(i)
        if (rk(k) >= h(i)) cycle  ! the distances of adaptive_distances: no separation
        j = gnbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        if (r2 >= h2) cycle
        fi = fpoly(kind, sqrt(r2) * ih)
        if (vel) then
          dv(1:d) = (m(j) * fi) * (v(:, j) - v(:, i))
          do a = 1, 3
            gv(:, a) = gv(:, a) + dx(a) * dv
          end do
        end if
        if (tem) then
          dt = t(j) - t(i)
          gt = gt + ((m(j) / rho(j)) * dt * fi) * dx
        end if
      end do
      if (vel) grad_v(:, :, i) = (fa / (omega(i) * rho(i))) * gv(1:d, 1:d)
      if (tem) grad_t(:, i) = fa * gt(1:d)
    end do
    !$omp end parallel do
  end subroutine adaptive_gather_gradients

  ! Minimum-image separation dx = x_i - x_j (three slots, the third zero in 2D;
  ! geometry.f90) and r^2.
  pure subroutine separation(xi, xj, box, periodic, d, dx, r2)
    integer(4), intent(in) :: d, periodic(d)
    real(dp), intent(in) :: xi(d), xj(d), box(d)
    real(dp), intent(out) :: dx(3), r2
    integer :: a
    r2 = 0.0_dp
    dx = 0.0_dp
    do a = 1, d
      dx(a) = xi(a) - xj(a)
      if (periodic(a) /= 0) dx(a) = image(dx(a), box(a), 1.0_dp / box(a))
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
  ! a_s = p/(Omega rho^2), b_s = tau/(Omega rho^2), jq = J/Omega (heat / rho_i rho_j),
  ! a_l = p_L/(Omega_L rho_L^2), w_l = sqrt(M) grad rho_L / rho_L.
  ! On nthreads > 1 threads the rows are cut into pieces and summed in slices
  ! of work(nwork), nwork >= (d + 1) n nthreads (see the module's header).
  subroutine adaptive_rates(x, v, d, n, m, box, periodic, offsets, nbrs, npairs, rho, omega, h, &
                            a_s, b_s, nbs, has_tensor, jq, njq, has_heat, sound, nsound, &
                            alpha, beta, has_long, omega_l, hl, a_l, nl, w_l, nw, has_root, &
                            kind, nthreads, work, nwork, acc, dudt)
    integer(4), intent(in) :: d, n, nbs, njq, nsound, nl, nw, kind, nthreads
    integer(4), intent(in) :: has_tensor, has_heat, has_long, has_root
    integer(8), intent(in) :: npairs, nwork
    real(8), intent(in) :: x(d, n), v(d, n), m(n), box(d), rho(n), omega(n), h(n)
    real(8), intent(in) :: a_s(n), b_s(d, d, nbs), jq(d, njq), sound(nsound), alpha, beta
    real(8), intent(in) :: omega_l(nl), hl(nl), a_l(nl), w_l(d, nw)
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: work(nwork), acc(d, n), dudt(n)
    !f2py intent(hide) :: d, n, npairs, nbs, njq, nsound, nl, nw, nwork
    integer :: i, np
    logical :: tensor, heat, long, root, av
    ! F(r, h_i) = fs(i) P_F(r / h_i) with fs = a C(h_i) / h_i^2 (and fl, ihl for H_i)
    real(dp), allocatable :: fs(:), ihs(:), fl(:), ihl(:)
    tensor = has_tensor /= 0
    heat = has_heat /= 0
    long = has_long /= 0
    root = has_root /= 0
    av = alpha > 0.0_dp .or. beta > 0.0_dp
    np = nparts(nthreads)
    if (np > 1 .and. nwork < int(d + 1, 8) * n * np) np = 1
    allocate (fs(n), ihs(n), fl(merge(n, 1, long)), ihl(merge(n, 1, long)))
    do i = 1, n
      ihs(i) = 1.0_dp / h(i)
      fs(i) = kernel_slope(kind) * kernel_norm(h(i), d, kind) * ihs(i) * ihs(i)
    end do
    if (long) then
      do i = 1, n
        ihl(i) = 1.0_dp / hl(i)
        fl(i) = kernel_slope(kind) * kernel_norm(hl(i), d, kind) * ihl(i) * ihl(i)
      end do
    end if
    if (np == 1) then
      acc = 0.0_dp
      dudt = 0.0_dp
      do i = 1, n
        call rate_row(i, acc, dudt)
      end do
    else
      call sliced(work, work(int(d, 8) * n * np + 1))
    end if

  contains

    ! Slices acc_p(:, :, p), du_p(:, p) of the work array, filled by one thread
    ! each (pieces p, p + np, ...), then added in slice order.
    subroutine sliced(acc_p, du_p)
      real(dp), intent(inout) :: acc_p(d, n, 0:np - 1), du_p(n, 0:np - 1)
      integer :: p, q, nk, ii, a
      integer, allocatable :: bnd(:)
      nk = max(np, min(16 * np, n / 64))
      allocate (bnd(0:nk))
      call split_rows(offsets, n, nk, bnd)
      !$omp parallel do schedule(static, 1) private(q, ii) num_threads(np)
      do p = 0, np - 1
        acc_p(:, :, p) = 0.0_dp
        du_p(:, p) = 0.0_dp
        do q = p, nk - 1, np
          do ii = bnd(q), bnd(q + 1) - 1
            call rate_row(ii, acc_p(:, :, p), du_p(:, p))
          end do
        end do
      end do
      !$omp end parallel do
      !$omp parallel do schedule(static) private(p, a) num_threads(np)
      do ii = 1, n
        do a = 1, d
          acc(a, ii) = acc_p(a, ii, 0)
        end do
        dudt(ii) = du_p(ii, 0)
        do p = 1, np - 1
          do a = 1, d
            acc(a, ii) = acc(a, ii) + acc_p(a, ii, p)
          end do
          dudt(ii) = dudt(ii) + du_p(ii, p)
        end do
      end do
      !$omp end parallel do
    end subroutine sliced

    ! The listed pairs of row i, added to acc and dudt.
    subroutine rate_row(i, acc, dudt)
      integer, intent(in) :: i
      real(dp), intent(inout) :: acc(d, n), dudt(n)
      integer :: j, bi, bj, wi, wj
      integer(8) :: k
      real(dp) :: dx(3), vij(3), gi(3), gj(3), fi(3), fj(3), f(3)
      real(dp) :: r2, r, ei, ej, s, vdx
      do k = offsets(i) + 1, offsets(i + 1)
        j = nbrs(k) + 1
        call separation(x(:, i), x(:, j), box, periodic, d, dx, r2)
        vij = 0.0_dp
        vij(1:d) = v(:, i) - v(:, j)
        r = -1.0_dp
        if (r2 < h(i) * h(i) .or. r2 < h(j) * h(j)) then
          r = sqrt(r2)
          gi = factor(r, fs(i), ihs(i)) * dx
          gj = factor(r, fs(j), ihs(j)) * dx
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
            s = half_heat(d, jq(:, i), jq(:, j), gi, gj) / (rho(i) * rho(j))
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
            gi = factor(r, fl(i), ihl(i)) * dx
            gj = factor(r, fl(j), ihl(j)) * dx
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
    end subroutine rate_row

    ! F(r, h) = f P_F(r/h) (0 beyond the support), f = a C / h^2, ih = 1/h.
    pure real(dp) function factor(r, f, ih) result(fr)
      real(dp), intent(in) :: r, f, ih
      real(dp) :: q
      q = r * ih
      fr = 0.0_dp
      if (q < 1.0_dp) fr = f * fpoly(kind, q)
    end function factor

  end subroutine adaptive_rates

  include 'rows.f90'

  include 'pair_physics.f90'

  include 'geometry.f90'

end module adaptive
