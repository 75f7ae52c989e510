! The sweep of kernel_sums::pair_sums over the cells, strip by strip in two colours,
! included by its specialisations: each declares `velocity`, `viscous` (which sums to add),
! `shock` (the artificial viscosity's sweep instead of the depth's) and `polynomial` (the
! kernel family), as constants where it can, so that the compiler
! removes their branches and the candidate loop has none left to stop it vectorising.
! Arrays are in cell order (xc, yc, vc, uc, wc and the sums hc, ...), strip s's particles
! shifted by (s - 1) pad, so a row of the searched block is a contiguous range: loads and
! stores, no gathers, no scatters.
    integer(ip) :: s, t, colour, r, nr, ix, iy, d, bin, jx0, jx1
    integer(lp) :: k, k0, k1, kend, j, tp, send, off  ! 64-bit, like the reals: vectors of doubles
    ! t's candidate ranges in the work arrays: a row, or its two pieces in two strips
    integer(lp), dimension(2 * cells_per_support + 2) :: pa, pb
    real(dp) :: fx, fy, half
    ! added before truncating to an integer, so that int() rounds down ((fx - half) columns_per_cell
    ! > -shift_col)
    integer(ip), parameter :: shift = cells_per_support + 2, shift_col = columns_per_cell * shift
    real(dp) :: beyond2, dx, dy, r2, rr, w, f, va, vb, vm, du, dv, xa, ya, ua, wa, da, ca, vr, pij
    logical :: live
    ! t's sums, one partial sum per lane
    real(dp), dimension(lanes) :: acc, gx, gy, sxx, sxy, syx, syy, su, sv, sx, sy
    ! each thread's own copy of the kernel: its constants are then known not to change
    ! with the stores of the candidate loop, which loads them once instead of in every
    ! vector
    type(kernel_t) :: kl

    kl = kern
    beyond2 = 4.0_dp * kern%support**2
    do colour = 1, 2
      !$omp parallel do schedule(dynamic) if(work >= min_pair_work) &
      !$omp private(ix, iy, d, bin, jx0, jx1, fx, fy, half, send, off) &
      !$omp private(t, tp, r, nr, pa, pb, k, k0, k1, kend, j, dx, dy, r2, rr, w, f, va, vb, vm, du, dv) &
      !$omp private(xa, ya, ua, wa, da, ca, live, acc, gx, gy, sxx, sxy, syx, syy, su, sv, sx, sy) &
      !$omp firstprivate(kl)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          tp = t + (s - 1) * pad
          ! The owned half of t's block, one range of cell order per row from t's own up
          ! (the rows below lie before t): each row's columns clipped to those the disc of
          ! the support around t reaches in it, rows it misses left out (disc_half, from
          ! t's height in its cell row; t at fx, fy in cells from the grid's corner and in
          ! cell ix, iy, as the binning computes them).
          fx = (xc(tp) - xmin) * inv_cs
          fy = (yc(tp) - ymin) * inv_cs
          ix = min(max(int(fx), 0), ncx - 1)
          iy = min(max(int(fy), 0), ncy - 1)
          bin = min(max(int((fy - iy) * disc_bins), 0), disc_bins - 1)
          ! The ranges in the work arrays.  A row lies in t's strip or the next (strips
          ! are at least `reach` rows high; in 1-D, where the row is t's and its cells, t's
          ! range may reach into the next strip, in 2-D a row lies in one).
          send = strip_first(s + 1)
          off = (s - 1) * pad
          nr = 0
          do d = 0, min(reach, ncy - 1 - iy)
            half = disc_half(d, bin)
            if (half < 0.0_dp) exit
            ! in columns (an eighth of a cell: build_cells) of the row's cells
            jx1 = min(int((fx + half) * columns_per_cell + shift_col) - shift_col, &
                      columns_per_cell * (ix + reach + 1) - 1, columns_per_cell * ncx - 1)
            kend = column_start(jx1 + columns_per_cell * ncx * (iy + d) + 2) - 1
            if (d == 0) then
              ! t's own row from t on: the row's clipped start lies before t
              k1 = t + 1
            else
              jx0 = max(int((fx - half) * columns_per_cell + shift_col) - shift_col, &
                        columns_per_cell * (ix - reach), 0)
              k1 = max(column_start(jx0 + columns_per_cell * ncx * (iy + d) + 1), t + 1)
            end if
            if (k1 > kend) cycle
            if (k1 < send) then
              nr = nr + 1
              pa(nr) = k1 + off
              pb(nr) = min(kend, send - 1) + off
            end if
            if (kend >= send) then
              nr = nr + 1
              pa(nr) = max(k1, send) + off + pad
              pb(nr) = kend + off + pad
            end if
          end do
          va = vc(tp)
          xa = xc(tp)
          ya = yc(tp)
          if (velocity .or. viscous .or. shock) then
            ua = uc(tp)
            wa = wc(tp)
          end if
          if (shock) then
            da = dc(tp)
            ca = cc(tp)
          end if
          acc = 0.0_dp; gx = 0.0_dp; gy = 0.0_dp; sx = 0.0_dp; sy = 0.0_dp
          sxx = 0.0_dp; sxy = 0.0_dp; syx = 0.0_dp; syy = 0.0_dp
          su = 0.0_dp; sv = 0.0_dp
          do r = 1, nr
            ! Whole vectors: the last one's lanes past pb(r) read the strip's next entries
            ! or its padding, weigh zero and write back what they read (a scalar
            ! remainder loop took half the time of the sweep over lists of about 24
            ! entries).  Candidates at r >= support weigh exactly zero in every kernel,
            ! so they change no sum; the lanes past the row are put there (beyond2).
            ! t's own volume is masked too: without that select gcc kept the loop's
            ! stores out of registers (2.5 times slower).
            do k0 = pa(r), pb(r), lanes
            !$omp simd private(k, live, vb, vm, dx, dy, r2, rr, w, f, du, dv, vr, pij)
            do j = 1, lanes
              k = k0 + j - 1
              live = k <= pb(r)
              vb = vc(k)
              vm = merge(va, 0.0_dp, live)
              dx = xa - xc(k)
              dy = ya - yc(k)
              r2 = dx * dx + dy * dy + merge(0.0_dp, beyond2, live)
              rr = sqrt(r2)
              if (polynomial) then
                ! neither waits for the square root but f's last product
                ! without their constants, which multiply the sums once (kernel_scales)
                w = poly6_shape_sq(kl, r2)
                f = spiky_shape_sq(kl, rr, r2)
              else
                w = depth_weight(kl, rr)
                f = gradient_factor(kl, rr)
              end if
              if (shock) then
                ! Monaghan's viscous pressure Pi of an approaching pair times the gradient
                ! factor: t gets -V_k Pi grad_t W, k gets +V_t Pi grad_t W
                ! (min(v.r, 0): zero for receding pairs without a condition, under which
                ! gcc would not vectorise the division)
                vr = (ua - uc(k)) * dx + (wa - wc(k)) * dy
                pij = -alpha * 0.5_dp * (ca + cc(k)) * kl%hs * min(vr, 0.0_dp) &
                      / ((r2 + soft) * max(0.5_dp * (da + dc(k)), tiny(1.0_dp))) * f
                sx(j) = sx(j) - vb * pij * dx
                sy(j) = sy(j) - vb * pij * dy
                axc(k) = axc(k) + vm * pij * dx
                ayc(k) = ayc(k) + vm * pij * dy
              else
                acc(j) = acc(j) + vb * w
                gx(j) = gx(j) + vb * f * dx
                gy(j) = gy(j) + vb * f * dy
                hc(k) = hc(k) + vm * w
                gxc(k) = gxc(k) - vm * f * dx
                gyc(k) = gyc(k) - vm * f * dy
              end if
              if (velocity) then
                du = (uc(k) - ua) * f
                dv = (wc(k) - wa) * f
                sxx(j) = sxx(j) + vb * du * dx
                sxy(j) = sxy(j) + vb * du * dy
                syx(j) = syx(j) + vb * dv * dx
                syy(j) = syy(j) + vb * dv * dy
                sxxc(k) = sxxc(k) + vm * du * dx
                sxyc(k) = sxyc(k) + vm * du * dy
                syxc(k) = syxc(k) + vm * dv * dx
                syyc(k) = syyc(k) + vm * dv * dy
              end if
              if (viscous) then
                if (polynomial) then
                  w = viscosity_shape(kl, rr)
                else
                  w = laplacian_weight(kl, rr)
                end if
                du = (uc(k) - ua) * w
                dv = (wc(k) - wa) * w
                su(j) = su(j) + vb * du
                sv(j) = sv(j) + vb * dv
                luc(k) = luc(k) - vm * du
                lvc(k) = lvc(k) - vm * dv
              end if
            end do
            end do
          end do
          if (shock) then
            axc(tp) = axc(tp) + lane_sum(sx)
            ayc(tp) = ayc(tp) + lane_sum(sy)
          else
            hc(tp) = hc(tp) + lane_sum(acc)
            gxc(tp) = gxc(tp) + lane_sum(gx)
            gyc(tp) = gyc(tp) + lane_sum(gy)
          end if
          if (velocity) then
            sxxc(tp) = sxxc(tp) + lane_sum(sxx); sxyc(tp) = sxyc(tp) + lane_sum(sxy)
            syxc(tp) = syxc(tp) + lane_sum(syx); syyc(tp) = syyc(tp) + lane_sum(syy)
          end if
          if (viscous) then
            luc(tp) = luc(tp) + lane_sum(su)
            lvc(tp) = lvc(tp) + lane_sum(sv)
          end if
        end do
      end do
      !$omp end parallel do
    end do
