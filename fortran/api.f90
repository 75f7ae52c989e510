! Thin interface scanned by f2py (module dasph._core).  Plain subroutines with
! C kinds, explicit shapes and an intent on every argument; every output is an
! intent(inout) buffer owned by the Python driver, so nothing is allocated or
! copied per call.  The physics lives in the modules these routines call.
! Kernel arguments: family (1 poly6/spiky/viscosity, 2 Gaussian), dims (1 or 2),
! hs (smoothing length, m).

subroutine set_threads(nthreads)
  use, intrinsic :: iso_c_binding, only: c_int
  !$ use omp_lib, only: omp_set_num_threads
  implicit none
  integer(c_int), intent(in) :: nthreads
  !$ call omp_set_num_threads(nthreads)
end subroutine set_threads

subroutine max_threads(nthreads)
  use, intrinsic :: iso_c_binding, only: c_int
  !$ use omp_lib, only: omp_get_max_threads
  implicit none
  integer(c_int), intent(out) :: nthreads
  nthreads = 1
  !$ nthreads = omp_get_max_threads()
end subroutine max_threads

subroutine cells_per_support_value(c)
  ! The number of cells per support radius the neighbour search is built for.
  use, intrinsic :: iso_c_binding, only: c_int
  use binning, only: cells_per_support
  implicit none
  integer(c_int), intent(out) :: c
  c = cells_per_support
end subroutine cells_per_support_value

subroutine columns_per_cell_value(c)
  ! The columns each cell is cut into (build_cells): column_start holds c ncx ncy + 1 entries.
  use, intrinsic :: iso_c_binding, only: c_int
  use binning, only: columns_per_cell
  implicit none
  integer(c_int), intent(out) :: c
  c = columns_per_cell
end subroutine columns_per_cell_value

subroutine min_pair_work_value(w)
  ! Owned pairs below which the neighbour search and the pair sums run on one thread.
  use, intrinsic :: iso_c_binding, only: c_int
  use parallel_thresholds, only: min_pair_work
  implicit none
  integer(c_int), intent(out) :: w
  w = min_pair_work
end subroutine min_pair_work_value

subroutine build_cells(n, x, y, xmin, ymin, cs, ncx, ncy, cell_of, cell_start, column_start, cell_members, &
                       xs, ys, place, nsub)
  ! The cells, each cut into nsub columns: columns_per_cell for the pair sums' binning
  ! (their rows are clipped to columns), 1 for the searches that take whole cells, which
  ! then need no column pass and keep each cell's particles in index order.
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use binning, only: build_cells_impl => build_cells
  implicit none
  integer(c_int), intent(in) :: n, nsub, ncx, ncy
  real(c_double), intent(in) :: x(n), y(n), xmin, ymin, cs
  integer(c_int), intent(inout) :: cell_of(n), cell_start(ncx * ncy + 1), column_start(nsub * ncx * ncy + 1)
  integer(c_int), intent(inout) :: cell_members(n), place(n)
  real(c_double), intent(inout) :: xs(n), ys(n)
  call build_cells_impl(n, x, y, xmin, ymin, cs, ncx, ncy, nsub, cell_of, cell_start, column_start, &
                        cell_members, xs, ys, place)
end subroutine build_cells

subroutine neighbour_list(nl, n, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, &
                          support, cap, nstart, nbr, counts, needed, ntot)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use binning, only: build_neighbour_list
  implicit none
  integer(c_int), intent(in) :: nl, n, ncx, ncy, cap
  real(c_double), intent(in) :: xs(n), ys(n), cs, support
  integer(c_int), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
  integer(c_int), intent(inout) :: nstart(nl + 1), nbr(cap), counts(nl)
  integer(c_int), intent(out) :: needed, ntot
  call build_neighbour_list(nl, n, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, &
                            support, cap, nstart, nbr, counts, needed, ntot)
end subroutine neighbour_list

subroutine build_strips(cs, support, ncx, ncy, cell_start, nstrip, strip_first, nfirst)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use binning, only: build_strips_impl => build_strips
  implicit none
  integer(c_int), intent(in) :: ncx, ncy, nfirst
  integer(c_int), intent(in) :: cell_start(ncx * ncy + 1)
  real(c_double), intent(in) :: cs, support
  integer(c_int), intent(out) :: nstrip
  integer(c_int), intent(inout) :: strip_first(nfirst)
  call build_strips_impl(cs, support, ncx, ncy, cell_start, nstrip, strip_first)
