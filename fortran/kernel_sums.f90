!> Kernel sums.  The sums the step needs run in one sweep (pair_sums) straight over the
!> cells of `binning` (the particles after i in cell order within the support: the owned
!> half of its searched block): each pair is evaluated once and added to both particles
!> (W and lap W are symmetric, grad_j W_ji = -grad_i W_ij), which on one thread takes 0.65
!> of the time of evaluating every pair from both sides (benchmarks/bench_symmetry.py).
!>
!> Only the first nt particles (the targets) receive sums; the others (ghosts, periodic
!> copies) contribute as neighbours only (their own sums are computed and dropped).  The
!> particles are visited strip by strip (binning::build_strips), the strips in two
!> colours, even then odd: strips of one colour touch disjoint particles, and every
!> particle receives its contributions in an order fixed by the strips alone, so the sums
!> do not depend on the number of OpenMP threads.
!>
!> Sums at arbitrary points (depth maps, the ghost walls' mean fluid depth) search the
!> cells directly (point_weight_sums).
module kernel_sums
  use dasph_kinds, only: dp, ip, lp
  use parallel_thresholds, only: min_pair_targets, min_pair_work, min_pointwise
  use kernels, only: kernel_t, KERNEL_GAUSSIAN
  use binning, only: stencil_ranges, max_ranges, cells_per_support, columns_per_cell
  implicit none
  private
  public :: pair_sums, artificial_viscosity_sums, velocity_gradient_from_sums, add_viscous_acceleration
  public :: fluid_mean_depth, depth_at_points
  ! the cell sweeps' layout and helpers, shared with adaptive_smoothing's sweeps
  public :: reserve, lanes, pad, far, chord_margin

  ! Work arrays of pair_sums in cell order, kept between calls so that a step does not
  ! allocate (and fault in) fresh pages: positions, volumes and velocities (padded by a
  ! vector), and the sums.  f2py calls hold the interpreter lock, so no two calls overlap.
  real(dp), allocatable, save :: xc(:), yc(:), vc(:), uc(:), wc(:), hc(:), gxc(:), gyc(:)
  real(dp), allocatable, save :: sxxc(:), sxyc(:), syxc(:), syyc(:), luc(:), lvc(:)
  ! and for the artificial viscosity's sweep: depths, wave speeds and the accelerations
  real(dp), allocatable, save :: dc(:), cc(:), axc(:), ayc(:)
  ! each particle's place in the work arrays
  integer(ip), allocatable, save :: placed(:)

  ! Reals per step of the candidate loop: one 256-bit vector (AVX2).  8 lanes, as on the
  ! AVX-512 machine of the previous rounds, took 14.6 against 12.4 ms at 1e5 in 2-D on
  ! this AVX2 one (rows of about 11 candidates padded to 16 lanes, in two vectors).
  integer, parameter :: lanes = 4
  ! Each strip is followed by `pad` padding entries in the work arrays, so that the lanes
  ! of a row's last vector that lie past the row (read and written back unchanged: they
  ! weigh zero) stay within the strip and its padding, which no thread of the same
  ! colour writes: the stores need no mask (AVX2 has no cheap masked store, and gcc
  ! left the loop scalar for the conditional ones).
  integer, parameter :: pad = lanes - 1
  ! padding positions: far from every particle (their squares stay finite), zero volume
  real(dp), parameter :: far = 1.0e150_dp
  ! widening of the sweeps' chords and reaches (cells), far more than the rounding of the
  ! positions in cells, so that a row clipped to a support's disc never leaves out a pair
  ! within the support (the candidates beyond it weigh zero)
  real(dp), parameter :: chord_margin = 1.0e-6_dp

