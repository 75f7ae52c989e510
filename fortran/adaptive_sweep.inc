! The sweep of adaptive_smoothing's pair sums over the cells, strip by strip in two colours,
! included by its specialisations: each declares `polynomial` (the kernel family), and which
! sums it adds: the depth gradient (always, unless `pressure` or `shock`) with `velocity`
! and `viscous`, the earth-pressure accelerations (`pressure`) or the artificial viscosity's
! (`shock`), as constants, so that the compiler removes their branches and the candidate
! loop vectorises.  As kernel_sums' sweep (cell_sweep.inc): arrays in cell order, strip s's
! particles shifted by (s - 1) pad, so that a row of candidates is a contiguous range; every
! particle t takes the candidates after it in cell order, here within the reach of its cell
! (cell_reach), so that each pair r < max(sup_t, sup_b) is summed once, by whichever of the
! two comes first, and added to both; each candidate weighs zero beyond both supports (each
! kernel's 1 - q is clipped at 0), so no lane is tested.
    integer(ip) :: s, t, colour, r, nr, ix, iy, d, jx0, jx1
    integer(lp) :: k, k0, k1, kend, j, tp, send, off
    integer(lp), allocatable :: pa(:), pb(:)
    real(dp) :: fx, fy, rad, band, half
    real(dp) :: dx, dy, r2, rr, ir, ea, eb, fa, fb, fp, fm, lw, vb, vm, du, dv, vr, lab, pij, px, py
    real(dp) :: xa, ya, va, ila, ga, oa, fla, ua, wa, la, da, ca
    real(dp) :: axx, axy, ayy, bxx, bxy, byy, cxx, cxy, cyy
    logical :: live, ghost_a
    real(dp), dimension(lanes) :: gx, gy, sxx, sxy, syx, syy, su, sv

    do colour = 1, 2
      !$omp parallel if(n >= min_pair_targets) &
      !$omp private(pa, pb, t, tp, r, nr, ix, iy, d, jx0, jx1, k, k0, k1, kend, j, send, off, fx, fy, rad) &
      !$omp private(band, half, dx, dy, r2, rr, ir, ea, eb, fa, fb, fp, fm, lw, vb, vm, du, dv, vr, lab, pij, px, py) &
      !$omp private(xa, ya, va, ila, ga, oa, fla, ua, wa, la, da, ca, axx, axy, ayy, bxx, bxy, byy, cxx, cxy, cyy) &
      !$omp private(live, ghost_a) &
      !$omp private(gx, gy, sxx, sxy, syx, syy, su, sv)
      allocate(pa(2 * rows + 2), pb(2 * rows + 2))
      !$omp do schedule(dynamic)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          tp = t + (s - 1) * pad
          ! the rows from t's own up, each clipped to the columns the disc of its cell's
          ! reach around t meets in it (t at fx, fy in cells from the grid's corner)
          fx = (xc(tp) - xmin) * inv_cs
          fy = (yc(tp) - ymin) * inv_cs
          ix = min(max(int(fx), 0), ncx - 1)
          iy = min(max(int(fy), 0), ncy - 1)
          rad = radius_in_cells(reach(ix + ncx * iy + 1), inv_cs)
          send = strip_first(s + 1)
          off = (s - 1) * pad
          nr = 0
          do d = 0, min(ceiling(rad), ncy - 1 - iy)
            band = merge(0.0_dp, max(real(iy + d, dp) - fy, 0.0_dp), d == 0)
            if (band >= rad) exit
            half = sqrt(rad * rad - band * band) + chord_margin
            jx0 = max(int(floor((fx - half) * nsub)), 0)
            jx1 = min(int(floor((fx + half) * nsub)), nsub * ncx - 1)
            if (jx0 > jx1) cycle
            k1 = max(int(column_start(jx0 + nsub * ncx * (iy + d) + 1), lp), t + 1)
            kend = column_start(jx1 + nsub * ncx * (iy + d) + 2) - 1
            if (k1 > kend) cycle
            ! a row lies in t's strip or the next (strips at least the largest reach high;
            ! in 1-D t's range may reach into the next strip)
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
          xa = xc(tp); ya = yc(tp); va = vc(tp); ila = ic(tp); ga = gc(tp)
          if (.not. shock) oa = oc(tp)  ! the artificial viscosity has no grad-h factor
          if (viscous) fla = lc(tp)
          if (velocity .or. viscous .or. shock) then
            ua = uc(tp); wa = wc(tp)
          end if
          if (shock) then
            la = lnc(tp); da = dc(tp); ca = cc(tp)
          end if
          if (pressure) then
            ghost_a = ghc(tp)
            axx = pxc(tp); axy = pyc(tp); ayy = pzc(tp)
          end if
          gx = 0.0_dp; gy = 0.0_dp
          sxx = 0.0_dp; sxy = 0.0_dp; syx = 0.0_dp; syy = 0.0_dp; su = 0.0_dp; sv = 0.0_dp
          do r = 1, nr
            ! whole vectors: the lanes past pb(r) read the next entries or the strip's
            ! padding, weigh zero (beyond2) and write back what they read
            do k0 = pa(r), pb(r), lanes
            !$omp simd private(k, live, vb, vm, dx, dy, r2, rr, ir, ea, eb, fa, fb, fp, fm, lw, du, dv, vr, lab) &
            !$omp private(pij, px, py, bxx, bxy, byy, cxx, cxy, cyy)
            do j = 1, lanes
              k = k0 + j - 1
              live = k <= pb(r)
              vb = vc(k)
              vm = merge(va, 0.0_dp, live)
              dx = xa - xc(k)
              dy = ya - yc(k)
              r2 = dx * dx + dy * dy + merge(0.0_dp, beyond2, live)
              rr = sqrt(r2)
              ! the two kernels' gradient factors (dW/dr)/r; 1/r = r / r^2, zero at r = 0
              if (polynomial) then
                ir = rr / max(r2, tiny(1.0_dp))
                ea = max(1.0_dp - rr * ila, 0.0_dp)  ! 1 - q, zero beyond the support
                eb = max(1.0_dp - rr * ic(k), 0.0_dp)
                fa = ga * (ea * ea) * ir
                fb = gc(k) * (eb * eb) * ir
              else
                fa = gaussian_gradient(sh, rr, ila)
                fb = gaussian_gradient(sh, rr, ic(k))
              end if
              if (pressure) then
                ! 1/2 [P_a grad W(l_a)/Omega_a + P_b grad W(l_b)/Omega_b]: a ghost takes
                ! its partner's P, so the wall pushes with the fluid particle's coefficient
                ! (a ghost target reads its candidate's P: axx .. ayy stand for a's own)
                cxx = merge(pxc(k), axx, ghost_a)
                cxy = merge(pyc(k), axy, ghost_a)
                cyy = merge(pzc(k), ayy, ghost_a)
                bxx = merge(cxx, pxc(k), ghc(k))
                bxy = merge(cxy, pyc(k), ghc(k))
                byy = merge(cyy, pzc(k), ghc(k))
                fa = fa * oa
                fb = fb * oc(k)
                px = 0.5_dp * ((cxx * fa + bxx * fb) * dx + (cxy * fa + bxy * fb) * dy)
                py = 0.5_dp * ((cxy * fa + bxy * fb) * dx + (cyy * fa + byy * fb) * dy)
                gx(j) = gx(j) - vb * px
                gy(j) = gy(j) - vb * py
                gxc(k) = gxc(k) + vm * px
                gyc(k) = gyc(k) + vm * py
              else if (shock) then
                ! Pi_ab times the kernels' mean gradient, zero for a receding pair
                vr = (ua - uc(k)) * dx + (wa - wc(k)) * dy
                lab = 0.5_dp * (la + lnc(k))
                pij = -alpha * 0.5_dp * (ca + cc(k)) * lab * min(vr, 0.0_dp) &
                      / ((r2 + eps * lab * lab) * max(0.5_dp * (da + dc(k)), tiny(1.0_dp))) &
                      * (0.5_dp * (fa + fb))
                gx(j) = gx(j) - vb * pij * dx
                gy(j) = gy(j) - vb * pij * dy
                gxc(k) = gxc(k) + vm * pij * dx
                gyc(k) = gyc(k) + vm * pij * dy
              else
                ! the depth gradient, grad-h corrected: antisymmetric in the pair
                fp = 0.5_dp * (fa * oa + fb * oc(k))
                gx(j) = gx(j) + vb * fp * dx
                gy(j) = gy(j) + vb * fp * dy
                gxc(k) = gxc(k) - vm * fp * dx
                gyc(k) = gyc(k) - vm * fp * dy
                if (velocity) then
                  fm = 0.5_dp * (fa + fb)
                  du = (uc(k) - ua) * fm
                  dv = (wc(k) - wa) * fm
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
                    lw = 0.5_dp * (fla * ea + lc(k) * eb)
                  else
                    lw = 0.5_dp * (gaussian_laplacian(sh, rr, ila) + gaussian_laplacian(sh, rr, ic(k)))
                  end if
                  du = (uc(k) - ua) * lw
                  dv = (wc(k) - wa) * lw
                  su(j) = su(j) + vb * du
                  sv(j) = sv(j) + vb * dv
                  luc(k) = luc(k) - vm * du
                  lvc(k) = lvc(k) - vm * dv
                end if
              end if
            end do
            end do
          end do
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
      !$omp end do
      deallocate(pa, pb)
      !$omp end parallel
    end do