end subroutine build_strips

! The pair sums straight from the cells (no neighbour list): nt targets among the n binned
! particles; status -2 when the cells are too small for the support, -3 when they are not
! cut into columns_per_cell columns (build_cells).
subroutine pair_sums(nt, n, ncol, nstrip, nts, ntl, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, &
                     column_start, u, v, vol, family, dims, hs, strip_first, with_velocity, with_viscous, &
                     h, dhdx, dhdy, gxx, gxy, gyx, gyy, lu, lv, status)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernels, only: make_kernel
  use kernel_sums, only: pair_sums_impl => pair_sums
  use binning, only: columns_per_cell
  implicit none
  integer(c_int), intent(in) :: nt, n, ncol, nstrip, nts, ntl, ncx, ncy, family, dims, with_velocity, with_viscous
  real(c_double), intent(in) :: xs(n), ys(n), xmin, ymin, cs, u(n), v(n), vol(n), hs
  integer(c_int), intent(in) :: cell_members(n), column_start(ncol), strip_first(nstrip + 1)
  real(c_double), intent(inout) :: h(nt), dhdx(nt), dhdy(nt)
  real(c_double), intent(inout) :: gxx(nts), gxy(nts), gyx(nts), gyy(nts), lu(ntl), lv(ntl)
  integer(c_int), intent(out) :: status
  status = -3
  if (ncol /= columns_per_cell * ncx * ncy + 1) return
  call pair_sums_impl(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, column_start, u, v, vol, &
                      make_kernel(family, dims, hs), nstrip, strip_first, with_velocity /= 0, &
                      with_viscous /= 0, nts, ntl, h, dhdx, dhdy, gxx, gxy, gyx, gyy, lu, lv, status)
end subroutine pair_sums

subroutine velocity_gradient_from_sums(nt, h, gxx, gxy, gyx, gyy)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernel_sums, only: finish_impl => velocity_gradient_from_sums
  implicit none
  integer(c_int), intent(in) :: nt
  real(c_double), intent(in) :: h(nt)
  real(c_double), intent(inout) :: gxx(nt), gxy(nt), gyx(nt), gyy(nt)
  call finish_impl(nt, h, gxx, gxy, gyx, gyy)
end subroutine velocity_gradient_from_sums

subroutine add_viscous_acceleration(nt, nu, h, lu, lv, ax, ay)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernel_sums, only: add_impl => add_viscous_acceleration
  implicit none
  integer(c_int), intent(in) :: nt
  real(c_double), intent(in) :: nu, h(nt), lu(nt), lv(nt)
  real(c_double), intent(inout) :: ax(nt), ay(nt)
  call add_impl(nt, nu, h, lu, lv, ax, ay)
end subroutine add_viscous_acceleration

! The point sums search the cells of build_cells directly.
subroutine fluid_mean_depth(i0, i1, n, nfluid, x, y, h, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                            cell_members, family, dims, hs, hbar)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernels, only: make_kernel
  use kernel_sums, only: fluid_mean_depth_impl => fluid_mean_depth
  implicit none
  integer(c_int), intent(in) :: i0, i1, n, nfluid, ncx, ncy, family, dims
  real(c_double), intent(in) :: x(n), y(n), h(nfluid), xs(n), ys(n), xmin, ymin, cs, hs
  integer(c_int), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
  real(c_double), intent(inout) :: hbar(i1 - i0 + 1)
  call fluid_mean_depth_impl(i0, i1, n, nfluid, x, y, h, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                             cell_members, make_kernel(family, dims, hs), hbar)
end subroutine fluid_mean_depth

subroutine depth_at_points(np, px, py, n, vol, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, cell_members, &
                           family, dims, hs, hp)
  ! Kernel-sum depth at arbitrary points (grids for error norms and deposit maps).
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernels, only: make_kernel
  use kernel_sums, only: depth_at_points_impl => depth_at_points
  implicit none
  integer(c_int), intent(in) :: np, n, ncx, ncy, family, dims
  real(c_double), intent(in) :: px(np), py(np), vol(n), xs(n), ys(n), xmin, ymin, cs, hs
  integer(c_int), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
  real(c_double), intent(inout) :: hp(np)
  call depth_at_points_impl(np, px, py, n, vol, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, cell_members, &
                            make_kernel(family, dims, hs), hp)
