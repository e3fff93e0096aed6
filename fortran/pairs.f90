! The SPH pair passes of docs/engine.md over a CSR half list.
!
! Every listed pair (i, j), j > i, is visited once and scattered to both
! particles.  The rows are split into as many parts as there are threads, with
! about equal numbers of listed pairs; part p scatters into its own slice of
! the accumulators, and the slices are summed in part order afterwards, so a
! given thread count gives the same bits on every run.
!
! Conventions: positions x(d, n) etc. are the transposes of the C-ordered
! (n, d) Python arrays; tensors are tau(b, a, i) = tau[i, a, b].  Periodic
! axes have lp = L, il = 1/L, walls lp = il = 0 (see image_lengths).  Lucy's
! kernel is inlined: with q = r/h < 1 and C its normalisation,
!   W = C (1 + 3q)(1 - q)^3,  F = (dW/dr)/r = -12 C (1 - q)^2 / h^2,
!   lap W = -12 C (1 - q) [(1 - 3q) + (d - 1)(1 - q)] / h^2.
! Optional inputs and outputs not in use are size-1 dummies, ignored unless
! their flag is set (and never indexed beyond their size).
module pairs
  !$ use omp_lib
  use kernels, only: lucy_norm
  implicit none
  private
  public :: set_threads, get_threads, densities, gradients, rates, close_pairs

  integer, parameter :: dp = kind(1.0d0)

