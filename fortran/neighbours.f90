! Neighbour search: the half list of every pair closer than a cutoff, in CSR form.
!
! Row i holds every j > i whose minimum-image distance is below the cutoff, in
! ascending j; indices are stored 0-based for Python.  Two methods give
! identical arrays:
!   method 0, verlet: all pairs, O(N^2) (the paper's list);
!   method 1, cells:  cell-linked list, O(N), cells of side >= cutoff.
! Each method counts the pairs of every row first and fills the rows only when
! the caller's buffer holds them all, so no pair is ever dropped.
module neighbours
  !$ use omp_lib
  implicit none
  private
  public :: build_list

  integer, parameter :: dp = kind(1.0d0), i8 = selected_int_kind(18)
  ! Rows handed to a thread at a time; rows differ in cost, results do not
  ! depend on the schedule.
  integer, parameter :: row_chunk = 64
  ! At most this many cells per particle (plus a floor), so that a dilute
  ! system in a large box does not allocate a huge, mostly empty grid.
  integer(i8), parameter :: cells_per_particle = 4, min_cells = 4096

contains

  ! Build the half list of the n positions x(d, n) in the box (lengths box,
  ! periodic(k) /= 0 for periodic axes, walls otherwise).
  !
  ! On return offsets(1:n+1) holds the row starts (offsets(1) = 0) and npairs
  ! the number of pairs.  nbrs(1:npairs) is filled only if npairs <= cap;
  ! otherwise the caller must grow nbrs and call again.
  subroutine build_list(x, d, n, box, periodic, cutoff, method, offsets, nbrs, cap, npairs)
    integer(4), intent(in) :: d, n, method
    real(8), intent(in) :: x(d, n), box(d), cutoff
    integer(4), intent(in) :: periodic(d)
    integer(8), intent(in) :: cap
    integer(8), intent(inout) :: offsets(n + 1)
    integer(4), intent(inout) :: nbrs(cap)
    integer(8), intent(out) :: npairs
    !f2py intent(hide) :: d, n, cap

    real(dp) :: lp(d), il(d)

    call image_lengths(box, periodic, d, lp, il)
    if (method == 0) then
      call verlet_list(x, d, n, lp, il, cutoff * cutoff, offsets, nbrs, cap)
    else
      call cell_list(x, d, n, box, periodic, lp, il, cutoff, offsets, nbrs, cap)
    end if
    npairs = offsets(n + 1)
  end subroutine build_list

  ! Periodic axes: lp = L, il = 1/L; walls: lp = il = 0, so min_image leaves
  ! the separation unchanged.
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

  ! Squared minimum-image distance between particles i and j.  The image
  ! shift is L * nint(dx / L), rounded half away from zero with aint so that
  ! the compiler inlines it (exact halves are at r >= L/2 >= cutoff).
  pure function dist2(x, d, i, j, lp, il) result(r2)
    integer(4), intent(in) :: d
    real(dp), intent(in) :: x(d, *), lp(d), il(d)
    integer, intent(in) :: i, j
    real(dp) :: r2, dx
    integer :: k
    r2 = 0.0_dp
    do k = 1, d
      dx = x(k, i) - x(k, j)
      dx = dx - lp(k) * aint(dx * il(k) + sign(0.5_dp, dx))
      r2 = r2 + dx * dx
    end do
  end function dist2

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

  subroutine verlet_list(x, d, n, lp, il, c2, offsets, nbrs, cap)
    integer(4), intent(in) :: d, n
    real(dp), intent(in) :: x(d, n), lp(d), il(d), c2
    integer(8), intent(in) :: cap
    integer(8), intent(inout) :: offsets(n + 1)
    integer(4), intent(inout) :: nbrs(cap)
    integer :: i, j
    integer(8) :: cnt, p

    !$omp parallel do schedule(dynamic, row_chunk) private(j, cnt)
    do i = 1, n
      cnt = 0
      do j = i + 1, n
        if (dist2(x, d, i, j, lp, il) < c2) cnt = cnt + 1
      end do
      offsets(i + 1) = cnt
    end do
    !$omp end parallel do
    call prefix_sum(offsets, n)
    if (offsets(n + 1) > cap) return

    !$omp parallel do schedule(dynamic, row_chunk) private(j, p)
    do i = 1, n
      p = offsets(i)
      do j = i + 1, n
        if (dist2(x, d, i, j, lp, il) < c2) then
          p = p + 1
          nbrs(p) = j - 1
        end if
      end do
    end do
    !$omp end parallel do
  end subroutine verlet_list

  subroutine cell_list(x, d, n, box, periodic, lp, il, cutoff, offsets, nbrs, cap)
    integer(4), intent(in) :: d, n
    real(dp), intent(in) :: x(d, n), box(d), lp(d), il(d), cutoff
    integer(4), intent(in) :: periodic(d)
    integer(8), intent(in) :: cap
    integer(8), intent(inout) :: offsets(n + 1)
    integer(4), intent(inout) :: nbrs(cap)

    integer :: nc(3), ncell, i, k, maxrow
    integer, allocatable :: pcell(:), cstart(:), cpart(:), bufa(:), bufb(:)
    real(dp) :: c2

    c2 = cutoff * cutoff
    call grid_shape(box, d, n, cutoff, nc)
    ncell = nc(1) * nc(2) * nc(3)
    allocate (pcell(n), cstart(0:ncell), cpart(n))
    call bin_particles(x, d, n, box, periodic, nc, pcell, cstart, cpart)

    ! Count: rows are visited in cell order so that neighbouring cells stay
    ! in cache; every row is independent, so the order does not matter.
    !$omp parallel do schedule(dynamic, row_chunk) private(i)
    do k = 1, n
      i = cpart(k)
      offsets(i + 1) = row_count(i)
    end do
    !$omp end parallel do
    call prefix_sum(offsets, n)
    if (offsets(n + 1) > cap) return

    maxrow = int(maxval(offsets(2:n + 1) - offsets(1:n)))
    !$omp parallel private(i, bufa, bufb)
    allocate (bufa(max(maxrow, 1)), bufb(max(maxrow, 1)))
    !$omp do schedule(dynamic, row_chunk)
    do k = 1, n
      i = cpart(k)
      call row_fill(i, bufa, bufb)
      nbrs(offsets(i) + 1:offsets(i + 1)) = bufa(1:offsets(i + 1) - offsets(i))
    end do
    !$omp end do
    deallocate (bufa, bufb)
    !$omp end parallel

  contains

    ! Number of j > i within the cutoff, over the neighbour cells of i.
    integer(8) function row_count(i) result(cnt)
      integer, intent(in) :: i
      integer :: cells(27), ncl, l, q, j
      call neighbour_cells(pcell(i), nc, periodic, d, cells, ncl)
      cnt = 0
      do l = 1, ncl
        do q = cstart(cells(l)) + 1, cstart(cells(l) + 1)
          j = cpart(q)
          if (j <= i) cycle
          if (dist2(x, d, i, j, lp, il) < c2) cnt = cnt + 1
        end do
      end do
    end function row_count

    ! Row i in ascending j, left in a.  Each cell contributes an ascending run
    ! (cells list their particles in ascending index), so merging the runs
    ! sorts the row.
    subroutine row_fill(i, a, b)
      integer, intent(in) :: i
      integer, intent(inout) :: a(:), b(:)
      integer :: cells(27), ncl, l, q, j, m, nrun, rb(0:27)
      call neighbour_cells(pcell(i), nc, periodic, d, cells, ncl)
      m = 0
      nrun = 0
      rb(0) = 0
      do l = 1, ncl
        do q = cstart(cells(l)) + 1, cstart(cells(l) + 1)
          j = cpart(q)
          if (j <= i) cycle
          if (dist2(x, d, i, j, lp, il) < c2) then
            m = m + 1
            a(m) = j - 1
          end if
        end do
        if (m > rb(nrun)) then
          nrun = nrun + 1
          rb(nrun) = m
        end if
      end do
      call merge_runs(a, b, rb, nrun)
    end subroutine row_fill

  end subroutine cell_list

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

  ! The distinct cells adjacent to (and including) cell c.  An axis with
  ! fewer than three cells lists each of its cells once.
  pure subroutine neighbour_cells(c, nc, periodic, d, cells, ncl)
    integer, intent(in) :: c, nc(3)
    integer(4), intent(in) :: d
    integer(4), intent(in) :: periodic(d)
    integer, intent(out) :: cells(27), ncl
    integer :: ax(3, 3), na(3), cc(3), k, a1, a2, a3, rest

    rest = c
    do k = 1, 3
      cc(k) = mod(rest, nc(k))
      rest = rest / nc(k)
    end do
    na = 1
    ax(1, :) = cc
    do k = 1, d
      call axis_cells(cc(k), nc(k), periodic(k) /= 0, ax(:, k), na(k))
    end do
    ncl = 0
    do a3 = 1, na(3)
      do a2 = 1, na(2)
        do a1 = 1, na(1)
          ncl = ncl + 1
          cells(ncl) = ax(a1, 1) + nc(1) * (ax(a2, 2) + nc(2) * ax(a3, 3))
        end do
      end do
    end do
  end subroutine neighbour_cells

  pure subroutine axis_cells(ck, nck, periodic, list, m)
    integer, intent(in) :: ck, nck
    logical, intent(in) :: periodic
    integer, intent(out) :: list(3), m
    integer :: k
    if (nck < 3) then
      m = nck
      list(1:m) = [(k, k = 0, nck - 1)]
    else if (periodic) then
      m = 3
      list = modulo([ck - 1, ck, ck + 1], nck)
    else
      m = 0
      do k = max(ck - 1, 0), min(ck + 1, nck - 1)
        m = m + 1
        list(m) = k
      end do
    end if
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
    integer :: r, k, lo, mid, hi, p, q, o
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
        do o = lo + 1, hi
          if (q > hi) then
            dst(o) = src(p)
            p = p + 1
          else if (p > mid) then
            dst(o) = src(q)
            q = q + 1
          else if (src(p) < src(q)) then
            dst(o) = src(p)
            p = p + 1
          else
            dst(o) = src(q)
            q = q + 1
          end if
        end do
      end if
      k = k + 1
      rb(k) = hi
    end do
    nr = k
  end subroutine merge_pass

end module neighbours