end subroutine depth_at_points

subroutine hold_at_basin_edge(n, x, x_start, y, u, s_end, half_width, held)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use basin_edge, only: hold_impl => hold_at_basin_edge
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(inout) :: x(n), u(n)
  real(c_double), intent(in) :: x_start(n), y(n), s_end, half_width
  integer(c_int), intent(out) :: held
  call hold_impl(n, x, x_start, y, u, s_end, half_width, held)
end subroutine hold_at_basin_edge

subroutine bed_slope(n, s, m, s0, ds, theta_tab, sin_t, cos_t)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use bed_profile, only: bed_slope_impl => bed_slope
  implicit none
  integer(c_int), intent(in) :: n, m
  real(c_double), intent(in) :: s(n), s0, ds, theta_tab(m)
  real(c_double), intent(inout) :: sin_t(n), cos_t(n)
  call bed_slope_impl(n, s, m, s0, ds, theta_tab, sin_t, cos_t)
end subroutine bed_slope

subroutine bed_curvature(n, s, m, s0, ds, kappa_tab, kappa)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use bed_profile, only: bed_curvature_impl => bed_curvature
  implicit none
  integer(c_int), intent(in) :: n, m
  real(c_double), intent(in) :: s(n), s0, ds, kappa_tab(m)
  real(c_double), intent(inout) :: kappa(n)
  call bed_curvature_impl(n, s, m, s0, ds, kappa_tab, kappa)
end subroutine bed_curvature

subroutine zone_value(n, s, nz, edges, values, f)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use bed_profile, only: zone_value_impl => zone_value
  implicit none
  integer(c_int), intent(in) :: n, nz
  real(c_double), intent(in) :: s(n), edges(max(nz - 1, 1)), values(nz)
  real(c_double), intent(inout) :: f(n)
  call zone_value_impl(n, s, nz, edges, values, f)
end subroutine zone_value

subroutine set_gravity(n, g, sin_t, ax, ay)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: set_gravity_impl => set_gravity
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: g, sin_t(n)
  real(c_double), intent(inout) :: ax(n), ay(n)
  call set_gravity_impl(n, g, sin_t, ax, ay)
end subroutine set_gravity

subroutine bed_normal_gravity(n, g, cos_t, gn)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: bed_normal_gravity_impl => bed_normal_gravity
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: g, cos_t(n)
  real(c_double), intent(inout) :: gn(n)
  call bed_normal_gravity_impl(n, g, cos_t, gn)
end subroutine bed_normal_gravity

subroutine add_centripetal(n, u, kappa, gn)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: add_centripetal_impl => add_centripetal
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: u(n), kappa(n)
  real(c_double), intent(inout) :: gn(n)
  call add_centripetal_impl(n, u, kappa, gn)
end subroutine add_centripetal

subroutine add_hydrostatic_pressure(n, gn, dhdx, dhdy, ax, ay)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: add_hydrostatic_pressure_impl => add_hydrostatic_pressure
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: gn(n), dhdx(n), dhdy(n)
  real(c_double), intent(inout) :: ax(n), ay(n)
  call add_hydrostatic_pressure_impl(n, gn, dhdx, dhdy, ax, ay)
end subroutine add_hydrostatic_pressure

subroutine add_earth_pressure(n, gn, kx, ky, ex, ey, dhdx, dhdy, ax, ay)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: add_earth_pressure_impl => add_earth_pressure
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: gn(n), kx(n), ky(n), ex(n), ey(n), dhdx(n), dhdy(n)
  real(c_double), intent(inout) :: ax(n), ay(n)
  call add_earth_pressure_impl(n, gn, kx, ky, ex, ey, dhdx, dhdy, ax, ay)
end subroutine add_earth_pressure

subroutine predict_velocity(n, dt, ax, ay, u, v)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: predict_velocity_impl => predict_velocity
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, ax(n), ay(n)
  real(c_double), intent(inout) :: u(n), v(n)
  call predict_velocity_impl(n, dt, ax, ay, u, v)
