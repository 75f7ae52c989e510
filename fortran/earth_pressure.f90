!> Earth-pressure coefficients of frictional materials (PHYSICS.md s. 6).
!>
!> k_i is updated from the strain increment along the principal directions of
!> motion, dEps_i = -(e_i . grad U . e_i) dt (compression positive), as
!> k_i = k_i' + C dEps_i, so extension lowers k toward the active bound and
!> compression raises it toward the passive bound; k is then clipped to
!>   k_x(act/pass) = 2 [1 -/+ sqrt(1 - cos^2(phi_int)/cos^2(phi_b))] / cos^2(phi_int) - 1
!>   k_y(act/pass) = 0.5 [k_x + 1 -/+ sqrt((k_x - 1)^2 + 4 tan^2(phi_b))]
!> (Savage & Hutter; the paper's eq. 32 is misprinted).  phi_b is the mobilised
!> (effective) basal friction angle, phi_b <= phi_int (the driver clamps it).
module earth_pressure
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: kx_bounds, ky_bounds, motion_direction, earth_pressure_update

contains

  !> Active and passive k along the motion for internal friction phi_int and basal tan(phi_b).
  pure elemental subroutine kx_bounds(cos2_int, tan_b, k_act, k_pass)
    real(dp), intent(in) :: cos2_int, tan_b
    real(dp), intent(out) :: k_act, k_pass
    real(dp) :: root
    ! cos^2(phi_b) = 1 / (1 + tan^2(phi_b))
    root = sqrt(max(1.0_dp - cos2_int * (1.0_dp + tan_b * tan_b), 0.0_dp))
    k_act = 2.0_dp * (1.0_dp - root) / cos2_int - 1.0_dp
    k_pass = 2.0_dp * (1.0_dp + root) / cos2_int - 1.0_dp
  end subroutine kx_bounds

  !> Active and passive k across the motion, from the current k_x.
  pure elemental subroutine ky_bounds(kx, tan_b, k_act, k_pass)
    real(dp), intent(in) :: kx, tan_b
    real(dp), intent(out) :: k_act, k_pass
    real(dp) :: root
    root = sqrt((kx - 1.0_dp)**2 + 4.0_dp * tan_b * tan_b)
    k_act = 0.5_dp * (kx + 1.0_dp - root)
    k_pass = 0.5_dp * (kx + 1.0_dp + root)
  end subroutine ky_bounds

  !> Unit direction of motion; where a particle is at rest the last direction is kept.
  subroutine motion_direction(n, u, v, ex, ey)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: u(n), v(n)
    real(dp), intent(inout) :: ex(n), ey(n)
    integer(ip) :: i
    real(dp) :: speed

    !$omp parallel do schedule(static) if(n >= min_pointwise) private(speed)
    do i = 1, n
      speed = sqrt(u(i) * u(i) + v(i) * v(i))
      if (speed > 0.0_dp) then
        ex(i) = u(i) / speed
        ey(i) = v(i) / speed
      end if
    end do
    !$omp end parallel do
  end subroutine motion_direction

  !> Strain-driven update of kx, ky with stiffness C over dt, clipped to the bounds.
  subroutine earth_pressure_update(n, dt, stiffness, cos2_int, tan_b, ex, ey, &
                                   dudx, dudy, dvdx, dvdy, kx, ky)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, stiffness, cos2_int, tan_b(n), ex(n), ey(n)
    real(dp), intent(in) :: dudx(n), dudy(n), dvdx(n), dvdy(n)
    real(dp), intent(inout) :: kx(n), ky(n)
    integer(ip) :: i
    real(dp) :: e11, e22, lo, hi

    !$omp parallel do schedule(static) if(n >= min_pointwise) private(e11, e22, lo, hi)
    do i = 1, n
      ! strain rates along e1 = (ex, ey) and e2 = (-ey, ex)
      e11 = ex(i) * (dudx(i) * ex(i) + dudy(i) * ey(i)) + ey(i) * (dvdx(i) * ex(i) + dvdy(i) * ey(i))
      e22 = ey(i) * (dudx(i) * ey(i) - dudy(i) * ex(i)) - ex(i) * (dvdx(i) * ey(i) - dvdy(i) * ex(i))
      call kx_bounds(cos2_int, tan_b(i), lo, hi)
      kx(i) = min(max(kx(i) - stiffness * e11 * dt, lo), hi)
      call ky_bounds(kx(i), tan_b(i), lo, hi)
      ky(i) = min(max(ky(i) - stiffness * e22 * dt, lo), hi)
    end do
    !$omp end parallel do
  end subroutine earth_pressure_update

end module earth_pressure
