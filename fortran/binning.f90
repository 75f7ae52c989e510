!> Neighbour binning: cell lists of side >= the kernel support, built by a
!> counting sort, and per-particle neighbour lists in compressed-row form.
!>
!> Particles are binned on a regular grid of `ncx * ncy` cells (ncy = 1 in 1-D,
!> where every y is zero).  `cell_start(c) .. cell_start(c+1)-1` indexes the
!> particles of cell c in `cell_members`, so each cell is one contiguous range.
!> A pair is a neighbour pair when r < support; the cell side is the support
!> enlarged by a relative 1e-12 so that rounding in the cell index can never
!> separate a pair by two cells (pairs exactly at r = support are excluded
!> everywhere, matching the kernels, which are zero there).
module binning
  use dasph_kinds, only: dp, ip, lp
  use parallel_thresholds, only: min_pair_targets
  implicit none
  private
  public :: cell_side, build_cells, gather_neighbours, build_neighbour_list

contains

  !> Cell side used for a kernel support radius (m).
  pure function cell_side(support) result(cs)
    real(dp), intent(in) :: support
    real(dp) :: cs
    cs = support * (1.0_dp + 1.0e-12_dp)
  end function cell_side

  !> Cell of each particle and the cell-ordered particle list (counting sort, O(N)).
  subroutine build_cells(n, x, y, xmin, ymin, cs, ncx, ncy, cell_of, cell_start, cell_members)
    integer(ip), intent(in) :: n, ncx, ncy
    real(dp), intent(in) :: x(n), y(n), xmin, ymin, cs
    integer(ip), intent(out) :: cell_of(n)
    integer(ip), intent(out) :: cell_start(ncx * ncy + 1)
    integer(ip), intent(out) :: cell_members(n)
    integer(ip) :: i, c, ix, iy, ncell
    real(dp) :: inv_cs

    ncell = ncx * ncy
    inv_cs = 1.0_dp / cs
    cell_start = 0
    do i = 1, n
      ix = min(max(int((x(i) - xmin) * inv_cs), 0), ncx - 1)
      iy = min(max(int((y(i) - ymin) * inv_cs), 0), ncy - 1)
      c = ix + ncx * iy + 1
      cell_of(i) = c
      cell_start(c + 1) = cell_start(c + 1) + 1
    end do
    cell_start(1) = 1
    do c = 1, ncell
      cell_start(c + 1) = cell_start(c + 1) + cell_start(c)
    end do
    ! Fill in particle order so each cell lists its particles in ascending index.
    block
      integer(ip), allocatable :: fill(:)
      allocate(fill(ncell))
      fill(:) = cell_start(1:ncell)
      do i = 1, n
        c = cell_of(i)
        cell_members(fill(c)) = i
        fill(c) = fill(c) + 1
      end do
    end block
  end subroutine build_cells

  !> Particles within `support` of the point (px, py).  Writes at most `cap`
  !> indices to buf; m returns the number found (which may exceed cap).
  pure subroutine gather_neighbours(px, py, n, x, y, xmin, ymin, cs, ncx, ncy, &
                                    cell_start, cell_members, support, cap, buf, m)
    real(dp), intent(in) :: px, py, xmin, ymin, cs, support
    integer(ip), intent(in) :: n, ncx, ncy, cap
    real(dp), intent(in) :: x(n), y(n)
    integer(ip), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
    integer(ip), intent(inout) :: buf(cap)
    integer(ip), intent(out) :: m
    integer(ip) :: ix, iy, jx, jy, c, k, j
    real(dp) :: dx, dy, s2, inv_cs

    inv_cs = 1.0_dp / cs
    s2 = support * support
    ix = int(floor((px - xmin) * inv_cs))
    iy = int(floor((py - ymin) * inv_cs))
    m = 0
    do jy = max(iy - 1, 0), min(iy + 1, ncy - 1)
      do jx = max(ix - 1, 0), min(ix + 1, ncx - 1)
        c = jx + ncx * jy + 1
        do k = cell_start(c), cell_start(c + 1) - 1
          j = cell_members(k)
          dx = px - x(j)
          dy = py - y(j)
          if (dx * dx + dy * dy < s2) then
            m = m + 1
            if (m <= cap) buf(m) = j
          end if
        end do
      end do
    end do
  end subroutine gather_neighbours

  !> Neighbour lists of the first nt particles among all n (self included).
  !> nbr(nstart(i) : nstart(i+1)-1) are the neighbours of i, ascending by cell.
  !> counts(i) returns the number of neighbours of i.  If on entry counts(1) >= 0, counts
  !> holds last step's numbers: the lists are then gathered in one pass into slots (of that
  !> size plus some slack, in the scratch array slots) and copied, packed, into nbr; only if
  !> a slot overflows (or slots or nbr is too small, slots_needed says how large slots must
  !> be) are they counted first and gathered again.  If the lists need more than
  !> cap entries nothing is filled and ntot returns the size needed (the caller grows nbr and
  !> calls again); ntot = -1 when the pair count would overflow 32-bit indices.
  subroutine build_neighbour_list(nt, n, x, y, xmin, ymin, cs, ncx, ncy, cell_start, &
                                  cell_members, support, cap, nstart, nbr, counts, slot_cap, slots, &
                                  slots_needed, ntot)
    integer(ip), intent(in) :: nt, n, ncx, ncy, cap, slot_cap
    real(dp), intent(in) :: x(n), y(n), xmin, ymin, cs, support
    integer(ip), intent(in) :: cell_start(ncx * ncy + 1), cell_members(n)
    integer(ip), intent(out) :: nstart(nt + 1)
    integer(ip), intent(inout) :: nbr(cap), counts(nt), slots(slot_cap)
    integer(ip), intent(out) :: slots_needed, ntot
    integer(ip) :: i, m, nothing(1)
    integer(lp) :: total

    slots_needed = 0
    if (counts(1) >= 0) then
      if (gathered_in_slots()) return
    end if

    !$omp parallel do schedule(static) if(nt >= min_pair_targets) private(m, nothing)
    do i = 1, nt
      call gather_neighbours(x(i), y(i), n, x, y, xmin, ymin, cs, ncx, ncy, &
                             cell_start, cell_members, support, 0_ip, nothing, m)
      counts(i) = m
    end do
    !$omp end parallel do
    total = sum(int(counts, lp))
    if (total > int(huge(1_ip), lp) - 1) then
      ntot = -1
      return
    end if
    nstart(1) = 1
    do i = 1, nt
      nstart(i + 1) = nstart(i) + counts(i)
    end do
    ntot = nstart(nt + 1) - 1
    if (ntot > cap) return

    !$omp parallel do schedule(static) if(nt >= min_pair_targets) private(m)
    do i = 1, nt
      call gather_neighbours(x(i), y(i), n, x, y, xmin, ymin, cs, ncx, ncy, &
                             cell_start, cell_members, support, counts(i), &
                             nbr(nstart(i)), m)
    end do
    !$omp end parallel do

  contains

    !> One gathering pass into slots sized from the previous counts, then compaction;
    !> false (lists unusable) if a slot overflowed or the slots do not fit in nbr.
    logical function gathered_in_slots() result(ok)
      integer(ip) :: overflow, k
      integer(ip), allocatable :: slot_start(:)
      integer(lp) :: total_slots

      ok = .false.
      total_slots = 0
      do i = 1, nt
        total_slots = total_slots + counts(i) + counts(i) / 8 + 2
      end do
      slots_needed = int(min(total_slots, int(huge(1_ip), lp)), ip)
      if (total_slots > int(slot_cap, lp)) return
      allocate(slot_start(nt + 1))
      slot_start(1) = 1
      do i = 1, nt
        slot_start(i + 1) = slot_start(i) + counts(i) + counts(i) / 8 + 2
      end do
      overflow = 0
      !$omp parallel do schedule(static) if(nt >= min_pair_targets) private(m) reduction(+:overflow)
      do i = 1, nt
        call gather_neighbours(x(i), y(i), n, x, y, xmin, ymin, cs, ncx, ncy, cell_start, &
                               cell_members, support, slot_start(i + 1) - slot_start(i), &
                               slots(slot_start(i)), m)
        if (m > slot_start(i + 1) - slot_start(i)) overflow = overflow + 1
        counts(i) = m
      end do
      !$omp end parallel do
      if (overflow > 0) return
      nstart(1) = 1
      do i = 1, nt
        nstart(i + 1) = nstart(i) + counts(i)
      end do
      ntot = nstart(nt + 1) - 1
      if (ntot > cap) return
      ! pack: from the scratch slots into nbr, every list independently
      !$omp parallel do schedule(static) if(nt >= min_pair_targets) private(k)
      do i = 1, nt
        do k = 0, counts(i) - 1
          nbr(nstart(i) + k) = slots(slot_start(i) + k)
        end do
      end do
      !$omp end parallel do
      ok = .true.
    end function gathered_in_slots

  end subroutine build_neighbour_list

end module binning
