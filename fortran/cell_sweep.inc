! The sweep of kernel_sums::pair_sums over the cells, strip by strip in two colours,
! included by its specialisations: each declares `velocity`, `viscous` (which sums to add)
! and `polynomial` (the kernel family), as constants where it can, so that the compiler
! removes their branches and the candidate loop has none left to stop it vectorising.
! Arrays are in cell order (xc, yc, vc, uc, wc and the sums hc, ...), so a row of the
! searched block is a contiguous range: loads and stores, no gathers, no scatters.
    integer(ip) :: s, t, colour, r, nr, c, ka(max_ranges), kb(max_ranges)
    integer(lp) :: k, k0, k1, kend, j  ! 64-bit, like the reals: vectors of 8 lanes, not 16
    real(dp) :: dx, dy, rr, w, f, va, vb, du, dv, xa, ya, ua, wa
    ! t's sums, one partial sum per lane
    real(dp), dimension(lanes) :: acc, gx, gy, sxx, sxy, syx, syy, su, sv

    do colour = 1, 2
      !$omp parallel do schedule(dynamic) if(work >= min_pair_work) &
      !$omp private(t, c, r, nr, ka, kb, k, k0, k1, kend, j, dx, dy, rr, w, f, va, vb, du, dv, xa, ya, ua, wa) &
      !$omp private(acc, gx, gy, sxx, sxy, syx, syy, su, sv)
      do s = colour, nstrip, 2
        do t = strip_first(s), strip_first(s + 1) - 1
          c = cell_of(cell_members(t)) - 1
          call stencil_ranges(mod(c, ncx), c / ncx, reach, ncx, ncy, cell_start, nr, ka, kb)
          va = vc(t)
          xa = xc(t)
          ya = yc(t)
          if (velocity .or. viscous) then
            ua = uc(t)
            wa = wc(t)
          end if
          acc = 0.0_dp; gx = 0.0_dp; gy = 0.0_dp
          sxx = 0.0_dp; sxy = 0.0_dp; syx = 0.0_dp; syy = 0.0_dp
          su = 0.0_dp; sv = 0.0_dp
          do r = 1, nr
            ! the candidates after t in cell order (rows below t's lie before it: empty)
            k1 = max(ka(r), t + 1)
            kend = kb(r)
            if (k1 > kend) cycle
            ! Whole vectors: the last one's lanes past kend read the padding or the next
            ! cells, weigh zero and store nothing (a scalar remainder loop took half the
            ! time of the sweep over lists of about 24 entries).  Candidates at r >= support
            ! weigh exactly zero in every kernel, so they change no sum.
            do k0 = k1, kend, lanes
            !$omp simd private(k, vb, dx, dy, rr, w, f, du, dv)
            do j = 1, lanes
              k = k0 + j - 1
              vb = merge(vc(k), 0.0_dp, k <= kend)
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
              if (k <= kend) then
                hc(k) = hc(k) + va * w
                gxc(k) = gxc(k) - va * f * dx
                gyc(k) = gyc(k) - va * f * dy
              end if
              if (velocity) then
                du = (uc(k) - ua) * f
                dv = (wc(k) - wa) * f
                sxx(j) = sxx(j) + vb * du * dx
                sxy(j) = sxy(j) + vb * du * dy
                syx(j) = syx(j) + vb * dv * dx
                syy(j) = syy(j) + vb * dv * dy
                if (k <= kend) then
                  sxxc(k) = sxxc(k) + va * du * dx
                  sxyc(k) = sxyc(k) + va * du * dy
                  syxc(k) = syxc(k) + va * dv * dx
                  syyc(k) = syyc(k) + va * dv * dy
                end if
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
                if (k <= kend) then
                  luc(k) = luc(k) - va * du
                  lvc(k) = lvc(k) - va * dv
                end if
              end if
            end do
            end do
          end do
          hc(t) = hc(t) + lane_sum(acc)
          gxc(t) = gxc(t) + lane_sum(gx)
          gyc(t) = gyc(t) + lane_sum(gy)
          if (velocity) then
            sxxc(t) = sxxc(t) + lane_sum(sxx); sxyc(t) = sxyc(t) + lane_sum(sxy)
            syxc(t) = syxc(t) + lane_sum(syx); syyc(t) = syyc(t) + lane_sum(syy)
          end if
          if (viscous) then
            luc(t) = luc(t) + lane_sum(su)
            lvc(t) = lvc(t) + lane_sum(sv)
          end if
        end do
      end do
      !$omp end parallel do
    end do
