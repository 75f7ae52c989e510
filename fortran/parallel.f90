!> Sizes below which a loop runs on one thread: forking a team costs microseconds,
!> and far more when the cores are shared, so small particle sets stay serial.
module parallel_thresholds
  implicit none
  private
  public :: min_pointwise, min_pair_targets

  integer, parameter :: min_pointwise = 20000     !< particles, for loops of a few flops each
  integer, parameter :: min_pair_targets = 1000   !< target particles, for loops over neighbour lists
end module parallel_thresholds
