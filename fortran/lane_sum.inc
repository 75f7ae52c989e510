! The sum of a sweep's per-lane partial sums, included (not compiled on its own) by each
! module whose sweeps use it: a procedure of another module is not inlined without link-time
! optimisation (called from kernel_sums' public copy, the global sweep took 12 % longer).
  !> Sum of a sweep's per-lane partial sums, in lane order.
  pure real(dp) function lane_sum(a)
    real(dp), intent(in) :: a(:)
    integer :: j

    lane_sum = a(1)
    do j = 2, size(a)
      lane_sum = lane_sum + a(j)
    end do
  end function lane_sum
