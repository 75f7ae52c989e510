! Kernel evaluation W(r), (dW/dr)/r and lap W for a kernel_t, included (not compiled on its
! own) by the kernels module and by kernel_sums, so that the pair loops can inline it: a
! call per pair into another module cannot be inlined and halved the loops' speed.
! The bodies have no branch that depends on r (q is clamped at 1 where the polynomials
! vanish; merge selects).  The polynomial family's functions are also callable on their
! own, so that a pair loop specialised to that family has no branch at all and vectorises.
  !> Depth kernel W(r) (1/m in 1-D, 1/m^2 in 2-D).
  pure elemental function depth_weight(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w

    if (k%family == KERNEL_GAUSSIAN) then
      w = merge(k%cw * exp(-r * r * k%inv_a2), 0.0_dp, r < k%support)
    else
      w = poly6_weight(k, r)
    end if
  end function depth_weight

  !> Poly6 depth kernel (the polynomial family's W).
  pure elemental function poly6_weight(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w, q

    q = min(r * k%inv_hs, 1.0_dp)
    w = k%cw * (1.0_dp - q * q)**3
  end function poly6_weight

  !> The depth kernels as functions of r^2 (no square root), each without a branch, for
  !> loops that test the family once outside (the grid sums' rows).
  pure elemental function poly6_weight_sq(k, r2) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r2
    real(dp) :: w

    w = k%cw * poly6_shape_sq(k, r2)
  end function poly6_weight_sq

  !> The poly6 weight without its constant, W / cw (a sweep multiplies its sums by cw once).
  pure elemental function poly6_shape_sq(k, r2) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r2
    real(dp) :: w

    ! 1 - r^2/l^2 in one fused product, clipped at 0 (not the ratio clipped at 1: a
    ! multiplication, a minimum and a subtraction, one step longer on the sweep's chain)
    w = max(1.0_dp - r2 * k%inv_hs2, 0.0_dp)**3
  end function poly6_shape_sq

  pure elemental function gaussian_weight_sq(k, r2) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r2
    real(dp) :: w

    w = merge(k%cw * exp(-r2 * k%inv_a2), 0.0_dp, r2 < k%support * k%support)
  end function gaussian_weight_sq

  !> Gradient factor (dW/dr)/r, so that grad_p W_pq = factor * (x_p - x_q).
  !> Zero at r = 0, where the direction is undefined.
  pure elemental function gradient_factor(k, r) result(f)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: f

    if (k%family == KERNEL_GAUSSIAN) then
      f = merge(-2.0_dp * k%inv_a2 * k%cw * exp(-r * r * k%inv_a2), 0.0_dp, &
                r < k%support .and. r > 0.0_dp)
    else
      f = merge(spiky_factor(k, r), 0.0_dp, r > 0.0_dp)
    end if
  end function gradient_factor

  !> Spiky gradient factor (the polynomial family's (dW/dr)/r) for r > 0; finite at r = 0
  !> (r is kept off zero), where a pair loop multiplies it by a component of
  !> x_p - x_q = 0.  Without the test for r = 0 the division is unconditional, which the
  !> vectoriser needs (a division under a condition is not if-converted).
  pure elemental function spiky_factor(k, r) result(f)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: f, q

    q = min(r * k%inv_hs, 1.0_dp)
    f = k%cg * (1.0_dp - q)**2 / max(r, 1.0e-30_dp * k%hs)
  end function spiky_factor

  !> The spiky gradient factor from r and r^2 (as spiky_factor) without its constant cg
  !> (a sweep multiplies its sums by cg once), with 1/r = r (1/r^2): the division waits for
  !> r^2 only, not for the square root, so that a pair loop runs both side by side (in the
  !> cell sweep the chain square root -> division set the pace).
  pure elemental function spiky_shape_sq(k, r, r2) result(f)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r, r2
    real(dp) :: f, q, inv_r2

    inv_r2 = 1.0_dp / max(r2, (1.0e-30_dp * k%hs)**2)
    q = max(1.0_dp - r * k%inv_hs, 0.0_dp)  ! 1 - r/l, fused as poly6_shape_sq's
    f = q**2 * (r * inv_r2)
  end function spiky_shape_sq

  !> Laplacian of the viscous kernel (1/m^3 in 1-D, 1/m^4 in 2-D).
  pure elemental function laplacian_weight(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w, r2a

    if (k%family == KERNEL_GAUSSIAN) then
      r2a = r * r * k%inv_a2
      w = merge(k%cw * exp(-r2a) * k%inv_a2 * (4.0_dp * r2a - 2.0_dp * k%dims), 0.0_dp, r < k%support)
    else
      w = viscosity_laplacian(k, r)
    end if
  end function laplacian_weight

  !> Laplacian of the viscosity kernel (the polynomial family's lap W).
  pure elemental function viscosity_laplacian(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w

    w = k%cl * viscosity_shape(k, r)
  end function viscosity_laplacian

  !> viscosity_laplacian without its constant, divided by cl.
  pure elemental function viscosity_shape(k, r) result(w)
    type(kernel_t), intent(in) :: k
    real(dp), intent(in) :: r
    real(dp) :: w

    w = 1.0_dp - min(r * k%inv_hs, 1.0_dp)
  end function viscosity_shape