contains

  subroutine set_threads(nthreads)
    integer(4), intent(in) :: nthreads
    !$ call omp_set_num_threads(max(1, nthreads))
  end subroutine set_threads

  function get_threads() result(nthreads)
    integer(4) :: nthreads
    nthreads = 1
    !$ nthreads = omp_get_max_threads()
  end function get_threads

  ! ---------------------------------------------------------------- densities

  ! rho = sum_j m_j W(r, h) (with the self term); if want_long, rho_long with
  ! H; if want_sg, grad rho_long = sum_j m_j F(r, H) dx and
  ! lap rho_long = sum_j m_j lapW(r, H) (with the self term).
  subroutine densities(x, d, n, m, box, periodic, offsets, nbrs, npairs, h, hl, &
                       want_long, want_sg, rho, rho_long, nl, grad_long, ng, lap_long, nlap)
    integer(4), intent(in) :: d, n, want_long, want_sg, nl, ng, nlap
    integer(8), intent(in) :: npairs
    real(8), intent(in) :: x(d, n), m(n), box(d), h, hl
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: rho(n), rho_long(nl), grad_long(d, ng), lap_long(nlap)
    !f2py intent(hide) :: d, n, npairs, nl, ng, nlap

    logical :: long, sg
    integer :: np, p, i, j, k
    integer(8) :: q
    integer, allocatable :: bnd(:)
    real(dp), allocatable :: srho(:, :), slong(:, :), sgrad(:, :, :), slap(:, :)
    real(dp) :: lp(d), il(d), xi(d), dx(d), gi(d), r2, rc2, h2, hl2, r, ih, ihl, &
                ch, cl, fl, s, sl, w, f, lw, qq, omq, mi, rhoi, rli, lapi

    long = want_long /= 0 .and. nl >= n
    sg = want_sg /= 0 .and. ng >= n .and. nlap >= n
    call image_lengths(box, periodic, d, lp, il)
    h2 = h * h
    hl2 = hl * hl
    rc2 = h2
    if (long .or. sg) rc2 = max(h2, hl2)
    ih = 1.0_dp / h
    ihl = 1.0_dp / hl
    ch = lucy_norm(h, d)
    cl = lucy_norm(hl, d)
    fl = -12.0_dp * cl / hl2

    np = nparts()
    allocate (bnd(0:np), srho(n, 0:np - 1))
    allocate (slong(merge(n, 1, long), 0:np - 1))
    allocate (sgrad(d, merge(n, 1, sg), 0:np - 1), slap(merge(n, 1, sg), 0:np - 1))
    call split_rows(offsets, n, np, bnd)

    !$omp parallel do schedule(static, 1) private(i, j, k, q, xi, dx, gi, r2, r, qq, omq, &
    !$omp   w, f, lw, mi, rhoi, rli, lapi)
    do p = 0, np - 1
      srho(:, p) = 0.0_dp
      if (long) slong(:, p) = 0.0_dp
      if (sg) then
        sgrad(:, :, p) = 0.0_dp
        slap(:, p) = 0.0_dp
      end if
      do i = bnd(p), bnd(p + 1) - 1
        xi = x(:, i)
        mi = m(i)
        rhoi = 0.0_dp
        rli = 0.0_dp
        lapi = 0.0_dp
        gi = 0.0_dp
        do q = offsets(i) + 1, offsets(i + 1)
          j = nbrs(q) + 1
          call separation(xi, x(:, j), lp, il, d, dx, r2)
          if (r2 >= rc2) cycle
          r = sqrt(r2)
          if (r2 < h2) then
            qq = r * ih
            omq = 1.0_dp - qq
            w = ch * (1.0_dp + 3.0_dp * qq) * omq * omq * omq
            rhoi = rhoi + m(j) * w
            srho(j, p) = srho(j, p) + mi * w
          end if
          if (r2 < hl2) then
            qq = r * ihl
            omq = 1.0_dp - qq
            if (long) then
              w = cl * (1.0_dp + 3.0_dp * qq) * omq * omq * omq
              rli = rli + m(j) * w
              slong(j, p) = slong(j, p) + mi * w
            end if
            if (sg) then
              f = fl * omq * omq
              lw = fl * omq * ((1.0_dp - 3.0_dp * qq) + (d - 1) * omq)
              do k = 1, d
                gi(k) = gi(k) + m(j) * f * dx(k)
                sgrad(k, j, p) = sgrad(k, j, p) - mi * f * dx(k)
              end do
              lapi = lapi + m(j) * lw
              slap(j, p) = slap(j, p) + mi * lw
            end if
          end if
        end do
        srho(i, p) = srho(i, p) + rhoi
        if (long) slong(i, p) = slong(i, p) + rli
        if (sg) then
          sgrad(:, i, p) = sgrad(:, i, p) + gi
          slap(i, p) = slap(i, p) + lapi
        end if
      end do
    end do
    !$omp end parallel do

    ! Self terms: W(0, h) = C, lapW(0, H) = -12 C_H d / H^2.
    !$omp parallel do schedule(static) private(s, sl, k)
    do i = 1, n
      s = m(i) * ch
      do p = 0, np - 1
        s = s + srho(i, p)
      end do
      rho(i) = s
      if (long) then
        sl = m(i) * cl
        do p = 0, np - 1
          sl = sl + slong(i, p)
        end do
        rho_long(i) = sl
      end if
      if (sg) then
        sl = m(i) * fl * d
        do p = 0, np - 1
          sl = sl + slap(i, p)
        end do
        lap_long(i) = sl
        do k = 1, d
          sl = 0.0_dp
          do p = 0, np - 1
            sl = sl + sgrad(k, i, p)
          end do
          grad_long(k, i) = sl
        end do
      end if
    end do
    !$omp end parallel do
  end subroutine densities

  ! ---------------------------------------------------------------- gradients

  ! With g = F(r, h) dx over pairs r < h:
  !   grad_v(b, a, i) = (1/rho_i) sum_j m_j g_a (v_j - v_i)_b     (want_v)
  !   grad_t(a, i)    = sum_j (m_j/rho_j) (T_j - T_i) g_a        (want_t)
  subroutine gradients(x, v, d, n, m, rho, t, nt, box, periodic, offsets, nbrs, npairs, h, &
                       want_v, want_t, grad_v, ngv, grad_t, ngt)
    integer(4), intent(in) :: d, n, nt, want_v, want_t, ngv, ngt
    integer(8), intent(in) :: npairs
    real(8), intent(in) :: x(d, n), v(d, n), m(n), rho(n), t(nt), box(d), h
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: grad_v(d, d, ngv), grad_t(d, ngt)
    !f2py intent(hide) :: d, n, nt, npairs, ngv, ngt

    logical :: gv, gt
    integer :: np, p, i, j, a, b
    integer(8) :: q
    integer, allocatable :: bnd(:)
    real(dp), allocatable :: sv(:, :, :, :), st(:, :, :), mr(:)
    real(dp) :: lp(d), il(d), xi(d), vi(d), dx(d), g(d), dv(d), svi(d, d), sti(d), &
                r2, h2, ih, fh, qq, omq, mi, mri, ti, dt, s

    gv = want_v /= 0 .and. ngv >= n
    gt = want_t /= 0 .and. ngt >= n .and. nt >= n
    call image_lengths(box, periodic, d, lp, il)
    h2 = h * h
    ih = 1.0_dp / h
    fh = -12.0_dp * lucy_norm(h, d) / h2

    np = nparts()
    allocate (bnd(0:np))
    allocate (sv(d, d, merge(n, 1, gv), 0:np - 1), st(d, merge(n, 1, gt), 0:np - 1))
    allocate (mr(merge(n, 1, gt)))
    if (gt) mr = m / rho
    call split_rows(offsets, n, np, bnd)

    !$omp parallel do schedule(static, 1) private(i, j, a, b, q, xi, vi, dx, g, dv, svi, sti, &
    !$omp   r2, qq, omq, mi, mri, ti, dt)
    do p = 0, np - 1
      if (gv) sv(:, :, :, p) = 0.0_dp
      if (gt) st(:, :, p) = 0.0_dp
      do i = bnd(p), bnd(p + 1) - 1
        xi = x(:, i)
        vi = v(:, i)
        mi = m(i)
        if (gt) then
          mri = mr(i)
          ti = t(i)
        end if
        svi = 0.0_dp
        sti = 0.0_dp
        do q = offsets(i) + 1, offsets(i + 1)
          j = nbrs(q) + 1
          call separation(xi, x(:, j), lp, il, d, dx, r2)
          if (r2 >= h2) cycle
          qq = sqrt(r2) * ih
          omq = 1.0_dp - qq
          g = (fh * omq * omq) * dx
          if (gv) then
            dv = v(:, j) - vi
            do a = 1, d
              do b = 1, d
                svi(b, a) = svi(b, a) + m(j) * g(a) * dv(b)
                sv(b, a, j, p) = sv(b, a, j, p) + mi * g(a) * dv(b)
              end do
            end do
          end if
          if (gt) then
            dt = t(j) - ti
            sti = sti + (mr(j) * dt) * g
            st(:, j, p) = st(:, j, p) + (mri * dt) * g
          end if
        end do
        if (gv) sv(:, :, i, p) = sv(:, :, i, p) + svi
        if (gt) st(:, i, p) = st(:, i, p) + sti
      end do
    end do
    !$omp end parallel do

    !$omp parallel do schedule(static) private(p, a, b, s)
    do i = 1, n
      if (gv) then
        do a = 1, d
          do b = 1, d
            s = 0.0_dp
            do p = 0, np - 1
              s = s + sv(b, a, i, p)
            end do
            grad_v(b, a, i) = s / rho(i)
          end do
        end do
      end if
      if (gt) then
        do a = 1, d
          s = 0.0_dp
          do p = 0, np - 1
            s = s + st(a, i, p)
          end do
          grad_t(a, i) = s
        end do
      end if
    end do
    !$omp end parallel do
  end subroutine gradients

  ! -------------------------------------------------------------------- rates

  ! Accelerations acc(d, n) and energy rates dudt(n) of engine.md, pass 3.
  ! Short scale (r < h): pressure p_short (+ tau_short if want_tau), heat
  ! flux (if want_heat), Monaghan viscosity (if av_alpha or av_beta > 0).
  ! Long scale (r < H, if want_long): p_long (+ tau_long if want_tau_long)
  ! with rho_long.
  subroutine rates(x, v, d, n, m, rho, rho_long, nrl, p_short, tau_short, nts, &
                   p_long, npl, tau_long, ntl, heat_flux, nhf, sound_speed, nss, &
                   box, periodic, offsets, nbrs, npairs, h, hl, av_alpha, av_beta, &
                   want_tau, want_long, want_tau_long, want_heat, acc, dudt)
    integer(4), intent(in) :: d, n, nrl, nts, npl, ntl, nhf, nss, &
                              want_tau, want_long, want_tau_long, want_heat
    integer(8), intent(in) :: npairs
    real(8), intent(in) :: x(d, n), v(d, n), m(n), rho(n), rho_long(nrl), p_short(n), &
                           tau_short(d, d, nts), p_long(npl), tau_long(d, d, ntl), &
                           heat_flux(d, nhf), sound_speed(nss), box(d), h, hl, &
                           av_alpha, av_beta
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    real(8), intent(inout) :: acc(d, n), dudt(n)
    !f2py intent(hide) :: d, n, npairs, nrl, nts, npl, ntl, nhf, nss

    logical :: tau_s, long, tau_l, heat, visc, visc_a
    integer :: np, p, i, j, k
    integer(8) :: q
    integer, allocatable :: bnd(:)
    real(dp), allocatable :: sacc(:, :, :), sdu(:, :), ps(:), pl(:), ts(:, :, :), tl(:, :, :), &
                             jr(:, :)
    real(dp) :: lp(d), il(d), xi(d), vi(d), dx(d), vij(d), g(d), fv(d), acci(d), &
                r2, rc2, h2, hl2, r, ih, ihl, fh, fl, qq, omq, a, e, sq, mi, dui, vdx, mu, &
                eps2, s, ci, rhoi

    tau_s = want_tau /= 0 .and. nts >= n
    long = want_long /= 0 .and. npl >= n .and. nrl >= n
    tau_l = long .and. want_tau_long /= 0 .and. ntl >= n
    heat = want_heat /= 0 .and. nhf >= n
    visc_a = av_alpha > 0.0_dp .and. nss >= n
    visc = visc_a .or. av_beta > 0.0_dp
    call image_lengths(box, periodic, d, lp, il)
    h2 = h * h
    hl2 = hl * hl
    rc2 = h2
    if (long) rc2 = max(h2, hl2)
    ih = 1.0_dp / h
    ihl = 1.0_dp / hl
    fh = -12.0_dp * lucy_norm(h, d) / h2
    fl = -12.0_dp * lucy_norm(hl, d) / hl2
    eps2 = 0.01_dp * h2

    ! Per-particle pressures over density squared, so the pair body has no
    ! division.
    allocate (ps(n), pl(merge(n, 1, long)), ts(d, d, merge(n, 1, tau_s)), &
              tl(d, d, merge(n, 1, tau_l)), jr(d, merge(n, 1, heat)))
    ps = p_short / rho**2
    if (long) pl = p_long(1:n) / rho_long(1:n)**2
    if (tau_s) then
      do i = 1, n
        ts(:, :, i) = tau_short(:, :, i) / rho(i)**2
      end do
    end if
    if (tau_l) then
      do i = 1, n
        tl(:, :, i) = tau_long(:, :, i) / rho_long(i)**2
      end do
    end if
    if (heat) then
      do i = 1, n
        jr(:, i) = heat_flux(:, i) / rho(i)**2
      end do
    end if

    np = nparts()
    allocate (bnd(0:np), sacc(d, n, 0:np - 1), sdu(n, 0:np - 1))
    call split_rows(offsets, n, np, bnd)

    !$omp parallel do schedule(static, 1) private(i, j, k, q, xi, vi, dx, vij, g, fv, acci, &
    !$omp   r2, r, qq, omq, a, e, sq, s, mi, dui, vdx, mu, ci, rhoi)
    do p = 0, np - 1
      sacc(:, :, p) = 0.0_dp
      sdu(:, p) = 0.0_dp
      do i = bnd(p), bnd(p + 1) - 1
        xi = x(:, i)
        vi = v(:, i)
        mi = m(i)
        rhoi = rho(i)
        ci = 0.0_dp
        if (visc_a) ci = sound_speed(i)
        acci = 0.0_dp
        dui = 0.0_dp
        do q = offsets(i) + 1, offsets(i + 1)
          j = nbrs(q) + 1
          call separation(xi, x(:, j), lp, il, d, dx, r2)
          if (r2 >= rc2) cycle
          r = sqrt(r2)
          vij = vi - v(:, j)
          if (r2 < h2) then
            qq = r * ih
            omq = 1.0_dp - qq
            g = (fh * omq * omq) * dx
            a = ps(i) + ps(j)
            if (visc) then
              vdx = dot(vij, dx, d)
              if (vdx < 0.0_dp) then
                mu = h * vdx / (r2 + eps2)
                s = av_beta * mu * mu
                if (visc_a) s = s - av_alpha * 0.5_dp * (ci + sound_speed(j)) * mu
                a = a + s / (0.5_dp * (rhoi + rho(j)))
              end if
            end if
            fv = a * g
            if (tau_s) then
              do k = 1, d
                fv(k) = fv(k) + dot(ts(:, k, i) + ts(:, k, j), g, d)
              end do
            end if
            e = 0.5_dp * dot(vij, fv, d)
            sq = 0.0_dp
            if (heat) sq = dot(jr(:, i) + jr(:, j), g, d)
            acci = acci - m(j) * fv
            sacc(:, j, p) = sacc(:, j, p) + mi * fv
            dui = dui + m(j) * (e - sq)
            sdu(j, p) = sdu(j, p) + mi * (e + sq)
          end if
          if (long .and. r2 < hl2) then
            qq = r * ihl
            omq = 1.0_dp - qq
            g = (fl * omq * omq) * dx
            fv = (pl(i) + pl(j)) * g
            if (tau_l) then
              do k = 1, d
                fv(k) = fv(k) + dot(tl(:, k, i) + tl(:, k, j), g, d)
              end do
            end if
            e = 0.5_dp * dot(vij, fv, d)
            acci = acci - m(j) * fv
            sacc(:, j, p) = sacc(:, j, p) + mi * fv
            dui = dui + m(j) * e
            sdu(j, p) = sdu(j, p) + mi * e
          end if
        end do
        sacc(:, i, p) = sacc(:, i, p) + acci
        sdu(i, p) = sdu(i, p) + dui
      end do
    end do
    !$omp end parallel do

    !$omp parallel do schedule(static) private(p, k, s)
    do i = 1, n
      do k = 1, d
        s = 0.0_dp
        do p = 0, np - 1
          s = s + sacc(k, i, p)
        end do
        acc(k, i) = s
      end do
      s = 0.0_dp
      do p = 0, np - 1
        s = s + sdu(i, p)
      end do
      dudt(i) = s
    end do
    !$omp end parallel do
  end subroutine rates

  ! -------------------------------------------------------------- close pairs

  ! Listed pairs closer than distance and approaching (v_ij . dx < 0), in
  ! list order, 0-based, into pi(1:cap), pj(1:cap); count is the true number
  ! (the caller grows the buffers and calls again if count > cap).
  subroutine close_pairs(x, v, d, n, box, periodic, offsets, nbrs, npairs, distance, &
                         pair_i, pair_j, cap, count)
    integer(4), intent(in) :: d, n
    integer(8), intent(in) :: npairs, cap
    real(8), intent(in) :: x(d, n), v(d, n), box(d), distance
    integer(4), intent(in) :: periodic(d), nbrs(npairs)
    integer(8), intent(in) :: offsets(n + 1)
    integer(4), intent(inout) :: pair_i(cap), pair_j(cap)
    integer(8), intent(out) :: count
    !f2py intent(hide) :: d, n, npairs, cap

    integer :: np, p, i, j
    integer(8) :: q, o
    integer, allocatable :: bnd(:), first(:), last(:)
    integer(8), allocatable :: cnt(:)
    real(dp) :: lp(d), il(d), c2

    call image_lengths(box, periodic, d, lp, il)
    c2 = distance * distance
    np = nparts()
    allocate (bnd(0:np), first(0:np - 1), last(0:np - 1), cnt(0:np))
    call split_rows(offsets, n, np, bnd)

    ! Count per part, remembering the first and last row with a match; close
    ! pairs are rare, so the fill rescans only those rows.
    !$omp parallel do schedule(static, 1) private(i, j, q)
    do p = 0, np - 1
      cnt(p + 1) = 0
      first(p) = bnd(p + 1)
      last(p) = bnd(p) - 1
      do i = bnd(p), bnd(p + 1) - 1
        do q = offsets(i) + 1, offsets(i + 1)
          j = nbrs(q) + 1
          if (is_close(i, j)) then
            cnt(p + 1) = cnt(p + 1) + 1
            first(p) = min(first(p), i)
            last(p) = i
          end if
        end do
      end do
    end do
    !$omp end parallel do
    cnt(0) = 0
    do p = 1, np
      cnt(p) = cnt(p) + cnt(p - 1)
    end do
    count = cnt(np)
    if (count > cap) return

    !$omp parallel do schedule(static, 1) private(i, j, q, o)
    do p = 0, np - 1
      o = cnt(p)
      do i = first(p), last(p)
        do q = offsets(i) + 1, offsets(i + 1)
          j = nbrs(q) + 1
          if (is_close(i, j)) then
            o = o + 1
            pair_i(o) = i - 1
            pair_j(o) = j - 1
          end if
        end do
      end do
    end do
    !$omp end parallel do

  contains

    ! Locals only: host variables would be shared between threads.
    logical function is_close(i, j)
      integer, intent(in) :: i, j
      real(dp) :: dx(d), r2
      call separation(x(:, i), x(:, j), lp, il, d, dx, r2)
      is_close = .false.
      if (r2 < c2) is_close = dot(v(:, i) - v(:, j), dx, d) < 0.0_dp
    end function is_close

  end subroutine close_pairs

  ! ------------------------------------------------------------------ helpers

  ! Number of parts the rows are split into: the thread count, so that the
  ! summation order (and thus the bits) depends only on it.
  integer function nparts()
    nparts = 1
    !$ nparts = omp_get_max_threads()
  end function nparts

  ! Part p holds rows bnd(p) .. bnd(p+1)-1, chosen so that every part starts
  ! at the first row whose list offset reaches p/np of all listed pairs.
  pure subroutine split_rows(offsets, n, np, bnd)
    integer(4), intent(in) :: n
    integer, intent(in) :: np
    integer(8), intent(in) :: offsets(n + 1)
    integer, intent(out) :: bnd(0:np)
    integer :: p, lo, hi, mid
    integer(8) :: target
    bnd(0) = 1
    do p = 1, np - 1
      target = (offsets(n + 1) * p) / np
      lo = bnd(p - 1)
      hi = n + 1
      do while (lo < hi)
        mid = (lo + hi) / 2
        if (offsets(mid) >= target) then
          hi = mid
        else
          lo = mid + 1
        end if
      end do
      bnd(p) = lo
    end do
    bnd(np) = n + 1
  end subroutine split_rows

  ! Periodic axes: lp = L, il = 1/L; walls: lp = il = 0 (no image shift).
  pure subroutine image_lengths(box, periodic, d, lp, il)
    integer(4), intent(in) :: d
    real(dp), intent(in) :: box(d)
    integer(4), intent(in) :: periodic(d)
    real(dp), intent(out) :: lp(d), il(d)
    where (periodic /= 0)
      lp = box
      il = 1.0_dp / box
    elsewhere
      lp = 0.0_dp
      il = 0.0_dp
    end where
  end subroutine image_lengths

  ! Minimum-image separation dx = x_i - x_j and its square; the shift
  ! L * nint(dx/L) is written with aint so that it is inlined (as in
  ! module neighbours).
  pure subroutine separation(xi, xj, lp, il, d, dx, r2)
    integer(4), intent(in) :: d
    real(dp), intent(in) :: xi(d), xj(d), lp(d), il(d)
    real(dp), intent(out) :: dx(d), r2
    integer :: k
    r2 = 0.0_dp
    do k = 1, d
      dx(k) = xi(k) - xj(k)
      dx(k) = dx(k) - lp(k) * aint(dx(k) * il(k) + sign(0.5_dp, dx(k)))
      r2 = r2 + dx(k) * dx(k)
    end do
  end subroutine separation

  pure function dot(a, b, d) result(s)
    integer(4), intent(in) :: d
    real(dp), intent(in) :: a(d), b(d)
    real(dp) :: s
    integer :: k
    s = 0.0_dp
    do k = 1, d
      s = s + a(k) * b(k)
    end do
  end function dot

end module pairs
