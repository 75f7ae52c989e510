!> Time-step control helpers (PHYSICS.md s. 7).  The driver combines them:
!> dt = min(cfl l / max_signal_speed, viscous limit, dt_growth dt_prev, dt_max).
module timestep
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pointwise
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  implicit none
  private
  public :: max_signal_speed, max_speed, count_nonfinite, mean_plan_spacing, min_crossing_time, wave_speed

contains

  !> sqrt(k max(gn, 0) h) with k = max(kx, ky, 1) (m/s): a particle's wave speed, the one
  !> expression of the step limits and the artificial viscosity.
  pure elemental function particle_wave_speed(kx, ky, gn, h) result(c)
    real(dp), intent(in) :: kx, ky, gn, h
    real(dp) :: c
    c = sqrt(max(kx, ky, 1.0_dp) * max(gn, 0.0_dp) * h)
  end function particle_wave_speed

  !> c_p = particle_wave_speed of every particle, the wave speed of the step-limit
  !> diagnostic and the artificial viscosity (in NumPy it took 2.8 ms at 1e5, its
  !> temporaries written afresh at every call).
  subroutine wave_speed(n, kx, ky, gn, h, c)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: kx(n), ky(n), gn(n), h(n)
    real(dp), intent(out) :: c(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      c(i) = particle_wave_speed(kx(i), ky(i), gn(i), h(i))
    end do
    !$omp end parallel do
  end subroutine wave_speed

  !> max_p (|U_p| + sqrt(k_p gn_p h_p)) with k_p = max(kx, ky, 1) (m/s).
  function max_signal_speed(n, u, v, kx, ky, gn, h) result(c)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: u(n), v(n), kx(n), ky(n), gn(n), h(n)
    real(dp) :: c
    integer(ip) :: i

    c = 0.0_dp
    !$omp parallel do schedule(static) if(n >= min_pointwise) reduction(max:c)
    do i = 1, n
      c = max(c, sqrt(u(i) * u(i) + v(i) * v(i)) + particle_wave_speed(kx(i), ky(i), gn(i), h(i)))
    end do
    !$omp end parallel do
  end function max_signal_speed

  !> min_p l_p / (|U_p| + sqrt(k_p gn_p h_p)) (s): the CFL limit with one smoothing length
  !> per particle (huge where nothing moves and there is no depth).
  function min_crossing_time(n, l, u, v, kx, ky, gn, h) result(tmin)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: l(n), u(n), v(n), kx(n), ky(n), gn(n), h(n)
    real(dp) :: tmin, c
    integer(ip) :: i

    tmin = huge(1.0_dp)
    !$omp parallel do schedule(static) if(n >= min_pointwise) private(c) reduction(min:tmin)
    do i = 1, n
      c = sqrt(u(i) * u(i) + v(i) * v(i)) + particle_wave_speed(kx(i), ky(i), gn(i), h(i))
      if (c > 0.0_dp) tmin = min(tmin, l(i) / c)
    end do
    !$omp end parallel do
  end function min_crossing_time

  !> max_p |U_p| (m/s): the rest and settling criteria.
  function max_speed(n, u, v) result(c)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: u(n), v(n)
    real(dp) :: c
    integer(ip) :: i

    c = 0.0_dp
    !$omp parallel do schedule(static) if(n >= min_pointwise) reduction(max:c)
    do i = 1, n
      c = max(c, sqrt(u(i) * u(i) + v(i) * v(i)))
    end do
    !$omp end parallel do
  end function max_speed

  !> Number of non-finite entries (NaN or Inf) in a.
  function count_nonfinite(n, a) result(bad)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: a(n)
    integer(ip) :: bad, i

    bad = 0
    !$omp parallel do schedule(static) if(n >= min_pointwise) reduction(+:bad)
    do i = 1, n
      if (.not. ieee_is_finite(a(i))) bad = bad + 1
    end do
    !$omp end parallel do
  end function count_nonfinite

  !> Mean plan area (2-D, m^2) or length (1-D, m) per particle, mean(V/h).
  !> Summed serially in particle order so it is bit-identical for any thread count.
  function mean_plan_spacing(n, vol, h) result(a)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: vol(n), h(n)
    real(dp) :: a
    integer(ip) :: i

    a = 0.0_dp
    do i = 1, n
      a = a + vol(i) / h(i)
    end do
    a = a / real(n, dp)
  end function mean_plan_spacing

end module timestep
