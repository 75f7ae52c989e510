! The pair sweep of artificial_viscosity::add_artificial_viscosity over the owned-pair lists,
! strip by strip in two colours (as kernel_sums' pair_sweep.inc), included by its two
! specialisations, which declare `polynomial` (the kernel family) as a constant.
      integer(ip) :: a, b, k, s, t, colour
      real(dp) :: dx, dy, r2, f, vr, pij, xa, ya, ua, va, ha, ca, vola, sx, sy, hbar

      do colour = 1, 2
        !$omp parallel do schedule(dynamic) if(work >= min_pair_work) &
        !$omp private(t, a, b, k, dx, dy, r2, f, vr, pij, xa, ya, ua, va, ha, ca, vola, sx, sy, hbar)
        do s = colour, nstrip, 2
          do t = strip_first(s), strip_first(s + 1) - 1
            a = strip_members(t)
            xa = x(a); ya = y(a); ua = u(a); va = v(a); ha = h(a); ca = c(a); vola = vol(a)
            sx = 0.0_dp; sy = 0.0_dp
            ! the entries of one list are distinct particles: the scattered updates never collide
            !$omp simd reduction(+:sx, sy) private(b, dx, dy, r2, f, vr, pij, hbar)
            do k = nstart(a), nstart(a) + counts(a) - 1
              b = nbr(k)
              dx = xa - x(b)
              dy = ya - y(b)
              r2 = dx * dx + dy * dy
              vr = (ua - u(b)) * dx + (va - v(b)) * dy
              hbar = max(0.5_dp * (ha + h(b)), tiny(1.0_dp))
              ! Pi_ij, zero for receding pairs
              pij = merge(-alpha * 0.5_dp * (ca + c(b)) * kern%hs * vr / ((r2 + soft) * hbar), 0.0_dp, &
                          vr < 0.0_dp)
              if (polynomial) then
                f = spiky_factor(kern, sqrt(r2))
              else
                f = gradient_factor(kern, sqrt(r2))
              end if
              ! grad_a W_ab = f (dx, dy): a gets -V_b Pi grad_a W, b gets +V_a Pi grad_a W
              pij = pij * f
              sx = sx - vol(b) * pij * dx
              sy = sy - vol(b) * pij * dy
              if (b <= nt) then
                ax(b) = ax(b) + vola * pij * dx
                ay(b) = ay(b) + vola * pij * dy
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
