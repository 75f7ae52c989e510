! Kernel evaluation W(r), (dW/dr)/r and lap W for a kernel_t, included (not compiled on its
! own) by the kernels module and by kernel_sums, so that the pair loops can inline it: a
! call per pair into another module cannot be inlined and halved the loops' speed.
  !> Depth kernel W(r) (1/m in 1-D, 1/m^2 in 2-D).
  pure elemental function depth_weight(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w, q

    w = 0.0_dp
    if (r >= k%support) return
    if (k%family == KERNEL_GAUSSIAN) then
      w = k%cw * exp(-r * r * k%inv_a2)
    else
      q = r * k%inv_hs
      w = k%cw * (1.0_dp - q * q)**3
    end if
  end function depth_weight

  !> Gradient factor (dW/dr)/r, so that grad_p W_pq = factor * (x_p - x_q).
  !> Zero at r = 0, where the direction is undefined.
  pure elemental function gradient_factor(k, r) result(f)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: f, q

    f = 0.0_dp
    if (r >= k%support .or. r <= 0.0_dp) return
    if (k%family == KERNEL_GAUSSIAN) then
      f = -2.0_dp * k%inv_a2 * k%cw * exp(-r * r * k%inv_a2)
    else
      q = r * k%inv_hs
      f = k%cg * (1.0_dp - q)**2 / r
    end if
  end function gradient_factor

  !> Laplacian of the viscous kernel (1/m^3 in 1-D, 1/m^4 in 2-D).
  pure elemental function laplacian_weight(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w, r2a

    w = 0.0_dp
    if (r >= k%support) return
    if (k%family == KERNEL_GAUSSIAN) then
      r2a = r * r * k%inv_a2
      w = k%cw * exp(-r2a) * k%inv_a2 * (4.0_dp * r2a - 2.0_dp * k%dims)
    else
      w = k%cl * (1.0_dp - r * k%inv_hs)
    end if
  end function laplacian_weight
