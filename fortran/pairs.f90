! The SPH pair passes of docs/engine.md over a CSR half list.
!
! Every listed pair (i, j), j > i, is visited once and scattered to both
! particles.  The rows are cut into pieces with about equal numbers of listed
! pairs, dealt out in turn to as many accumulator slices as there are threads
! (see npieces); slice p is filled by one thread, and the slices are summed in
! slice order afterwards, so a given thread count gives the same bits on
! every run.
!
! Conventions: positions x(d, n) etc. are the transposes of the C-ordered
! (n, d) Python arrays; tensors are tau(b, a, i) = tau[i, a, b].  Inside the
! pair loops every vector has three slots, the third zero in 2D, so that the
! loops have constant trip counts and strides: positions and velocities are
! first laid out as (3, n) work arrays (O(n), negligible beside the pairs),
! as are the per-particle factors p/rho^2 and the like.
!
! Work arrays and threads belong to the caller (the Python backend
! instance), not to this module, which keeps no state: every public routine
! takes nthreads (its parallel regions run on that many threads and its
! rows are summed in that many slices) and work(nwork), a float64 array it
! carves its work arrays from.  It returns need, the length of work the
! call needs; if nwork is shorter, it returns at once without computing
! anything and the caller grows work and calls again.  A caller that keeps
! its work array from call to call writes the same pages on every step (an
! array allocated afresh faults each 4 KiB page again when first written:
! about 200 faults per rate pass at 8000 particles, a fifth of its time).
!
! Each public routine prepares the work arrays, runs the row loop (a *_rows
! routine) on every part and sums the parts.  What one pair contributes
! (kernel factors, forces, work, heat, viscosity, gradient terms) is in
! fortran/pair_physics.f90, included at the end of this module so that the
! row loops inline it.  The Wendland kernels (argument kernel = 1, 2, 3;
! module kernels) fill the kernel columns in loops of their own, so the
! Lucy loops are unchanged.
! Optional inputs and outputs not in use are size-1 dummies, ignored unless
! their flag is set (and never indexed beyond their size).
!
! A row (particle i and its listed partners) is treated in stages, as in the
! Cython backend: gather_row computes every separation and keeps, without a
! branch, the pairs inside each support (r^2 < h^2, r^2 < H^2) in compacted
! sets in list order; the kernel factors of a set are then formed in a loop
! that vectorises, and a last loop over the set adds to particle i and
! scatters to j.  Skipping pairs by a branch on r mispredicts often (a third
! to nine tenths of the listed pairs are outside a support) and made these
! loops about twice as slow.
module pairs
  use kernels, only: kernel_norm, kernel_slope, lucy_id, wendland_w, wendland_f, wendland_lap
  implicit none
  private
  public :: densities, gradients, rates, close_pairs, shifts

  integer, parameter :: dp = kind(1.0d0), i8 = selected_int_kind(18)
  ! Particles below which the per-particle loops around the pair passes stay
  ! on one thread: waking a second costs more than the loop.
  integer, parameter :: parallel_min = 2048

  ! One kernel scale: kernel id, support h, h^2, 1/h, normalisation C and
  ! F(0, h) = a C / h^2 (-12 C / h^2 for Lucy).
  type :: scale
    integer :: kind
    real(dp) :: h, h2, ih, c, f
  end type scale

  ! Minimum-image geometry: lp = L, il = 1/L on periodic axes, 0 on walls
  ! and on the unused third slot in 2D.
  type :: geometry
    real(dp) :: lp(3), il(3)
  end type geometry

  ! Slots the rate pass keeps of the coefficient block (rates refuses more).
  integer, parameter :: max_coef = 16

  ! Which terms the rates pass includes, and its constants.
  type :: rate_terms
    logical :: tau_s, long, tau_l, heat, visc, visc_a, stored
    ! The coefficient block (pair_physics.f90) in its first slots: a fixed
    ! size keeps its loads as cheap as those of scalar fields in the pair loop.
    real(dp) :: coef(max_coef)
    type(scale) :: short, lng
    type(geometry) :: geo
  end type rate_terms

  ! Slots of the density accumulator record of one particle.
  integer, parameter :: s_rho = 1, s_long = 2, s_lap = 3, s_grad = 4

