! The sweep of kernel_sums::pair_sums over the cells, strip by strip in two colours,
! included by its specialisations: each declares `velocity`, `viscous` (which sums to add)
! and `polynomial` (the kernel family), as constants where it can, so that the compiler
! removes their branches and the candidate loop has none left to stop it vectorising.
! Arrays are in cell order (xc, yc, vc, uc, wc and the sums hc, ...), strip s's particles
! shifted by (s - 1) pad, so a row of the searched block is a contiguous range: loads and
! stores, no gathers, no scatters.
    integer(ip) :: s, t, colour, r, nr, c, sp, ix, iy, d, ka(max_ranges), kb(max_ranges)
    integer(ip), dimension(0:cells_per_support) :: jx0, jx1
    real(dp) :: fx, fy, band
    real(dp), dimension(0:cells_per_support) :: half
    ! widening of the disc (cells), far more than the rounding of fx, fy and radius
    real(dp), parameter :: margin = 1.0e-6_dp
    ! added before truncating to an integer, so that int() rounds down (fx - half > -shift)
    integer(ip), parameter :: shift = cells_per_support + 2
    integer(lp) :: k, k0, k1, kend, j, tp, off  ! 64-bit, like the reals: vectors of doubles
    real(dp) :: dx, dy, rr, w, f, va, vb, vm, du, dv, xa, ya, ua, wa
    logical :: live
    ! t's sums, one partial sum per lane
    real(dp), dimension(lanes) :: acc, gx, gy, sxx, sxy, syx, syy, su, sv

    do colour = 1, 2
      !$omp parallel do schedule(dynamic) if(work >= min_pair_work) &
      !$omp private(ix, iy, d, jx0, jx1, fx, fy, band, half) &
      !$omp private(t, tp, c, r, nr, sp, off, ka, kb, k, k0, k1, kend, j, dx, dy, rr, w, f, va, vb, vm, du, dv) &
      !$omp private(xa, ya, ua, wa, live, acc, gx, gy, sxx, sxy, syx, syy, su, sv)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          c = cell_of(cell_members(t)) - 1
          ix = mod(c, ncx)
          iy = c / ncx
          tp = t + (s - 1) * pad
          ! The owned half of t's block, one range of cell order per row from t's own up
          ! (the rows below lie before t): each row's columns clipped to those the disc of
          ! the support around t reaches in it (t at fx, fy in cells from the grid's
          ! corner, as the binning computes them), rows it misses left out.  The corners
          ! of the 7 x 7 cells lie beyond the support: 12.8 -> 10.4 vectors of candidates
          ! per particle at 1e5 in 2-D, B = 4.  Widened by the margin, the disc never
          ! leaves out a pair within the support (candidates beyond it weigh zero).
          fx = (xc(tp) - xmin) * inv_cs
          fy = (yc(tp) - ymin) * inv_cs
          do d = 0, cells_per_support
            band = max(real(iy + d, dp) - fy - margin, 0.0_dp)  ! from t to row iy + d
            half(d) = sqrt(max(radius * radius - band * band, 0.0_dp)) + margin
            jx0(d) = max(int(fx - half(d) + shift) - shift, ix - reach, 0)
            jx1(d) = merge(min(int(fx + half(d) + shift) - shift, ix + reach, ncx - 1), -1, band < radius)
          end do
          nr = 0
          do d = 0, min(reach, ncy - 1 - iy)
            if (jx0(d) > jx1(d)) cycle
            nr = nr + 1
            ka(nr) = cell_start(jx0(d) + ncx * (iy + d) + 1)
            kb(nr) = cell_start(jx1(d) + ncx * (iy + d) + 2) - 1
          end do
          va = vc(tp)
          xa = xc(tp)
          ya = yc(tp)
          if (velocity .or. viscous) then
            ua = uc(tp)
            wa = wc(tp)
          end if
          acc = 0.0_dp; gx = 0.0_dp; gy = 0.0_dp
          sxx = 0.0_dp; sxy = 0.0_dp; syx = 0.0_dp; syy = 0.0_dp
          su = 0.0_dp; sv = 0.0_dp
          sp = s
          do r = 1, nr
            ! the candidates after t in cell order, piece by piece in the strips they lie
            ! in (in 2-D a row lies in one strip, in 1-D t's range may reach into the next)
            k1 = max(ka(r), t + 1)
            do while (k1 <= kb(r))
              do while (k1 >= strip_first(sp + 1))
                sp = sp + 1
              end do
              off = (sp - 1) * pad
              kend = min(int(kb(r), lp), int(strip_first(sp + 1), lp) - 1)
              ! Whole vectors: the last one's lanes past kend read the strip's next entries
              ! or its padding, weigh zero and write back what they read (a scalar
              ! remainder loop took half the time of the sweep over lists of about 24
              ! entries).  Candidates at r >= support weigh exactly zero in every kernel,
              ! so they change no sum.
              do k0 = k1 + off, kend + off, lanes
              !$omp simd private(k, live, vb, vm, dx, dy, rr, w, f, du, dv)
              do j = 1, lanes
                k = k0 + j - 1
                live = k <= kend + off
                vb = vc(k)
                vb = merge(vb, 0.0_dp, live)
                vm = merge(va, 0.0_dp, live)
                dx = xa - xc(k)
                dy = ya - yc(k)
                rr = sqrt(dx * dx + dy * dy)
                if (polynomial) then
                  w = poly6_weight(kern, rr)
                  f = spiky_factor(kern, rr)
                else
                  w = depth_weight(kern, rr)
                  f = gradient_factor(kern, rr)
                end if
                acc(j) = acc(j) + vb * w
                gx(j) = gx(j) + vb * f * dx
                gy(j) = gy(j) + vb * f * dy
                hc(k) = hc(k) + vm * w
                gxc(k) = gxc(k) - vm * f * dx
                gyc(k) = gyc(k) - vm * f * dy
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
                    w = viscosity_laplacian(kern, rr)
                  else
                    w = laplacian_weight(kern, rr)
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
              k1 = kend + 1
            end do
          end do
          hc(tp) = hc(tp) + lane_sum(acc)
          gxc(tp) = gxc(tp) + lane_sum(gx)
          gyc(tp) = gyc(tp) + lane_sum(gy)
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
