! Lucy's quartic kernel in 1, 2 and 3 dimensions (see src/vdwsph/kernels.py).
!
! lucy_norm is public for the pair passes (module pairs) but not wrapped for
! Python (fortran/meson.build skips it).
module kernels
  implicit none
  integer, parameter, private :: dp = kind(1.0d0)
  real(dp), parameter, private :: pi = 3.14159265358979323846264338327950288_dp
contains

  ! The normalisation C_d of W(r, h) = C_d (1 + 3q)(1 - q)^3 (units 1/length^d).
  pure function lucy_norm(h, dim) result(c)
    real(dp), intent(in) :: h
    integer, intent(in) :: dim
    real(dp) :: c
    select case (dim)
    case (1)
      c = 5.0_dp / (4.0_dp * h)
    case (2)
      c = 5.0_dp / (pi * h * h)
    case default
      c = 105.0_dp / (16.0_dp * pi * h * h * h)
    end select
  end function lucy_norm

  ! W(r, h) and dW/dr for an array of separations.
  subroutine lucy_kernel(r, n, h, dim, w, dwdr)
    integer(4), intent(in) :: n, dim
    real(8), intent(in) :: r(n), h
    real(8), intent(out) :: w(n), dwdr(n)
    !f2py intent(hide) :: n
    real(dp) :: c, q, omq
    integer :: k
    c = lucy_norm(h, dim)
    do k = 1, n
      q = r(k) / h
      if (q < 1.0_dp) then
        omq = 1.0_dp - q
        w(k) = c * (1.0_dp + 3.0_dp * q) * omq**3
        dwdr(k) = -12.0_dp * c * q * omq * omq / h
      else
        w(k) = 0.0_dp
        dwdr(k) = 0.0_dp
      end if
    end do
  end subroutine lucy_kernel

end module kernels
