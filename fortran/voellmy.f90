!> Voellmy basal resistance (Hungr 1995) with static friction (PHYSICS.md s. 5):
!>   tau / (rho h) = gn tan(phi_eff) + g |U|^2 / (xi h),  tan(phi_eff) = (1 - r_u) tan(phi_b),
!> acting against the tentative velocity U* = U + dt a_drive.
!>
!> Coulomb part, robust static friction: the speed loss dt gn tan(phi_eff) can stop a
!> particle, never reverse it, so a mass whose driving acceleration is below
!> gn tan(phi_eff) stays exactly at rest.
!> Turbulent part, integrated implicitly: the speed after the Coulomb loss, w, becomes
!> w' solving w' = w - dt g w'^2 / (xi h), i.e. w' = 2 w / (1 + sqrt(1 + 4 a w)) with
!> a = dt g / (xi h).  This is unconditionally stable for thin, fast fronts and
!> monotone (the drag can only slow a particle); inv_xi = 0 switches it off.
module voellmy
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: voellmy_friction

contains

  !> Applies basal resistance in place to the tentative velocities (u, v) (m/s).
  subroutine voellmy_friction(n, dt, g, inv_xi, gn, h, tan_phi, u, v)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, g, inv_xi, gn(n), h(n), tan_phi(n)
    real(dp), intent(inout) :: u(n), v(n)
    integer(ip) :: i
    real(dp) :: speed, w, a, scale

    !$omp parallel do schedule(static) if(n >= min_pointwise) private(speed, w, a, scale)
    do i = 1, n
      speed = sqrt(u(i) * u(i) + v(i) * v(i))
      w = speed - dt * gn(i) * tan_phi(i)
      if (w <= 0.0_dp) then
        u(i) = 0.0_dp
        v(i) = 0.0_dp
        cycle
      end if
      if (inv_xi > 0.0_dp .and. h(i) > 0.0_dp) then
        a = dt * g * inv_xi / h(i)
        w = 2.0_dp * w / (1.0_dp + sqrt(1.0_dp + 4.0_dp * a * w))
      end if
      scale = w / speed
      u(i) = u(i) * scale
      v(i) = v(i) * scale
    end do
    !$omp end parallel do
  end subroutine voellmy_friction

end module voellmy
