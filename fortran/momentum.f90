!> Driving accelerations of the depth-averaged momentum balance (PHYSICS.md s. 4)
!> and the explicit updates of velocities and positions (eqs. 38-39, the leapfrog's kicks and drift).
!> sigma_z / (rho h) is carried per particle as the effective normal gravity gn.
module momentum
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  implicit none
  private
  public :: set_gravity, bed_normal_gravity, add_centripetal, add_hydrostatic_pressure, &
            add_earth_pressure, earth_pressure_tensor, predict_velocity, advance_positions, drift_positions

contains

  !> Starts the acceleration with gravity along the bed: a_s = g sin(theta), a_y = 0.
  subroutine set_gravity(n, g, sin_t, ax, ay)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: g, sin_t(n)
    real(dp), intent(out) :: ax(n), ay(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      ax(i) = g * sin_t(i)
      ay(i) = 0.0_dp
    end do
    !$omp end parallel do
  end subroutine set_gravity

  !> Bed-normal gravity gn = g cos(theta) (m/s^2).
  subroutine bed_normal_gravity(n, g, cos_t, gn)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: g, cos_t(n)
    real(dp), intent(out) :: gn(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      gn(i) = g * cos_t(i)
    end do
    !$omp end parallel do
  end subroutine bed_normal_gravity

  !> Adds the centripetal part U_s^2 kappa of sigma_z / (rho h) and clamps at zero,
  !> where the flow would leave a convex bed.
  subroutine add_centripetal(n, u, kappa, gn)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: u(n), kappa(n)
    real(dp), intent(inout) :: gn(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      gn(i) = max(gn(i) + u(i) * u(i) * kappa(i), 0.0_dp)
    end do
    !$omp end parallel do
  end subroutine add_centripetal

  !> Fluid pressure gradient (k = 1): a -= gn grad h.
  subroutine add_hydrostatic_pressure(n, gn, dhdx, dhdy, ax, ay)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: gn(n), dhdx(n), dhdy(n)
    real(dp), intent(inout) :: ax(n), ay(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      ax(i) = ax(i) - gn(i) * dhdx(i)
      ay(i) = ay(i) - gn(i) * dhdy(i)
    end do
    !$omp end parallel do
  end subroutine add_hydrostatic_pressure

  !> Earth-pressure gradient in the principal directions of motion e1 = (ex, ey),
  !> e2 = (-ey, ex): a -= gn (kx (grad h . e1) e1 + ky (grad h . e2) e2).
  subroutine add_earth_pressure(n, gn, kx, ky, ex, ey, dhdx, dhdy, ax, ay)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: gn(n), kx(n), ky(n), ex(n), ey(n), dhdx(n), dhdy(n)
    real(dp), intent(inout) :: ax(n), ay(n)
    integer(ip) :: i
    real(dp) :: g1, g2

    !$omp parallel do schedule(static) if(n >= min_pointwise) private(g1, g2)
    do i = 1, n
      g1 = kx(i) * (dhdx(i) * ex(i) + dhdy(i) * ey(i))
      g2 = ky(i) * (-dhdx(i) * ey(i) + dhdy(i) * ex(i))
      ax(i) = ax(i) - gn(i) * (g1 * ex(i) - g2 * ey(i))
      ay(i) = ay(i) - gn(i) * (g1 * ey(i) + g2 * ex(i))
    end do
    !$omp end parallel do
  end subroutine add_earth_pressure

  !> The pressure tensor gn (kx e1 e1 + ky e2 e2) of add_earth_pressure, whose product with
  !> grad h is that acceleration (with per-particle lengths each kernel's term takes its own
  !> particle's tensor, adaptive_smoothing::adaptive_pressure_sums).
  subroutine earth_pressure_tensor(n, gn, kx, ky, ex, ey, pxx, pxy, pyy)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: gn(n), kx(n), ky(n), ex(n), ey(n)
    real(dp), intent(out) :: pxx(n), pxy(n), pyy(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      pxx(i) = gn(i) * (kx(i) * ex(i) * ex(i) + ky(i) * ey(i) * ey(i))
      pxy(i) = gn(i) * (kx(i) - ky(i)) * ex(i) * ey(i)
      pyy(i) = gn(i) * (kx(i) * ey(i) * ey(i) + ky(i) * ex(i) * ex(i))
    end do
    !$omp end parallel do
  end subroutine earth_pressure_tensor

  !> Tentative velocity U* = U + dt a (eq. 38, before basal resistance).
  subroutine predict_velocity(n, dt, ax, ay, u, v)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, ax(n), ay(n)
    real(dp), intent(inout) :: u(n), v(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      u(i) = u(i) + dt * ax(i)
      v(i) = v(i) + dt * ay(i)
    end do
    !$omp end parallel do
  end subroutine predict_velocity

  !> Central-difference position update x += dt (U + U') / 2 (eq. 39).
  subroutine advance_positions(n, dt, u_old, v_old, u, v, x, y)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, u_old(n), v_old(n), u(n), v(n)
    real(dp), intent(inout) :: x(n), y(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      x(i) = x(i) + 0.5_dp * dt * (u(i) + u_old(i))
      y(i) = y(i) + 0.5_dp * dt * (v(i) + v_old(i))
    end do
    !$omp end parallel do
  end subroutine advance_positions

  !> Drift with the current velocity, x += dt U: the leapfrog's drift between its half
  !> kicks, and after a full kick the symplectic Euler update.  Eq. 39's average
  !> (U + U')/2 with the explicit eq. 38 multiplies the energy of an undamped oscillation
  !> by about 1 + (omega dt)^2/2 per step; both uses keep it bounded.
  subroutine drift_positions(n, dt, u, v, x, y)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: dt, u(n), v(n)
    real(dp), intent(inout) :: x(n), y(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      x(i) = x(i) + dt * u(i)
      y(i) = y(i) + dt * v(i)
    end do
    !$omp end parallel do
  end subroutine drift_positions

end module momentum
