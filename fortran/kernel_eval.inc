! Kernel evaluation W(r), (dW/dr)/r and lap W for a kernel_t, included (not compiled on its
! own) by the kernels module and by kernel_sums, so that the pair loops can inline it: a
! call per pair into another module cannot be inlined and halved the loops' speed.
! The bodies have no branch that depends on r (q is clamped at 1 where the polynomials
! vanish; merge selects), so the pair loops vectorise; the family test is the same for
! every pair and is hoisted out of the loops by the compiler.
  !> Depth kernel W(r) (1/m in 1-D, 1/m^2 in 2-D).
  pure elemental function depth_weight(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w, q

    if (k%family == KERNEL_GAUSSIAN) then
      w = merge(k%cw * exp(-r * r * k%inv_a2), 0.0_dp, r < k%support)
    else
      q = min(r * k%inv_hs, 1.0_dp)
      w = k%cw * (1.0_dp - q * q)**3
    end if
  end function depth_weight

  !> Gradient factor (dW/dr)/r, so that grad_p W_pq = factor * (x_p - x_q).
  !> Zero at r = 0, where the direction is undefined.
  pure elemental function gradient_factor(k, r) result(f)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: f, q, r_safe

    ! r_safe keeps the discarded r = 0 lane finite (no overflow to trap on)
    r_safe = max(r, 1.0e-30_dp * k%hs)
    if (k%family == KERNEL_GAUSSIAN) then
      f = merge(-2.0_dp * k%inv_a2 * k%cw * exp(-r * r * k%inv_a2), 0.0_dp, &
                r < k%support .and. r > 0.0_dp)
    else
      q = min(r * k%inv_hs, 1.0_dp)
      f = merge(k%cg * (1.0_dp - q)**2 / r_safe, 0.0_dp, r > 0.0_dp)
    end if
  end function gradient_factor

  !> Laplacian of the viscous kernel (1/m^3 in 1-D, 1/m^4 in 2-D).
  pure elemental function laplacian_weight(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w, r2a

    if (k%family == KERNEL_GAUSSIAN) then
      r2a = r * r * k%inv_a2
      w = merge(k%cw * exp(-r2a) * k%inv_a2 * (4.0_dp * r2a - 2.0_dp * k%dims), 0.0_dp, r < k%support)
    else
      w = k%cl * (1.0_dp - min(r * k%inv_hs, 1.0_dp))
    end if
  end function laplacian_weight