end subroutine predict_velocity

subroutine advance_positions(n, dt, u_old, v_old, u, v, x, y)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: advance_positions_impl => advance_positions
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, u_old(n), v_old(n), u(n), v(n)
  real(c_double), intent(inout) :: x(n), y(n)
  call advance_positions_impl(n, dt, u_old, v_old, u, v, x, y)
end subroutine advance_positions

subroutine drift_positions(n, dt, u, v, x, y)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: drift_positions_impl => drift_positions
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, u(n), v(n)
  real(c_double), intent(inout) :: x(n), y(n)
  call drift_positions_impl(n, dt, u, v, x, y)
end subroutine drift_positions

subroutine voellmy_friction(n, dt, g, inv_xi, gn, h, tan_phi, u, v)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use voellmy, only: voellmy_friction_impl => voellmy_friction
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, g, inv_xi, gn(n), h(n), tan_phi(n)
  real(c_double), intent(inout) :: u(n), v(n)
  call voellmy_friction_impl(n, dt, g, inv_xi, gn, h, tan_phi, u, v)
end subroutine voellmy_friction

subroutine voellmy_friction_printed(n, dt, g, inv_xi, gn, h, tan_phi, u, v)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use voellmy, only: voellmy_friction_printed_impl => voellmy_friction_printed
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, g, inv_xi, gn(n), h(n), tan_phi(n)
  real(c_double), intent(inout) :: u(n), v(n)
  call voellmy_friction_printed_impl(n, dt, g, inv_xi, gn, h, tan_phi, u, v)
end subroutine voellmy_friction_printed

subroutine earth_pressure_bounds(n, cos2_int, tan_b, kx, kx_act, kx_pass, ky_act, ky_pass)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use earth_pressure, only: kx_bounds, ky_bounds
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: cos2_int, tan_b(n), kx(n)
  real(c_double), intent(inout) :: kx_act(n), kx_pass(n), ky_act(n), ky_pass(n)
  call kx_bounds(cos2_int, tan_b, kx_act, kx_pass)
  call ky_bounds(kx, tan_b, ky_act, ky_pass)
end subroutine earth_pressure_bounds

subroutine motion_direction(n, u, v, ex, ey)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use earth_pressure, only: motion_direction_impl => motion_direction
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: u(n), v(n)
  real(c_double), intent(inout) :: ex(n), ey(n)
  call motion_direction_impl(n, u, v, ex, ey)
end subroutine motion_direction

subroutine earth_pressure_update(n, dt, stiffness, cos2_int, tan_b, ex, ey, dudx, dudy, dvdx, dvdy, &
                                 kx, ky)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use earth_pressure, only: earth_pressure_update_impl => earth_pressure_update
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, stiffness, cos2_int, tan_b(n), ex(n), ey(n)
  real(c_double), intent(in) :: dudx(n), dudy(n), dvdx(n), dvdy(n)
  real(c_double), intent(inout) :: kx(n), ky(n)
  call earth_pressure_update_impl(n, dt, stiffness, cos2_int, tan_b, ex, ey, dudx, dudy, dvdx, dvdy, &
                                  kx, ky)
end subroutine earth_pressure_update

subroutine effective_earth_pressure_update(n, dt, stiffness, cos2_int, tan_b, r_u, ex, ey, dudx, dudy, dvdx, &
                                           dvdy, kx, ky)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use earth_pressure, only: effective_update_impl => effective_earth_pressure_update
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, stiffness, cos2_int, tan_b(n), r_u(n), ex(n), ey(n)
  real(c_double), intent(in) :: dudx(n), dudy(n), dvdx(n), dvdy(n)
  real(c_double), intent(inout) :: kx(n), ky(n)
  call effective_update_impl(n, dt, stiffness, cos2_int, tan_b, r_u, ex, ey, dudx, dudy, dvdx, dvdy, kx, ky)
end subroutine effective_earth_pressure_update

subroutine effective_earth_pressure_bounds(n, cos2_int, tan_b, r_u, kx, kx_act, kx_pass, ky_act, ky_pass)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use earth_pressure, only: effective_kx_bounds, effective_ky_bounds
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: cos2_int, tan_b(n), r_u(n), kx(n)
  real(c_double), intent(inout) :: kx_act(n), kx_pass(n), ky_act(n), ky_pass(n)
  call effective_kx_bounds(cos2_int, tan_b, r_u, kx_act, kx_pass)
  call effective_ky_bounds(kx, tan_b, r_u, ky_act, ky_pass)
