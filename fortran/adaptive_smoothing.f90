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
!> The sums' lists hold each pair once, listed by its owner.  Built from the cells at the
!> step's positions (adaptive_neighbour_list), the owner is the particle with the larger
!> support (ties: the one first in cell order), which finds the other within its own support.
!> The skin's lists (a run's; candidate_reach) are candidates instead, kept across steps: the
!> relation is symmetric (b listed for a iff r0 < max(radius_a, radius_b) at the build,
!> mirror_candidates), so each pair is owned by its lower index for the lists' whole life and
!> the sums sweep each list's tail (b > a), skipping the candidates beyond both supports.  No
!> pair is missed while every support is within its particle's reach: a pair within
!> max(sup_a, sup_b) = sup_o now has r < sup_o <= reach_o, so r0 < radius_o and it is listed.
!> Each particle searches the cells within its own radius of its cell (cells sized from a
!> reference support), so the work per particle is its neighbour count, about the same for
!> every particle since l_i adapts to the local spacing: O(N).  A pair summed is less than
!> the largest support apart, so strips at least that high (binning::build_strips with the
!> largest support), taken in three colours (s, s + 3, ... together), never share a particle:
!> the sums do not depend on the thread count.
module adaptive_smoothing
  use dasph_kinds, only: dp, ip, lp
  use parallel_thresholds, only: min_pair_targets, min_pointwise
  use kernels, only: KERNEL_GAUSSIAN
  implicit none
  private
  public :: shape_t, make_shape, particle_lengths, adaptive_neighbour_list, adaptive_pair_sums, &
            adaptive_pressure_sums, adaptive_artificial_viscosity, adaptive_point_sums, &
            sort_candidates, candidate_reach, mirror_candidates, spread_candidates

  real(dp), parameter :: pi = acos(-1.0_dp)
  ! search radius of a length's gather over the length tried (1.25 -> 1.03: the Newton step
  ! 88 -> 68 ms at 2-D 1e5, results bit-identical; docs/performance.md)
  real(dp), parameter :: search_margin = 1.03_dp
  ! the terms of antisymmetric_pair_sums
  integer, parameter :: PAIR_EARTH_PRESSURE = 1, PAIR_ARTIFICIAL_VISCOSITY = 2
  ! how particle_lengths gathers: cells in cell order, cells in index order, candidate lists
  integer, parameter, public :: GATHER_CELLS = 0, GATHER_INDEX = 1, GATHER_LISTS = 2

  !> Dimensionless constants of a kernel family: W(r, l) = cw / l^D w(q), and so on.
  type :: shape_t
    integer :: family = 1
    integer :: dims = 1
    real(dp) :: cw = 0.0_dp, cg = 0.0_dp, cl = 0.0_dp
    real(dp) :: supf = 1.0_dp   !< support / l
  end type shape_t

