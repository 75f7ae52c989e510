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
!>
!> With pore pressure the Mohr-Coulomb bounds belong to the effective stress: the
!> effective-stress variant bounds the total k = r_u + (1 - r_u) k', with k' between the
!> bounds above for the grains' own basal friction (not reduced by r_u), and k'_y's bounds
!> from k'_x = (k_x - r_u) / (1 - r_u).
module earth_pressure
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: kx_bounds, ky_bounds, effective_kx_bounds, effective_ky_bounds, motion_direction, &
            earth_pressure_update, effective_earth_pressure_update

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

  !> Bounds of the total k along the motion when the effective stress obeys Mohr-Coulomb,
  !> for the pore-pressure ratio r_u (< 1).
  pure elemental subroutine effective_kx_bounds(cos2_int, tan_b, r_u, k_act, k_pass)
    real(dp), intent(in) :: cos2_int, tan_b, r_u
    real(dp), intent(out) :: k_act, k_pass
    call kx_bounds(cos2_int, tan_b, k_act, k_pass)
    k_act = r_u + (1.0_dp - r_u) * k_act
    k_pass = r_u + (1.0_dp - r_u) * k_pass
  end subroutine effective_kx_bounds

  !> Bounds of the total k across the motion from the current total k_x (effective stress).
  pure elemental subroutine effective_ky_bounds(kx, tan_b, r_u, k_act, k_pass)
    real(dp), intent(in) :: kx, tan_b, r_u
    real(dp), intent(out) :: k_act, k_pass
    call ky_bounds((kx - r_u) / (1.0_dp - r_u), tan_b, k_act, k_pass)
    k_act = r_u + (1.0_dp - r_u) * k_act
    k_pass = r_u + (1.0_dp - r_u) * k_pass
  end subroutine effective_ky_bounds

  !> Strain rates along e1 = (ex, ey) and e2 = (-ey, ex) from the velocity gradient.
  pure elemental subroutine principal_strain_rates(ex, ey, dudx, dudy, dvdx, dvdy, e11, e22)
    real(dp), intent(in) :: ex, ey, dudx, dudy, dvdx, dvdy
    real(dp), intent(out) :: e11, e22
    e11 = ex * (dudx * ex + dudy * ey) + ey * (dvdx * ex + dvdy * ey)
    e22 = ey * (dudx * ey - dudy * ex) - ex * (dvdx * ey - dvdy * ex)
  end subroutine principal_strain_rates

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

  !> One particle's strain-driven update k_i - C e_ii dt, clipped to the bounds for
  !> internal friction cos^2(phi_int) and basal tan(phi_b).
  pure elemental subroutine clipped_strain_update(dt, stiffness, cos2_int, tan_b, e11, e22, kx, ky)
    real(dp), intent(in) :: dt, stiffness, cos2_int, tan_b, e11, e22
    real(dp), intent(inout) :: kx, ky
    real(dp) :: lo, hi
    call kx_bounds(cos2_int, tan_b, lo, hi)
    kx = min(max(kx - stiffness * e11 * dt, lo), hi)
    call ky_bounds(kx, tan_b, lo, hi)
    ky = min(max(ky - stiffness * e22 * dt, lo), hi)
  end subroutine clipped_strain_update

  !> Strain-driven update of kx, ky with stiffness C over dt, clipped to the bounds.
  subroutine earth_pressure_update(n, dt, stiffness, cos2_int, tan_b, ex, ey, &
                                   dudx, dudy, dvdx, dvdy, kx, ky)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, stiffness, cos2_int, tan_b(n), ex(n), ey(n)
    real(dp), intent(in) :: dudx(n), dudy(n), dvdx(n), dvdy(n)
    real(dp), intent(inout) :: kx(n), ky(n)
    integer(ip) :: i
    real(dp) :: e11, e22

    ! simd: gcc's cost model leaves the loop scalar otherwise (2.4 -> 0.3 ms a call at 1e5,
    ! with -fno-semantic-interposition, which lets the bounds' public routines inline)
    !$omp parallel do simd schedule(static) if(n >= min_pointwise) private(e11, e22)
    do i = 1, n
      call principal_strain_rates(ex(i), ey(i), dudx(i), dudy(i), dvdx(i), dvdy(i), e11, e22)
      call clipped_strain_update(dt, stiffness, cos2_int, tan_b(i), e11, e22, kx(i), ky(i))
    end do
    !$omp end parallel do simd
  end subroutine earth_pressure_update

  !> As earth_pressure_update, with the bounds of the total k for the effective stress at
  !> each particle's pore-pressure ratio r_u (< 1); tan_b is the grains' basal friction.
  !> The update runs on the effective k' = (k - r_u) / (1 - r_u), whose stiffness is
  !> C / (1 - r_u) (dk = -C e dt), and maps back.
  subroutine effective_earth_pressure_update(n, dt, stiffness, cos2_int, tan_b, r_u, ex, ey, &
                                             dudx, dudy, dvdx, dvdy, kx, ky)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, stiffness, cos2_int, tan_b(n), r_u(n), ex(n), ey(n)
    real(dp), intent(in) :: dudx(n), dudy(n), dvdx(n), dvdy(n)
    real(dp), intent(inout) :: kx(n), ky(n)
    integer(ip) :: i
    real(dp) :: e11, e22, grains, kxe, kye

    !$omp parallel do simd schedule(static) if(n >= min_pointwise) private(e11, e22, grains, kxe, kye)
    do i = 1, n
      call principal_strain_rates(ex(i), ey(i), dudx(i), dudy(i), dvdx(i), dvdy(i), e11, e22)
      grains = 1.0_dp - r_u(i)  ! the share of the normal stress the grains carry
      kxe = (kx(i) - r_u(i)) / grains
      kye = (ky(i) - r_u(i)) / grains
      call clipped_strain_update(dt, stiffness / grains, cos2_int, tan_b(i), e11, e22, kxe, kye)
      kx(i) = r_u(i) + grains * kxe
      ky(i) = r_u(i) + grains * kye
    end do
    !$omp end parallel do simd
  end subroutine effective_earth_pressure_update

end module earth_pressure
