! The row split of the threaded pair passes, included by modules pairs and
! adaptive (not a source of its own: fortran/meson.build).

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