end subroutine effective_earth_pressure_bounds

subroutine relax_pore_pressure(n, dt, diffusivity, r_hydro, h, r_u)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use pore_pressure, only: relax_pore_pressure_impl => relax_pore_pressure
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: dt, diffusivity, r_hydro, h(n)
  real(c_double), intent(inout) :: r_u(n)
  call relax_pore_pressure_impl(n, dt, diffusivity, r_hydro, h, r_u)
end subroutine relax_pore_pressure

subroutine wave_speed(n, kx, ky, gn, h, c)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use timestep, only: wave_speed_impl => wave_speed
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: kx(n), ky(n), gn(n), h(n)
  real(c_double), intent(inout) :: c(n)
  call wave_speed_impl(n, kx, ky, gn, h, c)
end subroutine wave_speed

subroutine max_signal_speed(n, u, v, kx, ky, gn, h, c)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use timestep, only: max_signal_speed_impl => max_signal_speed
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: u(n), v(n), kx(n), ky(n), gn(n), h(n)
  real(c_double), intent(out) :: c
  c = max_signal_speed_impl(n, u, v, kx, ky, gn, h)
end subroutine max_signal_speed

subroutine max_speed(n, u, v, c)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use timestep, only: max_speed_impl => max_speed
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: u(n), v(n)
  real(c_double), intent(out) :: c
  c = max_speed_impl(n, u, v)
end subroutine max_speed

subroutine line_loads(n, s, y, u, vol, family, dims, hs, nlines, lines, ny, y0, dy, period, s_periodic, &
                      rho, alpha, h, un, q)
  ! Kernel-interpolated depth, velocity toward the barrier and line load at ny sample points
  ! across each barrier line (barrier_impact).
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernels, only: make_kernel
  use barrier_impact, only: line_loads_impl => line_loads
  implicit none
  integer(c_int), intent(in) :: n, family, dims, nlines, ny
  real(c_double), intent(in) :: s(n), y(n), u(n), vol(n), hs, lines(nlines), y0, dy, period, s_periodic, rho, alpha
  real(c_double), intent(inout) :: h(ny, nlines), un(ny, nlines), q(ny, nlines)
  call line_loads_impl(n, s, y, u, vol, make_kernel(family, dims, hs), nlines, lines, ny, y0, dy, period, &
                       s_periodic, rho, alpha, h, un, q)
end subroutine line_loads

subroutine count_nonfinite(n, a, bad)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use timestep, only: count_nonfinite_impl => count_nonfinite
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: a(n)
  integer(c_int), intent(out) :: bad
  bad = count_nonfinite_impl(n, a)
end subroutine count_nonfinite

subroutine mean_plan_spacing(n, vol, h, a)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use timestep, only: mean_plan_spacing_impl => mean_plan_spacing
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: vol(n), h(n)
  real(c_double), intent(out) :: a
  a = mean_plan_spacing_impl(n, vol, h)
end subroutine mean_plan_spacing

subroutine kernel_values(nr, r, family, dims, hs, w, grad_factor, lap)
  ! W(r), (dW/dr)/r and lap W at distances r, for tests and plots.
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernels, only: kernel_t, make_kernel, depth_weight, gradient_factor, laplacian_weight
  implicit none
  integer(c_int), intent(in) :: nr, family, dims
  real(c_double), intent(in) :: r(nr), hs
  real(c_double), intent(inout) :: w(nr), grad_factor(nr), lap(nr)
  type(kernel_t) :: kern
  kern = make_kernel(family, dims, hs)
  w = depth_weight(kern, r)
  grad_factor = gradient_factor(kern, r)
  lap = laplacian_weight(kern, r)
end subroutine kernel_values

subroutine periodic_sources(n, x, y, s_end, y_lo, y_hi, margin, cap, src, image, ncopy)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use periodic, only: periodic_sources_impl => periodic_sources
  implicit none
  integer(c_int), intent(in) :: n, cap
  real(c_double), intent(in) :: x(n), y(n), s_end, y_lo, y_hi, margin
  integer(c_int), intent(inout) :: src(cap), image(cap)
  integer(c_int), intent(out) :: ncopy
  call periodic_sources_impl(n, x, y, s_end, y_lo, y_hi, margin, cap, src, image, ncopy)
