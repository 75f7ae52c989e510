!> Periodic channel sides (PHYSICS.md s. 8): inside the channel (s < s_end) the
!> side walls y = y_lo and y = y_hi are joined.  Particles within `margin` of a side
!> are copied, shifted by the width w = y_hi - y_lo, beyond the other side for the
!> kernel sums; particles that cross a side are moved to the other side.  Past the
!> mouth (s >= s_end) the flow is free.
module periodic
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: periodic_sources, fill_periodic_copies, periodic_wrap

contains

  !> Indices of the particles 1..n to copy: +i for a copy shifted by +w (i lies
  !> near y_lo), -i for a copy shifted by -w (i lies near y_hi).  ncopy returns
  !> the number needed, which may exceed cap (then only cap are written).
  subroutine periodic_sources(n, x, y, s_end, y_lo, y_hi, margin, cap, src, ncopy)
    integer(ip), intent(in) :: n, cap
    real(dp), intent(in) :: x(n), y(n), s_end, y_lo, y_hi, margin
    integer(ip), intent(inout) :: src(cap)
    integer(ip), intent(out) :: ncopy
    integer(ip) :: i

    ncopy = 0
    do i = 1, n
      if (x(i) >= s_end) cycle
      if (y(i) < y_lo + margin) then
        ncopy = ncopy + 1
        if (ncopy <= cap) src(ncopy) = i
      end if
      if (y(i) > y_hi - margin) then
        ncopy = ncopy + 1
        if (ncopy <= cap) src(ncopy) = -i
      end if
    end do
  end subroutine periodic_sources

  !> Writes the copies into positions n+1 .. n+ncopy of the particle arrays.
  subroutine fill_periodic_copies(n, ncopy, src, width, x, y, vol, u, v)
    integer(ip), intent(in) :: n, ncopy, src(ncopy)
    real(dp), intent(in) :: width
    real(dp), intent(inout) :: x(n + ncopy), y(n + ncopy), vol(n + ncopy), u(n + ncopy), v(n + ncopy)
    integer(ip) :: k, i

    !$omp parallel do schedule(static) if(ncopy >= min_pointwise) private(i)
    do k = 1, ncopy
      i = abs(src(k))
      x(n + k) = x(i)
      y(n + k) = y(i) + sign(width, real(src(k), dp))
      vol(n + k) = vol(i)
      u(n + k) = u(i)
      v(n + k) = v(i)
    end do
    !$omp end parallel do
  end subroutine fill_periodic_copies

  !> Moves particles that left the channel through a side to the other side.
  subroutine periodic_wrap(n, x, x_start, y, s_end, y_lo, y_hi, nwrapped)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: x(n), x_start(n), s_end, y_lo, y_hi
    real(dp), intent(inout) :: y(n)
    integer(ip), intent(out) :: nwrapped
    integer(ip) :: i
    real(dp) :: width

    width = y_hi - y_lo
    nwrapped = 0
    do i = 1, n
      ! only particles that are in the channel and were in it at the step's start: one
      ! that came back from the basin beside the mouth is the basin edge's (basin_edge)
      if (x(i) >= s_end .or. x_start(i) >= s_end) cycle
      if (y(i) >= y_hi) then
        y(i) = y(i) - width
        nwrapped = nwrapped + 1
      else if (y(i) < y_lo) then
        y(i) = y(i) + width
        nwrapped = nwrapped + 1
      end if
    end do
  end subroutine periodic_wrap

end module periodic
