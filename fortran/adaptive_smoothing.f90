!> One smoothing length per particle (numerics smoothing = 'particle', docs/physics.md).
!>
!> Length: l_i = B (V_i / h_i)^(1/D) with the particle's own depth sum
!> h_i = sum_j V_j W(r_ij, l_i) (a gather: every neighbour weighted with i's kernel).  With
!> s(q) = l^D W(r, l) (a function of q = r/l only) the condition is
!>   F(l) = G(l) - B^D V_i = 0,   G(l) = sum_j V_j s(r_ij / l),
!> and G grows with l (each s(r/l) does), so the root is unique where it exists; it is found
!> by Newton's method on F, safeguarded by bisection inside the bracket it keeps, to
!> |F| <= tol B^D V_i (then |l - B (V/h)^(1/D)| <= tol l / D), in at most max_iter iterations.
!> A particle so isolated that l would pass l_cap keeps l_cap (its depth is then below the
!> consistent one); status tells which.
!>
!> Grad-h correction: with h_i = G(l_i)/l_i^D and l_i a function of h_i, the derivative of
!> the depth along a displacement is dh_i = (1/Omega_i) sum_j V_j grad W(r_ij, l_i) . dx_ij with
!>   Omega_i = 1 + (l_i / (D h_i)) dh_i/dl_i = l_i G'(l_i) / (D G(l_i))
!> (1 for a uniform layer, where G grows as l^D).  The pressure term then follows from the
!> gradient of the internal energy 1/2 g sum_k V_k h_k:
!>   grad h_i -> 1/2 sum_j V_j [grad W(r_ij, l_i) / Omega_i + grad W(r_ij, l_j) / Omega_j],
!> antisymmetric in i, j, so the pressure forces V_i g_n grad h_i of a pair cancel (momentum is
!> conserved pairwise where g_n is uniform); the spiky gradient stands for grad W, as with one
!> length.  The velocity-gradient and viscous sums use the mean of the two kernels' gradients
!> and Laplacians (symmetric in i, j; no correction: they interpolate, they do not derive from
!> an energy).  A pair interacts when r < max(support_i, support_j).
!>
!> Earth pressure (a per-particle pressure tensor P_i = g_n,i (k_x e1 e1 + k_y e2 e2)_i) enters
!> the same way, each kernel's term with its own particle's P:
!>   a_i = -1/2 sum_j V_j [P_i grad W(r_ij, l_i) / Omega_i + P_j grad W(r_ij, l_j) / Omega_j],
!> the gradient of 1/2 sum_k V_k g_n,k k_k h_k for a frozen isotropic k (energy kept, pair forces
!> antisymmetric).  The plain P_i grad h_i gives j's kernel term i's coefficient: where a thin
!> particle with a long kernel (a front, active k) reaches a compressed one (passive k, 11 times
!> more), the push it exerts is multiplied by the wrong k, and the compression feeds itself.
!>
!> The sums come straight from the cells, as the global length's (kernel_sums): the cells of
!> a reference support, cut into columns; each length's depth sum G(l) over the chords of its
!> support disc in the cells' rows (whole vectors of candidates in cell order, no test per
!> candidate: the weights vanish beyond the support), gathered once within a margin of the
!> length tried and summed again at each Newton iterate; each pair of the pair sums once, by
!> whichever of the two comes first in cell order, which sweeps the candidates after it within
!> the reach of its cell (cell_reach: the largest support whose disc meets the cell, so no
!> pair r < max(sup_a, sup_b) is missed) and adds the pair to both, each candidate weighing
!> zero beyond both supports (each kernel's 1 - q clipped at 0).  Each particle's work is its
!> neighbour count, about the same everywhere since l_i adapts to the local spacing, and the
!> cells' reach is local: O(N).  No lists are kept (a Verlet skin of candidate lists cost 85
!> against these sweeps' 42 ms a step at 2-D 1e5, docs/performance.md).  Strips at least the
!> largest reach high (binning::strips_of_height, from cell_reach's rows) in two colours, as kernel_sums', never share a
!> particle: the sums do not depend on the thread count.
module adaptive_smoothing
  use dasph_kinds, only: dp, ip, lp
  use parallel_thresholds, only: min_pair_targets, min_pointwise
  use kernels, only: KERNEL_GAUSSIAN
  use kernel_sums, only: reserve, lanes, pad, far, chord_margin
  use binning, only: strips_of_height
  implicit none
  private
  public :: shape_t, make_shape, particle_lengths, adaptive_neighbour_list, adaptive_pair_sums, &
            adaptive_pressure_sums, adaptive_artificial_viscosity, adaptive_point_sums, reach_and_strips

  real(dp), parameter :: pi = acos(-1.0_dp)
  ! search radius of a length's gather over the length tried (1.25 -> 1.03: the Newton step
  ! 88 -> 68 ms at 2-D 1e5 with the lists of session 8, results bit-identical)
  real(dp), parameter :: search_margin = 1.03_dp

  ! Work arrays in cell order, kept between calls so that a step does not allocate (and
  ! fault in) fresh pages (f2py calls hold the interpreter lock, so no two calls overlap):
  ! the lengths' positions and volumes (padded by a vector at the end), and the pair
  ! sweeps' (place_cells: strip s's particles at k + (s - 1) pad) inputs and sums.
  real(dp), allocatable, save :: xg(:), yg(:), vg(:)
  real(dp), allocatable, save :: xc(:), yc(:), vc(:), ic(:), gc(:), oc(:), lc(:), uc(:), wc(:)
  real(dp), allocatable, save :: pxc(:), pyc(:), pzc(:), lnc(:), dc(:), cc(:)
  real(dp), allocatable, save :: gxc(:), gyc(:), sxxc(:), sxyc(:), syxc(:), syyc(:), luc(:), lvc(:)
  logical, allocatable, save :: ghc(:)
  integer(ip), allocatable, save :: placed(:)

  !> Dimensionless constants of a kernel family: W(r, l) = cw / l^D w(q), and so on.
  type :: shape_t
    integer :: family = 1
    integer :: dims = 1
    real(dp) :: cw = 0.0_dp, cg = 0.0_dp, cl = 0.0_dp
    real(dp) :: supf = 1.0_dp   !< support / l
  end type shape_t

