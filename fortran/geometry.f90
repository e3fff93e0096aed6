! The minimum image of a separation, the one form of every Fortran pass.
!
! Included (not a source of its own: fortran/meson.build) into the contains
! part of modules neighbours, pairs and adaptive, so that each loop inlines
! it and the gathering loops still vectorise (gfortran does not inline
! across modules).  The host module supplies `dp`.

  ! dx - L rint(dx / L) on a periodic axis (lp = L, il = 1/L), dx itself on
  ! a wall axis and on the unused third slot in 2D (lp = il = 0).  The
  ! nearest integer comes from adding and subtracting 1.5 * 2^52 (ties to
  ! even), two instructions that vectorise, for |dx / L| < 2^51; exact halves
  ! are at r >= L/2, beyond every cutoff.
  elemental real(dp) function image(dx, lp, il) result(s)
    real(dp), intent(in) :: dx, lp, il
    real(dp), parameter :: magic = 6755399441055744.0_dp
    s = dx - lp * ((dx * il + magic) - magic)
  end function image
