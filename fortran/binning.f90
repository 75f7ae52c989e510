!> Neighbour binning: cell lists of a fraction of the kernel support, built by a counting
!> sort, and neighbour lists that hold every pair once, in slots of one array.
!>
!> Particles are binned on a regular grid of `ncx * ncy` cells (ncy = 1 in 1-D,
!> where every y is zero).  `cell_start(c) .. cell_start(c+1)-1` indexes the
!> particles of cell c in `cell_members`, each cell's by column, then index; `xs, ys`
!> hold the coordinates in that order (so that the distance tests read memory
!> contiguously) and `place(i)` is particle i's position in it.  Cells of one grid row
!> are consecutive, so the cells searched in one row are one contiguous range.
!> A pair is a neighbour pair when r < support.  Cells of a third of the support
!> (enlarged by a relative 1e-12 so that rounding in the cell index can never put a
!> pair one cell further apart) make the searched block 7 x 7 cells, 5.4 support^2
!> instead of the 9 support^2 of 3 x 3 full cells: 40 % fewer distance tests (in 1-D
!> 2.3 instead of 3 supports).  Measured at 1e5 particles in 2-D (B = 4): full cells
!> 18.7 ms per search, halves 16.0, thirds 14.2, quarters 14.7 (the searches of the
!> per-particle lengths and the point sums bin at a third).  The pair sums
!> (kernel_sums::sweep_cells) and the owned-pair lists of the global length
!> (engine.Neighbours.build) bin at half the support instead (engine.SUMS_CELLS_PER_SUPPORT),
!> with each cell cut into columns of an eighth: the sweep clips each row of its search to
!> columns, so that a taller row adds few candidates and a particle searches three rows,
!> not four (the lists, which take whole cells, test 5 x 5 half cells, 6.25 support^2).
!> Each pair is listed once, by its owner, the particle that comes first in cell order:
!> a particle searches only the later members of its own cell and the cells after it
!> (the rest of its row within reach and the rows above), half the block.
!> Pairs exactly at r = support are excluded everywhere, matching the kernels, which are
!> zero there.
module binning
  use dasph_kinds, only: dp, ip, lp
  use parallel_thresholds, only: min_pair_targets, min_pair_work
  implicit none
  private
  public :: build_cells, stencil_ranges, build_neighbour_list, build_strips, strips_of_height

  !> Cells per support radius; the driver sizes the cells from it (dasph.engine.cell_side,
  !> side = support / cells_per_support enlarged by a relative 1e-12).
  integer, parameter, public :: cells_per_support = 3
  !> most contiguous ranges of cell order a search visits (one per row of the block)
  integer, parameter, public :: max_ranges = 2 * cells_per_support + 1
  !> columns per cell (build_cells): the pair sums' rows clipped to an eighth of a cell
  integer, parameter, public :: columns_per_cell = 8

