!> Voellmy basal resistance with static friction (PHYSICS.md s. 5), in the two readings of
!> eq. 26; both subroutines have the same argument list, and the scene picks one:
!>   voellmy_friction (Hungr 1995, the default):
!>     tau / (rho h) = gn tan(phi_eff) + g |U|^2 / (xi h)
!>   voellmy_friction_printed (eq. 26 as the paper prints it, tau = sigma_z (tan phi + |U|^2/xi)):
!>     tau / (rho h) = gn tan(phi_eff) + gn |U|^2 / xi        (h is not used)
!> with tan(phi_eff) = (1 - r_u) tan(phi_b), acting against the tentative velocity
!> U* = U + dt a_drive.
!>
!> Coulomb part, robust static friction: the speed loss dt gn tan(phi_eff) can stop a
!> particle, never reverse it, so a mass whose driving acceleration is below
!> gn tan(phi_eff) stays exactly at rest.
!> Turbulent part, integrated implicitly: the speed after the Coulomb loss, w, becomes
!> w' solving w' = w - a w'^2 with a = dt c (c = g/(xi h) or gn/xi), i.e.
!> w' = 2 w / (1 + sqrt(1 + 4 a w)).  This is unconditionally stable for thin, fast fronts
!> and monotone (the drag can only slow a particle); inv_xi = 0 switches it off.
module voellmy
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: voellmy_friction, voellmy_friction_printed

contains

  !> Hungr's form. dt (s), g (m/s^2), inv_xi = 1/xi (s^2/m), gn (m/s^2), h (m),
  !> tan_phi = tan(phi_eff); u, v (m/s) in place.
  subroutine voellmy_friction(n, dt, g, inv_xi, gn, h, tan_phi, u, v)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, g, inv_xi, gn(n), h(n), tan_phi(n)
    real(dp), intent(inout) :: u(n), v(n)
    integer(ip) :: i

    !$omp parallel do simd schedule(static) if(n >= min_pointwise)
    do i = 1, n
      ! no turbulent part where h = 0 (a fluid particle's depth never is: its own kernel's
      ! weight), by a factor 1 for every depth above 1e-300 and 0 at 0 instead of a select
      call resist(dt * gn(i) * tan_phi(i), &
                  dt * g * inv_xi / max(h(i), 1.0e-300_dp) * min(h(i) * 1.0e300_dp, 1.0_dp), u(i), v(i))
    end do
    !$omp end parallel do simd
  end subroutine voellmy_friction

  !> Eq. 26 as printed: the turbulent deceleration gn |U|^2 / xi, independent of depth
  !> (xi then in m^2/s^2).  Same arguments as voellmy_friction; g and h are unused.
  subroutine voellmy_friction_printed(n, dt, g, inv_xi, gn, h, tan_phi, u, v)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, g, inv_xi, gn(n), h(n), tan_phi(n)
    real(dp), intent(inout) :: u(n), v(n)
    integer(ip) :: i

    !$omp parallel do simd schedule(static) if(n >= min_pointwise)
    do i = 1, n
      call resist(dt * gn(i) * tan_phi(i), dt * gn(i) * inv_xi, u(i), v(i))
    end do
    !$omp end parallel do simd
  end subroutine voellmy_friction_printed

  !> One particle: Coulomb speed loss dw (m/s), then the implicit turbulent step with
  !> a = dt x (turbulent deceleration / |U|^2) (s/m); a <= 0 means no turbulent part.
  !> Without a branch or a select on a comparison of reals (gcc will not if-convert those
  !> under -ftrapping-math), so that the loops vectorise (1.03 -> 0.3 ms a call at 1e5):
  !> a = 0 gives 2 w / (1 + sqrt(1)) = w exactly; a particle the Coulomb loss stops has
  !> w = 0, so its scale is 0 and its velocity +0 (the + 0 turns a -0 into +0).
  elemental subroutine resist(dw, a, u, v)
    real(dp), intent(in) :: dw, a
    real(dp), intent(inout) :: u, v
    real(dp) :: speed, w, scale

    speed = sqrt(u * u + v * v)
    w = max(speed - dw, 0.0_dp)
    scale = 2.0_dp * w / (1.0_dp + sqrt(1.0_dp + 4.0_dp * max(a, 0.0_dp) * w)) / max(speed, tiny(1.0_dp))
    u = u * scale + 0.0_dp
    v = v * scale + 0.0_dp
  end subroutine resist

end module voellmy