end subroutine periodic_sources

subroutine fill_periodic_copies(n, ncopy, src, image, width, x, y, vol, u, v)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use periodic, only: fill_periodic_copies_impl => fill_periodic_copies
  implicit none
  integer(c_int), intent(in) :: n, ncopy, src(ncopy), image(ncopy)
  real(c_double), intent(in) :: width
  real(c_double), intent(inout) :: x(n + ncopy), y(n + ncopy), vol(n + ncopy), u(n + ncopy), v(n + ncopy)
  call fill_periodic_copies_impl(n, ncopy, src, image, width, x, y, vol, u, v)
end subroutine fill_periodic_copies

subroutine periodic_wrap(n, x, x_start, y, s_end, y_lo, y_hi, nwrapped)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use periodic, only: periodic_wrap_impl => periodic_wrap
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: x(n), x_start(n), s_end, y_lo, y_hi
  real(c_double), intent(inout) :: y(n)
  integer(c_int), intent(out) :: nwrapped
  call periodic_wrap_impl(n, x, x_start, y, s_end, y_lo, y_hi, nwrapped)
end subroutine periodic_wrap

subroutine fold_peak_fields(n, x, y, vol, u, v, family, dims, hs, nl, lengths, s0, ds, y0, dy, ns, ny, i0, i1, &
                            j0, j1, bed, nb, pad, nbi, nbj, blocks, min_depth, c, h_max, speed_max, load_max)
  ! Running maxima of depth, speed and line load on a grid (peak-field maps); cells are
  ! one-based here, i0..i1 and j0..j1 inclusive.
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernels, only: make_kernel
  use grid_sums, only: fold_impl => fold_peak_fields
  implicit none
  integer(c_int), intent(in) :: n, family, dims, nl, ns, ny, i0, i1, j0, j1, nb, pad, nbi, nbj
  real(c_double), intent(in) :: x(n), y(n), vol(n), u(n), v(n), hs, lengths(nl), s0, ds, y0, dy, min_depth, c
  integer(c_int), intent(in) :: bed(ns, ny), blocks(nbi, nbj)
  real(c_double), intent(inout) :: h_max(ns, ny), speed_max(ns, ny), load_max(ns, ny)
  call fold_impl(n, x, y, vol, u, v, make_kernel(family, dims, hs), nl, lengths, s0, ds, y0, dy, ns, ny, i0, i1, &
                 j0, j1, bed, nb, pad, nbi, nbj, blocks, min_depth, c, h_max, speed_max, load_max)
end subroutine fold_peak_fields

! One smoothing length per particle (adaptive_smoothing): the lengths by Newton on each
! particle's own depth sum over the chords of its support in the cells (nsub columns a cell,
! ncol = nsub ncx ncy + 1 entries of column_start).
subroutine particle_lengths(nt, n, ncol, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, column_start, vol, &
                            family, dims, b, l_cap, tol, max_iter, l, h, omega, status)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use adaptive_smoothing, only: make_shape, lengths_impl => particle_lengths
  implicit none
  integer(c_int), intent(in) :: nt, n, ncol, ncx, ncy, nsub, family, dims, max_iter
  real(c_double), intent(in) :: xs(n), ys(n), xmin, ymin, cs, vol(n), b, l_cap, tol
  integer(c_int), intent(in) :: cell_members(n), column_start(ncol)
  real(c_double), intent(inout) :: l(n), h(nt), omega(nt)
  integer(c_int), intent(inout) :: status(nt)
  call lengths_impl(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, column_start, vol, &
                    make_shape(family, dims), b, l_cap, tol, max_iter, l, h, omega, status)
end subroutine particle_lengths