contains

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

  !> 1/r of a pair, 0 at r = 0 (the gradient kernels' factor).
  pure elemental function inverse_distance(r) result(ir)
    real(dp), intent(in) :: r
    real(dp) :: ir

    ir = merge(1.0_dp / max(r, tiny(1.0_dp)), 0.0_dp, r > 0.0_dp)
  end function inverse_distance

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

  !> (dW/dr)/r of the gradient kernel (spiky; the Gaussian's own), with il = 1/l, ir = 1/r
  !> (0 at r = 0: inverse_distance, once per pair for both kernels) and the spiky's factor
  !> fg = cg il^(D+1) (kernel_factors; the Gaussian reads neither ir nor fg).
  pure elemental function gradient(sh, r, ir, il, fg) result(f)
    type(shape_t), intent(in) :: sh
    real(dp), intent(in) :: r, ir, il, fg
    real(dp) :: f, q, ia

    if (sh%family == KERNEL_GAUSSIAN) then
      ia = 2.0_dp * il
      f = merge(-2.0_dp * ia * ia * sh%cw * ia**sh%dims * exp(-(r * ia)**2), 0.0_dp, &
                r * il < 1.5_dp .and. r > 0.0_dp)
    else
      q = min(r * il, 1.0_dp)
      f = fg * (1.0_dp - q)**2 * ir
    end if
  end function gradient

  !> Laplacian of the viscous kernel, with il = 1/l and fl = cl il^(D+2) (kernel_factors; the
  !> Gaussian does not read it).
  pure elemental function laplacian(sh, r, il, fl) result(w)
    type(shape_t), intent(in) :: sh
    real(dp), intent(in) :: r, il, fl
    real(dp) :: w, ia, r2a

    if (sh%family == KERNEL_GAUSSIAN) then
      ia = 2.0_dp * il
      r2a = (r * ia)**2
      w = merge(sh%cw * ia**sh%dims * exp(-r2a) * ia * ia * (4.0_dp * r2a - 2.0_dp * sh%dims), 0.0_dp, &
                r * il < 1.5_dp)
    else
      w = fl * (1.0_dp - min(r * il, 1.0_dp))
    end if
  end function laplacian

  !> Per particle 1/l and the factors of gradient and laplacian that depend on l alone, once
  !> per call instead of once per pair (the integer powers were a library call per pair);
  !> the same operations as before, so the sums are unchanged to the bit.
  subroutine kernel_factors(sh, n, l, il, fg, fl)
    type(shape_t), intent(in) :: sh
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: l(n)
    real(dp), intent(out) :: il(n), fg(n), fl(n)
    integer(ip) :: i

    !$omp parallel do schedule(static) if(n >= min_pointwise)
    do i = 1, n
      il(i) = 1.0_dp / l(i)
      fg(i) = sh%cg * il(i)**(sh%dims + 1)
      fl(i) = sh%cl * il(i)**(sh%dims + 2)
    end do
    !$omp end parallel do
  end subroutine kernel_factors

  !> Cell (ix, iy) of particle i and the first, last cell column within reach.
  pure subroutine cell_xy(c, ncx, ix, iy)
    integer(ip), intent(in) :: c, ncx
    integer(ip), intent(out) :: ix, iy
    ix = mod(c - 1, ncx)
    iy = (c - 1) / ncx
  end subroutine cell_xy

  !> Lengths, depths and Omega of the targets 1..nt (see the module's comment).  l holds a
  !> guess on entry (last step's length); status(i) = iterations taken, -1 if l_cap was
  !> reached, -2 if max_iter passed without convergence.  Each gather takes its neighbours
  !> in cell order (mode GATHER_CELLS), or in index order (GATHER_INDEX: the order of the
  !> skin's lists), or (GATHER_LISTS) from the particle's candidate list where the radius is
  !> within its reach (candidate_reach), else from the cells in index order: the same
  !> neighbours in the same order either way, so the same lengths to the bit.
  subroutine particle_lengths(nt, n, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, vol, &
                              sh, B, l_cap, tol, max_iter, mode, x, y, cstart, ccount, cand, reach, &
                              l, h, omega, status)
    integer(ip), intent(in) :: nt, n, ncx, ncy, max_iter
    real(dp), intent(in) :: xs(n), ys(n), cs, vol(n), B, l_cap, tol
    integer(ip), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
    type(shape_t), intent(in) :: sh
    integer, intent(in) :: mode
    real(dp), intent(in) :: x(*), y(*), reach(*)
    integer(ip), intent(in) :: cstart(*), ccount(*), cand(*)
    real(dp), intent(inout) :: l(n)
    real(dp), intent(out) :: h(nt), omega(nt)
    integer(ip), intent(out) :: status(nt)
    real(dp), allocatable :: r2(:), vb(:)
    integer(ip), allocatable :: ib(:)
    integer(ip) :: i, m, it, st
    real(dp) :: target, li, ls, lo, hi, g, dg, ln, f

    !$omp parallel if(nt >= min_pair_targets) private(r2, vb, ib, i, m, it, st, target, li, ls, lo, hi, g, dg, ln, f)
    allocate(r2(256), vb(256), ib(256))
    !$omp do schedule(dynamic, 64)
    do i = 1, nt
      target = B**sh%dims * vol(i)
      li = min(max(l(i), 1.0e-12_dp * l_cap), l_cap)
      ! gather within a margin of the guess: from one step to the next a length changes by
      ! well under the margin (the step moves neighbours by at most C_cfl l), and a longer
      ! root re-gathers below; a wider margin only adds candidates of zero weight
      ls = min(search_margin * li, l_cap)
      call neighbours_within(i, ls, r2, vb, ib, m)
      lo = 0.0_dp
      hi = -1.0_dp
      st = -2
      do it = 1, max_iter
        call evaluate(sh, li, m, r2, vb, g, dg)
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
        if (ln > ls) then  ! the search must reach the new support
          ls = min(max(search_margin * ln, 1.5_dp * ls), l_cap)
          call neighbours_within(i, ls, r2, vb, ib, m)
        end if
        li = ln
      end do
      if (st == -2) call evaluate(sh, li, m, r2, vb, g, dg)  ! the depth and Omega of the length kept
      l(i) = li
      h(i) = g / li**sh%dims
      omega(i) = merge(li * dg / (sh%dims * g), 1.0_dp, g > 0.0_dp)
      status(i) = st
    end do
    !$omp end do
    deallocate(r2, vb, ib)
    !$omp end parallel

  contains

    !> r2, vb, m of particle i's gather within supf lsearch: from its candidate list where
    !> that holds every particle within the radius, else from the cells (the buffers are
    !> arguments: the parallel region's private copies are not host-associated).
    subroutine neighbours_within(i, lsearch, r2, vb, ib, m)
      integer(ip), intent(in) :: i
      real(dp), intent(in) :: lsearch
      real(dp), allocatable, intent(inout) :: r2(:), vb(:)
      integer(ip), allocatable, intent(inout) :: ib(:)
      integer(ip), intent(out) :: m

      if (mode == GATHER_LISTS) then
        if (sh%supf * lsearch <= reach(i)) then
          call gather_listed(i, lsearch, n, x, y, cstart(i), ccount(i), cand, vol, sh%supf, r2, vb, ib, m)
          return
        end if
      end if
      call gather(i, lsearch, n, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, vol, sh%supf, &
                  mode /= GATHER_CELLS, r2, vb, ib, m)
    end subroutine neighbours_within

  end subroutine particle_lengths

  !> G(l) and dG/dl over the m gathered neighbours (squared distances r2, volumes vb), from
  !> s(q) = l^D W(r, l), a function of q^2 = r2 / l^2 alone (no square root per neighbour):
  !> G = sum V s, dG/dl = -sum V (ds/dq) q / l.
  pure subroutine evaluate(sh, lx, m, r2, vb, gx, dgx)
    type(shape_t), intent(in) :: sh
    integer(ip), intent(in) :: m
    real(dp), intent(in) :: lx, r2(m), vb(m)
    real(dp), intent(out) :: gx, dgx
    integer(ip) :: k
    real(dp) :: il, il2, q2, t, ga, da

    il = 1.0_dp / lx
    il2 = il * il
    ga = 0.0_dp
    da = 0.0_dp
    if (sh%family == KERNEL_GAUSSIAN) then
      ! s = cw 2^D exp(-4 q^2) within q < 1.5, q ds/dq = -8 q^2 s
      do k = 1, m
        q2 = r2(k) * il2
        if (q2 < 2.25_dp) then
          t = vb(k) * exp(-4.0_dp * q2)
          ga = ga + t
          da = da + t * q2
        end if
      end do
      gx = sh%cw * 2.0_dp**sh%dims * ga
      dgx = 8.0_dp * sh%cw * 2.0_dp**sh%dims * il * da
    else
      ! poly6: s = cw t^3 with t = max(1 - q^2, 0), q ds/dq = -6 cw q^2 t^2
      do k = 1, m
        q2 = r2(k) * il2
        t = max(1.0_dp - q2, 0.0_dp)
        ga = ga + vb(k) * (t * t * t)
        da = da + vb(k) * (q2 * t * t)
      end do
      gx = sh%cw * ga
      dgx = 6.0_dp * sh%cw * il * da
    end if
  end subroutine evaluate

  !> Squared distances r2 and volumes vb of the m particles within the support (supf
  !> lsearch) of particle i, in cell order, or with by_index in index order (ib: the
  !> indices); the buffers grow as needed.
  subroutine gather(i, lsearch, n, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, vol, supf, &
                    by_index, r2, vb, ib, m)
    integer(ip), intent(in) :: i, n, ncx, ncy
    real(dp), intent(in) :: lsearch, xs(n), ys(n), cs, vol(n), supf
    integer(ip), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
    logical, intent(in) :: by_index
    real(dp), allocatable, intent(inout) :: r2(:), vb(:)
    integer(ip), allocatable, intent(inout) :: ib(:)
    integer(ip), intent(out) :: m
    integer(ip) :: ix, iy, jx0, jx1, jy, reach, k, j, key
    real(dp) :: px, py, dx, dy, d2, s2, rk, vk

    s2 = (supf * lsearch)**2
    reach = ceiling(supf * lsearch / cs)
    px = xs(place(i))
    py = ys(place(i))
    call cell_xy(cell_of(i), ncx, ix, iy)
    jx0 = max(ix - reach, 0)
    jx1 = min(ix + reach, ncx - 1)
    m = 0
    do jy = max(iy - reach, 0), min(iy + reach, ncy - 1)
      do k = cell_start(jx0 + ncx * jy + 1), cell_start(jx1 + ncx * jy + 2) - 1
        dx = px - xs(k)
        dy = py - ys(k)
        d2 = dx * dx + dy * dy
        if (d2 < s2) then
          if (m == size(r2)) call grow(r2, vb, ib)
          m = m + 1
          r2(m) = d2
          vb(m) = vol(cell_members(k))
          ib(m) = cell_members(k)
        end if
      end do
    end do
    if (.not. by_index) return
    do k = 2, m  ! by insertion: the cell order is close to the index order (solver::sort_by_cell)
      key = ib(k)
      if (ib(k - 1) <= key) cycle  ! in place (most are): no stores (as sort_candidates' sort)
      rk = r2(k); vk = vb(k)
      j = k - 1
      do while (j >= 1)
        if (ib(j) <= key) exit
        ib(j + 1) = ib(j); r2(j + 1) = r2(j); vb(j + 1) = vb(j)
        j = j - 1
      end do
      ib(j + 1) = key; r2(j + 1) = rk; vb(j + 1) = vk
    end do
  end subroutine gather

  !> The gather's buffers, full, twice as long.
  pure subroutine grow(r2, vb, ib)
    real(dp), allocatable, intent(inout) :: r2(:), vb(:)
    integer(ip), allocatable, intent(inout) :: ib(:)
    real(dp), allocatable :: tmp(:)
    integer(ip), allocatable :: itmp(:)
    integer(ip) :: m

    m = size(r2)
    allocate(tmp(2 * m)); tmp(:m) = r2; call move_alloc(tmp, r2)
    allocate(tmp(2 * m)); tmp(:m) = vb; call move_alloc(tmp, vb)
    allocate(itmp(2 * m)); itmp(:m) = ib; call move_alloc(itmp, ib)
  end subroutine grow

  !> gather from particle i's candidate list cand(c0 : c0 + nc - 1) (ascending, i itself not
  !> in it): the particles within supf lsearch in index order, i at its own, as gather with
  !> by_index to the bit (x, y in particle order hold the values of xs, ys).
  pure subroutine gather_listed(i, lsearch, n, x, y, c0, nc, cand, vol, supf, r2, vb, ib, m)
    integer(ip), intent(in) :: i, n, c0, nc, cand(*)
    real(dp), intent(in) :: lsearch, x(n), y(n), vol(n), supf
    real(dp), allocatable, intent(inout) :: r2(:), vb(:)
    integer(ip), allocatable, intent(inout) :: ib(:)
    integer(ip), intent(out) :: m
    integer(ip) :: k, j
    real(dp) :: px, py, dx, dy, d2, s2
    logical :: self_done

    s2 = (supf * lsearch)**2
    px = x(i)
    py = y(i)
    m = 0
    self_done = .false.
    do while (size(r2) < nc + 1)  ! room for every candidate and i
      call grow(r2, vb, ib)
    end do
    do k = c0, c0 + nc - 1
      j = cand(k)
      if (.not. self_done .and. j > i) then
        m = m + 1
        r2(m) = 0.0_dp
        vb(m) = vol(i)
        self_done = .true.
      end if
      dx = px - x(j)
      dy = py - y(j)
      d2 = dx * dx + dy * dy
      if (d2 < s2) then
        m = m + 1
        r2(m) = d2
        vb(m) = vol(j)
      end if
    end do
    if (.not. self_done) then
      m = m + 1
      r2(m) = 0.0_dp
      vb(m) = vol(i)
    end if
  end subroutine gather_listed

  !> Owned-pair lists for per-particle supports sup(i) = supf l(i): particle a lists b when
  !> r < sup(a) and a owns the pair (sup(b) < sup(a), or equal and b later in cell order),
  !> pairs of two non-targets (index > nt) left out.  Lists in nbr(nstart(a) : nstart(a+1)-1),
  !> ascending in cell order; a counting pass, then the fill.  needed > cap: nbr too small
  !> (call again with a larger one); ntot = number of pairs, -1 on 32-bit overflow.  With
  !> owned_only false, the candidate lists of the skin instead: every b /= a within sup(a)
  !> (there the skin's radius), pairs of two non-targets left out, ascending in cell order,
  !> a b whose own radius does not reach a entered as -b (for mirror_candidates).
  !> With presized, one pass instead of two: the lists go into the slots nstart(a) :
  !> nstart(a+1) - 1 given (sized from the last build), counts(a) = the list's true length,
  !> needed = number of lists longer than their slot (then only their first entries are
  !> written: call again without presized).
  subroutine adaptive_neighbour_list(n, nt, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, cell_members, &
                                     sup, owned_only, presized, cap, nstart, nbr, counts, needed, ntot)
    integer(ip), intent(in) :: n, nt, ncx, ncy, cap
    real(dp), intent(in) :: xs(n), ys(n), cs, sup(n)
    logical, intent(in) :: owned_only, presized
    integer(ip), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
    integer(ip), intent(inout) :: nstart(n + 1)
    integer(ip), intent(out) :: counts(n), needed, ntot
    integer(ip), intent(inout) :: nbr(cap)
    integer(ip) :: a, m
    integer(lp) :: total

    if (presized) then
      needed = 0
      !$omp parallel do schedule(dynamic, 64) if(n >= min_pair_targets) private(m) reduction(+:needed)
      do a = 1, n
        call owned(a, .true., m)
        counts(a) = m
        if (m > nstart(a + 1) - nstart(a)) needed = needed + 1
      end do
      !$omp end parallel do
      ntot = int(min(sum(int(counts, lp)), int(huge(1_ip), lp)), ip)
      return
    end if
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
          if (owned_only) then
            if (sup(b) > sa .or. (sup(b) == sa .and. k < pa)) cycle
          end if
          if (fill) then
            if (nstart(a) + m < nstart(a + 1)) then
              ! a candidate that does not list a (outside its own radius) marked for
              ! mirror_candidates: -b (the relation is made symmetric there)
              nbr(nstart(a) + m) = b
              if (.not. owned_only) then
                if (d2 >= sup(b) * sup(b)) nbr(nstart(a) + m) = -b
              end if
            end if
          end if
          m = m + 1
        end do
      end do
    end subroutine owned

  end subroutine adaptive_neighbour_list

  !> Each candidate list cand(cstart(a) : cstart(a) + ccount(a) - 1) in ascending index, by
  !> insertion (a list comes in cell order, close to the index order: solver::sort_by_cell),
  !> and its tail, the candidates b > a: tcount(a) of them from tstart(a) (the pairs a owns
  !> in the symmetric relation of mirror_candidates).  The last run(a) entries of a list
  !> (those mirror_candidates appended, in ascending order of the lists they came from) are
  !> sorted as a run of their own and merged in: inserted one by one they would each travel
  !> half the list.  The index order does not change while the lists are kept, so they are
  !> sorted once.
  subroutine sort_candidates(n, cstart, ccount, run, cand, tstart, tcount)
    integer(ip), intent(in) :: n, cstart(n), ccount(n), run(n)
    integer(ip), intent(inout) :: cand(*)
    integer(ip), intent(out) :: tstart(n), tcount(n)
    integer(ip) :: a, k, j, c0, p, q
    integer(ip), allocatable :: tail(:)

    !$omp parallel if(n >= min_pair_targets) private(k, j, c0, p, q, tail)
    allocate(tail(max(maxval(run), 1)))
    !$omp do schedule(dynamic, 256)
    do a = 1, n
      c0 = cstart(a) - 1
      q = run(a)
      p = ccount(a) - q
      call insertion_sort(cand(c0 + 1 : c0 + p))
      if (q > 0) then
        tail(:q) = cand(c0 + p + 1 : c0 + p + q)
        call insertion_sort(tail(:q))
        k = p + q  ! merged from the back: the run's entries each go to their place once
        j = p
        do while (q >= 1)
          if (j >= 1) then
            if (cand(c0 + j) > tail(q)) then
              cand(c0 + k) = cand(c0 + j)
              j = j - 1
              k = k - 1
              cycle
            end if
          end if
          cand(c0 + k) = tail(q)
          q = q - 1
          k = k - 1
        end do
      end if
      k = ccount(a)
      do while (k >= 1)
        if (cand(c0 + k) < a) exit
        k = k - 1
      end do
      tstart(a) = c0 + k + 1
      tcount(a) = ccount(a) - k
    end do
    !$omp end do
    deallocate(tail)
    !$omp end parallel

  contains

    pure subroutine insertion_sort(v)
      integer(ip), intent(inout) :: v(:)
      integer(ip) :: k, j, key

      do k = 2, size(v)
        key = v(k)
        ! in place already (most are): nothing stored, so that the next entry's test does
        ! not wait on a store (that wait was most of the sort's time on sorted lists)
        if (v(k - 1) <= key) cycle
        j = k - 1
        do while (j >= 1)
          if (v(j) <= key) exit
          v(j + 1) = v(j)
          j = j - 1
        end do
        v(j + 1) = key
      end do
    end subroutine insertion_sort

  end subroutine sort_candidates

  !> How far each particle's candidate list still holds every neighbour: reach(i) such that
  !> every j with |x_i - x_j| < reach(i) now is in i's list.  The lists hold every j that was
  !> within radius(i) at x0, y0; since then particle j moved by d_j = x_j - x0_j, so a pair
  !> left out is now at least radius(i) - |d_i - d_j| apart.  Every j within radius(i) of i
  !> now lies in the cells within k_i = ceiling(radius(i) / cs) of i's cell, and
  !> |d_i - d_j| <= |d_i - c| + hw with c and hw the centre and half diagonal of a box that
  !> holds the displacements of the particles in those cells.  So
  !>   reach(i) = radius(i) (1 - 1e-9) - |d_i - c| - hw,
  !> exact (1e-9 for rounding) whatever the particles did.  The boxes: each cell's own, a
  !> max filter over the cells within kc = ceiling(rc / cs), then filters of twice, four
  !> times ... that reach (each from two of the last); i takes the first that reaches k_i.
  !> Neighbourhoods this small keep a flow that moves as a whole or shears slowly within its
  !> lists for many steps.
  subroutine candidate_reach(n, x, y, x0, y0, radius, rc, cell_of, cs, ncx, ncy, reach)
    integer(ip), intent(in) :: n, cell_of(n), ncx, ncy
    real(dp), intent(in) :: x(n), y(n), x0(n), y0(n), radius(n), rc, cs
    real(dp), intent(out) :: reach(n)
    ! boxes as (min dx, -max dx, min dy, -max dy): one min for all four
    real(dp), allocatable :: cell_box(:, :), row_box(:, :), near(:, :, :)
    real(dp) :: b(4), dx, dy
    integer(ip) :: i, kc, nlev, lev, k, ix, iy, jx, jy, ncell

    if (n == 0) return
    ncell = ncx * ncy
    kc = max(ceiling(rc / cs), 1)
    nlev = 1
    do while (kc * 2**(nlev - 1) < ceiling(maxval(radius) / cs))
      nlev = nlev + 1
    end do
    allocate(cell_box(4, ncell), row_box(4, ncell), near(4, ncell, nlev))
    cell_box = huge(1.0_dp)
    do i = 1, n
      b = [x(i) - x0(i), x0(i) - x(i), y(i) - y0(i), y0(i) - y(i)]
      cell_box(:, cell_of(i)) = min(cell_box(:, cell_of(i)), b)
    end do
    !$omp parallel do schedule(static) if(ncell >= min_pointwise) private(ix, jx, b)
    do iy = 0, ncy - 1  ! the filter over kc along the rows ...
      do ix = 0, ncx - 1
        b = huge(1.0_dp)
        do jx = max(ix - kc, 0), min(ix + kc, ncx - 1)
          b = min(b, cell_box(:, jx + ncx * iy + 1))
        end do
        row_box(:, ix + ncx * iy + 1) = b
      end do
    end do
    !$omp end parallel do
    !$omp parallel do schedule(static) if(ncell >= min_pointwise) private(ix, jy, b)
    do iy = 0, ncy - 1  ! ... then along the columns
      do ix = 0, ncx - 1
        b = huge(1.0_dp)
        do jy = max(iy - kc, 0), min(iy + kc, ncy - 1)
          b = min(b, row_box(:, ix + ncx * jy + 1))
        end do
        near(:, ix + ncx * iy + 1, 1) = b
      end do
    end do
    !$omp end parallel do
    do lev = 2, nlev  ! reach 2k from two boxes of reach k, k cells to either side
      k = kc * 2**(lev - 2)
      !$omp parallel do schedule(static) if(ncell >= min_pointwise) private(ix)
      do iy = 0, ncy - 1
        do ix = 0, ncx - 1
          row_box(:, ix + ncx * iy + 1) = min(near(:, max(ix - k, 0) + ncx * iy + 1, lev - 1), &
                                             near(:, min(ix + k, ncx - 1) + ncx * iy + 1, lev - 1))
        end do
      end do
      !$omp end parallel do
      !$omp parallel do schedule(static) if(ncell >= min_pointwise) private(ix)
      do iy = 0, ncy - 1
        do ix = 0, ncx - 1
          near(:, ix + ncx * iy + 1, lev) = min(row_box(:, ix + ncx * max(iy - k, 0) + 1), &
                                               row_box(:, ix + ncx * min(iy + k, ncy - 1) + 1))
        end do
      end do
      !$omp end parallel do
    end do
    !$omp parallel do schedule(static) if(n >= min_pointwise) private(lev, b, dx, dy)
    do i = 1, n
      lev = 1
      do while (kc * 2**(lev - 1) < ceiling(radius(i) / cs))
        lev = lev + 1
      end do
      b = near(:, cell_of(i), lev)
      ! the box [b1, -b2] x [b3, -b4]: its centre and half diagonal (the square roots'
      ! rounding, a few ulp of a displacement, is far inside the 1e-9 of the radius; the
      ! library's hypot, guarded against overflow, cost as much as the rest of the reach)
      dx = x(i) - x0(i) - 0.5_dp * (b(1) - b(2))
      dy = y(i) - y0(i) - 0.5_dp * (b(3) - b(4))
      reach(i) = radius(i) * (1.0_dp - 1.0e-9_dp) - sqrt(dx * dx + dy * dy) &
                 - 0.5_dp * sqrt((b(1) + b(2))**2 + (b(3) + b(4))**2)
    end do
    !$omp end parallel do
  end subroutine candidate_reach

  !> The candidate relation made symmetric: b is listed for a iff r0 < max(radius_a,
  !> radius_b) at the build, so that each pair can be owned by its lower index for the lists'
  !> whole life (sort_candidates: the tails).  adaptive_neighbour_list marked each b of a's
  !> list that does not list a as -b; here a is appended to each such b's list and the mark
  !> dropped, serially (the marks are few: a few % of the entries, at fronts whose skins
  !> were widened).  inc(b) = entries b receives; over = number of lists whose slot
  !> cstart(b) : cstart(b+1) - 1 cannot take them (then nothing is changed: spread the lists
  !> into larger slots with spread_candidates and call again with counted, inc as it
  !> came back, marked(a) = whether list a holds a mark).
  subroutine mirror_candidates(n, counted, cstart, ccount, cand, inc, marked, over)
    integer(ip), intent(in) :: n, cstart(n + 1)
    logical, intent(in) :: counted
    integer(ip), intent(inout) :: ccount(n), cand(*), inc(n)
    logical, intent(inout) :: marked(n)
    integer(ip), intent(out) :: over
    integer(ip) :: a, k, b

    if (.not. counted) then
      !$omp parallel do schedule(static) if(n >= min_pointwise) private(k)
      do a = 1, n
        marked(a) = .false.
        inc(a) = 0
        do k = cstart(a), cstart(a) + ccount(a) - 1
          if (cand(k) < 0) marked(a) = .true.
        end do
      end do
      !$omp end parallel do
      do a = 1, n
        if (.not. marked(a)) cycle
        do k = cstart(a), cstart(a) + ccount(a) - 1
          if (cand(k) < 0) inc(-cand(k)) = inc(-cand(k)) + 1
        end do
      end do
    end if
    over = count(ccount + inc > cstart(2:) - cstart(:n))
    if (over > 0) return
    do a = 1, n
      if (.not. marked(a)) cycle
      do k = cstart(a), cstart(a) + ccount(a) - 1
        b = -cand(k)
        if (b <= 0) cycle
        cand(k) = b
        cand(cstart(b) + ccount(b)) = a
        ccount(b) = ccount(b) + 1
      end do
    end do
  end subroutine mirror_candidates

  !> The lists cand(cstart(a) : cstart(a) + ccount(a) - 1) moved in place to start at
  !> fresh(a) >= cstart(a) (fresh ascending with room for each list): from the last list
  !> to the first, so that no list is overwritten before it is moved.
  subroutine spread_candidates(n, cstart, fresh, ccount, cand)
    integer(ip), intent(in) :: n, cstart(n), fresh(n), ccount(n)
    integer(ip), intent(inout) :: cand(*)
    integer(ip) :: a, k

    do a = n, 1, -1
      if (fresh(a) == cstart(a)) cycle
      do k = ccount(a) - 1, 0, -1
        cand(fresh(a) + k) = cand(cstart(a) + k)
      end do
    end do
  end subroutine spread_candidates

  !> The depth gradient with the grad-h correction, and where asked for the raw
  !> velocity-gradient and viscous sums (as kernel_sums::pair_sums, the kernels averaged over
  !> the pair's two lengths), for the targets 1..nt; the depths come from particle_lengths.
  subroutine adaptive_pair_sums(nt, n, x, y, u, v, vol, l, omega, sh, nstart, counts, nbr, nstrip, strip_first, &
                                strip_members, with_velocity, with_viscous, nts, ntl, dhdx, dhdy, &
                                gxx, gxy, gyx, gyy, lu, lv)
    integer(ip), intent(in) :: nt, n, nstart(n), counts(n), nbr(*), nstrip, nts, ntl
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(n)
    real(dp), intent(in) :: x(n), y(n), u(n), v(n), vol(n), l(n), omega(n)
    type(shape_t), intent(in) :: sh
    logical, intent(in) :: with_velocity, with_viscous
    real(dp), intent(out) :: dhdx(nt), dhdy(nt)
    real(dp), intent(inout) :: gxx(nts), gxy(nts), gyx(nts), gyy(nts), lu(ntl), lv(ntl)
    integer(ip) :: a, b, k, s, t, colour
    real(dp) :: dx, dy, d2, sa, sp, r, ir, ila, ilb, fa, fb, fp, fm, fv, lw, va, vb, du, dv, oa
    real(dp) :: gx, gy, sxx, sxy, syx, syy, su, sv
    real(dp), allocatable :: il(:), fg(:), fl(:), io(:)

    allocate(il(n), fg(n), fl(n), io(n))
    call kernel_factors(sh, n, l, il, fg, fl)

    !$omp parallel do schedule(static) if(nt >= min_pointwise)
    do a = 1, n
      io(a) = 1.0_dp / omega(a)  ! once per particle, not per pair
    end do
    !$omp end parallel do
    !$omp parallel do schedule(static) if(nt >= min_pointwise)
    do a = 1, nt
      dhdx(a) = 0.0_dp
      dhdy(a) = 0.0_dp
      include "pair_motion_zero.inc"
    end do
    !$omp end parallel do
    do colour = 1, 3
      !$omp parallel do schedule(dynamic) if(n >= min_pair_targets) &
      !$omp private(t, a, b, k, dx, dy, d2, sa, sp, r, ir, ila, ilb, fa, fb, fp, fm, fv, lw, va, vb, du, dv, oa, gx, gy, &
      !$omp sxx, sxy, &
      !$omp syx, syy, &
      !$omp su, sv)
      do s = colour, nstrip, 3
        do t = strip_first(s), strip_first(s + 1) - 1
          a = strip_members(t)
          va = vol(a)
          ila = il(a)
          sa = sh%supf * l(a)
          oa = io(a)
          gx = 0.0_dp; gy = 0.0_dp
          sxx = 0.0_dp; sxy = 0.0_dp; syx = 0.0_dp; syy = 0.0_dp
          su = 0.0_dp; sv = 0.0_dp
          do k = nstart(a), nstart(a) + counts(a) - 1
            b = nbr(k)
            dx = x(a) - x(b)
            dy = y(a) - y(b)
            d2 = dx * dx + dy * dy
            sp = max(sa, sh%supf * l(b))
            if (d2 >= sp * sp) cycle  ! a candidate of the skin beyond both supports
            vb = vol(b)
            ilb = il(b)
            r = sqrt(d2)
            ir = inverse_distance(r)
            fa = gradient(sh, r, ir, ila, fg(a))
            fb = gradient(sh, r, ir, ilb, fg(b))
            fm = 0.5_dp * (fa + fb)
            fp = 0.5_dp * (fa * oa + fb * io(b))
            gx = gx + vb * fp * dx
            gy = gy + vb * fp * dy
            if (b <= nt) then
              dhdx(b) = dhdx(b) - va * fp * dx
              dhdy(b) = dhdy(b) - va * fp * dy
            end if
            fv = fm
            if (with_viscous) lw = 0.5_dp * (laplacian(sh, r, ila, fl(a)) + laplacian(sh, r, ilb, fl(b)))
            include "pair_motion_terms.inc"
          end do
          if (a <= nt) then
            dhdx(a) = dhdx(a) + gx
            dhdy(a) = dhdy(a) + gy
            include "pair_motion_store.inc"
          end if
        end do
      end do
      !$omp end parallel do
    end do
  end subroutine adaptive_pair_sums

  !> Earth-pressure accelerations with per-particle lengths (see the module's comment): adds
  !> -1/2 sum_j V_j [P_a grad W(l_a)/Omega_a + P_b grad W(l_b)/Omega_b] to (ax, ay) of the
  !> targets 1..nt, P = (pxx, pxy; pxy, pyy) per particle: the fluid's own, a periodic copy's
  !> its source's; a ghost (nt < j <= nown) takes its fluid partner's P, so that the wall
  !> pushes on each particle with that particle's coefficient.  Lists and strips as
  !> adaptive_pair_sums.
  subroutine adaptive_pressure_sums(nt, nown, n, x, y, vol, l, omega, pxx, pxy, pyy, sh, nstart, counts, nbr, &
                                    nstrip, strip_first, strip_members, ax, ay)
    integer(ip), intent(in) :: nt, nown, n, nstart(n), counts(n), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(n)
    real(dp), intent(in) :: x(n), y(n), vol(n), l(n), omega(n), pxx(n), pxy(n), pyy(n)
    type(shape_t), intent(in) :: sh
    real(dp), intent(inout) :: ax(nt), ay(nt)
    real(dp) :: none(1)

    call antisymmetric_pair_sums(PAIR_EARTH_PRESSURE, nt, nown, n, x, y, vol, l, omega, pxx, pxy, pyy, &
                                 none, none, none, none, 0.0_dp, 0.0_dp, sh, nstart, counts, nbr, nstrip, strip_first, &
                                 strip_members, ax, ay)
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
  !> speeds given.  Lists and strips as adaptive_pair_sums.
  subroutine adaptive_artificial_viscosity(nt, n, x, y, u, v, vol, l, depth, wave, alpha, eps, sh, nstart, counts, &
                                           nbr, nstrip, strip_first, strip_members, ax, ay)
    integer(ip), intent(in) :: nt, n, nstart(n), counts(n), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(n)
    real(dp), intent(in) :: x(n), y(n), u(n), v(n), vol(n), l(n), depth(n), wave(n), alpha, eps
    type(shape_t), intent(in) :: sh
    real(dp), intent(inout) :: ax(nt), ay(nt)
    real(dp) :: none(1)

    call antisymmetric_pair_sums(PAIR_ARTIFICIAL_VISCOSITY, nt, nt, n, x, y, vol, l, none, none, none, none, &
                                 u, v, depth, wave, alpha, eps, sh, nstart, counts, nbr, nstrip, strip_first, &
                                 strip_members, ax, ay)
  end subroutine adaptive_artificial_viscosity

  !> The sweep of the pair forces that are equal and opposite: for each listed pair (a, b) a
  !> force F_ab per unit volume squared (of the term `term`), a getting -V_b F_ab and b
  !> +V_a F_ab.  The strips in three colours (the module's comment): the sums do not depend
  !> on the thread count.  Arrays a term does not use may have length 1.
  subroutine antisymmetric_pair_sums(term, nt, nown, n, x, y, vol, l, omega, pxx, pxy, pyy, u, v, depth, wave, &
                                     alpha, eps, sh, nstart, counts, nbr, nstrip, strip_first, strip_members, ax, ay)
    integer, intent(in) :: term
    integer(ip), intent(in) :: nt, nown, n, nstart(n), counts(n), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(n)
    real(dp), intent(in) :: x(n), y(n), vol(n), l(n), omega(*), pxx(*), pxy(*), pyy(*)
    real(dp), intent(in) :: u(*), v(*), depth(*), wave(*), alpha, eps
    type(shape_t), intent(in) :: sh
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip) :: a, b, k, s, t, colour
    real(dp) :: dx, dy, d2, sa, sp, r, ir, fx, fy, sx, sy, va
    real(dp), allocatable :: il(:), fg(:), fl(:)

    allocate(il(n), fg(n), fl(n))
    call kernel_factors(sh, n, l, il, fg, fl)
    do colour = 1, 3
      !$omp parallel do schedule(dynamic) if(n >= min_pair_targets) &
      !$omp private(t, a, b, k, dx, dy, d2, sa, sp, r, ir, fx, fy, sx, sy, va)
      do s = colour, nstrip, 3
        do t = strip_first(s), strip_first(s + 1) - 1
          a = strip_members(t)
          va = vol(a)
          sa = sh%supf * l(a)
          sx = 0.0_dp; sy = 0.0_dp
          do k = nstart(a), nstart(a) + counts(a) - 1
            b = nbr(k)
            dx = x(a) - x(b)
            dy = y(a) - y(b)
            d2 = dx * dx + dy * dy
            sp = max(sa, sh%supf * l(b))
            if (d2 >= sp * sp) cycle  ! a candidate of the skin beyond both supports
            r = sqrt(d2)
            ir = inverse_distance(r)
            if (term == PAIR_EARTH_PRESSURE) then
              call pressure_pair(a, b, dx, dy, r, ir, fx, fy)
            else
              call viscosity_pair(a, b, dx, dy, r, ir, fx, fy)
            end if
            sx = sx - vol(b) * fx
            sy = sy - vol(b) * fy
            if (b <= nt) then
              ax(b) = ax(b) + va * fx
              ay(b) = ay(b) + va * fy
            end if
          end do
          if (a <= nt) then
            ax(a) = ax(a) + sx
            ay(a) = ay(a) + sy
          end if
        end do
      end do
      !$omp end parallel do
    end do

  contains

    !> 1/2 [P_a grad W(l_a)/Omega_a + P_b grad W(l_b)/Omega_b]; a ghost's P is its
    !> partner's (a pair of a ghost and a copy is never listed).
    pure subroutine pressure_pair(a, b, dx, dy, r, ir, fx, fy)
      integer(ip), intent(in) :: a, b
      real(dp), intent(in) :: dx, dy, r, ir
      real(dp), intent(out) :: fx, fy
      real(dp) :: fa, fb, cxx, cxy, cyy, axx, axy, ayy, bxx, bxy, byy

      if (a > nt .and. a <= nown) then
        axx = pxx(b); axy = pxy(b); ayy = pyy(b)
      else
        axx = pxx(a); axy = pxy(a); ayy = pyy(a)
      end if
      if (b > nt .and. b <= nown) then
        bxx = axx; bxy = axy; byy = ayy
      else
        bxx = pxx(b); bxy = pxy(b); byy = pyy(b)
      end if
      fa = gradient(sh, r, ir, il(a), fg(a)) / omega(a)
      fb = gradient(sh, r, ir, il(b), fg(b)) / omega(b)
      cxx = axx * fa + bxx * fb
      cxy = axy * fa + bxy * fb
      cyy = ayy * fa + byy * fb
      fx = 0.5_dp * (cxx * dx + cxy * dy)
      fy = 0.5_dp * (cxy * dx + cyy * dy)
    end subroutine pressure_pair

    !> Pi_ab gradbar W_ab of adaptive_artificial_viscosity; zero for a receding pair.
    pure subroutine viscosity_pair(a, b, dx, dy, r, ir, fx, fy)
      integer(ip), intent(in) :: a, b
      real(dp), intent(in) :: dx, dy, r, ir
      real(dp), intent(out) :: fx, fy
      real(dp) :: vr, lab, pij

      vr = (u(a) - u(b)) * dx + (v(a) - v(b)) * dy
      if (vr >= 0.0_dp) then
        fx = 0.0_dp; fy = 0.0_dp
        return
      end if
      lab = 0.5_dp * (l(a) + l(b))
      pij = -alpha * 0.5_dp * (wave(a) + wave(b)) * lab * vr &
            / ((r * r + eps * lab * lab) * max(0.5_dp * (depth(a) + depth(b)), tiny(1.0_dp))) &
            * 0.5_dp * (gradient(sh, r, ir, il(a), fg(a)) + gradient(sh, r, ir, il(b), fg(b)))
      fx = pij * dx
      fy = pij * dy
    end subroutine viscosity_pair

  end subroutine antisymmetric_pair_sums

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

end module adaptive_smoothing
