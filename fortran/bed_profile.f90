!> Bed geometry seen by each particle: slope and along-slope curvature of the
!> extruded profile z(s), looked up in a table on a uniform s grid that the
!> Python driver builds once per scene (planes, arcs or splines alike).
module bed_profile
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: bed_slope, bed_curvature, zone_value

contains

  !> Interpolated table value at s (clamped to the table's range).
  pure function interpolate(s, m, s0, ds, tab) result(f)
    real(dp), intent(in) :: s, s0, ds, tab(m)
    integer(ip), intent(in) :: m
    real(dp) :: f, t
    integer(ip) :: k

    if (m == 1) then
      f = tab(1)
      return
    end if
    t = (s - s0) / ds
    if (t <= 0.0_dp) then
      f = tab(1)
    else if (t >= real(m - 1, dp)) then
      f = tab(m)
    else
      k = int(t) + 1
      t = t - real(k - 1, dp)
      f = (1.0_dp - t) * tab(k) + t * tab(k + 1)
    end if
  end function interpolate

  !> sin and cos of the bed inclination theta(s) at each particle.
  subroutine bed_slope(n, s, m, s0, ds, theta_tab, sin_t, cos_t)
    integer(ip), intent(in) :: n, m
    real(dp), intent(in) :: s(n), s0, ds, theta_tab(m)
    real(dp), intent(out) :: sin_t(n), cos_t(n)
    integer(ip) :: i
    real(dp) :: th

    !$omp parallel do schedule(static) if(n >= min_pointwise) private(th)
    do i = 1, n
      th = interpolate(s(i), m, s0, ds, theta_tab)
      sin_t(i) = sin(th)
      cos_t(i) = cos(th)
    end do
    !$omp end parallel do
  end subroutine bed_slope

  !> Along-slope curvature kappa(s) = d theta / ds (1/m) at each particle.
  subroutine bed_curvature(n, s, m, s0, ds, kappa_tab, kappa)
    integer(ip), intent(in) :: n, m
    real(dp), intent(in) :: s(n), s0, ds, kappa_tab(m)
    real(dp), intent(out) :: kappa(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      kappa(i) = interpolate(s(i), m, s0, ds, kappa_tab)
    end do
    !$omp end parallel do
  end subroutine bed_curvature

  !> Piecewise-constant property by zone along s: value(z) for edges(z-1) <= s < edges(z).
  subroutine zone_value(n, s, nz, edges, values, f)
    integer(ip), intent(in) :: n, nz
    real(dp), intent(in) :: s(n), edges(max(nz - 1, 1)), values(nz)
    real(dp), intent(out) :: f(n)
    integer(ip) :: i, z

    !$omp parallel do schedule(static) if(n >= min_pointwise) private(z)
    do i = 1, n
      z = 1
      do while (z < nz)
        if (s(i) < edges(z)) exit
        z = z + 1
      end do
      f(i) = values(z)
    end do
    !$omp end parallel do
  end subroutine zone_value

end module bed_profile