! The reach of each cell for the per-particle pair sweeps (adaptive_smoothing::cell_reach),
! and strips as high as the sweeps need for it.
subroutine reach_and_strips(n, ncell, nfirst, sup, cell_members, cs, ncx, ncy, cell_start, reach, nstrip, &
                            strip_first)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use adaptive_smoothing, only: reach_impl => reach_and_strips
  implicit none
  integer(c_int), intent(in) :: n, ncell, nfirst, ncx, ncy, cell_members(n), cell_start(ncell + 1)
  real(c_double), intent(in) :: sup(n), cs
  real(c_double), intent(inout) :: reach(ncell)
  integer(c_int), intent(out) :: nstrip
  integer(c_int), intent(inout) :: strip_first(nfirst)
  call reach_impl(n, sup, cell_members, cs, ncx, ncy, cell_start, reach, nstrip, strip_first)
end subroutine reach_and_strips

subroutine adaptive_neighbour_list(n, nt, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, &
                                   sup, cap, nstart, nbr, counts, needed, ntot)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use adaptive_smoothing, only: list_impl => adaptive_neighbour_list
  implicit none
  integer(c_int), intent(in) :: n, nt, ncx, ncy, cap
  real(c_double), intent(in) :: xs(n), ys(n), cs, sup(n)
  integer(c_int), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
  integer(c_int), intent(inout) :: nstart(n + 1), counts(n), nbr(cap)
  integer(c_int), intent(out) :: needed, ntot
  call list_impl(n, nt, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, &
                 sup, cap, nstart, nbr, counts, needed, ntot)
end subroutine adaptive_neighbour_list

! The per-particle pair sums over the cells (adaptive_smoothing), each from the cells of the
! last binning, their reach (cell_reach) and strips at least the largest reach high.
subroutine adaptive_pair_sums(nt, n, ncol, ncell, nstrip, nts, ntl, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, &
                              nsub, column_start, reach, u, v, vol, l, omega, family, dims, strip_first, &
                              with_velocity, with_viscous, dhdx, dhdy, gxx, gxy, gyx, gyy, lu, lv)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use adaptive_smoothing, only: make_shape, sums_impl => adaptive_pair_sums
  implicit none
  integer(c_int), intent(in) :: nt, n, ncol, ncell, nstrip, nts, ntl, ncx, ncy, nsub, family, dims
  integer(c_int), intent(in) :: with_velocity, with_viscous
  real(c_double), intent(in) :: xs(n), ys(n), xmin, ymin, cs, reach(ncell), u(n), v(n), vol(n), l(n), omega(n)
  integer(c_int), intent(in) :: cell_members(n), column_start(ncol), strip_first(nstrip + 1)
  real(c_double), intent(inout) :: dhdx(nt), dhdy(nt)
  real(c_double), intent(inout) :: gxx(nts), gxy(nts), gyx(nts), gyy(nts), lu(ntl), lv(ntl)
  call sums_impl(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, column_start, reach, u, v, vol, l, &
                 omega, make_shape(family, dims), nstrip, strip_first, with_velocity /= 0, with_viscous /= 0, &
                 nts, ntl, dhdx, dhdy, gxx, gxy, gyx, gyy, lu, lv)
end subroutine adaptive_pair_sums

subroutine adaptive_pressure_sums(nt, nown, n, ncol, ncell, nstrip, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, &
                                  nsub, column_start, reach, vol, l, omega, pxx, pxy, pyy, family, dims, strip_first, &
                                  ax, ay)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use adaptive_smoothing, only: make_shape, pressure_impl => adaptive_pressure_sums
  implicit none
  integer(c_int), intent(in) :: nt, nown, n, ncol, ncell, nstrip, ncx, ncy, nsub, family, dims
  real(c_double), intent(in) :: xs(n), ys(n), xmin, ymin, cs, reach(ncell), vol(n), l(n), omega(n)
  real(c_double), intent(in) :: pxx(n), pxy(n), pyy(n)
  integer(c_int), intent(in) :: cell_members(n), column_start(ncol), strip_first(nstrip + 1)
  real(c_double), intent(inout) :: ax(nt), ay(nt)
  call pressure_impl(nt, nown, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, column_start, reach, vol, &
                     l, omega, pxx, pxy, pyy, make_shape(family, dims), nstrip, strip_first, ax, ay)
end subroutine adaptive_pressure_sums

