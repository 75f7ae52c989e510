!> Real kind shared by every dasph module (IEEE double, identical to C double).
module dasph_kinds
  use, intrinsic :: iso_fortran_env, only: real64, int32, int64
  implicit none
  private
  public :: dp, ip, lp

  integer, parameter :: dp = real64   !< floating-point kind
  integer, parameter :: ip = int32    !< particle and cell indices
  integer, parameter :: lp = int64    !< pair counts (can exceed 2**31)
end module dasph_kinds
