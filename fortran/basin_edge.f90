!> Upstream edge of the basin beside the channel mouth (docs/physics.md): outside the
!> channel walls (|y| > half width) and upstream of the mouth (s < s_end) there is no
!> bed, so material that spreads back there is held on the mouth line, its upstream
!> velocity removed (an inelastic edge).  Which particles: those outside the channel walls
!> upstream of the mouth that were past the mouth at the step's start; a particle that was
!> in the channel and crossed a side wall is the periodic sides' (periodic_wrap).
module basin_edge
  use dasph_kinds, only: dp, ip
  implicit none
  private
  public :: hold_at_basin_edge

contains

  !> Clamps the particles beside the mouth to s = s_end and removes their upstream
  !> velocity; held returns how many were caught.
  subroutine hold_at_basin_edge(n, x, x_start, y, u, s_end, half_width, held)
    integer(ip), intent(in) :: n
    real(dp), intent(inout) :: x(n), u(n)
    real(dp), intent(in) :: x_start(n), y(n), s_end, half_width
    integer(ip), intent(out) :: held
    integer(ip) :: i

    held = 0
    do i = 1, n
      if (x(i) < s_end .and. x_start(i) >= s_end .and. abs(y(i)) > half_width) then
        x(i) = s_end
        u(i) = max(u(i), 0.0_dp)
        held = held + 1
      end if
    end do
  end subroutine hold_at_basin_edge

end module basin_edge
