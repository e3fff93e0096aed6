! The smoothing kernels in 1, 2 and 3 dimensions (see src/vdwsph/kernels.py):
! Lucy's quartic (id 0, the default) and the Wendland functions C2, C4, C6
! (ids 1, 2, 3, the order of vdwsph.kernels.KERNELS).  With q = r/h < 1 and
! C the normalisation, F = (dW/dr)/r = (C/h^2) a (1 - q)^k P_F(q) and
! lap W = (C/h^2) a (1 - q)^(k-1) [P_2(q) + (d - 1)(1 - q) P_F(q)].
!
! Only lucy_kernel and kernel_values are wrapped for Python; the rest is
! shared with module pairs (fortran/meson.build skips it).
module kernels
  implicit none
  integer, parameter, private :: dp = kind(1.0d0)
  real(dp), parameter, private :: pi = 3.14159265358979323846264338327950288_dp
  integer, parameter :: lucy_id = 0, wendland_c2 = 1, wendland_c4 = 2, wendland_c6 = 3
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

  ! The normalisation C_d of kernel `kind` (units 1/length^d).
  pure function kernel_norm(h, dim, kind) result(c)
    real(dp), intent(in) :: h
    integer, intent(in) :: dim, kind
    real(dp) :: c, hd
    hd = h
    if (dim == 2) hd = h * h
    if (dim >= 3) hd = h * h * h
    select case (kind)
    case (wendland_c2)
      select case (dim)
      case (1)
        c = 1.5_dp / hd
      case (2)
        c = 7.0_dp / pi / hd
      case default
        c = 21.0_dp / (2.0_dp * pi) / hd
      end select
    case (wendland_c4)
      select case (dim)
      case (1)
        c = 27.0_dp / 16.0_dp / hd
      case (2)
        c = 9.0_dp / pi / hd
      case default
        c = 495.0_dp / (32.0_dp * pi) / hd
      end select
    case (wendland_c6)
      select case (dim)
      case (1)
        c = 15.0_dp / 8.0_dp / hd
      case (2)
        c = 78.0_dp / (7.0_dp * pi) / hd
      case default
        c = 1365.0_dp / (64.0_dp * pi) / hd
      end select
    case default
      c = lucy_norm(h, dim)
    end select
  end function kernel_norm

  ! a of F = (C/h^2) a (1 - q)^k P_F(q); F(0, h) = a C / h^2.
  pure function kernel_slope(kind) result(a)
    integer, intent(in) :: kind
    real(dp) :: a
    select case (kind)
    case (wendland_c2)
      a = -20.0_dp
    case (wendland_c4)
      a = -56.0_dp / 3.0_dp
    case (wendland_c6)
      a = -22.0_dp
    case default
      a = -12.0_dp
    end select
  end function kernel_slope

  ! w(k) = W(r_k, h) of a Wendland kernel for r_k^2 = r2(k) < h^2; c = C, ih = 1/h.
  pure subroutine wendland_w(kind, c, ih, r2, n, w)
    integer, intent(in) :: kind, n
    real(dp), intent(in) :: c, ih, r2(n)
    real(dp), intent(out) :: w(n)
    real(dp) :: q, o2
    integer :: k
    select case (kind)
    case (wendland_c2)
      do k = 1, n
        q = sqrt(r2(k)) * ih
        o2 = (1.0_dp - q)**2
        w(k) = c * o2 * o2 * (1.0_dp + 4.0_dp * q)
      end do
    case (wendland_c4)
      do k = 1, n
        q = sqrt(r2(k)) * ih
        o2 = (1.0_dp - q)**2
        w(k) = c * o2 * o2 * o2 * (1.0_dp + q * (6.0_dp + q * (35.0_dp / 3.0_dp)))
      end do
    case default
      do k = 1, n
        q = sqrt(r2(k)) * ih
        o2 = (1.0_dp - q)**2
        w(k) = c * (o2 * o2) * (o2 * o2) * (1.0_dp + q * (8.0_dp + q * (25.0_dp + 32.0_dp * q)))
      end do
    end select
  end subroutine wendland_w

  ! out(k) = F(r_k, h) of a Wendland kernel; f = a C / h^2.
  pure subroutine wendland_f(kind, f, ih, r2, n, out)
    integer, intent(in) :: kind, n
    real(dp), intent(in) :: f, ih, r2(n)
    real(dp), intent(out) :: out(n)
    real(dp) :: q, omq, o2
    integer :: k
    select case (kind)
    case (wendland_c2)
      do k = 1, n
        omq = 1.0_dp - sqrt(r2(k)) * ih
        out(k) = f * omq * omq * omq
      end do
    case (wendland_c4)
      do k = 1, n
        q = sqrt(r2(k)) * ih
        omq = 1.0_dp - q
        o2 = omq * omq
        out(k) = f * o2 * o2 * omq * (1.0_dp + 5.0_dp * q)
      end do
    case default
      do k = 1, n
        q = sqrt(r2(k)) * ih
        omq = 1.0_dp - q
        o2 = omq * omq
        out(k) = f * o2 * o2 * o2 * omq * (1.0_dp + q * (7.0_dp + 16.0_dp * q))
      end do
    end select
  end subroutine wendland_f

  ! out(k) = lap W(r_k, h) of a Wendland kernel; f = a C / h^2, dm1 = d - 1.
  pure subroutine wendland_lap(kind, f, ih, dm1, r2, n, out)
    integer, intent(in) :: kind, n
    real(dp), intent(in) :: f, ih, dm1, r2(n)
    real(dp), intent(out) :: out(n)
    real(dp) :: q, omq, o2
    integer :: k
    select case (kind)
    case (wendland_c2)
      do k = 1, n
        q = sqrt(r2(k)) * ih
        omq = 1.0_dp - q
        out(k) = f * omq * omq * ((1.0_dp - 4.0_dp * q) + dm1 * omq)
      end do
    case (wendland_c4)
      do k = 1, n
        q = sqrt(r2(k)) * ih
        omq = 1.0_dp - q
        o2 = omq * omq
        out(k) = f * o2 * o2 * ((1.0_dp + q * (4.0_dp - 35.0_dp * q)) &
                                + dm1 * omq * (1.0_dp + 5.0_dp * q))
      end do
    case default
      do k = 1, n
        q = sqrt(r2(k)) * ih
        omq = 1.0_dp - q
        o2 = omq * omq
        out(k) = f * o2 * o2 * o2 * ((1.0_dp + q * (6.0_dp - q * (15.0_dp + 160.0_dp * q))) &
                                     + dm1 * omq * (1.0_dp + q * (7.0_dp + 16.0_dp * q)))
      end do
    end select
  end subroutine wendland_lap

  ! W(r, h) and dW/dr of Lucy's kernel for an array of separations.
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

  ! W(r, h) and dW/dr of kernel `kind` for an array of separations.
  subroutine kernel_values(r, n, h, dim, kind, w, dwdr)
    integer(4), intent(in) :: n, dim, kind
    real(8), intent(in) :: r(n), h
    real(8), intent(out) :: w(n), dwdr(n)
    !f2py intent(hide) :: n
    real(dp) :: c, f, r2(1), wk(1), fk(1)
    integer :: k
    if (kind == lucy_id) then
      call lucy_kernel(r, n, h, dim, w, dwdr)
      return
    end if
    c = kernel_norm(h, dim, kind)
    f = kernel_slope(kind) * c / (h * h)
    do k = 1, n
      if (r(k) < h) then
        r2(1) = r(k) * r(k)
        call wendland_w(kind, c, 1.0_dp / h, r2, 1, wk)
        call wendland_f(kind, f, 1.0_dp / h, r2, 1, fk)
        w(k) = wk(1)
        dwdr(k) = fk(1) * r(k)
      else
        w(k) = 0.0_dp
        dwdr(k) = 0.0_dp
      end if
    end do
  end subroutine kernel_values

end module kernels
