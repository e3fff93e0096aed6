! Work arrays of the pair passes, kept from one call to the next.
!
! Every pass needs O(n) scratch: the three-slot copies of x and v, the
! per-particle factors and one accumulator slice per thread.  Allocated
! afresh on each call, that memory goes back to the system in between, and
! each of its 4 KiB pages faults again when first written: about 200 faults
! per rate pass at 8000 particles, a fifth of its time on one thread, and
! on two the faults of both threads queue for the process's page tables.  A
! slot keeps its buffer (and grows it when a call needs more), so steady
! runs write the same pages on every step.
!
! The f2py wrappers hold the GIL for the whole call, so two calls never use
! the slots at once; within a call each array has a slot of its own.
module workspace
  implicit none
  private
  public :: reserve, free_slots

  integer, parameter :: dp = kind(1.0d0)

  ! The slots, one per work array a pass may hold at the same time.
  integer, parameter, public :: w_x3 = 1, w_v3 = 2, w_acc = 3, w_acc2 = 4, &
                                w_ps = 5, w_pl = 6, w_jr = 7, w_ts = 8, w_tl = 9
  integer, parameter :: nslots = 9

  type :: buffer
    real(dp), allocatable :: a(:)
  end type buffer

  type(buffer), target, save :: slots(nslots)

contains

  ! The first m elements of a slot's buffer (at least one), grown if shorter.
  function reserve(slot, m) result(p)
    integer, intent(in) :: slot
    integer(8), intent(in) :: m
    real(dp), pointer, contiguous :: p(:)
    integer(8) :: want
    want = max(m, 1_8)
    if (allocated(slots(slot)%a)) then
      if (size(slots(slot)%a, kind=8) < want) deallocate (slots(slot)%a)
    end if
    if (.not. allocated(slots(slot)%a)) allocate (slots(slot)%a(want))
    p => slots(slot)%a(1:want)
  end function reserve

  ! Free every slot (the memory of the largest system run so far).
  subroutine free_slots()
    integer :: k
    do k = 1, nslots
      if (allocated(slots(k)%a)) deallocate (slots(k)%a)
    end do
  end subroutine free_slots

end module workspace
