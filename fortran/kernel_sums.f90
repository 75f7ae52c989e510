!> Kernel sums.  The sums the step needs run over the owned-pair lists of `binning`
!> (the particles after i in cell order within the support: nbr(nstart(i) : nstart(i) +
!> counts(i) - 1)): each pair is evaluated once and added to both particles (W and
!> lap W are symmetric, grad_j W_ji = -grad_i W_ij), which on one thread takes 0.64 of
!> the time of evaluating every pair from both sides (benchmarks/bench_symmetry.py).
!>
!> Only the first nt particles (the targets) receive sums; the others (ghosts, periodic
!> copies) contribute as neighbours only, and pairs of two of them are skipped.  Lists
!> are visited strip by strip (binning::build_strips), the strips in two colours, even
!> then odd: strips of one colour touch disjoint particles, and every particle receives
!> its contributions in an order fixed by the strips alone, so the sums do not depend on
!> the number of OpenMP threads.
!>
!> Sums at arbitrary points (depth maps, the ghost walls' mean fluid depth) search the
!> cells directly (point_weight_sums).
module kernel_sums
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pair_targets
  use kernels, only: kernel_t, KERNEL_GAUSSIAN
  use binning, only: stencil_ranges, max_ranges
  implicit none
  private
  public :: depth_and_gradient_sum, velocity_gradient_sum, viscous_sum, fluid_mean_depth, depth_at_points

contains

  ! private copies of the kernel functions, inlined into the pair loops
  include "kernel_eval.inc"

  !> Depth h_i = sum_j V_j W(r_ij), self included, and depth gradient
  !> grad h_i = sum_j V_j grad_i W_spiky(r_ij), in one pass.
  subroutine depth_and_gradient_sum(nt, nl, n, x, y, vol, kern, nstart, counts, nbr, nstrip, strip_first, &
                                    strip_members, h, dhdx, dhdy)
    integer(ip), intent(in) :: nt, nl, n, nstart(nl), counts(nl), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(nl)
    real(dp), intent(in) :: x(n), y(n), vol(n)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: h(nt), dhdx(nt), dhdy(nt)
    integer(ip) :: a, b, k, s, t, colour
    real(dp) :: acc, gx, gy, dx, dy, r, w, f

    h = vol(1:nt) * depth_weight(kern, 0.0_dp)
    dhdx = 0.0_dp
    dhdy = 0.0_dp
    do colour = 1, 2
      !$omp parallel do schedule(dynamic) if(nl >= min_pair_targets) &
      !$omp private(t, a, b, k, acc, gx, gy, dx, dy, r, w, f)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          a = strip_members(t)
          acc = 0.0_dp
          gx = 0.0_dp
          gy = 0.0_dp
          do k = nstart(a), nstart(a) + counts(a) - 1
            b = nbr(k)
            if (a > nt .and. b > nt) cycle
            dx = x(a) - x(b)
            dy = y(a) - y(b)
            r = sqrt(dx * dx + dy * dy)
            w = depth_weight(kern, r)
            f = gradient_factor(kern, r)
            acc = acc + vol(b) * w
            gx = gx + vol(b) * f * dx
            gy = gy + vol(b) * f * dy
            if (b <= nt) then
              h(b) = h(b) + vol(a) * w
              dhdx(b) = dhdx(b) - vol(a) * f * dx
              dhdy(b) = dhdy(b) - vol(a) * f * dy
            end if
          end do
          if (a <= nt) then
            h(a) = h(a) + acc
            dhdx(a) = dhdx(a) + gx
            dhdy(a) = dhdy(a) + gy
          end if
        end do
      end do
      !$omp end parallel do
    end do
  end subroutine depth_and_gradient_sum

  !> Velocity gradient G_ab = dU_a/dx_b = (1/h_i) sum_j V_j (U_j - U_i)_a d_b W_ij (1/s).
  !> The pair's term for j, V_i (U_i - U_j)_a d_b W_ji, is V_i (U_j - U_i)_a d_b W_ij.
  subroutine velocity_gradient_sum(nt, nl, n, x, y, u, v, vol, h, kern, nstart, counts, nbr, nstrip, &
                                   strip_first, strip_members, dudx, dudy, dvdx, dvdy)
    integer(ip), intent(in) :: nt, nl, n, nstart(nl), counts(nl), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(nl)
    real(dp), intent(in) :: x(n), y(n), u(n), v(n), vol(n), h(nt)
    type(kernel_t), intent(in) :: kern
    real(dp), intent(out) :: dudx(nt), dudy(nt), dvdx(nt), dvdy(nt)
    integer(ip) :: a, b, k, s, t, colour, i
    real(dp) :: dx, dy, f, du, dv, axx, axy, ayx, ayy

    dudx = 0.0_dp; dudy = 0.0_dp; dvdx = 0.0_dp; dvdy = 0.0_dp
    do colour = 1, 2
      !$omp parallel do schedule(dynamic) if(nl >= min_pair_targets) &
      !$omp private(t, a, b, k, dx, dy, f, du, dv, axx, axy, ayx, ayy)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          a = strip_members(t)
          axx = 0.0_dp; axy = 0.0_dp; ayx = 0.0_dp; ayy = 0.0_dp
          do k = nstart(a), nstart(a) + counts(a) - 1
            b = nbr(k)
            if (a > nt .and. b > nt) cycle
            dx = x(a) - x(b)
            dy = y(a) - y(b)
            f = gradient_factor(kern, sqrt(dx * dx + dy * dy))
            du = (u(b) - u(a)) * f
            dv = (v(b) - v(a)) * f
            axx = axx + vol(b) * du * dx
            axy = axy + vol(b) * du * dy
            ayx = ayx + vol(b) * dv * dx
            ayy = ayy + vol(b) * dv * dy
            if (b <= nt) then
              dudx(b) = dudx(b) + vol(a) * du * dx
              dudy(b) = dudy(b) + vol(a) * du * dy
              dvdx(b) = dvdx(b) + vol(a) * dv * dx
              dvdy(b) = dvdy(b) + vol(a) * dv * dy
            end if
          end do
          if (a <= nt) then
            dudx(a) = dudx(a) + axx; dudy(a) = dudy(a) + axy
            dvdx(a) = dvdx(a) + ayx; dvdy(a) = dvdy(a) + ayy
          end if
        end do
      end do
      !$omp end parallel do
    end do
    !$omp parallel do schedule(static) if(nt >= min_pair_targets)
    do i = 1, nt
      if (h(i) > 0.0_dp) then
        dudx(i) = dudx(i) / h(i); dudy(i) = dudy(i) / h(i)
        dvdx(i) = dvdx(i) / h(i); dvdy(i) = dvdy(i) / h(i)
      else
        dudx(i) = 0.0_dp; dudy(i) = 0.0_dp; dvdx(i) = 0.0_dp; dvdy(i) = 0.0_dp
      end if
    end do
    !$omp end parallel do
  end subroutine velocity_gradient_sum

  !> Adds the Newtonian viscous acceleration nu/h_i sum_j V_j (U_j - U_i) lap W_ij (m/s^2).
  subroutine viscous_sum(nt, nl, n, x, y, u, v, vol, h, nu, kern, nstart, counts, nbr, nstrip, &
                         strip_first, strip_members, ax, ay)
    integer(ip), intent(in) :: nt, nl, n, nstart(nl), counts(nl), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(nl)
    real(dp), intent(in) :: x(n), y(n), u(n), v(n), vol(n), h(nt), nu
    type(kernel_t), intent(in) :: kern
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip) :: a, b, k, s, t, colour
    real(dp) :: dx, dy, w, du, dv, su, sv, cb

    do colour = 1, 2
      !$omp parallel do schedule(dynamic) if(nl >= min_pair_targets) &
      !$omp private(t, a, b, k, dx, dy, w, du, dv, su, sv, cb)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          a = strip_members(t)
          su = 0.0_dp
          sv = 0.0_dp
          do k = nstart(a), nstart(a) + counts(a) - 1
            b = nbr(k)
            if (a > nt .and. b > nt) cycle
            dx = x(a) - x(b)
            dy = y(a) - y(b)
            w = laplacian_weight(kern, sqrt(dx * dx + dy * dy))
            du = (u(b) - u(a)) * w
            dv = (v(b) - v(a)) * w
            su = su + vol(b) * du
            sv = sv + vol(b) * dv
            if (b <= nt) then
              if (h(b) > 0.0_dp) then
                cb = nu * vol(a) / h(b)
                ax(b) = ax(b) - cb * du
                ay(b) = ay(b) - cb * dv
              end if
            end if
          end do
          if (a <= nt) then
            if (h(a) > 0.0_dp) then
              ax(a) = ax(a) + nu * su / h(a)
              ay(a) = ay(a) + nu * sv / h(a)
            end if
          end if
        end do
      end do
      !$omp end parallel do
    end do
  end subroutine viscous_sum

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
