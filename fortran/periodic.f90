!> Periodic channel sides (PHYSICS.md s. 8): inside the channel (s < s_end) the
!> side walls y = y_lo and y = y_hi are joined.  Particles within `margin` of a side
!> are copied, shifted by the width w = y_hi - y_lo (or a multiple of it, for a margin
!> wider than the channel), beyond the other side for the kernel sums; particles that cross a side are moved to the other side.  Past the
!> mouth (s >= s_end) the flow is free.
module periodic
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: periodic_sources, fill_periodic_copies, periodic_wrap

contains

  !> Indices of the particles 1..n to copy: +i for a copy shifted by +k w (i lies
  !> near y_lo), -i for a copy shifted by -k w (i lies near y_hi), k = image(.) >= 1.
  !> A support wider than the channel (a per-particle length in a thin layer) reaches
  !> images beyond the first: image k is made for the particles within margin - (k-1) w
  !> of a side.  The first images come first, in particle order, so a margin below w
  !> gives the copies of one image each.  ncopy returns the number needed, which may
  !> exceed cap (then only cap are written).
  subroutine periodic_sources(n, x, y, s_end, y_lo, y_hi, margin, cap, src, image, ncopy)
    integer(ip), intent(in) :: n, cap
    real(dp), intent(in) :: x(n), y(n), s_end, y_lo, y_hi, margin
    integer(ip), intent(inout) :: src(cap), image(cap)
    integer(ip), intent(out) :: ncopy
    integer(ip) :: i, k
    real(dp) :: reach

    ncopy = 0
    k = 0
    reach = margin
    do while (reach > 0.0_dp)
      k = k + 1
      do i = 1, n
        if (x(i) >= s_end) cycle
        if (y(i) < y_lo + reach) call add(i)
        if (y(i) > y_hi - reach) call add(-i)
      end do
      reach = reach - (y_hi - y_lo)
    end do

  contains

    subroutine add(j)
      integer(ip), intent(in) :: j
      ncopy = ncopy + 1
      if (ncopy <= cap) then
        src(ncopy) = j
        image(ncopy) = k
      end if
    end subroutine add

  end subroutine periodic_sources

  !> Writes the copies into positions n+1 .. n+ncopy of the particle arrays.
  subroutine fill_periodic_copies(n, ncopy, src, image, width, x, y, vol, u, v)
    integer(ip), intent(in) :: n, ncopy, src(ncopy), image(ncopy)
    real(dp), intent(in) :: width
    real(dp), intent(inout) :: x(n + ncopy), y(n + ncopy), vol(n + ncopy), u(n + ncopy), v(n + ncopy)
    integer(ip) :: k, i

    !$omp parallel do schedule(static) if(ncopy >= min_pointwise) private(i)
    do k = 1, ncopy
      i = abs(src(k))
      x(n + k) = x(i)
      y(n + k) = y(i) + sign(image(k) * width, real(src(k), dp))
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