contains

  ! a private copy, inlined into the sweeps
  include "lane_sum.inc"

  !> A support (m) as a radius in cells (inv_cs: cells a metre), widened far beyond the
  !> rounding of the positions in cells: the one radius from which the reaches, the strips'
  !> height, the sweeps' rows and every chord are taken, so that they agree.
  pure elemental real(dp) function radius_in_cells(sup, inv_cs)
    real(dp), intent(in) :: sup, inv_cs
    radius_in_cells = sup * inv_cs * (1.0_dp + 1.0e-9_dp) + chord_margin
  end function radius_in_cells


  pure function make_shape(family, dims) result(sh)
    integer, intent(in) :: family, dims
    type(shape_t) :: sh

    sh%family = family
    sh%dims = dims
    if (family == KERNEL_GAUSSIAN) then
      ! a = l/2, truncated at 3a and renormalised (as kernels::make_kernel); cw / a^D
      sh%supf = 1.5_dp
      if (dims == 1) then
        sh%cw = 1.0_dp / (sqrt(pi) * erf(3.0_dp))
      else
        sh%cw = 1.0_dp / (pi * (1.0_dp - exp(-9.0_dp)))
      end if
    else
      sh%supf = 1.0_dp
      if (dims == 1) then
        sh%cw = 35.0_dp / 32.0_dp; sh%cg = -6.0_dp; sh%cl = 12.0_dp
      else
        sh%cw = 4.0_dp / pi; sh%cg = -30.0_dp / pi; sh%cl = 40.0_dp / pi
      end if
    end if
  end function make_shape

  !> W(r, l) with il = 1/l.
  pure elemental function weight(sh, r, il) result(w)
    type(shape_t), intent(in) :: sh
    real(dp), intent(in) :: r, il
    real(dp) :: w, q, ia

    if (sh%family == KERNEL_GAUSSIAN) then
      ia = 2.0_dp * il
      w = merge(sh%cw * ia**sh%dims * exp(-(r * ia)**2), 0.0_dp, r * il < 1.5_dp)
    else
      q = min(r * il, 1.0_dp)
      w = sh%cw * il**sh%dims * (1.0_dp - q * q)**3
    end if
  end function weight

  !> (dW/dr)/r of the Gaussian, with il = 1/l (0 at r = 0; the polynomial kernels' terms
  !> are written inline in the sweep, adaptive_sweep.inc).
  pure elemental function gaussian_gradient(sh, r, il) result(f)
    type(shape_t), intent(in) :: sh
    real(dp), intent(in) :: r, il
    real(dp) :: f, ia

    ia = 2.0_dp * il
    f = merge(-2.0_dp * ia * ia * sh%cw * ia**sh%dims * exp(-(r * ia)**2), 0.0_dp, &
              r * il < 1.5_dp .and. r > 0.0_dp)
  end function gaussian_gradient

  !> Laplacian of the Gaussian, with il = 1/l (the viscous kernel's is inline in the sweep).
  pure elemental function gaussian_laplacian(sh, r, il) result(w)
    type(shape_t), intent(in) :: sh
    real(dp), intent(in) :: r, il
    real(dp) :: w, ia, r2a

    ia = 2.0_dp * il
    r2a = (r * ia)**2
    w = merge(sh%cw * ia**sh%dims * exp(-r2a) * ia * ia * (4.0_dp * r2a - 2.0_dp * sh%dims), 0.0_dp, &
              r * il < 1.5_dp)
  end function gaussian_laplacian

  !> Cell (ix, iy), from 0, of cell c.
  pure subroutine cell_xy(c, ncx, ix, iy)
    integer(ip), intent(in) :: c, ncx
    integer(ip), intent(out) :: ix, iy
    ix = mod(c - 1, ncx)
    iy = (c - 1) / ncx
  end subroutine cell_xy

  !> Owned-pair lists for per-particle supports sup(i) = supf l(i) (the pairs of the adaptive
  !> sums, for tests and diagnostics: the sums sweep the cells): particle a lists b when
  !> r < sup(a) and a owns the pair (sup(b) < sup(a), or equal and b later in cell order),
  !> pairs of two non-targets (index > nt) left out.  Lists in nbr(nstart(a) : nstart(a+1)-1),
  !> ascending in cell order; a counting pass, then the fill.  needed > cap: nbr too small
  !> (call again with a larger one); ntot = number of pairs, -1 on 32-bit overflow.
  subroutine adaptive_neighbour_list(n, nt, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, &
                                     sup, cap, nstart, nbr, counts, needed, ntot)
    integer(ip), intent(in) :: n, nt, ncx, ncy, cap
    real(dp), intent(in) :: xs(n), ys(n), cs, sup(n)
    integer(ip), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
    integer(ip), intent(inout) :: nstart(n + 1)
    integer(ip), intent(out) :: counts(n), needed, ntot
    integer(ip), intent(inout) :: nbr(cap)
    integer(ip) :: a, m
    integer(lp) :: total

    !$omp parallel do schedule(dynamic, 64) if(n >= min_pair_targets) private(m)
    do a = 1, n
      call owned(a, .false., m)
      counts(a) = m
    end do
    !$omp end parallel do
    nstart(1) = 1
    total = 1
    do a = 1, n
      total = total + counts(a)
      if (total > int(huge(1_ip), lp)) then
        ntot = -1
        needed = 0
        return
      end if
      nstart(a + 1) = int(total, ip)
    end do
    needed = nstart(n + 1) - 1
    ntot = needed
    if (needed > cap) return
    !$omp parallel do schedule(dynamic, 64) if(n >= min_pair_targets) private(m)
    do a = 1, n
      call owned(a, .true., m)
    end do
    !$omp end parallel do

  contains

    subroutine owned(a, fill, m)
      integer(ip), intent(in) :: a
      logical, intent(in) :: fill
      integer(ip), intent(out) :: m
      integer(ip) :: ix, iy, jx0, jx1, jy, reach, k, b, pa
      real(dp) :: px, py, dx, dy, d2, s2, sa

      m = 0
      sa = sup(a)
      s2 = sa * sa
      reach = ceiling(sa / cs)
      pa = place(a)
      px = xs(pa)
      py = ys(pa)
      call cell_xy(cell_of(a), ncx, ix, iy)
      jx0 = max(ix - reach, 0)
      jx1 = min(ix + reach, ncx - 1)
      do jy = max(iy - reach, 0), min(iy + reach, ncy - 1)
        do k = cell_start(jx0 + ncx * jy + 1), cell_start(jx1 + ncx * jy + 2) - 1
          if (k == pa) cycle
          ! the distance first: xs, ys run in cell order, sup(b) is a scattered read
          dx = px - xs(k)
          dy = py - ys(k)
          d2 = dx * dx + dy * dy
          if (d2 >= s2) cycle
          b = cell_members(k)
          if (a > nt .and. b > nt) cycle
          if (sup(b) > sa .or. (sup(b) == sa .and. k < pa)) cycle
          if (fill) nbr(nstart(a) + m) = b
          m = m + 1
        end do
      end do
    end subroutine owned

  end subroutine adaptive_neighbour_list

  !> Scatter sums at points p: wsum(p) = sum_j W(|p - x_j|, l_j) and
  !> out(p, c) = sum_j vals(j, c) W(|p - x_j|, l_j) over the particles j <= jmax, each
  !> weighted with its own kernel (each integrates to one, so sum_j V_j W integrates to
  !> the volume exactly).  The cells of build_cells; sup_max the largest support.
  subroutine adaptive_point_sums(np, px, py, jmax, n, nv, vals, l, xs, ys, xmin, ymin, cs, ncx, ncy, &
                                 cell_start, cell_members, sh, sup_max, wsum, out)
    integer(ip), intent(in) :: np, jmax, n, nv, ncx, ncy
    real(dp), intent(in) :: px(np), py(np), vals(n, nv), l(n), xs(n), ys(n), xmin, ymin, cs, sup_max
    integer(ip), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
    type(shape_t), intent(in) :: sh
    real(dp), intent(out) :: wsum(np), out(np, nv)
    integer(ip) :: p, ix, iy, jx0, jx1, jy, reach, k, j
    real(dp) :: fx, fy, dx, dy, w, sw, acc(nv)

    reach = ceiling(sup_max / cs)
    !$omp parallel do schedule(static) if(np >= min_pair_targets) &
    !$omp private(ix, iy, jx0, jx1, jy, k, j, fx, fy, dx, dy, w, sw, acc)
    do p = 1, np
      sw = 0.0_dp
      acc = 0.0_dp
      fx = (px(p) - xmin) / cs
      fy = (py(p) - ymin) / cs
      if (fx > -reach - 1.0_dp .and. fy > -reach - 1.0_dp .and. fx < ncx + reach + 1.0_dp &
          .and. fy < ncy + reach + 1.0_dp) then
        ix = int(floor(fx))
        iy = int(floor(fy))
        jx0 = max(ix - reach, 0)
        jx1 = min(ix + reach, ncx - 1)
        if (jx0 <= jx1) then
          do jy = max(iy - reach, 0), min(iy + reach, ncy - 1)
            do k = cell_start(jx0 + ncx * jy + 1), cell_start(jx1 + ncx * jy + 2) - 1
              j = cell_members(k)
              if (j > jmax) cycle
              dx = px(p) - xs(k)
              dy = py(p) - ys(k)
              w = weight(sh, sqrt(dx * dx + dy * dy), 1.0_dp / l(j))
              sw = sw + w
              acc = acc + vals(j, :) * w
            end do
          end do
        end if
      end if
      wsum(p) = sw
      out(p, :) = acc
    end do
    !$omp end parallel do
  end subroutine adaptive_point_sums

  !> The per-cell reach of the pair sweeps: reach(c) = the largest support of a particle whose
  !> support disc meets cell c (the particles of the cells of the last binning, supports sup
  !> by index).  A particle t's sweep over the candidates after it within reach(cell of t)
  !> then finds every pair r < max(sup_t, sup_b): if r < sup_b, b's disc holds t, so it
  !> meets t's cell and reach(cell of t) >= sup_b.  Each non-empty cell stamps the largest
  !> support of its members on the cells its disc meets (their nearest points within it).
  !> rows: the cell rows above its own that a particle's sweep reaches, the least height of
  !> the sweeps' strips (binning::strips_of_height).
  subroutine cell_reach(n, sup, cell_members, cs, ncx, ncy, cell_start, reach, rows)
    integer(ip), intent(in) :: n, ncx, ncy, cell_members(n), cell_start(ncx * ncy + 1)
    real(dp), intent(in) :: sup(n), cs
    real(dp), intent(out) :: reach(ncx * ncy)
    integer(ip), intent(out) :: rows
    real(dp), allocatable :: top(:)
    integer(ip) :: c, ix, iy, jy, jx0, jx1, k, m
    real(dp) :: rad, band, half

    allocate(top(ncx * ncy))
    !$omp parallel do schedule(static) if(n >= min_pointwise) private(k)
    do c = 1, ncx * ncy
      top(c) = 0.0_dp
      do k = cell_start(c), cell_start(c + 1) - 1
        top(c) = max(top(c), sup(cell_members(k)))
      end do
      reach(c) = 0.0_dp
    end do
    !$omp end parallel do
    ! serial: stamps of neighbouring cells overlap (a few cells a particle)
    do c = 1, ncx * ncy
      if (top(c) <= 0.0_dp) cycle
      call cell_xy(c, ncx, ix, iy)
      ! in cells; a cell's points lie within one cell of its corner
      rad = radius_in_cells(top(c), 1.0_dp / cs)
      m = ceiling(rad) + 1
      do jy = max(iy - m, 0), min(iy + m, ncy - 1)
        band = max(real(abs(jy - iy) - 1, dp), 0.0_dp)
        if (band >= rad) cycle
        half = sqrt(rad * rad - band * band)
        jx0 = max(ix - 1 - int(half), 0)
        jx1 = min(ix + 1 + int(half), ncx - 1)
        reach(jx0 + ncx * jy + 1:jx1 + ncx * jy + 1) = max(reach(jx0 + ncx * jy + 1:jx1 + ncx * jy + 1), top(c))
      end do
    end do
    ! the sweep of a particle in row iy takes the rows iy .. iy + ceiling(rad) (adaptive_sweep.inc)
    rows = ceiling(radius_in_cells(max(maxval(reach), 0.0_dp), 1.0_dp / cs))
  end subroutine cell_reach

  !> cell_reach's reach with strips that hold it (binning::strips_of_height): the cells of
  !> the last binning, strip_first as binning::build_strips fills it.
  subroutine reach_and_strips(n, sup, cell_members, cs, ncx, ncy, cell_start, reach, nstrip, strip_first)
    integer(ip), intent(in) :: n, ncx, ncy, cell_members(n), cell_start(ncx * ncy + 1)
    real(dp), intent(in) :: sup(n), cs
    real(dp), intent(out) :: reach(ncx * ncy)
    integer(ip), intent(out) :: nstrip, strip_first(*)
    integer(ip) :: rows

    call cell_reach(n, sup, cell_members, cs, ncx, ncy, cell_start, reach, rows)
    call strips_of_height(rows, ncx, ncy, cell_start, nstrip, strip_first)
  end subroutine reach_and_strips

  !> Lengths, depths and Omega of the targets 1..nt (see the module's comment).  Each particle
  !> gathers the candidates on the chords of its support disc (within search_margin of the
  !> length tried) in the rows of cells of the last binning (nsub columns a cell,
  !> column_start: binning::build_cells; positions xs, ys in cell order) as whole vectors in
  !> cell order: the weights vanish beyond the support, so the chords need no test per
  !> candidate; each Newton iterate sums over that buffer, a longer root gathers again; no
  !> list is kept between calls.  l holds a guess on entry (last step's length); status(i) =
  !> iterations taken, -1 if l_cap was reached, -2 if max_iter passed without convergence.
  subroutine particle_lengths(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, column_start, vol, &
                              sh, B, l_cap, tol, max_iter, l, h, omega, status)
    integer(ip), intent(in) :: nt, n, ncx, ncy, nsub, max_iter
    real(dp), intent(in) :: xs(n), ys(n), xmin, ymin, cs, vol(n), B, l_cap, tol
    integer(ip), intent(in) :: cell_members(n), column_start(nsub * ncx * ncy + 1)
    type(shape_t), intent(in) :: sh
    real(dp), intent(inout) :: l(n)
    real(dp), intent(out) :: h(nt), omega(nt)
    integer(ip), intent(out) :: status(nt)
    integer(ip) :: k, i, it, st, m
    real(dp) :: target, li, ls, lo, hi, g, dg, ln, f, inv_cs
    real(dp), allocatable :: r2(:), vb(:)

    call reserve(xg, n + lanes, 0); call reserve(yg, n + lanes, 1); call reserve(vg, n + lanes, 2)
    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do k = 1, n
      xg(k) = xs(k)
      yg(k) = ys(k)
      vg(k) = vol(cell_members(k))
    end do
    !$omp end parallel do
    xg(n + 1:n + lanes) = far
    yg(n + 1:n + lanes) = far
    vg(n + 1:n + lanes) = 0.0_dp
    inv_cs = 1.0_dp / cs
    !$omp parallel if(nt >= min_pair_targets) private(r2, vb, i, it, st, m, target, li, ls, lo, hi, g, dg, ln, f)
    allocate(r2(256), vb(256))
    !$omp do schedule(dynamic, 64)
    do k = 1, n
      i = cell_members(k)
      if (i > nt) cycle
      target = B**sh%dims * vol(i)
      li = min(max(l(i), 1.0e-12_dp * l_cap), l_cap)
      ! gather within a margin of the guess: from one step to the next a length changes by
      ! well under the margin (the step moves neighbours by at most C_cfl l), and a longer
      ! root gathers again below; a wider margin only adds candidates of zero weight
      ls = min(search_margin * li, l_cap)
      call chord_gather(k, ls, r2, vb, m)
      lo = 0.0_dp
      hi = -1.0_dp
      st = -2
      do it = 1, max_iter
        call evaluate(li, m, r2, vb, g, dg)
        f = g - target
        if (abs(f) <= tol * target) then
          st = it
          exit
        end if
        if (f < 0.0_dp) then
          if (li >= l_cap) then
            st = -1
            exit
          end if
          lo = li
        else
          hi = li
        end if
        ln = merge(li - f / dg, 2.0_dp * li, dg > 0.0_dp)
        if (ln <= lo .or. (hi > 0.0_dp .and. ln >= hi)) then
          ln = merge(0.5_dp * (lo + hi), 2.0_dp * li, hi > 0.0_dp)
        end if
        ln = min(ln, l_cap)
        if (ln > ls) then  ! the gather must reach the new support
          ls = min(max(search_margin * ln, 1.5_dp * ls), l_cap)
          call chord_gather(k, ls, r2, vb, m)
        end if
        li = ln
      end do
      if (st == -2) call evaluate(li, m, r2, vb, g, dg)  ! the depth and Omega of the length kept
      l(i) = li
      h(i) = g / li**sh%dims
      omega(i) = merge(li * dg / (sh%dims * g), 1.0_dp, g > 0.0_dp)
      status(i) = st
    end do
    !$omp end do
    deallocate(r2, vb)
    !$omp end parallel

  contains

    !> The squared distances r2 and volumes vb of the candidates of the particle at place k
    !> within supf ls: the chords of that disc in the rows of cells, whole vectors of
    !> candidates in cell order (the lanes past a row, and the padding after the last
    !> particle, with zero volume), m of them, a multiple of lanes; the buffers grow as needed
    !> (arguments: the parallel region's private copies are not host-associated).
    subroutine chord_gather(k, ls, r2, vb, m)
      integer(ip), intent(in) :: k
      real(dp), intent(in) :: ls
      real(dp), allocatable, intent(inout) :: r2(:), vb(:)
      integer(ip), intent(out) :: m
      real(dp) :: xa, ya, fx, fy, rad, band, half, dx, dy
      integer(ip) :: ix, iy, jy, jx0, jx1, mr, shift, nr, r
      integer(ip) :: c0(2 * ceiling(sh%supf * ls * inv_cs) + 3), c1(2 * ceiling(sh%supf * ls * inv_cs) + 3)
      integer(lp) :: k0, k1, kend, j, p

      xa = xg(k)
      ya = yg(k)
      fx = (xa - xmin) * inv_cs
      fy = (ya - ymin) * inv_cs
      ix = min(max(int(fx), 0), ncx - 1)
      iy = min(max(int(fy), 0), ncy - 1)
      rad = radius_in_cells(sh%supf * ls, inv_cs)
      mr = ceiling(rad)
      ! added before truncating to an integer, so that int() rounds down (fx - half > -mr - 1)
      shift = nsub * (mr + 2)
      ! the rows' column ranges first, then their ends in cell order: the loads of
      ! column_start (a cache miss each, often) then overlap instead of waiting in turn
      nr = 0
      do jy = max(iy - mr, 0), min(iy + mr, ncy - 1)
        ! the distance (cells) from the particle to the row's nearest edge, and its chord
        band = max(real(jy, dp) - fy, fy - real(jy + 1, dp), 0.0_dp)
        if (band >= rad) cycle
        half = sqrt(rad * rad - band * band) + chord_margin
        jx0 = max(int((fx - half) * nsub + shift) - shift, 0)
        jx1 = min(int((fx + half) * nsub + shift) - shift, nsub * ncx - 1)
        if (jx0 > jx1) cycle
        nr = nr + 1
        c0(nr) = jx0 + nsub * ncx * jy + 1
        c1(nr) = jx1 + nsub * ncx * jy + 2
      end do
      m = 0
      do r = 1, nr
        c0(r) = column_start(c0(r))
        c1(r) = column_start(c1(r)) - 1
        m = m + max(c1(r) - c0(r) + lanes, 0)
      end do
      if (m > size(r2)) call grow(r2, vb, m)
      m = 0
      do r = 1, nr
        k1 = c0(r)
        kend = c1(r)
        do k0 = k1, kend, lanes
          !$omp simd private(p, dx, dy)
          do j = 1, lanes
            p = k0 + j - 1
            dx = xa - xg(p)
            dy = ya - yg(p)
            r2(m + j) = dx * dx + dy * dy
            vb(m + j) = merge(vg(p), 0.0_dp, p <= kend)
          end do
          m = m + lanes
        end do
      end do
    end subroutine chord_gather

    !> G(l) = sum_j V_j s(r_j / l) and dG/dl over the m gathered candidates, from
    !> s(q) = l^D W(r, l), a function of q^2 = r2 / l^2 alone (no square root per
    !> candidate): G = sum V s, dG/dl = -sum V (ds/dq) q / l.
    subroutine evaluate(lx, m, r2, vb, gx, dgx)
      real(dp), intent(in) :: lx, r2(*), vb(*)
      integer(ip), intent(in) :: m
      real(dp), intent(out) :: gx, dgx

      if (sh%family == KERNEL_GAUSSIAN) then
        call gaussian_sums(1.0_dp / (lx * lx), m, r2, vb, gx, dgx)
        gx = sh%cw * 2.0_dp**sh%dims * gx
        dgx = 8.0_dp * sh%cw * 2.0_dp**sh%dims / lx * dgx
      else
        call poly6_sums(1.0_dp / (lx * lx), m, r2, vb, gx, dgx)
        gx = sh%cw * gx
        dgx = 6.0_dp * sh%cw / lx * dgx
      end if
    end subroutine evaluate

  end subroutine particle_lengths

  !> sum V t^3 and sum V q^2 t^2 with t = 1 - min(q^2, 1), q^2 = r2 il2 (poly6: s = cw t^3,
  !> q ds/dq = -6 cw q^2 t^2), one partial sum per lane (on their own, without the
  !> Gaussian's calls of exp, which kept the partial sums out of registers).
  pure subroutine poly6_sums(il2, m, r2, vb, ga, da)
    real(dp), intent(in) :: il2, r2(*), vb(*)
    integer(ip), intent(in) :: m
    real(dp), intent(out) :: ga, da
    real(dp) :: q2, t
    integer(ip) :: k

    ga = 0.0_dp
    da = 0.0_dp
    !$omp simd reduction(+:ga, da) private(q2, t)
    do k = 1, m
      q2 = min(r2(k) * il2, 1.0_dp)
      t = 1.0_dp - q2
      ga = ga + vb(k) * (t * t * t)
      da = da + vb(k) * (q2 * t * t)
    end do
  end subroutine poly6_sums

  !> sum V e and sum V q^2 e with e = exp(-4 q^2) within q < 1.5 (the Gaussian: s = cw 2^D e,
  !> q ds/dq = -8 q^2 s).
  pure subroutine gaussian_sums(il2, m, r2, vb, ga, da)
    real(dp), intent(in) :: il2, r2(*), vb(*)
    integer(ip), intent(in) :: m
    real(dp), intent(out) :: ga, da
    real(dp) :: q2, t
    integer(ip) :: k

    ga = 0.0_dp
    da = 0.0_dp
    do k = 1, m
      q2 = r2(k) * il2
      t = merge(vb(k) * exp(-4.0_dp * min(q2, 2.25_dp)), 0.0_dp, q2 < 2.25_dp)
      ga = ga + t
      da = da + t * min(q2, 2.25_dp)  ! the padding's q2 may overflow: 0 * Inf would be NaN
    end do
  end subroutine gaussian_sums

  !> The buffers grown to hold at least m entries, their first ones kept.
  pure subroutine grow(r2, vb, m)
    real(dp), allocatable, intent(inout) :: r2(:), vb(:)
    integer(ip), intent(in) :: m
    real(dp), allocatable :: t(:)

    allocate(t(2 * m))
    t(1:size(r2)) = r2
    call move_alloc(t, r2)
    allocate(t(2 * m))
    t(1:size(vb)) = vb
    call move_alloc(t, vb)
  end subroutine grow


  !> Copies of the set binned last into the sweep's work arrays, in cell order, strip s's
  !> particles at k + (s - 1) pad and its padding after them (far away, zero volume, no
  !> kernel): positions, volumes, 1/l, the gradient factor fg = cg l^-(D+1) and 1/Omega,
  !> where asked the Laplacian's factor, the velocities, and the sums zeroed.
  subroutine place_cells(n, xs, ys, cell_members, vol, l, omega, u, v, sh, nstrip, strip_first, &
                         with_laplacian, moving, with_velocity, with_omega)
    integer(ip), intent(in) :: n, nstrip, cell_members(n), strip_first(nstrip + 1)
    real(dp), intent(in) :: xs(n), ys(n), vol(n), l(n), omega(*), u(*), v(*)
    type(shape_t), intent(in) :: sh
    logical, intent(in) :: with_laplacian, moving, with_velocity
    logical, intent(in), optional :: with_omega  ! omega given (default): the artificial viscosity has none
    integer(ip) :: s, k, b, p, m, e
    real(dp) :: il
    logical :: grad_h

    grad_h = .true.
    if (present(with_omega)) grad_h = with_omega

    m = n + nstrip * pad
    if (allocated(placed)) then
      if (size(placed) < n) deallocate(placed)
    end if
    if (.not. allocated(placed)) allocate(placed(n + n / 4))
    call reserve(xc, m, 0); call reserve(yc, m, 1); call reserve(vc, m, 2); call reserve(ic, m, 3)
    call reserve(gc, m, 4); call reserve(oc, m, 5); call reserve(gxc, m, 6); call reserve(gyc, m, 7)
    if (with_laplacian) then
      call reserve(lc, m, 8); call reserve(luc, m, 9); call reserve(lvc, m, 10)
    end if
    if (moving) then
      call reserve(uc, m, 11); call reserve(wc, m, 12)
    end if
    if (with_velocity) then
      call reserve(sxxc, m, 13); call reserve(sxyc, m, 14); call reserve(syxc, m, 15); call reserve(syyc, m, 16)
    end if
    !$omp parallel do schedule(static) if(n >= min_pointwise) private(k, b, p, e, il)
    do s = 1, nstrip
      do k = strip_first(s), strip_first(s + 1) - 1
        b = cell_members(k)
        p = k + (s - 1) * pad
        placed(b) = p
        il = 1.0_dp / l(b)
        xc(p) = xs(k); yc(p) = ys(k); vc(p) = vol(b); ic(p) = il
        gc(p) = sh%cg * il**(sh%dims + 1)
        if (grad_h) oc(p) = 1.0_dp / omega(b)
        if (with_laplacian) lc(p) = sh%cl * il**(sh%dims + 2)
        if (moving) then
          uc(p) = u(b); wc(p) = v(b)
        end if
      end do
      do p = strip_first(s + 1) + (s - 1) * pad, strip_first(s + 1) + s * pad - 1
        xc(p) = far; yc(p) = far; vc(p) = 0.0_dp; ic(p) = 1.0_dp; gc(p) = 0.0_dp; oc(p) = 0.0_dp
        if (with_laplacian) lc(p) = 0.0_dp
        if (moving) then
          uc(p) = 0.0_dp; wc(p) = 0.0_dp
        end if
      end do
      p = strip_first(s) + (s - 1) * pad
      e = strip_first(s + 1) + s * pad - 1
      gxc(p:e) = 0.0_dp; gyc(p:e) = 0.0_dp
      if (with_laplacian) then
        luc(p:e) = 0.0_dp; lvc(p:e) = 0.0_dp
      end if
      if (with_velocity) then
        sxxc(p:e) = 0.0_dp; sxyc(p:e) = 0.0_dp; syxc(p:e) = 0.0_dp; syyc(p:e) = 0.0_dp
      end if
    end do
    !$omp end parallel do
  end subroutine place_cells

  !> Per-particle fields of one term in the work arrays (place_cells' layout, zero in the
  !> padding).
  subroutine place_field(n, nstrip, strip_first, cell_members, f, fc, slot)
    integer(ip), intent(in) :: n, nstrip, strip_first(nstrip + 1), cell_members(n), slot
    real(dp), intent(in) :: f(n)
    real(dp), allocatable, intent(inout) :: fc(:)
    integer(ip) :: s, k, p

    call reserve(fc, n + nstrip * pad, slot)
    !$omp parallel do schedule(static) if(n >= min_pointwise) private(k, p)
    do s = 1, nstrip
      do k = strip_first(s), strip_first(s + 1) - 1
        fc(k + (s - 1) * pad) = f(cell_members(k))
      end do
      do p = strip_first(s + 1) + (s - 1) * pad, strip_first(s + 1) + s * pad - 1
        fc(p) = 0.0_dp
      end do
    end do
    !$omp end parallel do
  end subroutine place_field

  !> The depth gradient with the grad-h correction, and where asked for the raw
  !> velocity-gradient and viscous sums (as kernel_sums::pair_sums, the kernels averaged over
  !> the pair's two lengths), for the targets 1..nt; the depths come from particle_lengths.
  !> The set binned last (cells of nsub columns; reach: cell_reach), every particle's l and
  !> Omega; strips at least the largest reach high (reach_and_strips).
  subroutine adaptive_pair_sums(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, column_start, &
                                reach, u, v, vol, l, omega, sh, nstrip, strip_first, with_velocity, with_viscous, &
                                nts, ntl, dhdx, dhdy, gxx, gxy, gyx, gyy, lu, lv)
    integer(ip), intent(in) :: nt, n, ncx, ncy, nsub, nstrip, nts, ntl
    integer(ip), intent(in) :: cell_members(n), column_start(nsub * ncx * ncy + 1), strip_first(nstrip + 1)
    real(dp), intent(in) :: xs(n), ys(n), xmin, ymin, cs, reach(ncx * ncy), u(n), v(n), vol(n), l(n), omega(n)
    type(shape_t), intent(in) :: sh
    logical, intent(in) :: with_velocity, with_viscous
    real(dp), intent(out) :: dhdx(nt), dhdy(nt)
    real(dp), intent(inout) :: gxx(nts), gxy(nts), gyx(nts), gyy(nts), lu(ntl), lv(ntl)
    integer(ip) :: i, p, rows
    real(dp) :: inv_cs, beyond2

    if (n == 0) return
    call place_cells(n, xs, ys, cell_members, vol, l, omega, u, v, sh, nstrip, strip_first, with_viscous, &
                     with_velocity .or. with_viscous, with_velocity)
    call sweep_setup(cs, reach, ncx, ncy, inv_cs, beyond2, rows)
    if (sh%family == KERNEL_GAUSSIAN) then
      call sweep_gaussian(with_velocity, with_viscous)
    else if (with_velocity .and. with_viscous) then
      call sweep_velocity_viscous()
    else if (with_velocity) then
      call sweep_velocity()
    else if (with_viscous) then
      call sweep_viscous()
    else
      call sweep_gradient()
    end if
    !$omp parallel do schedule(static) if(nt >= min_pointwise) private(p)
    do i = 1, nt
      p = placed(i)
      dhdx(i) = gxc(p)
      dhdy(i) = gyc(p)
      if (with_velocity) then
        gxx(i) = sxxc(p); gxy(i) = sxyc(p); gyx(i) = syxc(p); gyy(i) = syyc(p)
      end if
      if (with_viscous) then
        lu(i) = luc(p); lv(i) = lvc(p)
      end if
    end do
    !$omp end parallel do

  contains

    subroutine sweep_gradient()
      logical, parameter :: polynomial = .true., velocity = .false., viscous = .false.
      logical, parameter :: pressure = .false., shock = .false.
      real(dp), parameter :: alpha = 0.0_dp, eps = 0.0_dp
      include "adaptive_sweep.inc"
    end subroutine sweep_gradient

    subroutine sweep_velocity()
      logical, parameter :: polynomial = .true., velocity = .true., viscous = .false.
      logical, parameter :: pressure = .false., shock = .false.
      real(dp), parameter :: alpha = 0.0_dp, eps = 0.0_dp
      include "adaptive_sweep.inc"
    end subroutine sweep_velocity

    subroutine sweep_viscous()
      logical, parameter :: polynomial = .true., velocity = .false., viscous = .true.
      logical, parameter :: pressure = .false., shock = .false.
      real(dp), parameter :: alpha = 0.0_dp, eps = 0.0_dp
      include "adaptive_sweep.inc"
    end subroutine sweep_viscous

    subroutine sweep_velocity_viscous()
      logical, parameter :: polynomial = .true., velocity = .true., viscous = .true.
      logical, parameter :: pressure = .false., shock = .false.
      real(dp), parameter :: alpha = 0.0_dp, eps = 0.0_dp
      include "adaptive_sweep.inc"
    end subroutine sweep_velocity_viscous

    !> The Gaussian family (scalar: its exp does not vectorise), the sums asked for.
    subroutine sweep_gaussian(velocity, viscous)
      logical, intent(in) :: velocity, viscous
      logical, parameter :: polynomial = .false., pressure = .false., shock = .false.
      real(dp), parameter :: alpha = 0.0_dp, eps = 0.0_dp
      include "adaptive_sweep.inc"
    end subroutine sweep_gaussian

  end subroutine adaptive_pair_sums

  !> The sweeps' scale from metres to cells, the distance (squared) that puts the lanes past
  !> a row beyond every support, and the most rows a particle's reach spans.
  subroutine sweep_setup(cs, reach, ncx, ncy, inv_cs, beyond2, rows)
    integer(ip), intent(in) :: ncx, ncy
    real(dp), intent(in) :: cs, reach(ncx * ncy)
    real(dp), intent(out) :: inv_cs, beyond2
    integer(ip), intent(out) :: rows
    real(dp) :: top

    top = maxval(reach)
    inv_cs = 1.0_dp / cs
    beyond2 = 4.0_dp * top * top + 1.0_dp
    rows = ceiling(radius_in_cells(top, inv_cs)) + 1
  end subroutine sweep_setup

  !> Earth-pressure accelerations with per-particle lengths (see the module's comment): adds
  !> -1/2 sum_j V_j [P_a grad W(l_a)/Omega_a + P_b grad W(l_b)/Omega_b] to (ax, ay) of the
  !> targets 1..nt, P = (pxx, pxy; pxy, pyy) per particle: the fluid's own, a periodic copy's
  !> its source's; a ghost (nt < j <= nown) takes its fluid partner's P, so that the wall
  !> pushes on each particle with that particle's coefficient.  Cells as adaptive_pair_sums.
  subroutine adaptive_pressure_sums(nt, nown, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, &
                                    column_start, reach, vol, l, omega, pxx, pxy, pyy, sh, nstrip, strip_first, ax, ay)
    integer(ip), intent(in) :: nt, nown, n, ncx, ncy, nsub, nstrip
    integer(ip), intent(in) :: cell_members(n), column_start(nsub * ncx * ncy + 1), strip_first(nstrip + 1)
    real(dp), intent(in) :: xs(n), ys(n), xmin, ymin, cs, reach(ncx * ncy), vol(n), l(n), omega(n)
    real(dp), intent(in) :: pxx(n), pxy(n), pyy(n)
    type(shape_t), intent(in) :: sh
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip) :: i, s, k, rows
    real(dp) :: inv_cs, beyond2, none(1)

    if (n == 0) return
    call place_cells(n, xs, ys, cell_members, vol, l, omega, none, none, sh, nstrip, strip_first, .false., &
                     .false., .false.)
    call place_field(n, nstrip, strip_first, cell_members, pxx, pxc, 17)
    call place_field(n, nstrip, strip_first, cell_members, pxy, pyc, 18)
    call place_field(n, nstrip, strip_first, cell_members, pyy, pzc, 19)
    if (allocated(ghc)) then
      if (size(ghc) < n + nstrip * pad) deallocate(ghc)
    end if
    if (.not. allocated(ghc)) allocate(ghc(n + nstrip * pad + n / 4))
    !$omp parallel do schedule(static) if(n >= min_pointwise) private(k)
    do s = 1, nstrip
      do k = strip_first(s), strip_first(s + 1) - 1
        ghc(k + (s - 1) * pad) = cell_members(k) > nt .and. cell_members(k) <= nown
      end do
      ghc(strip_first(s + 1) + (s - 1) * pad:strip_first(s + 1) + s * pad - 1) = .false.
    end do
    !$omp end parallel do
    call sweep_setup(cs, reach, ncx, ncy, inv_cs, beyond2, rows)
    if (sh%family == KERNEL_GAUSSIAN) then
      call sweep_pressure_gaussian()
    else
      call sweep_pressure()
    end if
    !$omp parallel do schedule(static) if(nt >= min_pointwise)
    do i = 1, nt
      ax(i) = ax(i) + gxc(placed(i))
      ay(i) = ay(i) + gyc(placed(i))
    end do
    !$omp end parallel do

  contains

    subroutine sweep_pressure()
      logical, parameter :: polynomial = .true., velocity = .false., viscous = .false.
      logical, parameter :: pressure = .true., shock = .false.
      real(dp), parameter :: alpha = 0.0_dp, eps = 0.0_dp
      include "adaptive_sweep.inc"
    end subroutine sweep_pressure

    subroutine sweep_pressure_gaussian()
      logical, parameter :: polynomial = .false., velocity = .false., viscous = .false.
      logical, parameter :: pressure = .true., shock = .false.
      real(dp), parameter :: alpha = 0.0_dp, eps = 0.0_dp
      include "adaptive_sweep.inc"
    end subroutine sweep_pressure_gaussian

  end subroutine adaptive_pressure_sums

  !> Monaghan-type artificial viscosity with per-particle lengths, added to (ax, ay) of the
  !> targets 1..nt (the global length's form, kernel_sums::artificial_viscosity_sums, made
  !> pair-symmetric):
  !>   a_i += -sum_j V_j Pi_ij gradbar W_ij,  gradbar W_ij = 1/2 [grad W(r_ij, l_i) + grad W(r_ij, l_j)],
  !>   Pi_ij = -alpha cbar_ij mu_ij / hbar_ij  where v_ij . r_ij < 0 (approaching), else 0,
  !>   mu_ij = l_ij (v_ij . r_ij) / (r_ij^2 + eps l_ij^2),  l_ij = (l_i + l_j) / 2,
  !> cbar, hbar the means of the pair's wave speeds (wave) and depths (depth).  Pi_ij and
  !> gradbar W_ij are symmetric in i, j up to the sign of r_ij, so a pair's forces V_i V_j
  !> Pi_ij gradbar W_ij are equal and opposite: momentum is conserved pairwise.  The kernels'
  !> mean without the grad-h factor, as the viscous sums: the term dissipates, it does not
  !> derive from the energy; with equal lengths it is the global length's term exactly.
  !> Ghosts (at rest) and periodic copies act as neighbours only, with the depths and wave
  !> speeds given.  Cells as adaptive_pair_sums.
  subroutine adaptive_artificial_viscosity(nt, n, xs, ys, cell_members, xmin, ymin, cs, ncx, ncy, nsub, &
                                           column_start, reach, u, v, vol, l, depth, wave, alpha, eps, sh, nstrip, &
                                           strip_first, ax, ay)
    integer(ip), intent(in) :: nt, n, ncx, ncy, nsub, nstrip
    integer(ip), intent(in) :: cell_members(n), column_start(nsub * ncx * ncy + 1), strip_first(nstrip + 1)
    real(dp), intent(in) :: xs(n), ys(n), xmin, ymin, cs, reach(ncx * ncy), u(n), v(n), vol(n), l(n)
    real(dp), intent(in) :: depth(n), wave(n), alpha, eps
    type(shape_t), intent(in) :: sh
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip) :: i, rows
    real(dp) :: inv_cs, beyond2, none(1)

    if (n == 0) return
    call place_cells(n, xs, ys, cell_members, vol, l, none, u, v, sh, nstrip, strip_first, &
                     .false., .true., .false., with_omega=.false.)
    call place_field(n, nstrip, strip_first, cell_members, l, lnc, 17)
    call place_field(n, nstrip, strip_first, cell_members, depth, dc, 18)
    call place_field(n, nstrip, strip_first, cell_members, wave, cc, 19)
    call sweep_setup(cs, reach, ncx, ncy, inv_cs, beyond2, rows)
    if (sh%family == KERNEL_GAUSSIAN) then
      call sweep_shock_gaussian()
    else
      call sweep_shock()
    end if
    !$omp parallel do schedule(static) if(nt >= min_pointwise)
    do i = 1, nt
      ax(i) = ax(i) + gxc(placed(i))
      ay(i) = ay(i) + gyc(placed(i))
    end do
    !$omp end parallel do

  contains

    subroutine sweep_shock()
      logical, parameter :: polynomial = .true., velocity = .false., viscous = .false.
      logical, parameter :: pressure = .false., shock = .true.
      include "adaptive_sweep.inc"
    end subroutine sweep_shock

    subroutine sweep_shock_gaussian()
      logical, parameter :: polynomial = .false., velocity = .false., viscous = .false.
      logical, parameter :: pressure = .false., shock = .true.
      include "adaptive_sweep.inc"
    end subroutine sweep_shock_gaussian

  end subroutine adaptive_artificial_viscosity

end module adaptive_smoothing
