!> Kernel sums over precomputed neighbour lists (see `binning`): the neighbours of i are
!> nbr(nstart(i) : nstart(i) + counts(i) - 1).
!>
!> The depth and depth-gradient sum, the one every step needs, evaluates each pair once
!> (see there).  The others loop over target particles i = 1..nt and their neighbours;
!> every particle accumulates only its own result, in list order.  Either way the results
!> do not depend on the number of OpenMP threads.  Indices above nt (ghost particles,
!> periodic copies) contribute as neighbours only.
module kernel_sums
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pair_targets
  use kernels, only: kernel_t, KERNEL_GAUSSIAN
  implicit none
  private
  public :: depth_and_gradient_sum, velocity_gradient_sum, viscous_sum, fluid_mean_depth

contains

  ! private copies of the kernel functions, inlined into the pair loops
  include "kernel_eval.inc"

  !> Depth h_i = sum_j V_j W(r_ij) and depth gradient grad h_i = sum_j V_j grad_i W_spiky(r_ij)
  !> in one pass, each pair of targets evaluated once and added to both (W and |grad W|
  !> are symmetric; grad_j W_ji = -grad_i W_ij): on one thread this takes 0.64 of the time
  !> of evaluating every pair from both sides (benchmarks/bench_symmetry.py).
  !> A pair is owned by the particle listed first in cell order: in a list (ascending by
  !> cell, a cell's particles ascending by index) the entries from the particle itself
  !> on.  Neighbours that are not targets (ghosts, periodic copies, indices > nt) own
  !> nothing: each target evaluates them on its own.  The strips of binning::build_strips
  !> are done in two colours, even then odd; strips of one colour touch disjoint
  !> particles, and every particle receives its contributions in an order fixed by the
  !> strips alone, so the sums do not depend on the number of threads.
  subroutine depth_and_gradient_sum(nt, nlisted, n, x, y, vol, kern, nstart, counts, nbr, nstrip, strip_first, &
                                    strip_members, h, dhdx, dhdy)
    integer(ip), intent(in) :: nt, nlisted, n, nstart(nt), counts(nt), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(nlisted)
    real(dp), intent(in) :: x(n), y(n), vol(n)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: h(nt), dhdx(nt), dhdy(nt)
    integer(ip) :: i, k, j, s, t, colour, kself, kend
    real(dp) :: acc, gx, gy, dx, dy, r, w, f, vi

    h = 0.0_dp
    dhdx = 0.0_dp
    dhdy = 0.0_dp
    do colour = 1, 2
      !$omp parallel do schedule(dynamic) if(nt >= min_pair_targets) &
      !$omp private(t, i, k, j, kself, kend, acc, gx, gy, dx, dy, r, w, f, vi)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          i = strip_members(t)
          if (i > nt) cycle  ! listed, but no target of this sum
          vi = vol(i)
          acc = 0.0_dp
          gx = 0.0_dp
          gy = 0.0_dp
          ! before the particle itself: pairs owned by the neighbour, unless it is no target
          kself = nstart(i)
          kend = nstart(i) + counts(i) - 1
          do while (kself <= kend)
            j = nbr(kself)
            if (j == i) exit
            if (j > nt) then
              dx = x(i) - x(j)
              dy = y(i) - y(j)
              r = sqrt(dx * dx + dy * dy)
              acc = acc + vol(j) * depth_weight(kern, r)
              f = vol(j) * gradient_factor(kern, r)
              gx = gx + f * dx
              gy = gy + f * dy
            end if
            kself = kself + 1
          end do
          acc = acc + vi * depth_weight(kern, 0.0_dp)
          ! from the particle itself on: owned pairs, added to both ends
          do k = kself + 1, kend
            j = nbr(k)
            dx = x(i) - x(j)
            dy = y(i) - y(j)
            r = sqrt(dx * dx + dy * dy)
            w = depth_weight(kern, r)
            f = gradient_factor(kern, r)
            acc = acc + vol(j) * w
            gx = gx + vol(j) * f * dx
            gy = gy + vol(j) * f * dy
            if (j <= nt) then
              h(j) = h(j) + vi * w
              dhdx(j) = dhdx(j) - vi * f * dx
              dhdy(j) = dhdy(j) - vi * f * dy
            end if
          end do
          h(i) = h(i) + acc
          dhdx(i) = dhdx(i) + gx
          dhdy(i) = dhdy(i) + gy
        end do
      end do
      !$omp end parallel do
    end do
  end subroutine depth_and_gradient_sum

  !> Velocity gradient G_ab = dU_a/dx_b = (1/h_i) sum_j V_j (U_j - U_i)_a d_b W_ij (1/s).
  subroutine velocity_gradient_sum(nt, n, x, y, u, v, vol, h, kern, nstart, counts, nbr, &
                                   dudx, dudy, dvdx, dvdy)
    integer(ip), intent(in) :: nt, n, nstart(nt), counts(nt), nbr(*)
    real(dp), intent(in) :: x(n), y(n), u(n), v(n), vol(n), h(nt)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: dudx(nt), dudy(nt), dvdx(nt), dvdy(nt)
    integer(ip) :: i, k, j
    real(dp) :: dx, dy, f, du, dv, axx, axy, ayx, ayy

    !$omp parallel do schedule(static) if(nt >= min_pair_targets) private(k, j, dx, dy, f, du, dv, axx, axy, ayx, ayy)
    do i = 1, nt
      axx = 0.0_dp; axy = 0.0_dp; ayx = 0.0_dp; ayy = 0.0_dp
      do k = nstart(i), nstart(i) + counts(i) - 1
        j = nbr(k)
        dx = x(i) - x(j)
        dy = y(i) - y(j)
        f = vol(j) * gradient_factor(kern, sqrt(dx * dx + dy * dy))
        du = u(j) - u(i)
        dv = v(j) - v(i)
        axx = axx + du * f * dx
        axy = axy + du * f * dy
        ayx = ayx + dv * f * dx
        ayy = ayy + dv * f * dy
      end do
      if (h(i) > 0.0_dp) then
        dudx(i) = axx / h(i); dudy(i) = axy / h(i)
        dvdx(i) = ayx / h(i); dvdy(i) = ayy / h(i)
      else
        dudx(i) = 0.0_dp; dudy(i) = 0.0_dp; dvdx(i) = 0.0_dp; dvdy(i) = 0.0_dp
      end if
    end do
    !$omp end parallel do
  end subroutine velocity_gradient_sum

  !> Adds the Newtonian viscous acceleration nu/h_i sum_j V_j (U_j - U_i) lap W_ij (m/s^2).
  subroutine viscous_sum(nt, n, x, y, u, v, vol, h, nu, kern, nstart, counts, nbr, ax, ay)
    integer(ip), intent(in) :: nt, n, nstart(nt), counts(nt), nbr(*)
    real(dp), intent(in) :: x(n), y(n), u(n), v(n), vol(n), h(nt), nu
    type(kernel_t), intent(in) :: kern
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip) :: i, k, j
    real(dp) :: dx, dy, w, su, sv

    !$omp parallel do schedule(static) if(nt >= min_pair_targets) private(k, j, dx, dy, w, su, sv)
    do i = 1, nt
      su = 0.0_dp
      sv = 0.0_dp
      do k = nstart(i), nstart(i) + counts(i) - 1
        j = nbr(k)
        dx = x(i) - x(j)
        dy = y(i) - y(j)
        w = vol(j) * laplacian_weight(kern, sqrt(dx * dx + dy * dy))
        su = su + (u(j) - u(i)) * w
        sv = sv + (v(j) - v(i)) * w
      end do
      if (h(i) > 0.0_dp) then
        ax(i) = ax(i) + nu * su / h(i)
        ay(i) = ay(i) + nu * sv / h(i)
      end if
    end do
    !$omp end parallel do
  end subroutine viscous_sum

  !> Kernel-weighted mean depth of the fluid neighbours (indices <= nfluid) of
  !> particles i0..i1: hbar_i = sum_j h_j W_ij / sum_j W_ij (eq. 36; 0 if none).
  subroutine fluid_mean_depth(i0, i1, nt, n, nfluid, x, y, h, kern, nstart, counts, nbr, hbar)
    integer(ip), intent(in) :: i0, i1, nt, n, nfluid, nstart(nt), counts(nt), nbr(*)
    real(dp), intent(in) :: x(n), y(n), h(nt)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: hbar(i0:i1)
    integer(ip) :: i, k, j
    real(dp) :: dx, dy, w, sw, swh

    !$omp parallel do schedule(static) if(i1 - i0 + 1 >= min_pair_targets) private(k, j, dx, dy, w, sw, swh)
    do i = i0, i1
      sw = 0.0_dp
      swh = 0.0_dp
      do k = nstart(i), nstart(i) + counts(i) - 1
        j = nbr(k)
        if (j > nfluid) cycle
        dx = x(i) - x(j)
        dy = y(i) - y(j)
        w = depth_weight(kern, sqrt(dx * dx + dy * dy))
        sw = sw + w
        swh = swh + w * h(j)
      end do
      if (sw > 0.0_dp) then
        hbar(i) = swh / sw
      else
        hbar(i) = 0.0_dp
      end if
    end do
    !$omp end parallel do
  end subroutine fluid_mean_depth

end module kernel_sums