contains

  ! private copies of the kernel functions and the lanes' sum, inlined into the pair loops
  include "kernel_eval.inc"
  include "lane_sum.inc"

  !> Every pair sum of a step in one sweep, each pair evaluated once:
  !>   depth            h_i = sum_j V_j W(r_ij), self included (m)
  !>   depth gradient   grad h_i = sum_j V_j grad_i W_spiky(r_ij)
  !> and, where asked for (with_velocity, with_viscous; otherwise the arrays may have
  !> length 1 and are not touched), the raw sums that velocity_gradient_from_sums and
  !> add_viscous_acceleration finish by dividing by h_i:
  !>   S_ab = sum_j V_j (U_j - U_i)_a d_b W_ij   (gxx, gxy, gyx, gyy: a, b = x, y)
  !>   L_a  = sum_j V_j (U_j - U_i)_a lap W_ij   (lu, lv)
  !> A pair's terms for j follow from i's: grad_j W_ji = -grad_i W_ij, so j gets
  !> -V_i grad_i W_ij in the gradient, V_i (U_j - U_i) grad_i W_ij in S (both signs flip)
  !> and -V_i (U_j - U_i) lap W_ij in L.
  !> The sums come straight from the cells, with no neighbour list: every particle t, in
  !> cell order, takes the candidates after it in the rows of its searched block (the
  !> owned half of binning::stencil_ranges' block, each row clipped to the columns
  !> (binning::build_cells, an eighth of a cell) the support's disc around t reaches in it),
  !> each pair once, added to both.  Copies of the positions, volumes and
  !> velocities in cell order make each row a contiguous range, so the candidate loop
  !> runs as SIMD lanes with plain loads and stores (measured against the sweep over
  !> owned-pair lists it replaced, whose gathers and scatters cost as much as the
  !> arithmetic: search + sums 18.4 -> 9-10 ms at 1e5 in 2-D); candidates beyond the
  !> support weigh exactly zero.  status = -2 when the cells are smaller than
  !> support / cells_per_support (the block would not fit the ranges), else 0.
  subroutine pair_sums(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, column_start, &
                       u, v, vol, kern, nstrip, strip_first, with_velocity, with_viscous, nts, ntl, &
                       h, dhdx, dhdy, gxx, gxy, gyx, gyy, lu, lv, status)
    integer(ip), intent(in) :: nt, n, ncx, ncy, nstrip, nts, ntl
    real(dp), intent(in) :: xs(n), ys(n), xmin, ymin, cs, u(n), v(n), vol(n)
    integer(ip), intent(in) :: cell_members(n), column_start(columns_per_cell * ncx * ncy + 1)
    integer(ip), intent(in) :: strip_first(nstrip + 1)
    type(kernel_t), intent(in) :: kern
    logical, intent(in) :: with_velocity, with_viscous
    real(dp), intent(out) :: h(nt), dhdx(nt), dhdy(nt)
    real(dp), intent(inout) :: gxx(nts), gxy(nts), gyx(nts), gyy(nts), lu(ntl), lv(ntl)
    integer(ip), intent(out) :: status
    integer(ip) :: i, p
    real(dp) :: none(1), sw, sg, sl

    call sweep_cells(n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, column_start, u, v, vol, kern, &
                     nstrip, strip_first, with_velocity, with_viscous, .false., 1, none, none, 0.0_dp, 0.0_dp, &
                     status)
    if (status /= 0 .or. n == 0) return
    sw = kernel_scales(kern, 1)
    sg = kernel_scales(kern, 2)
    sl = kernel_scales(kern, 3)
    !$omp parallel do schedule(static) if(nt >= min_pointwise) private(p)
    do i = 1, nt
      p = placed(i)
      h(i) = sw * hc(p)
      dhdx(i) = sg * gxc(p)
      dhdy(i) = sg * gyc(p)
      if (with_velocity) then
        gxx(i) = sg * sxxc(p); gxy(i) = sg * sxyc(p); gyx(i) = sg * syxc(p); gyy(i) = sg * syyc(p)
      end if
      if (with_viscous) then
        lu(i) = sl * luc(p); lv(i) = sl * lvc(p)
      end if
    end do
    !$omp end parallel do
  end subroutine pair_sums

  !> Adds the Monaghan-type artificial viscosity (m/s^2) of every approaching pair to ax, ay
  !> of the first nt particles, in a sweep over the cells as pair_sums' (each pair once):
  !>   a_i += -sum_j V_j Pi_ij grad_i W_ij,
  !>   Pi_ij = -alpha cbar_ij mu_ij / hbar_ij   where v_ij . r_ij < 0 (approaching), else 0,
  !>   mu_ij = l (v_ij . r_ij) / (r_ij^2 + eps l^2),
  !> v_ij = U_i - U_j, r_ij = x_i - x_j, cbar and hbar the means of the pair's wave speeds
  !> (wave, m/s) and depths (depth, m), grad W the pressure term's gradient kernel.  Pi_ij is
  !> symmetric and grad_j W_ji = -grad_i W_ij: the pair forces cancel, momentum is
  !> conserved.  Ghosts (at rest) and periodic copies act as neighbours only.  status as
  !> for pair_sums.  (docs/physics.md, Shock capturing; the lists it was summed over
  !> before cost a search every step.)
  subroutine artificial_viscosity_sums(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, &
                                       column_start, u, v, vol, depth, wave, kern, nstrip, strip_first, alpha, &
                                       eps, ax, ay, status)
    integer(ip), intent(in) :: nt, n, ncx, ncy, nstrip
    real(dp), intent(in) :: xs(n), ys(n), xmin, ymin, cs, u(n), v(n), vol(n), depth(n), wave(n), alpha, eps
    integer(ip), intent(in) :: cell_members(n), column_start(columns_per_cell * ncx * ncy + 1)
    integer(ip), intent(in) :: strip_first(nstrip + 1)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip), intent(out) :: status
    integer(ip) :: i
    real(dp) :: sg

    call sweep_cells(n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, column_start, u, v, vol, kern, &
                     nstrip, strip_first, .false., .false., .true., n, depth, wave, alpha, eps, status)
    if (status /= 0 .or. n == 0) return
    sg = kernel_scales(kern, 2)
    !$omp parallel do schedule(static) if(nt >= min_pointwise)
    do i = 1, nt
      ax(i) = ax(i) + sg * axc(placed(i))
      ay(i) = ay(i) + sg * ayc(placed(i))
    end do
    !$omp end parallel do
  end subroutine artificial_viscosity_sums

  !> The constant the sweep leaves out of its kernels (which = 1: the depth's, 2: the
  !> gradient's, 3: the Laplacian's), multiplied into its sums once: the polynomial
  !> family's cw, cg, cl (one product less per pair each), 1 for the Gaussian, whose scalar
  !> sweep evaluates the whole kernels.
  pure function kernel_scales(kern, which) result(c)
    type(kernel_t), intent(in) :: kern
    integer, intent(in) :: which
    real(dp) :: c

    c = 1.0_dp
    if (kern%family == KERNEL_GAUSSIAN) return
    select case (which)
    case (1)
      c = kern%cw
    case (2)
      c = kern%cg
    case default
      c = kern%cl
    end select
  end function kernel_scales

  !> The sweep of pair_sums (the depth, its gradient and the velocity and viscous sums
  !> asked for) or, with shock, of artificial_viscosity_sums (the depths and wave speeds of
  !> nd = n particles given), its results left in the work arrays in cell order.
  subroutine sweep_cells(n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, column_start, u, v, vol, &
                         kern, nstrip, strip_first, with_velocity, with_viscous, shock, nd, depth, wave, alpha, &
                         eps, status)
    integer(ip), intent(in) :: n, ncx, ncy, nstrip, nd
    real(dp), intent(in) :: xs(n), ys(n), xmin, ymin, cs, u(n), v(n), vol(n), depth(nd), wave(nd), alpha, eps
    integer(ip), intent(in) :: cell_members(n), column_start(columns_per_cell * ncx * ncy + 1)
    integer(ip), intent(in) :: strip_first(nstrip + 1)
    type(kernel_t), intent(in) :: kern
    logical, intent(in) :: with_velocity, with_viscous, shock
    integer(ip), intent(out) :: status
    integer(ip) :: i, k, b, s, p, m, reach
    integer(lp) :: work
    real(dp) :: w0, q, inv_cs, radius, band, soft
    logical :: moving
    ! The half-width (cells) of the support's disc around a particle in row d above its
    ! own, by the particle's height in its cell row in disc_bins bins: the disc's width
    ! at the bin's top, widened by chord_margin; -1 where the row lies beyond.
    ! The corners of the 7 x 7 cells lie beyond the support: 12.8 -> 10.4 vectors of
    ! candidates per particle at 1e5 in 2-D, B = 4.
    integer, parameter :: disc_bins = 64
    real(dp) :: disc_half(0:cells_per_support, 0:disc_bins - 1)
    integer :: d

    status = 0
    if (n == 0) return
    reach = ceiling(kern%support / cs)
    if (reach > cells_per_support) then
      status = -2
      return
    end if
    moving = with_velocity .or. with_viscous .or. shock
    soft = eps * kern%hs * kern%hs  ! the artificial viscosity's softening of mu at r -> 0
    ! the support in cells, and the binning's scale from metres to cells
    inv_cs = 1.0_dp / cs
    radius = kern%support * inv_cs
    do i = 0, disc_bins - 1
      do d = 0, cells_per_support
        band = max(d - real(i + 1, dp) / disc_bins - chord_margin, 0.0_dp)
        disc_half(d, i) = merge(sqrt(max(radius * radius - band * band, 0.0_dp)) + chord_margin, -1.0_dp, &
                                band < radius)
      end do
    end do
    m = n + nstrip * pad
    if (allocated(placed)) then
      if (size(placed) < n) deallocate(placed)
    end if
    if (.not. allocated(placed)) allocate(placed(n + n / 4))
    call reserve(xc, m, 0); call reserve(yc, m, 1); call reserve(vc, m, 2)
    if (shock) then
      call reserve(dc, m, 14); call reserve(cc, m, 15); call reserve(axc, m, 16); call reserve(ayc, m, 17)
    else
      call reserve(hc, m, 3); call reserve(gxc, m, 4); call reserve(gyc, m, 5)
    end if
    if (moving) then
      call reserve(uc, m, 6); call reserve(wc, m, 7)
    end if
    if (with_velocity) then
      call reserve(sxxc, m, 8); call reserve(sxyc, m, 9); call reserve(syxc, m, 10); call reserve(syyc, m, 11)
    end if
    if (with_viscous) then
      call reserve(luc, m, 12); call reserve(lvc, m, 13)
    end if
    w0 = depth_weight(kern, 0.0_dp) / kernel_scales(kern, 1)  ! the self term, scaled as the sweep's
    ! strip s's particles at k + (s - 1) pad, its padding after them
    !$omp parallel do schedule(static) if(n >= min_pointwise) private(k, b, p)
    do s = 1, nstrip
      do k = strip_first(s), strip_first(s + 1) - 1
        b = cell_members(k)
        p = k + (s - 1) * pad
        placed(b) = p
        xc(p) = xs(k)
        yc(p) = ys(k)
        vc(p) = vol(b)
        if (moving) then
          uc(p) = u(b)
          wc(p) = v(b)
        end if
        if (shock) then
          dc(p) = depth(b)
          cc(p) = wave(b)
        else
          hc(p) = vol(b) * w0
        end if
      end do
      do p = strip_first(s + 1) + (s - 1) * pad, strip_first(s + 1) + s * pad - 1
        xc(p) = far
        yc(p) = far
        vc(p) = 0.0_dp
        if (moving) then
          uc(p) = 0.0_dp
          wc(p) = 0.0_dp
        end if
        if (shock) then
          dc(p) = 0.0_dp
          cc(p) = 0.0_dp
        else
          hc(p) = 0.0_dp
        end if
      end do
      p = strip_first(s) + (s - 1) * pad
      k = strip_first(s + 1) + s * pad - 1
      if (shock) then
        axc(p:k) = 0.0_dp
        ayc(p:k) = 0.0_dp
      else
        gxc(p:k) = 0.0_dp
        gyc(p:k) = 0.0_dp
      end if
      if (with_velocity) then
        sxxc(p:k) = 0.0_dp; sxyc(p:k) = 0.0_dp; syxc(p:k) = 0.0_dp; syyc(p:k) = 0.0_dp
      end if
      if (with_viscous) then
        luc(p:k) = 0.0_dp; lvc(p:k) = 0.0_dp
      end if
    end do
    !$omp end parallel do
    ! owned pairs, roughly (particles times the mean number of particles in half a
    ! support, from the mean occupancy of the cells), for the thread threshold
    q = kern%support / cs
    work = int(real(n, dp) * n / (real(ncx, dp) * ncy) * merge(acos(-1.0_dp) * q * q / 2, q, ncy > 1), lp)
    if (kern%family == KERNEL_GAUSSIAN) then
      call cell_sweep_gaussian(with_velocity, with_viscous, shock)
    else if (shock) then
      call cell_sweep_shock()
    else if (with_velocity .and. with_viscous) then
      call cell_sweep_velocity_viscous()
    else if (with_velocity) then
      call cell_sweep_velocity()
    else if (with_viscous) then
      call cell_sweep_viscous()
    else
      call cell_sweep_depth()
    end if

  contains

    subroutine cell_sweep_depth()
      logical, parameter :: polynomial = .true., velocity = .false., viscous = .false., shock = .false.
      include "cell_sweep.inc"
    end subroutine cell_sweep_depth

    subroutine cell_sweep_velocity()
      logical, parameter :: polynomial = .true., velocity = .true., viscous = .false., shock = .false.
      include "cell_sweep.inc"
    end subroutine cell_sweep_velocity

    subroutine cell_sweep_viscous()
      logical, parameter :: polynomial = .true., velocity = .false., viscous = .true., shock = .false.
      include "cell_sweep.inc"
    end subroutine cell_sweep_viscous

    subroutine cell_sweep_velocity_viscous()
      logical, parameter :: polynomial = .true., velocity = .true., viscous = .true., shock = .false.
      include "cell_sweep.inc"
    end subroutine cell_sweep_velocity_viscous

    ! the artificial viscosity's sweep (the depths known): its pair term only
    subroutine cell_sweep_shock()
      logical, parameter :: polynomial = .true., velocity = .false., viscous = .false., shock = .true.
      include "cell_sweep.inc"
    end subroutine cell_sweep_shock

    ! the Gaussian's exp does not vectorise: one scalar sweep, its sums chosen at run time
    subroutine cell_sweep_gaussian(velocity, viscous, shock)
      logical, intent(in) :: velocity, viscous, shock
      logical, parameter :: polynomial = .false.
      include "cell_sweep.inc"
    end subroutine cell_sweep_gaussian

  end subroutine sweep_cells

  !> Grows a work array of the cell sweeps (sweep_cells here, adaptive_smoothing's) to at least
  !> m entries (its contents are not kept),
  !> indices from 1 - place stagger: the arrays' entries k lie at different offsets
  !> within a 4 KiB page (place = 0, 1, ... for the arrays in turn).  Allocated alike,
  !> they all began at the same offset, so that every load of a candidate's sums after
  !> the store of the same candidate's previous sum matched it in the address bits the
  !> CPU compares first (4K aliasing) and waited for it.
  subroutine reserve(a, m, place)
    real(dp), allocatable, intent(inout) :: a(:)
    integer(ip), intent(in) :: m
    integer, intent(in) :: place
    ! reals: 224 bytes, 18 places within 4096 bytes (kernel_sums' sweeps use 0-17); the
    ! per-particle sweeps' places 18 and 19 wrap to 4032 and 160 bytes, apart from every
    ! array a sweep stores to (24 reals, 21 places a page, measured no different)
    integer, parameter :: stagger = 28

    if (allocated(a)) then
      if (ubound(a, 1) >= m) return
      deallocate(a)
    end if
    allocate(a(1 - place * stagger:m + m / 4))
  end subroutine reserve


  !> Velocity gradient G_ab = dU_a/dx_b = S_ab / h_i (1/s), in place (0 where h_i = 0).
  subroutine velocity_gradient_from_sums(nt, h, gxx, gxy, gyx, gyy)
    integer(ip), intent(in) :: nt
    real(dp), intent(in) :: h(nt)
    real(dp), intent(inout) :: gxx(nt), gxy(nt), gyx(nt), gyy(nt)
    integer(ip) :: i
    real(dp) :: c

    !$omp parallel do schedule(static) if(nt >= min_pointwise) private(c)
    do i = 1, nt
      c = merge(1.0_dp / max(h(i), tiny(1.0_dp)), 0.0_dp, h(i) > 0.0_dp)
      gxx(i) = gxx(i) * c; gxy(i) = gxy(i) * c
      gyx(i) = gyx(i) * c; gyy(i) = gyy(i) * c
    end do
    !$omp end parallel do
  end subroutine velocity_gradient_from_sums

  !> Adds the Newtonian viscous acceleration nu L_a / h_i (m/s^2; nothing where h_i = 0).
  subroutine add_viscous_acceleration(nt, nu, h, lu, lv, ax, ay)
    integer(ip), intent(in) :: nt
    real(dp), intent(in) :: nu, h(nt), lu(nt), lv(nt)
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(nt >= min_pointwise)
    do i = 1, nt
      if (h(i) > 0.0_dp) then
        ax(i) = ax(i) + nu * lu(i) / h(i)
        ay(i) = ay(i) + nu * lv(i) / h(i)
      end if
    end do
    !$omp end parallel do
  end subroutine add_viscous_acceleration

  !> sw = sum_j W(|p - x_j|) and swa = sum_j a_j W(|p - x_j|) over the particles j <= jmax
  !> within the support of the point (px, py), found through the cells.
  pure subroutine point_weight_sums(px, py, jmax, n, a, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                                    cell_members, kern, sw, swa)
    real(dp), intent(in) :: px, py, xmin, ymin, cs
    integer(ip), intent(in) :: jmax, n, ncx, ncy
    real(dp), intent(in) :: a(*), xs(n), ys(n)
    integer(ip), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: sw, swa
    integer(ip) :: k, j, r, nr, ka(max_ranges), kb(max_ranges)
    real(dp) :: dx, dy, w, inv_cs, fx, fy

    sw = 0.0_dp
    swa = 0.0_dp
    inv_cs = 1.0_dp / cs
    ! points far outside the grid: no cell (and no integer overflow)
    fx = (px - xmin) * inv_cs
    fy = (py - ymin) * inv_cs
    if (fx < -4.0_dp .or. fy < -4.0_dp .or. fx > ncx + 4.0_dp .or. fy > ncy + 4.0_dp) return
    call stencil_ranges(int(floor(fx)), int(floor(fy)), ceiling(kern%support * inv_cs), ncx, ncy, &
                        cell_start, nr, ka, kb)
    do r = 1, nr
      do k = ka(r), kb(r)
        j = cell_members(k)
        if (j > jmax) cycle
        dx = px - xs(k)
        dy = py - ys(k)
        w = depth_weight(kern, sqrt(dx * dx + dy * dy))
        sw = sw + w
        swa = swa + a(j) * w
      end do
    end do
  end subroutine point_weight_sums

  !> Kernel-weighted mean depth of the fluid neighbours (indices <= nfluid) of
  !> particles i0..i1: hbar_i = sum_j h_j W_ij / sum_j W_ij (eq. 36; 0 if none).
  subroutine fluid_mean_depth(i0, i1, n, nfluid, x, y, h, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                              cell_members, kern, hbar)
    integer(ip), intent(in) :: i0, i1, n, nfluid, ncx, ncy
    real(dp), intent(in) :: x(n), y(n), h(nfluid), xs(n), ys(n), xmin, ymin, cs
    integer(ip), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: hbar(i0:i1)
    integer(ip) :: i
    real(dp) :: sw, swh

    !$omp parallel do schedule(static) if(i1 - i0 + 1 >= min_pair_targets) private(sw, swh)
    do i = i0, i1
      call point_weight_sums(x(i), y(i), nfluid, n, h, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                             cell_members, kern, sw, swh)
      hbar(i) = merge(swh / max(sw, tiny(1.0_dp)), 0.0_dp, sw > 0.0_dp)
    end do
    !$omp end parallel do
  end subroutine fluid_mean_depth

  !> Depth sum_j V_j W(|p - x_j|) at arbitrary points (grids for error norms and deposit maps).
  subroutine depth_at_points(np, px, py, n, vol, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                             cell_members, kern, hp)
    integer(ip), intent(in) :: np, n, ncx, ncy
    real(dp), intent(in) :: px(np), py(np), vol(n), xs(n), ys(n), xmin, ymin, cs
    integer(ip), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: hp(np)
    integer(ip) :: p
    real(dp) :: sw

    !$omp parallel do schedule(static) if(np >= min_pair_targets) private(sw)
    do p = 1, np
      call point_weight_sums(px(p), py(p), n, n, vol, xs, ys, xmin, ymin, cs, ncx, ncy, cell_start, &
                             cell_members, kern, sw, hp(p))
    end do
    !$omp end parallel do
  end subroutine depth_at_points

end module kernel_sums