subroutine adaptive_artificial_viscosity(nt, n, ncol, ncell, nstrip, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, &
                                         nsub, column_start, reach, u, v, vol, l, h, c, alpha, eps, family, dims, &
                                         strip_first, ax, ay)
  ! Monaghan-type artificial viscosity with per-particle lengths, pair-symmetric (l_ij and
  ! the kernels' mean; adaptive_smoothing::adaptive_artificial_viscosity), added to ax, ay.
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use adaptive_smoothing, only: make_shape, av_impl => adaptive_artificial_viscosity
  implicit none
  integer(c_int), intent(in) :: nt, n, ncol, ncell, nstrip, ncx, ncy, nsub, family, dims
  real(c_double), intent(in) :: xs(n), ys(n), xmin, ymin, cs, reach(ncell), u(n), v(n), vol(n), l(n), h(n), c(n)
  real(c_double), intent(in) :: alpha, eps
  integer(c_int), intent(in) :: cell_members(n), column_start(ncol), strip_first(nstrip + 1)
  real(c_double), intent(inout) :: ax(nt), ay(nt)
  call av_impl(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, column_start, reach, u, v, vol, l, h, &
               c, alpha, eps, make_shape(family, dims), nstrip, strip_first, ax, ay)
end subroutine adaptive_artificial_viscosity

subroutine earth_pressure_tensor(n, gn, kx, ky, ex, ey, pxx, pxy, pyy)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use momentum, only: tensor_impl => earth_pressure_tensor
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: gn(n), kx(n), ky(n), ex(n), ey(n)
  real(c_double), intent(inout) :: pxx(n), pxy(n), pyy(n)
  call tensor_impl(n, gn, kx, ky, ex, ey, pxx, pxy, pyy)
end subroutine earth_pressure_tensor

subroutine adaptive_point_sums(np, px, py, jmax, n, nv, vals, l, xs, ys, xmin, ymin, cs, ncx, ncy, &
                               cell_start, cell_members, family, dims, sup_max, wsum, out)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use adaptive_smoothing, only: make_shape, points_impl => adaptive_point_sums
  implicit none
  integer(c_int), intent(in) :: np, jmax, n, nv, ncx, ncy, family, dims
  real(c_double), intent(in) :: px(np), py(np), vals(n, nv), l(n), xs(n), ys(n), xmin, ymin, cs, sup_max
  integer(c_int), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
  real(c_double), intent(inout) :: wsum(np), out(np, nv)
  call points_impl(np, px, py, jmax, n, nv, vals, l, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                   cell_members, make_shape(family, dims), sup_max, wsum, out)
end subroutine adaptive_point_sums

subroutine min_crossing_time(n, l, u, v, kx, ky, gn, h, tmin)
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use timestep, only: crossing_impl => min_crossing_time
  implicit none
  integer(c_int), intent(in) :: n
  real(c_double), intent(in) :: l(n), u(n), v(n), kx(n), ky(n), gn(n), h(n)
  real(c_double), intent(out) :: tmin
  tmin = crossing_impl(n, l, u, v, kx, ky, gn, h)
end subroutine min_crossing_time

subroutine add_artificial_viscosity(nt, n, ncol, nstrip, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, &
                                    column_start, u, v, vol, h, c, family, dims, hs, strip_first, alpha, eps, &
                                    ax, ay, status)
  ! Monaghan-type artificial viscosity of the approaching pairs, added to ax, ay of the nt
  ! targets, straight from the cells as pair_sums (kernel_sums::artificial_viscosity_sums).
  use, intrinsic :: iso_c_binding, only: c_int, c_double
  use kernels, only: make_kernel
  use kernel_sums, only: av_impl => artificial_viscosity_sums
  use binning, only: columns_per_cell
  implicit none
  integer(c_int), intent(in) :: nt, n, ncol, nstrip, ncx, ncy, family, dims
  real(c_double), intent(in) :: xs(n), ys(n), xmin, ymin, cs, u(n), v(n), vol(n), h(n), c(n), hs, alpha, eps
  integer(c_int), intent(in) :: cell_members(n), column_start(ncol), strip_first(nstrip + 1)
  real(c_double), intent(inout) :: ax(nt), ay(nt)
  integer(c_int), intent(out) :: status
  status = -3
  if (ncol /= columns_per_cell * ncx * ncy + 1) return
  call av_impl(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, column_start, u, v, vol, h, c, &
               make_kernel(family, dims, hs), nstrip, strip_first, alpha, eps, ax, ay, status)
end subroutine add_artificial_viscosity