contains

  !> Cell of each particle, the cell-ordered particle list (counting sort, O(N)), the
  !> coordinates in that order and each particle's place in it.  Each cell is cut into nsub
  !> columns (nsub a power of two, so that a column index is the cell index's to the bit):
  !> the particles are sorted by column, each column's in ascending index, and
  !> column_start(k) .. column_start(k+1)-1 are column k's (k = jx + nsub ncx iy + 1, jx
  !> from nsub ix to nsub ix + nsub - 1).  A cell's columns are consecutive, so
  !> cell_start(c) = column_start(nsub (c - 1) + 1) and every cell is still one range; the
  !> pair sums clip each row of their search to columns (kernel_sums::sweep_cells).
  subroutine build_cells(n, x, y, xmin, ymin, cs, ncx, ncy, nsub, cell_of, cell_start, column_start, &
                         cell_members, xs, ys, place)
    integer(ip), intent(in) :: n, ncx, ncy, nsub
    real(dp), intent(in) :: x(n), y(n), xmin, ymin, cs
    integer(ip), intent(out) :: cell_of(n)
    integer(ip), intent(out) :: cell_start(ncx * ncy + 1), column_start(nsub * ncx * ncy + 1)
    integer(ip), intent(out) :: cell_members(n), place(n)
    real(dp), intent(out) :: xs(n), ys(n)
    integer(ip) :: i, c, k, ix, iy, jx, ncell, ncol
    real(dp) :: inv_cs, fx

    ncell = ncx * ncy
    ncol = nsub * ncell
    inv_cs = 1.0_dp / cs
    ! the cells and columns first, in a loop of their own (it vectorises), then the counts
    do i = 1, n
      fx = (x(i) - xmin) * inv_cs
      ix = min(max(int(fx), 0), ncx - 1)
      iy = min(max(int((y(i) - ymin) * inv_cs), 0), ncy - 1)
      jx = min(max(int(fx * nsub), nsub * ix), nsub * ix + nsub - 1)
      cell_of(i) = ix + ncx * iy + 1
      place(i) = jx + nsub * ncx * iy + 1  ! the column, until the fill below
    end do
    column_start = 0
    do i = 1, n
      k = place(i)
      column_start(k + 1) = column_start(k + 1) + 1
    end do
    column_start(1) = 1
    do k = 1, ncol
      column_start(k + 1) = column_start(k + 1) + column_start(k)
    end do
    ! Fill in particle order so each column lists its particles in ascending index
    ! (column_start(k) is the fill pointer meanwhile: one array less).
    do i = 1, n
      k = place(i)
      place(i) = column_start(k)
      column_start(k) = column_start(k) + 1
    end do
    ! column_start(k) is now the start of column k + 1: shift back
    do k = ncol, 2, -1
      column_start(k) = column_start(k - 1)
    end do
    column_start(1) = 1
    do c = 1, ncell + 1
      cell_start(c) = column_start(nsub * (c - 1) + 1)
    end do
    do i = 1, n
      cell_members(place(i)) = i
      xs(place(i)) = x(i)
      ys(place(i)) = y(i)
    end do
  end subroutine build_cells

  !> The contiguous ranges ka(r) .. kb(r) of cell order that hold the particles of the
  !> cells within `reach` cells of cell (ix, iy): one per grid row, nr of them.
  pure subroutine stencil_ranges(ix, iy, reach, ncx, ncy, cell_start, nr, ka, kb)
    integer(ip), intent(in) :: ix, iy, reach, ncx, ncy
    integer(ip), intent(in) :: cell_start(ncx * ncy + 1)
    integer(ip), intent(out) :: nr, ka(max_ranges), kb(max_ranges)
    integer(ip) :: jx0, jx1, jy

    nr = 0
    jx0 = max(ix - reach, 0)
    jx1 = min(ix + reach, ncx - 1)
    if (jx0 > jx1) return
    do jy = max(iy - reach, 0), min(iy + reach, ncy - 1)
      nr = nr + 1
      ka(nr) = cell_start(jx0 + ncx * jy + 1)
      kb(nr) = cell_start(jx1 + ncx * jy + 2) - 1
    end do
  end subroutine stencil_ranges

  !> The particles after particle i in cell order within `support` of it (its owned
  !> pairs).  Writes at most `cap` indices to buf (whose last entry, buf(cap + 1), is
  !> scratch); m returns the number found (which may exceed cap).
  pure subroutine gather_owned(i, n, xs, ys, place, cell_of, ncx, ncy, cell_start, cell_members, &
                               reach, support, cap, buf, m)
    integer(ip), intent(in) :: i, n, ncx, ncy, reach, cap
    real(dp), intent(in) :: xs(n), ys(n), support
    integer(ip), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
    integer(ip), intent(inout) :: buf(cap + 1)
    integer(ip), intent(out) :: m
    integer(ip) :: ix, iy, k, r, nr, ka(max_ranges), kb(max_ranges)
    real(dp) :: px, py, dx, dy, s2

    s2 = support * support
    px = xs(place(i))
    py = ys(place(i))
    ix = mod(cell_of(i) - 1, ncx)
    iy = (cell_of(i) - 1) / ncx
    call stencil_ranges(ix, iy, reach, ncx, ncy, cell_start, nr, ka, kb)
    m = 0
    do r = 1, nr
      ! rows below i's own lie before it in cell order (empty), its own row from the
      ! particle after it on, the rows above whole
      ka(r) = max(ka(r), place(i) + 1)
      ! Branch-free append: every candidate is written at the next free place (or the
      ! scratch entry once buf is full) and kept only if it is close enough; an
      ! accept-or-reject branch taken a third of the time is mispredicted too often.
      do k = ka(r), kb(r)
        dx = px - xs(k)
        dy = py - ys(k)
        buf(min(m, cap) + 1) = cell_members(k)
        m = m + merge(1_ip, 0_ip, dx * dx + dy * dy < s2)
      end do
    end do
  end subroutine gather_owned

  !> Owned-pair lists of the first nl particles among all n, in slots:
  !> nbr(nstart(i) : nstart(i) + counts(i) - 1) are the particles after i in cell order
  !> within support of it, ascending by cell.  A slot is some entries longer than its
  !> list, so that next step's lists, which differ little, fit in one pass without a
  !> counting pass or a compaction.
  !> If on entry counts(1) >= 0, counts holds last step's numbers and sizes the slots;
  !> otherwise a counting pass finds them first.  A list that outgrows its slot is
  !> gathered again into a new slot after the others.
  !> On return, needed > cap means nbr is too small (the lists are unusable; the caller
  !> grows nbr and calls again, with the counts now known), ntot is the number of pairs,
  !> -1 when the slots would overflow 32-bit indices, or -2 when the cells are smaller
  !> than support / cells_per_support (the search block would not fit its arrays).
  subroutine build_neighbour_list(nl, n, xs, ys, place, cell_of, cs, ncx, ncy, cell_start, &
                                  cell_members, support, cap, nstart, nbr, counts, needed, ntot)
    integer(ip), intent(in) :: nl, n, ncx, ncy, cap
    real(dp), intent(in) :: xs(n), ys(n), cs, support
    integer(ip), intent(in) :: place(n), cell_of(n), cell_start(ncx * ncy + 1), cell_members(n)
    integer(ip), intent(out) :: nstart(nl + 1)
    integer(ip), intent(inout) :: nbr(cap), counts(nl)
    integer(ip), intent(out) :: needed, ntot
    integer(ip) :: i, m, overflow, reach, nothing(1)
    integer(lp) :: total

    needed = 0
    ntot = 0
    nstart(1) = 1
    if (nl == 0) return
    reach = ceiling(support / cs)
    if (reach > cells_per_support) then
      ntot = -2
      return
    end if
    if (counts(1) < 0) then
      !$omp parallel do schedule(static) if(nl >= min_pair_targets) private(m, nothing)
      do i = 1, nl
        call gather_owned(i, n, xs, ys, place, cell_of, ncx, ncy, cell_start, cell_members, &
                          reach, support, 0_ip, nothing, m)
        counts(i) = m
      end do
      !$omp end parallel do
    end if

    total = 0
    do i = 1, nl
      total = total + slot_size(counts(i))
    end do
    if (total > int(huge(1_ip), lp) - 1) then
      ntot = -1
      return
    end if
    needed = int(total, ip)
    if (needed > cap) return
    do i = 1, nl
      nstart(i + 1) = nstart(i) + slot_size(counts(i))
    end do
    overflow = 0
    ! a slot of size s holds s - 1 neighbours and the scratch entry of gather_owned
    !$omp parallel do schedule(static) if(needed >= min_pair_work) private(m) reduction(+:overflow)
    do i = 1, nl
      call gather_owned(i, n, xs, ys, place, cell_of, ncx, ncy, cell_start, cell_members, &
                        reach, support, nstart(i + 1) - nstart(i) - 1, nbr(nstart(i)), m)
      if (m > nstart(i + 1) - nstart(i) - 1) overflow = overflow + 1
      counts(i) = m
    end do
    !$omp end parallel do
    if (overflow > 0) then
      ! The few lists that outgrew their slots (their counts are exact now) move to new
      ! slots after the others and are gathered again; nstart(nl + 1) stays the end of
      ! the regular slots.
      total = nstart(nl + 1)
      do i = 1, nl
        if (counts(i) > nstart(i + 1) - nstart(i) - 1) then
          if (total + counts(i) + 1 > int(cap, lp) + 1) then
            needed = int(min(total + counts(i) + 1 + (nl - i) * 2_lp, int(huge(1_ip), lp)), ip)
            return
          end if
          nstart(i) = int(total, ip)
          total = total + counts(i) + 1
          call gather_owned(i, n, xs, ys, place, cell_of, ncx, ncy, cell_start, cell_members, &
                            reach, support, counts(i), nbr(nstart(i)), m)
        end if
      end do
      needed = int(total - 1, ip)
    end if
    ntot = int(sum(int(counts, lp)), ip)

  contains

    !> Slot for a list of about m entries: an eighth more, and the scratch entry.
    pure integer(lp) function slot_size(m)
      integer(ip), intent(in) :: m
      slot_size = int(m, lp) + m / 8 + 2
    end function slot_size

  end subroutine build_neighbour_list

  !> Strips of the grid for sums that evaluate each pair once: strip s holds the cell rows
  !> (in 1-D, the cells) (s-1) H .. s H - 1, with H at least the R cells a support spans.
  !> A pair's owner is the particle listed first in cell order, so the pairs owned in
  !> strip s reach into strips s and s + 1 only, and strips two apart never touch the
  !> same particle.  H is also large enough for about max_strips strips, so that a strip
  !> is work worth a thread's while (and two threads rarely write to one cache line); it
  !> depends on the grid only, never on the number of threads.
  !> A strip is a contiguous range of cells, so its particles are the range
  !> cell_members(strip_first(s) : strip_first(s+1) - 1) of the cell order: no sorting.
  subroutine build_strips(cs, support, ncx, ncy, cell_start, nstrip, strip_first)
    real(dp), intent(in) :: cs, support
    integer(ip), intent(in) :: ncx, ncy, cell_start(ncx * ncy + 1)
    integer(ip), intent(out) :: nstrip
    integer(ip), intent(out) :: strip_first(*)

    call strips_of_height(ceiling(support / cs), ncx, ncy, cell_start, nstrip, strip_first)
  end subroutine build_strips

  !> Strips at least rows cell rows (in 1-D, cells) high, as build_strips: for sweeps that
  !> say themselves how many rows a particle's pairs span (adaptive_smoothing::cell_reach).
  subroutine strips_of_height(rows, ncx, ncy, cell_start, nstrip, strip_first)
    integer(ip), intent(in) :: rows, ncx, ncy, cell_start(ncx * ncy + 1)
    integer(ip), intent(out) :: nstrip
    integer(ip), intent(out) :: strip_first(*)
    integer, parameter :: max_strips = 128
    integer(ip) :: s, lines, height, cells_per_line

    lines = merge(ncy, ncx, ncy > 1)
    cells_per_line = merge(ncx, 1, ncy > 1)
    height = max(rows, (lines + max_strips - 1) / max_strips)
    nstrip = (lines + height - 1) / height
    do s = 1, nstrip
      strip_first(s) = cell_start((s - 1) * height * cells_per_line + 1)
    end do
    strip_first(nstrip + 1) = cell_start(ncx * ncy + 1)
  end subroutine strips_of_height

end module binning
