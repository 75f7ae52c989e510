!> Barrier impact force per unit width (eqs. 3, 48-49; PHYSICS.md s. 9) at several
!> barrier lines across the slope in one pass over the particles: for the particles in
!> the strip |s - s_line| < strip/2 of a line, F/L = alpha rho mean(h) mean(U_n^2), with
!> U_n = max(u, 0) (only flow toward the barrier loads it; means, not the printed sums).
module barrier_impact
  use dasph_kinds, only: dp, ip
  implicit none
  private
  public :: impact_forces_per_width

contains

  subroutine impact_forces_per_width(n, s, u, h, nlines, lines, strip, rho, alpha, force)
    integer(ip), intent(in) :: n, nlines
    real(dp), intent(in) :: s(n), u(n), h(n), lines(nlines), strip, rho, alpha
    real(dp), intent(out) :: force(nlines)
    integer(ip) :: i, k, counts(nlines)
    real(dp) :: sum_h(nlines), sum_un2(nlines), half, un

    half = 0.5_dp * strip
    counts = 0
    sum_h = 0.0_dp
    sum_un2 = 0.0_dp
    do i = 1, n
      un = max(u(i), 0.0_dp)
      do k = 1, nlines
        if (abs(s(i) - lines(k)) < half) then
          counts(k) = counts(k) + 1
          sum_h(k) = sum_h(k) + h(i)
          sum_un2(k) = sum_un2(k) + un * un
        end if
      end do
    end do
    do k = 1, nlines
      force(k) = 0.0_dp
      if (counts(k) > 0) force(k) = alpha * rho * (sum_h(k) / counts(k)) * (sum_un2(k) / counts(k))
    end do
  end subroutine impact_forces_per_width

end module barrier_impact