contains

  ! ---------------------------------------------------------------- densities

  ! rho = sum_j m_j W(r, h) (with the self term); if want_long, rho_long with
  ! H; if want_sg, grad rho_long = sum_j m_j F(r, H) dx and
  ! lap rho_long = sum_j m_j lapW(r, H) (with the self term).
  subroutine densities(x, d, n, m, box, periodic, offsets, nbrs, npairs, h, hl, &
                       want_long, want_sg, rho, rho_long, nl, grad_long, ng, lap_long, nlap, &
                       want_store, store_count, nsc, store_j, nsj, store_geo, work, nwork, &
                       nthreads, need, kernel)
    integer(4), intent(in) :: d, n, want_long, want_sg, nl, ng, nlap, want_store, nsc, nsj
    ! Threads of the call (see the module's header).
    integer(4), intent(in) :: nthreads
    ! The kernel id (0 Lucy, 1-3 Wendland C2, C4, C6).
    integer(4), intent(in) :: kernel
    !f2py integer(4) optional, intent(in) :: kernel = 0
    integer(8), intent(in) :: npairs, nwork
    real(8), intent(in) :: x(d, n), m(n), box(d), h, hl
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: rho(n), rho_long(nl), grad_long(d, ng), lap_long(nlap)
    ! The pair store (see pair_rows): row i's kept pairs at offsets(i) + 1 ...
    integer(4), intent(inout) :: store_count(nsc), store_j(nsj)
    real(8), intent(inout) :: store_geo(nsj, 4)
    ! The caller's work array and the length this call needs of it.
    real(8), intent(inout), target :: work(nwork)
    integer(8), intent(out) :: need
    !f2py intent(hide) :: d, n, npairs, nl, ng, nlap, nsc, nsj, nwork

    logical :: long, sg, keep
    integer :: np, nk, p, i, ns, a
    integer(8) :: used
    integer, allocatable :: bnd(:)
    ! acc(:, i, p): part p's sums for particle i, in slots s_rho, s_long, ...
    real(dp), pointer, contiguous :: x3(:, :), acc(:, :, :)
    type(scale) :: sh, sl
    type(geometry) :: geo

    long = want_long /= 0 .and. nl >= n
    sg = want_sg /= 0 .and. ng >= n .and. nlap >= n
    keep = want_store /= 0 .and. nsc >= n .and. nsj >= npairs
    ns = s_rho
    if (long) ns = s_long
    if (sg) ns = s_grad + 2
    np = nparts(nthreads)
    need = lines(3_i8 * n) + lines(int(ns, i8) * n * np)
    if (need > nwork) return
    sh = kernel_scale(h, d, kernel)
    sl = kernel_scale(hl, d, kernel)
    geo = image_geometry(box, periodic, d)
    used = 0
    x3 => three_slots(work, used, x, d, n, np)
    acc => parts3(work, used, ns, n, np)
    nk = npieces(n, np)
    allocate (bnd(0:nk))
    call split_rows(offsets, n, nk, bnd)

    !$omp parallel do schedule(static, 1) num_threads(np)
    do p = 0, np - 1
      acc(:, :, p) = 0.0_dp
      call density_rows(bnd, nk, p, np, x3, m, n, offsets, nbrs, geo, sh, sl, d, long, sg, &
                        ns, acc(:, :, p), keep, store_count, nsc, store_j, nsj, store_geo)
    end do
    !$omp end parallel do

    ! Sums over parts in part order, plus the self terms W(0, h) = C and
    ! lapW(0, H) = -12 C_H d / H^2.
    !$omp parallel if (n >= parallel_min) private(a) num_threads(np)
    call add_parts(acc, ns * n, np)
    !$omp do schedule(static)
    do i = 1, n
      rho(i) = m(i) * sh%c + acc(s_rho, i, 0)
    end do
    !$omp end do nowait
    if (long) then
      !$omp do schedule(static)
      do i = 1, n
        rho_long(i) = m(i) * sl%c + acc(s_long, i, 0)
      end do
      !$omp end do nowait
    end if
    if (sg) then
      !$omp do schedule(static)
      do i = 1, n
        lap_long(i) = m(i) * sl%f * d + acc(s_lap, i, 0)
        do a = 1, d
          grad_long(a, i) = acc(s_grad + a - 1, i, 0)
        end do
      end do
      !$omp end do nowait
    end if
    !$omp end parallel
  end subroutine densities

  subroutine density_rows(bnd, nk, p, np, x3, m, n, offsets, nbrs, geo, sh, sl, d, long, sg, &
                          ns, acc, keep, sc, nsc, sj, nsj, sgeo)
    integer, intent(in) :: nk, p, np, bnd(0:nk), n, ns
    integer(4), intent(in) :: d, nbrs(*), nsc, nsj
    logical, intent(in) :: keep
    integer(4), intent(inout) :: sc(nsc), sj(nsj)
    real(dp), intent(inout) :: sgeo(nsj, 4)
    integer(8), intent(in) :: offsets(n + 1)
    real(dp), intent(in) :: x3(3, n), m(n)
    type(geometry), intent(in) :: geo
    type(scale), intent(in) :: sh, sl
    logical, intent(in) :: long, sg
    real(dp), intent(inout) :: acc(ns, n)

    integer :: q, i, j, k, cn, cf, width
    real(dp) :: si(6), f, lw, mi, mj, dm1
    ! Compacted pairs of one row: near (r < h) and far (r < H) sets.
    integer, allocatable :: jn(:), jf(:)
    real(dp), allocatable :: dn(:, :), r2n(:), wn(:), df(:, :), r2f(:), wf(:), ff(:), lf(:)

    width = longest_in_pieces(offsets, n, bnd, nk, p, np) + 1
    allocate (jn(width), dn(3, width), r2n(width), wn(width))
    allocate (jf(width), df(3, width), r2f(width), wf(width), ff(width), lf(width))
    dm1 = real(d - 1, dp)
    do q = p, nk - 1, np  ! this part's pieces
      do i = bnd(q), bnd(q + 1) - 1
        mi = m(i)
        si = 0.0_dp
        call gather_row(x3, i, nbrs(offsets(i) + 1:offsets(i + 1)), &
                        int(offsets(i + 1) - offsets(i)), geo, sh%h2, sl%h2, long .or. sg, &
                        jn, dn, r2n, cn, jf, df, r2f, cf)
        if (keep) then
          if (long .or. sg) then
            call store_row(i, offsets(i), jf, df, r2f, cf, sc, nsc, sj, nsj, sgeo)
          else
            call store_row(i, offsets(i), jn, dn, r2n, cn, sc, nsc, sj, nsj, sgeo)
          end if
        end if
        ! Kernel columns first, in loops that vectorise; then the sums.
        if (sh%kind == lucy_id) then
          do k = 1, cn
            wn(k) = lucy_w(sh%c, sh%ih, r2n(k))
          end do
        else
          call wendland_w(sh%kind, sh%c, sh%ih, r2n, cn, wn)
        end if
        do k = 1, cn
          j = jn(k)
          si(s_rho) = si(s_rho) + density_term(m(j), wn(k))
          acc(s_rho, j) = acc(s_rho, j) + density_term(mi, wn(k))
        end do
        if ((long .or. sg) .and. sl%kind == lucy_id) then
          do k = 1, cf
            wf(k) = lucy_w(sl%c, sl%ih, r2f(k))
            ff(k) = lucy_f(sl%f, sl%ih, r2f(k))
            lf(k) = lucy_lap(sl%f, sl%ih, dm1, r2f(k))
          end do
        else if (long .or. sg) then
          if (long) call wendland_w(sl%kind, sl%c, sl%ih, r2f, cf, wf)
          if (sg) then
            call wendland_f(sl%kind, sl%f, sl%ih, r2f, cf, ff)
            call wendland_lap(sl%kind, sl%f, sl%ih, dm1, r2f, cf, lf)
          end if
        end if
        if (long .and. .not. sg) then
          do k = 1, cf
            j = jf(k)
            si(s_long) = si(s_long) + density_term(m(j), wf(k))
            acc(s_long, j) = acc(s_long, j) + density_term(mi, wf(k))
          end do
        else if (sg) then
          ! rho_long (if long), lap and grad in one loop: j's record is touched once.
          do k = 1, cf
            j = jf(k)
            mj = m(j)
            if (long) then
              si(s_long) = si(s_long) + density_term(mj, wf(k))
              acc(s_long, j) = acc(s_long, j) + density_term(mi, wf(k))
            end if
            lw = lf(k)
            si(s_lap) = si(s_lap) + density_term(mj, lw)
            acc(s_lap, j) = acc(s_lap, j) + density_term(mi, lw)
            ! grad_j W_ji = -grad_i W_ij, one component at a time (as array
            ! statements the four sums of i become one vector add without
            ! fused multiply-adds: other bits)
            f = ff(k)
            si(s_grad) = si(s_grad) + density_gradient_term(mj, f, df(1, k))
            si(s_grad + 1) = si(s_grad + 1) + density_gradient_term(mj, f, df(2, k))
            si(s_grad + 2) = si(s_grad + 2) + density_gradient_term(mj, f, df(3, k))
            acc(s_grad, j) = acc(s_grad, j) - density_gradient_term(mi, f, df(1, k))
            acc(s_grad + 1, j) = acc(s_grad + 1, j) - density_gradient_term(mi, f, df(2, k))
            acc(s_grad + 2, j) = acc(s_grad + 2, j) - density_gradient_term(mi, f, df(3, k))
          end do
        end if
        do k = 1, ns
          acc(k, i) = acc(k, i) + si(k)
        end do
      end do
    end do
  end subroutine density_rows

  ! ---------------------------------------------------------------- gradients

  ! With g = F(r, h) dx over pairs r < h:
  !   grad_v(b, a, i) = (1/rho_i) sum_j m_j g_a (v_j - v_i)_b     (want_v)
  !   grad_t(a, i)    = sum_j (m_j/rho_j) (T_j - T_i) g_a        (want_t)
  subroutine gradients(x, v, d, n, m, rho, t, nt, box, periodic, offsets, nbrs, npairs, h, &
                       want_v, want_t, grad_v, ngv, grad_t, ngt, work, nwork, nthreads, need, &
                       kernel)
    integer(4), intent(in) :: d, n, nt, want_v, want_t, ngv, ngt
    integer(4), intent(in) :: nthreads  ! as in densities
    integer(4), intent(in) :: kernel  ! as in densities
    !f2py integer(4) optional, intent(in) :: kernel = 0
    integer(8), intent(in) :: npairs, nwork
    real(8), intent(in) :: x(d, n), v(d, n), m(n), rho(n), t(nt), box(d), h
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: grad_v(d, d, ngv), grad_t(d, ngt)
    real(8), intent(inout), target :: work(nwork)  ! as in densities
    integer(8), intent(out) :: need
    !f2py intent(hide) :: d, n, nt, npairs, ngv, ngt, nwork

    logical :: gv, gt
    integer :: np, nk, p, i, nv, ntt, a, b
    integer(8) :: used
    integer, allocatable :: bnd(:)
    ! sv(:, :, i, p) velocity and st(:, i, p) temperature gradient sums of part p.
    real(dp), pointer, contiguous :: x3(:, :), v3(:, :), mr(:), sv(:, :, :, :), st(:, :, :)
    type(geometry) :: geo

    gv = want_v /= 0 .and. ngv >= n
    gt = want_t /= 0 .and. ngt >= n .and. nt >= n
    nv = merge(n, 1, gv)
    ntt = merge(n, 1, gt)
    np = nparts(nthreads)
    need = lines(3_i8 * n) + lines(3_i8 * nv) + lines(int(ntt, i8)) &
           + lines(9_i8 * nv * np) + lines(3_i8 * ntt * np)
    if (need > nwork) return
    geo = image_geometry(box, periodic, d)
    used = 0
    x3 => three_slots(work, used, x, d, n, np)
    v3 => three_slots(work, used, v, d, nv, np)
    mr => work1(work, used, ntt)
    if (gt) mr = m / rho
    nk = npieces(n, np)
    sv => parts4(work, used, 3, 3, nv, np)
    st => parts3(work, used, 3, ntt, np)
    allocate (bnd(0:nk))
    call split_rows(offsets, n, nk, bnd)

    !$omp parallel do schedule(static, 1) num_threads(np)
    do p = 0, np - 1
      sv(:, :, :, p) = 0.0_dp
      st(:, :, p) = 0.0_dp
      call gradient_rows(bnd, nk, p, np, x3, v3, nv, m, mr, t, nt, ntt, n, offsets, nbrs, &
                         geo, kernel_scale(h, d, kernel), gv, gt, sv(:, :, :, p), st(:, :, p))
    end do
    !$omp end parallel do

    !$omp parallel if (n >= parallel_min) private(a, b) num_threads(np)
    if (gv) then
      call add_parts(sv, 9 * nv, np)
      !$omp do schedule(static)
      do i = 1, n
        do a = 1, d
          do b = 1, d
            grad_v(b, a, i) = sv(b, a, i, 0) / rho(i)
          end do
        end do
      end do
      !$omp end do nowait
    end if
    if (gt) then
      call add_parts(st, 3 * ntt, np)
      !$omp do schedule(static)
      do i = 1, n
        do a = 1, d
          grad_t(a, i) = st(a, i, 0)
        end do
      end do
      !$omp end do nowait
    end if
    !$omp end parallel
  end subroutine gradients

  subroutine gradient_rows(bnd, nk, p, np, x3, v3, nv, m, mr, t, nt, ntt, n, offsets, nbrs, &
                           geo, sh, gv, gt, sv, st)
    integer, intent(in) :: nk, p, np, bnd(0:nk), nv, ntt, n
    integer(4), intent(in) :: nt, nbrs(*)
    integer(8), intent(in) :: offsets(n + 1)
    real(dp), intent(in) :: x3(3, n), v3(3, nv), m(n), mr(ntt), t(nt)
    type(geometry), intent(in) :: geo
    type(scale), intent(in) :: sh
    logical, intent(in) :: gv, gt
    real(dp), intent(inout) :: sv(3, 3, nv), st(3, ntt)

    integer :: q, i, j, k, cn, cf, width
    real(dp) :: vi(3), g(3), dv(3), svi(3, 3), sti(3), mi, mri, ti, dt
    ! The near set (r < h) of one row; the far set is not used (size-1 dummies).
    integer, allocatable :: jn(:), jf(:)
    real(dp), allocatable :: dn(:, :), r2n(:), fn(:), df(:, :), r2f(:)

    width = longest_in_pieces(offsets, n, bnd, nk, p, np) + 1
    allocate (jn(width), dn(3, width), r2n(width), fn(width), jf(1), df(3, 1), r2f(1))
    vi = 0.0_dp
    mri = 0.0_dp
    ti = 0.0_dp
    do q = p, nk - 1, np  ! this part's pieces
      do i = bnd(q), bnd(q + 1) - 1
        mi = m(i)
        if (gv) vi = v3(:, i)
        if (gt) then
          mri = mr(i)
          ti = t(i)
        end if
        svi = 0.0_dp
        sti = 0.0_dp
        call gather_row(x3, i, nbrs(offsets(i) + 1:offsets(i + 1)), &
                        int(offsets(i + 1) - offsets(i)), geo, sh%h2, sh%h2, .false., &
                        jn, dn, r2n, cn, jf, df, r2f, cf)
        if (sh%kind == lucy_id) then
          do k = 1, cn
            fn(k) = lucy_f(sh%f, sh%ih, r2n(k))
          end do
        else
          call wendland_f(sh%kind, sh%f, sh%ih, r2n, cn, fn)
        end if
        do k = 1, cn
          j = jn(k)
          g = fn(k) * dn(:, k)
          if (gv) then
            dv = v3(:, j) - vi
            svi = svi + velocity_gradient_term(m(j), g, dv)
            sv(:, :, j) = sv(:, :, j) + velocity_gradient_term(mi, g, dv)
          end if
          if (gt) then
            dt = t(j) - ti
            sti = sti + temperature_gradient_term(mr(j), dt, g)
            st(:, j) = st(:, j) + temperature_gradient_term(mri, dt, g)
          end if
        end do
        if (gv) sv(:, :, i) = sv(:, :, i) + svi
        if (gt) st(:, i) = st(:, i) + sti
      end do
    end do
  end subroutine gradient_rows

  ! -------------------------------------------------------------------- rates

  ! Accelerations acc(d, n) and energy rates dudt(n) of engine.md, pass 3.
  ! Short scale (r < h): pressure p_short (+ tau_short if want_tau), heat
  ! flux (if want_heat) and the terms of the coefficient block coef
  ! (short_factor in pair_physics.f90: Monaghan viscosity if av_alpha or
  ! av_beta > 0).
  ! Long scale (r < H, if want_long): p_long (+ the rank-one tensor part
  ! tau_long = w w^T given by its root w = tau_root(:, i), if want_tau_long)
  ! with rho_long.
  subroutine rates(x, v, d, n, m, rho, rho_long, nrl, p_short, tau_short, nts, &
                   p_long, npl, tau_root, ntl, heat_flux, nhf, sound_speed, nss, &
                   box, periodic, offsets, nbrs, npairs, h, hl, coef, ncoef, &
                   want_tau, want_long, want_tau_long, want_heat, acc, dudt, &
                   use_store, store_count, nsc, store_j, nsj, store_geo, work, nwork, &
                   nthreads, need, kernel)
    integer(4), intent(in) :: d, n, nrl, nts, npl, ntl, nhf, nss, ncoef, &
                              want_tau, want_long, want_tau_long, want_heat, use_store, nsc, nsj
    integer(4), intent(in) :: nthreads  ! as in densities
    integer(4), intent(in) :: kernel  ! as in densities
    !f2py integer(4) optional, intent(in) :: kernel = 0
    integer(4), intent(in) :: store_count(nsc), store_j(nsj)
    real(8), intent(in) :: store_geo(nsj, 4)
    integer(8), intent(in) :: npairs, nwork
    real(8), intent(in) :: x(d, n), v(d, n), m(n), rho(n), rho_long(nrl), p_short(n), &
                           tau_short(d, d, nts), p_long(npl), tau_root(d, ntl), &
                           heat_flux(d, nhf), sound_speed(nss), box(d), h, hl, coef(ncoef)
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: acc(d, n), dudt(n)
    real(8), intent(inout), target :: work(nwork)  ! as in densities
    integer(8), intent(out) :: need
    !f2py intent(hide) :: d, n, npairs, nrl, nts, npl, ntl, nhf, nss, nsc, nsj, nwork, ncoef

    type(rate_terms) :: terms
    integer :: np, nk, p, i, nl, nt, ntl3, nh, nc, a
    integer(8) :: used
    integer, allocatable :: bnd(:)
    ! sacc(1:3, i, p) acceleration and sacc(4, i, p) energy-rate sums of part p.
    real(dp), pointer, contiguous :: x3(:, :), v3(:, :), sacc(:, :, :), ps(:), pl(:), &
                                     ts(:, :, :), tl(:, :), jr(:, :)

    terms%tau_s = want_tau /= 0 .and. nts >= n
    terms%long = want_long /= 0 .and. npl >= n .and. nrl >= n
    terms%tau_l = terms%long .and. want_tau_long /= 0 .and. ntl >= n
    terms%heat = want_heat /= 0 .and. nhf >= n
    need = -1  ! the wrapper's error: a longer block than max_coef
    if (ncoef > max_coef) return
    terms%coef = 0.0_dp
    terms%coef(1:ncoef) = coef
    call coefficient_switches(coef, nss >= n, terms%visc, terms%visc_a)
    terms%short = kernel_scale(h, d, kernel)
    terms%lng = kernel_scale(hl, d, kernel)
    terms%geo = image_geometry(box, periodic, d)
    terms%stored = use_store /= 0 .and. nsc >= n .and. nsj >= npairs

    ! Per-particle pressures over density squared (tensors and heat fluxes
    ! padded to three slots), so that the pair body has no division.
    nl = merge(n, 1, terms%long)
    nt = merge(n, 1, terms%tau_s)
    ntl3 = merge(n, 1, terms%tau_l)
    nh = merge(n, 1, terms%heat)
    nc = merge(n, 1, terms%visc_a)
    np = nparts(nthreads)
    need = lines(int(n, i8)) + lines(int(nl, i8)) + lines(3_i8 * nh) + lines(9_i8 * nt) &
           + lines(3_i8 * ntl3) + 2 * lines(3_i8 * n) + lines(4_i8 * n * np)
    if (need > nwork) return
    used = 0
    ps => work1(work, used, n)
    pl => work1(work, used, nl)
    jr => work2(work, used, 3, nh)
    ts => work3(work, used, 3, 3, nt)
    tl => work2(work, used, 3, ntl3)
    x3 => work2(work, used, 3, n)
    v3 => work2(work, used, 3, n)
    !$omp parallel if (n >= parallel_min) num_threads(np)
    call fill_three_slots(x, d, n, x3)
    call fill_three_slots(v, d, n, v3)
    call over_rho_squared(p_short, rho, n, .true., ps)
    call over_rho_squared(p_long, rho_long, nl, terms%long, pl)
    call scaled_vectors(heat_flux, rho, d, nh, terms%heat, 2, jr)
    call scaled_tensors(tau_short, rho, d, nt, terms%tau_s, ts)
    call scaled_vectors(tau_root, rho_long, d, ntl3, terms%tau_l, 1, tl)
    !$omp end parallel
    nk = npieces(n, np)
    sacc => parts3(work, used, 4, n, np)
    allocate (bnd(0:nk))
    call split_rows(offsets, n, nk, bnd)

    !$omp parallel do schedule(static, 1) num_threads(np)
    do p = 0, np - 1
      sacc(:, :, p) = 0.0_dp
      call rate_rows(bnd, nk, p, np, x3, v3, m, rho, ps, pl, nl, ts, nt, tl, ntl3, jr, nh, &
                     sound_speed, nc, n, offsets, nbrs, terms, sacc(:, :, p), store_count, nsc, &
                     store_j, nsj, store_geo)
    end do
    !$omp end parallel do

    !$omp parallel if (n >= parallel_min) private(a) num_threads(np)
    call add_parts(sacc, 4 * n, np)
    !$omp do schedule(static)
    do i = 1, n
      do a = 1, d
        acc(a, i) = sacc(a, i, 0)
      end do
      dudt(i) = sacc(4, i, 0)
    end do
    !$omp end do nowait
    !$omp end parallel
  end subroutine rates

  subroutine rate_rows(bnd, nk, p, np, x3, v3, m, rho, ps, pl, nl, ts, nt, tl, ntl, jr, nh, c, &
                       nc, n, offsets, nbrs, terms, sacc, sc, nsc, sj, nsj, sgeo)
    integer, intent(in) :: nk, p, np, bnd(0:nk), nl, nt, ntl, nh, nc, n
    integer(4), intent(in) :: nbrs(*), nsc, nsj, sc(nsc), sj(nsj)
    real(dp), intent(in) :: sgeo(nsj, 4)
    integer(8), intent(in) :: offsets(n + 1)
    real(dp), intent(in) :: x3(3, n), v3(3, n), m(n), rho(n), ps(n), pl(nl), ts(3, 3, nt), &
                            tl(3, ntl), jr(3, nh), c(nc)
    type(rate_terms), intent(in) :: terms
    real(dp), intent(inout) :: sacc(4, n)

    integer :: q, i, j, k, cn, cf, width
    real(dp) :: vi(3), vij(3), g(3), fv(3), tg(3), si(4), e, sq, &
                mi, mj, vdx, ci, eps2, psi, rhoi, pli, bi(3)
    integer, allocatable :: jn(:), jf(:)
    real(dp), allocatable :: dn(:, :), r2n(:), fn(:), an(:), vn(:), df(:, :), r2f(:), ff(:)

    width = longest_in_pieces(offsets, n, bnd, nk, p, np) + 1
    allocate (jn(width), dn(3, width), r2n(width), fn(width), an(width), vn(width))
    allocate (jf(width), df(3, width), r2f(width), ff(width))
    eps2 = 0.01_dp * terms%short%h2
    ci = 0.0_dp
    pli = 0.0_dp
    bi = 0.0_dp
    do q = p, nk - 1, np  ! this part's pieces
      do i = bnd(q), bnd(q + 1) - 1
        vi = v3(:, i)
        mi = m(i)
        psi = ps(i)
        rhoi = rho(i)
        if (terms%visc_a) ci = c(i)
        if (terms%long) pli = pl(i)
        if (terms%tau_l) bi = tl(:, i)
        si = 0.0_dp
        if (.not. terms%stored) then
          call gather_row(x3, i, nbrs(offsets(i) + 1:offsets(i + 1)), &
                          int(offsets(i + 1) - offsets(i)), terms%geo, terms%short%h2, &
                          terms%lng%h2, terms%long, jn, dn, r2n, cn, jf, df, r2f, cf)
        else if (terms%long) then  ! the density pass kept this row's pairs
          call stored_row(i, offsets(i), sc, nsc, sj, nsj, sgeo, jf, df, r2f, cf)
          call select_near(jf, df, r2f, cf, terms%short%h2, jn, dn, r2n, cn)
        else
          call stored_row(i, offsets(i), sc, nsc, sj, nsj, sgeo, jn, dn, r2n, cn)
        end if
        ! F(r, h) = f (1 - q)^2 of every near pair, in a loop that vectorises.
        if (terms%short%kind == lucy_id) then
          do k = 1, cn
            fn(k) = lucy_f(terms%short%f, terms%short%ih, r2n(k))
          end do
        else
          call wendland_f(terms%short%kind, terms%short%f, terms%short%ih, r2n, cn, fn)
        end if
        ! The scalar factor A of each pair (short_factor: p/rho^2 of both and
        ! the terms of the coefficient block, Monaghan's Pi) and v_ij.dx, in a
        ! loop without stores to the accumulators whose pairs the CPU
        ! overlaps; then the forces.
        do k = 1, cn
          j = jn(k)
          vdx = approach(vi, v3(:, j), dn(:, k))
          vn(k) = vdx
          an(k) = short_factor(terms%coef, terms%visc, terms%visc_a, psi + ps(j), vdx, &
                               r2n(k), eps2, terms%short%h, ci, c, j, rhoi, rho(j))
        end do
        do k = 1, cn
          j = jn(k)
          mj = m(j)
          g = fn(k) * dn(:, k)
          fv = scalar_force(an(k), g)
          e = scalar_work(an(k), fn(k), vn(k))
          if (terms%tau_s) then
            vij = vi - v3(:, j)
            tg = tensor_force(ts(:, :, i), ts(:, :, j), g)
            fv = fv + tg
            e = e + pair_work(vij, tg)
          end if
          sq = 0.0_dp
          if (terms%heat) sq = heat_term(jr(:, i), jr(:, j), g)
          si(1:3) = si(1:3) - mj * fv
          sacc(1:3, j) = sacc(1:3, j) + mi * fv
          si(4) = si(4) + mj * (e - sq)
          sacc(4, j) = sacc(4, j) + mi * (e + sq)
        end do
        if (terms%long) then
          if (terms%lng%kind == lucy_id) then
            do k = 1, cf
              ff(k) = lucy_f(terms%lng%f, terms%lng%ih, r2f(k))
            end do
          else
            call wendland_f(terms%lng%kind, terms%lng%f, terms%lng%ih, r2f, cf, ff)
          end if
          do k = 1, cf
            j = jf(k)
            mj = m(j)
            vij = vi - v3(:, j)
            g = ff(k) * df(:, k)
            fv = scalar_force(pli + pl(j), g)
            if (terms%tau_l) call add_root_force(bi, tl(:, j), g, fv)
            e = pair_work(vij, fv)
            si(1:3) = si(1:3) - mj * fv
            sacc(1:3, j) = sacc(1:3, j) + mi * fv
            si(4) = si(4) + mj * e
            sacc(4, j) = sacc(4, j) + mi * e
          end do
        end if
        sacc(:, i) = sacc(:, i) + si
      end do
    end do
  end subroutine rate_rows

  ! The per-particle factors of the rate pass.  Each is a worksharing loop
  ! of the enclosing parallel region (one thread without one) that ends
  ! without a barrier: they write different arrays.

  ! out(i) = a(i) / rho_i^2 for i <= m (if on).
  subroutine over_rho_squared(a, rho, m, on, out)
    integer, intent(in) :: m
    real(dp), intent(in) :: a(*), rho(*)
    logical, intent(in) :: on
    real(dp), intent(out) :: out(m)
    integer :: i
    if (.not. on) return
    !$omp do schedule(static)
    do i = 1, m
      out(i) = a(i) / rho(i)**2
    end do
    !$omp end do nowait
  end subroutine over_rho_squared

  ! tr(:, :, i) = tau(:, :, i) / rho_i^2 for i <= m (if on, else zero),
  ! padded with zeros to 3 x 3.
  subroutine scaled_tensors(tau, rho, d, m, on, tr)
    integer(4), intent(in) :: d
    integer, intent(in) :: m
    real(dp), intent(in) :: tau(d, d, *), rho(*)
    logical, intent(in) :: on
    real(dp), intent(out) :: tr(3, 3, m)
    integer :: i
    !$omp do schedule(static)
    do i = 1, m
      tr(:, :, i) = 0.0_dp
      if (on) tr(1:d, 1:d, i) = tau(:, :, i) / rho(i)**2
    end do
    !$omp end do nowait
  end subroutine scaled_tensors

  ! b(:, i) = w(:, i) / rho_i^power (power 1 or 2) for i <= m (if on, else
  ! zero), padded with zeros to 3 slots.  The tensor root: tau_i / rho_i^2 =
  ! b_i b_i^T for tau_i = w_i w_i^T (power 1); the heat flux (power 2).
  subroutine scaled_vectors(w, rho, d, m, on, power, b)
    integer(4), intent(in) :: d
    integer, intent(in) :: m, power
    real(dp), intent(in) :: w(d, *), rho(*)
    logical, intent(in) :: on
    real(dp), intent(out) :: b(3, m)
    integer :: i, a
    real(dp) :: s
    !$omp do schedule(static)
    do i = 1, m
      b(3, i) = 0.0_dp
      if (on) then
        s = rho(i)
        if (power == 2) s = rho(i)**2
        do a = 1, d
          b(a, i) = w(a, i) / s
        end do
      else
        b(1:2, i) = 0.0_dp
      end if
    end do
    !$omp end do nowait
  end subroutine scaled_vectors

  ! parts(:, 0) = parts(:, 0) + parts(:, 1) + ... + parts(:, np - 1), in part
  ! order, so that the bits depend on the part count only.  Worksharing
  ! loops of the enclosing parallel region (the same static split of the
  ! same k elements, so no barrier between them), then a barrier.
  subroutine add_parts(parts, k, np)
    integer, intent(in) :: k, np
    real(dp), intent(inout) :: parts(k, 0:np - 1)
    integer :: p, q
    do p = 1, np - 1
      !$omp do schedule(static)
      do q = 1, k
        parts(q, 0) = parts(q, 0) + parts(q, p)
      end do
      !$omp end do nowait
    end do
    !$omp barrier
  end subroutine add_parts

  ! -------------------------------------------------------------- close pairs

  ! Listed pairs closer than distance and approaching (v_ij . dx < 0), in
  ! list order, 0-based, into pair_i(1:cap), pair_j(1:cap); count is the true
  ! number (the caller grows the buffers and calls again if count > cap).
  subroutine close_pairs(x, v, d, n, box, periodic, offsets, nbrs, npairs, distance, &
                         pair_i, pair_j, cap, count, work, nwork, nthreads, need)
    integer(4), intent(in) :: d, n
    integer(4), intent(in) :: nthreads  ! as in densities
    integer(8), intent(in) :: npairs, cap, nwork
    real(8), intent(in) :: x(d, n), v(d, n), box(d), distance
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    integer(4), intent(inout) :: pair_i(cap), pair_j(cap)
    integer(8), intent(out) :: count
    real(8), intent(inout), target :: work(nwork)  ! as in densities
    integer(8), intent(out) :: need
    !f2py intent(hide) :: d, n, npairs, cap, nwork

    integer :: np, p, lo, hi
    integer, allocatable :: bnd(:), first(:), last(:)
    integer(8), allocatable :: cnt(:)
    integer(8) :: c, used
    real(dp), pointer, contiguous :: x3(:, :), v3(:, :)
    type(geometry) :: geo

    count = 0
    np = nparts(nthreads)
    need = 2 * lines(3_i8 * n)
    if (need > nwork) return
    geo = image_geometry(box, periodic, d)
    used = 0
    x3 => three_slots(work, used, x, d, n, np)
    v3 => three_slots(work, used, v, d, n, np)
    allocate (bnd(0:np), first(0:np - 1), last(0:np - 1), cnt(0:np))
    call split_rows(offsets, n, np, bnd)

    ! Count per part, remembering the first and last row with a match; close
    ! pairs are rare, so the fill rescans only those rows.
    !$omp parallel do schedule(static, 1) num_threads(np)
    do p = 0, np - 1
      call close_rows(bnd(p), bnd(p + 1) - 1, x3, v3, n, offsets, nbrs, geo, distance**2, &
                      cnt(p + 1), first(p), last(p), .false., pair_i, pair_j, 0_8)
    end do
    !$omp end parallel do
    cnt(0) = 0
    do p = 1, np
      cnt(p) = cnt(p) + cnt(p - 1)
    end do
    count = cnt(np)
    if (count > cap) return

    !$omp parallel do schedule(static, 1) private(c, lo, hi) num_threads(np)
    do p = 0, np - 1
      call close_rows(first(p), last(p), x3, v3, n, offsets, nbrs, geo, distance**2, &
                      c, lo, hi, .true., pair_i, pair_j, cnt(p))
    end do
    !$omp end parallel do
  end subroutine close_pairs

  ! Close approaching pairs of rows i0..i1: their number, the first and last
  ! row holding one and, if fill, the pairs themselves from pair_*(o0 + 1).
  subroutine close_rows(i0, i1, x3, v3, n, offsets, nbrs, geo, c2, cnt, first, last, fill, &
                        pair_i, pair_j, o0)
    integer, intent(in) :: i0, i1, n
    integer(4), intent(in) :: nbrs(*)
    integer(8), intent(in) :: offsets(n + 1), o0
    real(dp), intent(in) :: x3(3, n), v3(3, n), c2
    type(geometry), intent(in) :: geo
    integer(8), intent(out) :: cnt
    integer, intent(out) :: first, last
    logical, intent(in) :: fill
    integer(4), intent(inout) :: pair_i(*), pair_j(*)

    integer :: i, j, lo, hi
    integer(8) :: q
    real(dp) :: dx(3), r2

    cnt = 0
    lo = i1 + 1
    hi = i0 - 1
    do i = i0, i1
      do q = offsets(i) + 1, offsets(i + 1)
        j = nbrs(q) + 1
        call separation(x3, i, j, geo, dx, r2)
        if (r2 >= c2) cycle
        if (sum((v3(:, i) - v3(:, j)) * dx) >= 0.0_dp) cycle
        cnt = cnt + 1
        if (fill) then
          pair_i(o0 + cnt) = i - 1
          pair_j(o0 + cnt) = j - 1
        end if
        lo = min(lo, i)
        hi = i
      end do
    end do
    first = lo
    last = hi
  end subroutine close_rows

  ! ---------------------------------------------------------- particle shifting

  ! One particle-shifting application (src/vdwsph/shifting.py, the formulas;
  ! vdwsph.backends.numpy_backend.shifts_of_pairs, the reference) over the
  ! listed pairs with r < h, in three sweeps of the rows:
  !   1. rho_i = m_i W(0) + sum_j m_j W_ij and g_i = grad rho_i = sum_j m_j F dx;
  !   2. <g>_i = V_i W(0) g_i + sum_j V_j W_ij g_j (V = m / rho) and the raw shift
  !      s_i = -A h^2 sum_j m_j (2 F / (rho_i + rho_j)) dx;
  !   3. <s>_i likewise;
  ! then switch_i = clip((off - h |<g>_i| / rho_i) / (off - on), 0, 1) (0 where
  ! rho_i < min_density) and dr_i = switch_i (s_i - <s>_i).  Parts and
  ! threads as the other passes (module header): each sweep adds into one
  ! accumulator slice per part, summed in part order.
  subroutine shifts(x, d, n, m, box, periodic, offsets, nbrs, npairs, h, strength, on, off, &
                    min_density, dr, switch, work, nwork, nthreads, need, kernel)
    integer(4), intent(in) :: d, n
    integer(4), intent(in) :: nthreads
    ! The kernel id (0 Lucy, 1-3 Wendland C2, C4, C6).
    integer(4), intent(in) :: kernel
    !f2py integer(4) optional, intent(in) :: kernel = 0
    integer(8), intent(in) :: npairs, nwork
    real(8), intent(in) :: x(d, n), m(n), box(d), h, strength, on, off, min_density
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: dr(d, n), switch(n)
    real(8), intent(inout), target :: work(nwork)
    integer(8), intent(out) :: need
    !f2py intent(hide) :: d, n, npairs, nwork

    integer, parameter :: ns = 6
    integer :: np, nk, p, i, a, stage
    integer(8) :: used
    integer, allocatable :: bnd(:)
    real(dp), pointer, contiguous :: x3(:, :), acc(:, :, :), rho(:), vol(:), g3(:, :), s3(:, :)
    real(dp) :: sm(3), rel, sw
    type(scale) :: sh
    type(geometry) :: geo

    np = nparts(nthreads)
    need = 3 * lines(3_i8 * n) + 2 * lines(int(n, i8)) + lines(int(ns, i8) * n * np)
    if (need > nwork) return
    sh = kernel_scale(h, d, kernel)
    geo = image_geometry(box, periodic, d)
    used = 0
    x3 => three_slots(work, used, x, d, n, np)
    g3 => work2(work, used, 3, n)
    s3 => work2(work, used, 3, n)
    rho => work1(work, used, n)
    vol => work1(work, used, n)
    acc => parts3(work, used, ns, n, np)
    nk = npieces(n, np)
    allocate (bnd(0:nk))
    call split_rows(offsets, n, nk, bnd)

    do stage = 1, 3
      !$omp parallel do schedule(static, 1) num_threads(np)
      do p = 0, np - 1
        acc(:, :, p) = 0.0_dp
        call shift_rows(stage, bnd, nk, p, np, x3, m, rho, vol, g3, s3, strength, n, &
                        offsets, nbrs, geo, sh, ns, acc(:, :, p))
      end do
      !$omp end parallel do

      !$omp parallel if (n >= parallel_min) private(a, sm, rel, sw) num_threads(np)
      call add_parts(acc, ns * n, np)
      select case (stage)
      case (1)  ! densities (with the self term) and their gradients
        !$omp do schedule(static)
        do i = 1, n
          rho(i) = m(i) * sh%c + acc(1, i, 0)
          vol(i) = m(i) / rho(i)
          g3(1, i) = acc(2, i, 0)
          g3(2, i) = acc(3, i, 0)
          g3(3, i) = acc(4, i, 0)
        end do
        !$omp end do nowait
      case (2)  ! the switch from the smoothed gradient; the raw shift
        !$omp do schedule(static)
        do i = 1, n
          do a = 1, 3
            sm(a) = g3(a, i) * (vol(i) * sh%c) + acc(a, i, 0)
          end do
          rel = h * sqrt(sm(1) * sm(1) + sm(2) * sm(2) + sm(3) * sm(3)) / rho(i)
          sw = min(max((off - rel) / (off - on), 0.0_dp), 1.0_dp)
          if (rho(i) < min_density) sw = 0.0_dp
          switch(i) = sw
          s3(1, i) = acc(4, i, 0)
          s3(2, i) = acc(5, i, 0)
          s3(3, i) = acc(6, i, 0)
        end do
        !$omp end do nowait
      case default  ! the raw shift less its smoothed part, switched
        !$omp do schedule(static)
        do i = 1, n
          do a = 1, d
            dr(a, i) = (s3(a, i) * (1.0_dp - vol(i) * sh%c) - acc(a, i, 0)) * switch(i)
          end do
        end do
        !$omp end do nowait
      end select
      !$omp end parallel
    end do
  end subroutine shifts

  ! Sweep `stage` of shifts over this part's rows, into acc (slots 1..ns):
  ! 1: rho (1), grad rho (2-4); 2: sum_j V_j W g_j (1-3), raw shift (4-6);
  ! 3: sum_j V_j W s_j (1-3).
  subroutine shift_rows(stage, bnd, nk, p, np, x3, m, rho, vol, g3, s3, strength, n, offsets, &
                        nbrs, geo, sh, ns, acc)
    integer, intent(in) :: stage, nk, p, np, bnd(0:nk), n, ns
    integer(4), intent(in) :: nbrs(*)
    integer(8), intent(in) :: offsets(n + 1)
    real(dp), intent(in) :: x3(3, n), m(n), rho(n), vol(n), g3(3, n), s3(3, n), strength
    type(geometry), intent(in) :: geo
    type(scale), intent(in) :: sh
    real(dp), intent(inout) :: acc(ns, n)

    integer :: q, i, j, k, cn, cf, width
    real(dp) :: si(6), mi, vi, rhoi, wk, fk, coef, cs, vw
    integer, allocatable :: jn(:), jf(:)
    real(dp), allocatable :: dn(:, :), r2n(:), wn(:), fn(:), df(:, :), r2f(:)

    width = longest_in_pieces(offsets, n, bnd, nk, p, np) + 1
    allocate (jn(width), dn(3, width), r2n(width), wn(width), fn(width))
    allocate (jf(1), df(3, 1), r2f(1))  ! the far set of gather_row, unused
    cs = -strength * sh%h2
    do q = p, nk - 1, np  ! this part's pieces
      do i = bnd(q), bnd(q + 1) - 1
        si = 0.0_dp
        call gather_row(x3, i, nbrs(offsets(i) + 1:offsets(i + 1)), &
                        int(offsets(i + 1) - offsets(i)), geo, sh%h2, sh%h2, .false., &
                        jn, dn, r2n, cn, jf, df, r2f, cf)
        if (sh%kind == lucy_id) then
          do k = 1, cn
            wn(k) = lucy_w(sh%c, sh%ih, r2n(k))
            fn(k) = lucy_f(sh%f, sh%ih, r2n(k))
          end do
        else
          call wendland_w(sh%kind, sh%c, sh%ih, r2n, cn, wn)
          call wendland_f(sh%kind, sh%f, sh%ih, r2n, cn, fn)
        end if
        mi = m(i)
        select case (stage)
        case (1)
          do k = 1, cn
            j = jn(k)
            wk = wn(k)
            fk = fn(k)
            si(1) = si(1) + density_term(m(j), wk)
            acc(1, j) = acc(1, j) + density_term(mi, wk)
            si(2) = si(2) + density_gradient_term(m(j), fk, dn(1, k))
            si(3) = si(3) + density_gradient_term(m(j), fk, dn(2, k))
            si(4) = si(4) + density_gradient_term(m(j), fk, dn(3, k))
            acc(2, j) = acc(2, j) - density_gradient_term(mi, fk, dn(1, k))
            acc(3, j) = acc(3, j) - density_gradient_term(mi, fk, dn(2, k))
            acc(4, j) = acc(4, j) - density_gradient_term(mi, fk, dn(3, k))
          end do
        case (2)
          vi = vol(i)
          rhoi = rho(i)
          do k = 1, cn
            j = jn(k)
            wk = wn(k)
            vw = vol(j) * wk
            si(1) = si(1) + vw * g3(1, j)
            si(2) = si(2) + vw * g3(2, j)
            si(3) = si(3) + vw * g3(3, j)
            vw = vi * wk
            acc(1, j) = acc(1, j) + vw * g3(1, i)
            acc(2, j) = acc(2, j) + vw * g3(2, i)
            acc(3, j) = acc(3, j) + vw * g3(3, i)
            coef = cs * shift_factor(rhoi, rho(j), fn(k))
            si(4) = si(4) + m(j) * (coef * dn(1, k))
            si(5) = si(5) + m(j) * (coef * dn(2, k))
            si(6) = si(6) + m(j) * (coef * dn(3, k))
            acc(4, j) = acc(4, j) - mi * (coef * dn(1, k))
            acc(5, j) = acc(5, j) - mi * (coef * dn(2, k))
            acc(6, j) = acc(6, j) - mi * (coef * dn(3, k))
          end do
        case default
          vi = vol(i)
          do k = 1, cn
            j = jn(k)
            wk = wn(k)
            vw = vol(j) * wk
            si(1) = si(1) + vw * s3(1, j)
            si(2) = si(2) + vw * s3(2, j)
            si(3) = si(3) + vw * s3(3, j)
            vw = vi * wk
            acc(1, j) = acc(1, j) + vw * s3(1, i)
            acc(2, j) = acc(2, j) + vw * s3(2, i)
            acc(3, j) = acc(3, j) + vw * s3(3, i)
          end do
        end select
        do k = 1, ns
          acc(k, i) = acc(k, i) + si(k)
        end do
      end do
    end do
  end subroutine shift_rows

  ! ------------------------------------------------------------------ helpers

  ! Number of parts the rows are split into: the thread count of the call
  ! (1 without OpenMP), so that the summation order (and thus the bits)
  ! depends only on it.
  pure integer function nparts(nthreads)
    integer(4), intent(in) :: nthreads
    nparts = 1
    !$ nparts = max(1, nthreads)
  end function nparts

  ! Pieces the rows are cut into for np accumulator slices: slice p takes
  ! pieces p, p + np, ...  Interleaved pieces balance the threads where the
  ! pair density varies along the particle order (a liquid in one part of the
  ! box), which equal numbers of listed pairs alone do not.
  pure integer function npieces(n, np)
    integer(4), intent(in) :: n
    integer, intent(in) :: np
    npieces = np
    if (np > 1) npieces = max(np, min(16 * np, n / 64))
  end function npieces

  include 'rows.f90'

  pure function kernel_scale(h, d, kind) result(s)
    real(dp), intent(in) :: h
    integer(4), intent(in) :: d, kind
    type(scale) :: s
    s%kind = kind
    s%h = h
    s%h2 = h * h
    s%ih = 1.0_dp / h
    s%c = kernel_norm(h, d, kind)
    s%f = kernel_slope(kind) * s%c / s%h2
  end function kernel_scale

  pure function image_geometry(box, periodic, d) result(geo)
    integer(4), intent(in) :: d
    real(dp), intent(in) :: box(d)
    integer(4), intent(in) :: periodic(d)
    type(geometry) :: geo
    integer :: k
    geo%lp = 0.0_dp
    geo%il = 0.0_dp
    do k = 1, d
      if (periodic(k) /= 0) then
        geo%lp(k) = box(k)
        geo%il(k) = 1.0_dp / box(k)
      end if
    end do
  end function image_geometry

  ! Work arrays: consecutive pieces of the caller's work array.  Each piece
  ! starts on a 64-byte line (8 doubles) of the array and holds at least one
  ! element; `used` counts the elements handed out so far.  lines(m) is the
  ! length a piece of m elements takes, so that the `need` of a pass is the
  ! sum of lines() of its pieces.
  pure integer(i8) function lines(m)
    integer(i8), intent(in) :: m
    lines = 8 * ((max(m, 1_i8) + 7) / 8)
  end function lines

  function piece(work, used, m) result(w)
    real(dp), intent(inout), target :: work(*)
    integer(i8), intent(inout) :: used
    integer(i8), intent(in) :: m
    real(dp), pointer, contiguous :: w(:)
    w => work(used + 1:used + max(m, 1_i8))
    used = used + lines(m)
  end function piece

  function work1(work, used, n1) result(w)
    real(dp), intent(inout), target :: work(*)
    integer(i8), intent(inout) :: used
    integer, intent(in) :: n1
    real(dp), pointer, contiguous :: w(:)
    w => piece(work, used, int(n1, i8))
  end function work1

  function work2(work, used, n1, n2) result(w)
    real(dp), intent(inout), target :: work(*)
    integer(i8), intent(inout) :: used
    integer, intent(in) :: n1, n2
    real(dp), pointer, contiguous :: w(:, :), buf(:)
    buf => piece(work, used, int(n1, i8) * n2)
    w(1:n1, 1:n2) => buf
  end function work2

  function work3(work, used, n1, n2, n3) result(w)
    real(dp), intent(inout), target :: work(*)
    integer(i8), intent(inout) :: used
    integer, intent(in) :: n1, n2, n3
    real(dp), pointer, contiguous :: w(:, :, :), buf(:)
    buf => piece(work, used, int(n1, i8) * n2 * n3)
    w(1:n1, 1:n2, 1:n3) => buf
  end function work3

  ! Accumulator slices: as work3 and a 4-index array, the last index (the
  ! part) running from 0 to np - 1.
  function parts3(work, used, n1, n2, np) result(w)
    real(dp), intent(inout), target :: work(*)
    integer(i8), intent(inout) :: used
    integer, intent(in) :: n1, n2, np
    real(dp), pointer, contiguous :: w(:, :, :), buf(:)
    buf => piece(work, used, int(n1, i8) * n2 * np)
    w(1:n1, 1:n2, 0:np - 1) => buf
  end function parts3

  function parts4(work, used, n1, n2, n3, np) result(w)
    real(dp), intent(inout), target :: work(*)
    integer(i8), intent(inout) :: used
    integer, intent(in) :: n1, n2, n3, np
    real(dp), pointer, contiguous :: w(:, :, :, :), buf(:)
    buf => piece(work, used, int(n1, i8) * n2 * n3 * np)
    w(1:n1, 1:n2, 1:n3, 0:np - 1) => buf
  end function parts4

  ! The first m columns of a (d, *) array as a (3, m) work array, the third
  ! row zero in 2D, filled on np threads.
  function three_slots(work, used, a, d, m, np) result(a3)
    real(dp), intent(inout), target :: work(*)
    integer(i8), intent(inout) :: used
    integer, intent(in) :: m, np
    integer(4), intent(in) :: d
    real(dp), intent(in) :: a(d, *)
    real(dp), pointer, contiguous :: a3(:, :)
    a3 => work2(work, used, 3, m)
    !$omp parallel if (m >= parallel_min) num_threads(np)
    call fill_three_slots(a, d, m, a3)
    !$omp end parallel
  end function three_slots

  ! a3 = the first m columns of a, padded to three rows: a worksharing loop
  ! of the enclosing parallel region, without a barrier at its end.
  subroutine fill_three_slots(a, d, m, a3)
    integer(4), intent(in) :: d
    integer, intent(in) :: m
    real(dp), intent(in) :: a(d, *)
    real(dp), intent(out) :: a3(3, m)
    integer :: i
    if (d == 3) then  ! the same layout: a plain copy
      !$omp do schedule(static)
      do i = 1, m
        a3(1, i) = a(1, i)
        a3(2, i) = a(2, i)
        a3(3, i) = a(3, i)
      end do
      !$omp end do nowait
    else
      !$omp do schedule(static)
      do i = 1, m
        a3(1, i) = a(1, i)
        a3(2, i) = a(2, i)
        a3(3, i) = 0.0_dp
      end do
      !$omp end do nowait
    end if
  end subroutine fill_three_slots

  ! Longest row in pieces p, p + np, ... of the nk pieces bnd (0 if none).
  pure integer function longest_in_pieces(offsets, n, bnd, nk, p, np)
    integer, intent(in) :: n, nk, p, np, bnd(0:nk)
    integer(8), intent(in) :: offsets(n + 1)
    integer :: q
    longest_in_pieces = 0
    do q = p, nk - 1, np
      longest_in_pieces = max(longest_in_pieces, longest_row(offsets, n, bnd(q), bnd(q + 1) - 1))
    end do
  end function longest_in_pieces

  ! Longest row among rows i0..i1 (0 if none).
  pure integer function longest_row(offsets, n, i0, i1)
    integer, intent(in) :: n, i0, i1
    integer(8), intent(in) :: offsets(n + 1)
    integer :: i
    longest_row = 0
    do i = i0, i1
      longest_row = max(longest_row, int(offsets(i + 1) - offsets(i)))
    end do
  end function longest_row

  ! The pair store: the density pass keeps row i's compacted set (the pairs
  ! inside the longest support in use) at the row's list offset lo, with
  ! 0-based partner indices, dx, dy, dz and r^2; the rate pass at the same
  ! positions reads it back instead of gathering the listed pairs.
  pure subroutine store_row(i, lo, js, ds, r2s, c, sc, nsc, sj, nsj, sgeo)
    integer, intent(in) :: i, c
    integer(8), intent(in) :: lo
    integer, intent(in) :: js(*)
    real(dp), intent(in) :: ds(3, *), r2s(*)
    integer(4), intent(in) :: nsc, nsj
    integer(4), intent(inout) :: sc(nsc), sj(nsj)
    real(dp), intent(inout) :: sgeo(nsj, 4)
    integer :: k
    sc(i) = c
    do k = 1, c
      sj(lo + k) = js(k) - 1
      sgeo(lo + k, 1) = ds(1, k)
      sgeo(lo + k, 2) = ds(2, k)
      sgeo(lo + k, 3) = ds(3, k)
      sgeo(lo + k, 4) = r2s(k)
    end do
  end subroutine store_row

  pure subroutine stored_row(i, lo, sc, nsc, sj, nsj, sgeo, js, ds, r2s, c)
    integer, intent(in) :: i
    integer(8), intent(in) :: lo
    integer(4), intent(in) :: nsc, nsj, sc(nsc), sj(nsj)
    real(dp), intent(in) :: sgeo(nsj, 4)
    integer, intent(inout) :: js(*)
    real(dp), intent(inout) :: ds(3, *), r2s(*)
    integer, intent(out) :: c
    integer :: k
    c = sc(i)
    do k = 1, c
      js(k) = sj(lo + k) + 1
      ds(1, k) = sgeo(lo + k, 1)
      ds(2, k) = sgeo(lo + k, 2)
      ds(3, k) = sgeo(lo + k, 3)
      r2s(k) = sgeo(lo + k, 4)
    end do
  end subroutine stored_row

  ! The pairs of the far set with r^2 < c2n, in order, without a branch.
  pure subroutine select_near(jf, df, r2f, cf, c2n, jn, dn, r2n, cn)
    integer, intent(in) :: jf(*), cf
    real(dp), intent(in) :: df(3, *), r2f(*), c2n
    integer, intent(inout) :: jn(*)
    real(dp), intent(inout) :: dn(3, *), r2n(*)
    integer, intent(out) :: cn
    integer :: k
    cn = 0
    do k = 1, cf
      jn(cn + 1) = jf(k)
      dn(:, cn + 1) = df(:, k)
      r2n(cn + 1) = r2f(k)
      cn = cn + merge(1, 0, r2f(k) < c2n)
    end do
  end subroutine select_near

  ! Separations dx = x_i - x_j (minimum image) of row i's listed partners nb,
  ! compacted into the pairs with r^2 < c2n (jn, dn, r2n; cn of them) and, if
  ! far, those with r^2 < c2f (jf, df, r2f; cf), both in list order.  Every
  ! pair is written and only the accepted ones kept, without a branch on r
  ! (which would mispredict often), so each set needs size(nb) + 1 slots.
  ! The image shift is L rint(dx/L): adding and subtracting 1.5 * 2^52
  ! rounds to an integer (ties to even) in two instructions.
  pure subroutine gather_row(x3, i, nb, nrow, geo, c2n, c2f, far, jn, dn, r2n, cn, &
                             jf, df, r2f, cf)
    real(dp), intent(in) :: x3(3, *), c2n, c2f
    integer, intent(in) :: i, nrow
    integer(4), intent(in) :: nb(nrow)
    type(geometry), intent(in) :: geo
    logical, intent(in) :: far
    integer, intent(inout) :: jn(*), jf(*)
    real(dp), intent(inout) :: dn(3, *), r2n(*), df(3, *), r2f(*)
    integer, intent(out) :: cn, cf
    real(dp) :: xi(3), lp(3), il(3), d1, d2, d3, r2
    integer :: k, j

    xi = x3(:, i)
    lp = geo%lp
    il = geo%il
    cn = 0
    cf = 0
    do k = 1, nrow
      j = nb(k) + 1
      d1 = xi(1) - x3(1, j)
      d2 = xi(2) - x3(2, j)
      d3 = xi(3) - x3(3, j)
      d1 = image(d1, lp(1), il(1))
      d2 = image(d2, lp(2), il(2))
      d3 = image(d3, lp(3), il(3))
      r2 = d1 * d1 + d2 * d2 + d3 * d3
      jn(cn + 1) = j
      dn(1, cn + 1) = d1
      dn(2, cn + 1) = d2
      dn(3, cn + 1) = d3
      r2n(cn + 1) = r2
      cn = cn + merge(1, 0, r2 < c2n)
      if (far) then
        jf(cf + 1) = j
        df(1, cf + 1) = d1
        df(2, cf + 1) = d2
        df(3, cf + 1) = d3
        r2f(cf + 1) = r2
        cf = cf + merge(1, 0, r2 < c2f)
      end if
    end do
  end subroutine gather_row

  ! Minimum-image separation dx = x_i - x_j (geometry.f90) and its square.
  pure subroutine separation(x3, i, j, geo, dx, r2)
    real(dp), intent(in) :: x3(3, *)
    integer, intent(in) :: i, j
    type(geometry), intent(in) :: geo
    real(dp), intent(out) :: dx(3), r2
    integer :: k
    r2 = 0.0_dp
    do k = 1, 3
      dx(k) = image(x3(k, i) - x3(k, j), geo%lp(k), geo%il(k))
      r2 = r2 + dx(k) * dx(k)
    end do
  end subroutine separation

  include 'pair_physics.f90'

  include 'geometry.f90'

end module pairs
