! Neighbour search: the half list of every pair closer than a cutoff, in CSR form.
!
! Row i holds every j > i whose minimum-image distance is below the cutoff, in
! ascending j; indices are stored 0-based for Python.  Two methods give
! identical arrays:
!   method 0, verlet: all pairs, O(N^2) (the paper's list);
!   method 1, cells:  cell-linked list, O(N), cells of side >= cutoff.
! Each method counts the pairs of every row first and fills the rows only when
! the caller's buffer holds them all, so no pair is ever dropped.
!
! Both methods test candidates with one kernel, scan: positions are copied
! into three coordinate arrays (in cell order for the cell list) so that a
! run of candidates is contiguous in memory and the distance tests vectorise.
module neighbours
  !$ use omp_lib
  implicit none
  private
  public :: build_list

  integer, parameter :: dp = kind(1.0d0), i8 = selected_int_kind(18)
  ! Rows handed to a thread at a time; rows differ in cost, the list does not
  ! depend on the schedule.
  integer, parameter :: row_chunk = 32
  ! At most this many cells per particle (plus a floor), so that a dilute
  ! system in a large box does not allocate a huge, mostly empty grid.
  integer(i8), parameter :: cells_per_particle = 4, min_cells = 4096

  ! Candidate positions: coordinates and particle index (1-based) of entry k,
  ! plus the minimum-image lengths (lp = L, il = 1/L on periodic axes, 0 on
  ! walls and on the unused third axis in 2D) and the squared cutoff.
  type :: candidates
    real(dp), allocatable :: x(:), y(:), z(:)
    integer, allocatable :: id(:)
    real(dp) :: lp(3), il(3), c2
  end type candidates

contains

  ! Build the half list of the n positions x(d, n) in the box (lengths box,
  ! periodic(k) /= 0 for periodic axes, walls otherwise).
  !
  ! On return offsets(1:n+1) holds the row starts (offsets(1) = 0) and npairs
  ! the number of pairs.  nbrs(1:npairs) is filled only if npairs <= cap;
  ! otherwise the caller must grow nbrs and call again.  The search runs on
  ! nthreads threads (the list does not depend on them).
  subroutine build_list(x, d, n, box, periodic, cutoff, method, offsets, nbrs, cap, npairs, &
                        nthreads)
    integer(4), intent(in) :: d, n, method, nthreads
    real(8), intent(in) :: x(d, n), box(d), cutoff
    integer(4), intent(in) :: periodic(d)
    integer(8), intent(in) :: cap
    integer(8), intent(inout) :: offsets(n + 1)
    integer(4), intent(inout) :: nbrs(cap)
    integer(8), intent(out) :: npairs
    !f2py intent(hide) :: d, n, cap

    integer :: nt
    nt = max(1, nthreads)
    if (method == 0) then
      call verlet_list(x, d, n, box, periodic, cutoff, offsets, nbrs, cap, nt)
    else
      call cell_list(x, d, n, box, periodic, cutoff, offsets, nbrs, cap, nt)
    end if
    npairs = offsets(n + 1)
  end subroutine build_list

  subroutine verlet_list(x, d, n, box, periodic, cutoff, offsets, nbrs, cap, nt)
    integer(4), intent(in) :: d, n
    integer, intent(in) :: nt
    real(dp), intent(in) :: x(d, n), box(d), cutoff
    integer(4), intent(in) :: periodic(d)
    integer(8), intent(in) :: cap
    integer(8), intent(inout) :: offsets(n + 1)
    integer(4), intent(inout) :: nbrs(cap)
    type(candidates) :: cand
    integer, allocatable :: order(:), buf(:)
    integer :: i, m

    allocate (order(n))
    do i = 1, n
      order(i) = i
    end do
    call set_candidates(x, d, n, box, periodic, cutoff, order, cand)

    !$omp parallel do schedule(dynamic, row_chunk) private(m) num_threads(nt)
    do i = 1, n
      m = 0
      call scan(cand, i, i + 1, n, m)
      offsets(i + 1) = m
    end do
    !$omp end parallel do
    call prefix_sum(offsets, n)
    if (offsets(n + 1) > cap) return

    !$omp parallel private(m, buf) num_threads(nt)
    allocate (buf(row_capacity(offsets, n)))
    !$omp do schedule(dynamic, row_chunk)
    do i = 1, n
      m = 0
      call scan(cand, i, i + 1, n, m, buf)
      nbrs(offsets(i) + 1:offsets(i + 1)) = buf(1:m) - 1
    end do
    !$omp end do
    !$omp end parallel
  end subroutine verlet_list

  subroutine cell_list(x, d, n, box, periodic, cutoff, offsets, nbrs, cap, nt)
    integer(4), intent(in) :: d, n
    integer, intent(in) :: nt
    real(dp), intent(in) :: x(d, n), box(d), cutoff
    integer(4), intent(in) :: periodic(d)
    integer(8), intent(in) :: cap
    integer(8), intent(inout) :: offsets(n + 1)
    integer(4), intent(inout) :: nbrs(cap)

    type(candidates) :: cand
    integer :: nc(3), ncell, k, m
    integer, allocatable :: pcell(:), cstart(:), cpart(:), bufa(:), bufb(:)
    real(dp) :: side(3), inv_side(3), prune2

    call grid_shape(box, d, n, cutoff, nc)
    side = 0.0_dp
    inv_side = 0.0_dp
    side(1:d) = box / nc(1:d)
    inv_side(1:d) = nc(1:d) / box
    ! A cell this far (squared) from a particle holds no partner; the margin
    ! is far above the round-off of the cell coordinates.
    prune2 = cutoff * cutoff * (1.0_dp + 1.0e-9_dp)
    ! With fewer than three cells on every axis each cell neighbours every
    ! other: the all-pairs scan finds the same list without the cell walk.
    if (all(nc < 3)) then
      call verlet_list(x, d, n, box, periodic, cutoff, offsets, nbrs, cap, nt)
      return
    end if
    ncell = nc(1) * nc(2) * nc(3)
    allocate (pcell(n), cstart(0:ncell), cpart(n))
    call bin_particles(x, d, n, box, periodic, nc, pcell, cstart, cpart)
    call set_candidates(x, d, n, box, periodic, cutoff, cpart, cand)

    ! Rows are visited in cell order (entry k of the candidates is particle
    ! cpart(k)), so that neighbouring cells stay in cache.
    !$omp parallel do schedule(dynamic, row_chunk) private(m) num_threads(nt)
    do k = 1, n
      m = 0
      call scan_cells(k, m)
      offsets(cpart(k) + 1) = m
    end do
    !$omp end parallel do
    call prefix_sum(offsets, n)
    if (offsets(n + 1) > cap) return

    !$omp parallel private(m, bufa, bufb) num_threads(nt)
    allocate (bufa(row_capacity(offsets, n)), bufb(row_capacity(offsets, n)))
    !$omp do schedule(dynamic, row_chunk)
    do k = 1, n
      m = 0
      call scan_cells(k, m, bufa, bufb)
      associate (i => cpart(k))
        nbrs(offsets(i) + 1:offsets(i + 1)) = bufa(1:m) - 1
      end associate
    end do
    !$omp end do
    !$omp end parallel

  contains

    ! The j > i of row i = cpart(k) within the cutoff, over the neighbour
    ! cells of i: their number m and, if a is present, the list ascending in
    ! a.  Each cell lists its particles ascending, so every cell adds an
    ! ascending run and merging the runs sorts the row.
    subroutine scan_cells(k, m, a, b)
      integer, intent(in) :: k
      integer, intent(out) :: m
      integer, intent(inout), optional :: a(:), b(:)
      integer :: cells(27), ncl, l, nrun, rb(0:27), ax
      real(dp) :: t(3)
      ! Where the particle sits in cell units (as bin_particles sees it),
      ! so that cells farther away than the cutoff are skipped.
      t = 0.0_dp
      do ax = 1, d
        t(ax) = x(ax, cpart(k)) * inv_side(ax)
        if (periodic(ax) /= 0) t(ax) = t(ax) - nc(ax) * floor(t(ax) / nc(ax))
      end do
      call neighbour_cells(pcell(cpart(k)), nc, periodic, d, t, side, prune2, cells, ncl)
      m = 0
      nrun = 0
      rb(0) = 0
      do l = 1, ncl
        call scan(cand, k, first_above(cand%id, cstart(cells(l)) + 1, cstart(cells(l) + 1), &
                                       cand%id(k)), cstart(cells(l) + 1), m, a)
        if (m > rb(nrun)) then
          nrun = nrun + 1
          rb(nrun) = m
        end if
      end do
      if (present(a)) call merge_runs(a, b, rb, nrun)
    end subroutine scan_cells

  end subroutine cell_list

  ! Candidate entries lo..hi within the cutoff of entry k (every caller
  ! passes only entries of larger particle index): m is advanced by their
  ! number and, if buf is present, their particle indices are appended to
  ! buf (which must hold m + the number found + 1 entries: every candidate
  ! is written, but only the ones that qualify are kept).  No branch on the
  ! distance test, which would mispredict often.
  subroutine scan(cand, k, lo, hi, m, buf)
    type(candidates), intent(in) :: cand
    integer, intent(in) :: k, lo, hi
    integer, intent(inout) :: m
    integer, intent(inout), optional :: buf(:)
    integer :: q, hits
    real(dp) :: xi, yi, zi, dx, dy, dz, c2, lp(3), il(3)

    xi = cand%x(k)
    yi = cand%y(k)
    zi = cand%z(k)
    lp = cand%lp
    il = cand%il
    c2 = cand%c2
    if (present(buf)) then
      do q = lo, hi
        dx = image(xi - cand%x(q), lp(1), il(1))
        dy = image(yi - cand%y(q), lp(2), il(2))
        dz = image(zi - cand%z(q), lp(3), il(3))
        buf(m + 1) = cand%id(q)
        m = m + merge(1, 0, dx * dx + dy * dy + dz * dz < c2)
      end do
    else
      hits = 0
      do q = lo, hi
        dx = image(xi - cand%x(q), lp(1), il(1))
        dy = image(yi - cand%y(q), lp(2), il(2))
        dz = image(zi - cand%z(q), lp(3), il(3))
        hits = hits + merge(1, 0, dx * dx + dy * dy + dz * dz < c2)
      end do
      m = m + hits
    end if
  end subroutine scan

  ! The first entry q in lo..hi with id(q) > i (hi + 1 if none), for id
  ! ascending over lo..hi.
  pure integer function first_above(id, lo, hi, i) result(q)
    integer, intent(in) :: id(:), lo, hi, i
    integer :: top, mid
    q = lo
    top = hi + 1
    do while (q < top)
      mid = (q + top) / 2
      if (id(mid) > i) then
        top = mid
      else
        q = mid + 1
      end if
    end do
  end function first_above

  ! Candidates in the given order: entry k is particle order(k).
  subroutine set_candidates(x, d, n, box, periodic, cutoff, order, cand)
    integer(4), intent(in) :: d, n
    real(dp), intent(in) :: x(d, n), box(d), cutoff
    integer(4), intent(in) :: periodic(d)
    integer, intent(in) :: order(n)
    type(candidates), intent(out) :: cand
    integer :: k
    allocate (cand%x(n), cand%y(n), cand%z(n), cand%id(n))
    cand%id = order
    cand%x = x(1, order)
    cand%y = x(2, order)
    if (d == 3) then
      cand%z = x(3, order)
    else
      cand%z = 0.0_dp
    end if
    cand%lp = 0.0_dp
    cand%il = 0.0_dp
    do k = 1, d
      if (periodic(k) /= 0) then
        cand%lp(k) = box(k)
        cand%il(k) = 1.0_dp / box(k)
      end if
    end do
    cand%c2 = cutoff * cutoff
  end subroutine set_candidates

  ! Turn the row counts in offsets(2:n+1) into row starts.
  pure subroutine prefix_sum(offsets, n)
    integer(4), intent(in) :: n
    integer(8), intent(inout) :: offsets(n + 1)
    integer :: i
    offsets(1) = 0
    do i = 1, n
      offsets(i + 1) = offsets(i + 1) + offsets(i)
    end do
  end subroutine prefix_sum

  ! Scratch length for one row: its longest count, plus one for scan.
  pure integer function row_capacity(offsets, n)
    integer(4), intent(in) :: n
    integer(8), intent(in) :: offsets(n + 1)
    integer :: i
    row_capacity = 0
    do i = 1, n
      row_capacity = max(row_capacity, int(offsets(i + 1) - offsets(i)))
    end do
    row_capacity = row_capacity + 1
  end function row_capacity

  ! Cells per axis: floor(L / cutoff), at least one, so that a cell side is
  ! never below the cutoff; coarsened (still >= cutoff) if the grid would be
  ! far larger than the number of particles.
  pure subroutine grid_shape(box, d, n, cutoff, nc)
    integer(4), intent(in) :: d, n
    real(dp), intent(in) :: box(d), cutoff
    integer, intent(out) :: nc(3)
    integer(i8) :: ncl(3), limit
    integer :: k
    ncl = 1
    do k = 1, d
      ncl(k) = max(1_i8, int(min(box(k) / cutoff, 1.0e9_dp), i8))
    end do
    limit = max(min_cells, cells_per_particle * int(n, i8))
    do while (product(ncl) > limit)
      k = maxloc(ncl, 1)
      ncl(k) = max(1_i8, ncl(k) / 2)
    end do
    nc = int(ncl)
  end subroutine grid_shape

  ! Cell of every particle and a counting sort of the particles by cell:
  ! cell c (0-based) holds cpart(cstart(c)+1 : cstart(c+1)), ascending.
  ! Periodic axes wrap the cell index, wall axes clamp it into the grid.
  subroutine bin_particles(x, d, n, box, periodic, nc, pcell, cstart, cpart)
    integer(4), intent(in) :: d, n
    real(dp), intent(in) :: x(d, n), box(d)
    integer(4), intent(in) :: periodic(d)
    integer, intent(in) :: nc(3)
    integer, intent(out) :: pcell(n), cstart(0:), cpart(n)
    integer :: i, k, ck, c, stride, ncell
    real(dp) :: inv_side(d), t

    ncell = nc(1) * nc(2) * nc(3)
    inv_side = nc(1:d) / box
    do i = 1, n
      c = 0
      stride = 1
      do k = 1, d
        t = x(k, i) * inv_side(k)
        ! Periodic: wrap into [0, nc) (the list stays correct for images
        ! outside the box).  Clamp in real arithmetic before the integer
        ! conversion so that far-away coordinates cannot overflow it.
        if (periodic(k) /= 0) t = t - nc(k) * floor(t / nc(k))
        ck = int(floor(max(-1.0_dp, min(t, real(nc(k), dp)))))
        ck = min(max(ck, 0), nc(k) - 1)
        c = c + stride * ck
        stride = stride * nc(k)
      end do
      pcell(i) = c
    end do

    cstart = 0
    do i = 1, n
      cstart(pcell(i) + 1) = cstart(pcell(i) + 1) + 1
    end do
    do c = 1, ncell
      cstart(c) = cstart(c) + cstart(c - 1)
    end do
    ! Fill in ascending i, advancing a per-cell cursor (reset afterwards).
    do i = 1, n
      cstart(pcell(i)) = cstart(pcell(i)) + 1
      cpart(cstart(pcell(i))) = i
    end do
    do c = ncell, 1, -1
      cstart(c) = cstart(c - 1)
    end do
    cstart(0) = 0
  end subroutine bin_particles

  ! The distinct cells adjacent to (and including) cell c that come closer
  ! than sqrt(prune2) to a particle at t (cell units: its cell is floor(t)
  ! but for round-off and clamping) in cells of the given sides.  An axis
  ! with fewer than three cells lists each of its cells once, at gap 0.
  pure subroutine neighbour_cells(c, nc, periodic, d, t, side, prune2, cells, ncl)
    integer, intent(in) :: c, nc(3)
    integer(4), intent(in) :: d
    integer(4), intent(in) :: periodic(d)
    real(dp), intent(in) :: t(3), side(3), prune2
    integer, intent(out) :: cells(27), ncl
    integer :: ax(3, 3), na(3), cc(3), k, a1, a2, a3, rest
    real(dp) :: gap(3, 3), g1, g2

    rest = c
    do k = 1, 3
      cc(k) = mod(rest, nc(k))
      rest = rest / nc(k)
    end do
    na = 1
    ax(1, :) = cc
    gap = 0.0_dp
    do k = 1, d
      call axis_cells(cc(k), nc(k), periodic(k) /= 0, t(k) - cc(k), side(k), ax(:, k), &
                      gap(:, k), na(k))
    end do
    ncl = 0
    do a3 = 1, na(3)
      do a2 = 1, na(2)
        g2 = gap(a3, 3)**2 + gap(a2, 2)**2
        do a1 = 1, na(1)
          g1 = g2 + gap(a1, 1)**2
          if (g1 >= prune2) cycle
          ncl = ncl + 1
          cells(ncl) = ax(a1, 1) + nc(1) * (ax(a2, 2) + nc(2) * ax(a3, 3))
        end do
      end do
    end do
  end subroutine neighbour_cells

  ! The cells ck-1, ck, ck+1 of one axis (wrapped or clipped) and the gaps
  ! to them of a particle at fraction f of its cell (side s).
  pure subroutine axis_cells(ck, nck, periodic, f, s, list, gap, m)
    integer, intent(in) :: ck, nck
    logical, intent(in) :: periodic
    real(dp), intent(in) :: f, s
    integer, intent(out) :: list(3), m
    real(dp), intent(out) :: gap(3)
    integer :: k
    m = 0
    if (nck < 3) then
      do k = 0, nck - 1
        m = m + 1
        list(m) = k
        gap(m) = 0.0_dp
      end do
      return
    end if
    do k = ck - 1, ck + 1
      if (.not. periodic .and. (k < 0 .or. k >= nck)) cycle
      m = m + 1
      list(m) = modulo(k, nck)
      if (k < ck) then
        gap(m) = max(0.0_dp, f) * s
      else if (k > ck) then
        gap(m) = max(0.0_dp, 1.0_dp - f) * s
      else
        gap(m) = 0.0_dp
      end if
    end do
  end subroutine axis_cells

  ! Merge the nr ascending runs a(rb(r-1)+1 : rb(r)), r = 1..nr, into one
  ! ascending run in a, using b as scratch (bottom-up, pairs of runs).
  pure subroutine merge_runs(a, b, rb, nr)
    integer, intent(inout) :: a(:), b(:), rb(0:), nr
    integer :: m
    logical :: in_a
    m = rb(nr)
    in_a = .true.
    do while (nr > 1)
      if (in_a) then
        call merge_pass(a, b, rb, nr)
      else
        call merge_pass(b, a, rb, nr)
      end if
      in_a = .not. in_a
    end do
    if (.not. in_a) a(1:m) = b(1:m)
  end subroutine merge_runs

  ! One pass: runs (1,2), (3,4), ... of src merged into dst; an odd last run
  ! is copied.  rb is rewritten in place (entry r//2 is written only after
  ! entries up to r were read).
  pure subroutine merge_pass(src, dst, rb, nr)
    integer, intent(in) :: src(:)
    integer, intent(inout) :: dst(:), rb(0:), nr
    integer :: r, k, lo, mid, hi, p, q, o, u, w, tq
    k = 0
    do r = 1, nr, 2
      lo = rb(r - 1)
      if (r == nr) then
        hi = rb(r)
        dst(lo + 1:hi) = src(lo + 1:hi)
      else
        mid = rb(r)
        hi = rb(r + 1)
        p = lo + 1
        q = mid + 1
        o = lo
        ! Branch-free steps: which side is taken is unpredictable.
        do while (p <= mid .and. q <= hi)
          u = src(p)
          w = src(q)
          tq = merge(1, 0, w < u)
          o = o + 1
          dst(o) = merge(w, u, w < u)
          q = q + tq
          p = p + 1 - tq
        end do
        dst(o + 1:o + 1 + mid - p) = src(p:mid)
        o = o + 1 + mid - p
        dst(o + 1:o + 1 + hi - q) = src(q:hi)
      end if
      k = k + 1
      rb(k) = hi
    end do
    nr = k
  end subroutine merge_pass

  include 'geometry.f90'

end module neighbours
