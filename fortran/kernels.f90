!> Smoothing kernels of the depth-averaged SPH, normalised over their dimension.
!>
!> The depth uses poly6, the depth gradient the spiky kernel, the viscous term the
!> Laplacian of the viscosity kernel (Mueller et al. 2003, re-derived for 1-D/2-D).
!> A truncated Gaussian (McDougall & Hungr 2004) replaces all three as an option.
!> Constants are computed once per smoothing length in `make_kernel`, so the pair
!> loops only evaluate polynomials of q = r/l.
!>
!> Normalisation (q = r/l, zero for q >= 1):
!>   poly6     1-D 35/(32 l) (1-q^2)^3      2-D 4/(pi l^2) (1-q^2)^3
!>   spiky     1-D 2/l (1-q)^3              2-D 10/(pi l^2) (1-q)^3
!>             dW/dr = -6/l^2 (1-q)^2       dW/dr = -30/(pi l^3) (1-q)^2
!>   viscosity lap W = 12/l^3 (1-q)         lap W = 40/(pi l^4) (1-q)
!> The 1-D viscosity constant follows from requiring W(l) = W'(l) = 0 and a unit
!> integral over [-l, l]; the paper's eq. (20) prints 24, the value for a kernel
!> normalised over [0, l] only.  Both constants also satisfy the second-moment
!> condition int r^2 lap W = 2 D, so the viscous sum converges to the Laplacian.
!> Gaussian: W = exp(-(r/a)^2) / (sqrt(pi) a) (1-D) or / (pi a^2) (2-D) with
!> a = l/2 (the paper's Fig. 4 pairing), truncated at 3a and renormalised so the
!> truncated kernel still integrates to one.
module kernels
  use dasph_kinds, only: dp
  implicit none
  private
  public :: kernel_t, make_kernel, depth_weight, gradient_factor, laplacian_weight
  public :: KERNEL_POLY6, KERNEL_GAUSSIAN

  integer, parameter :: KERNEL_POLY6 = 1
  integer, parameter :: KERNEL_GAUSSIAN = 2
  real(dp), parameter :: pi = acos(-1.0_dp)

  !> Kernel family, dimension and the constants for one smoothing length.
  type :: kernel_t
    integer :: family = KERNEL_POLY6
    integer :: dims = 1
    real(dp) :: hs = 1.0_dp        !< smoothing length l (m)
    real(dp) :: support = 1.0_dp   !< radius beyond which every kernel is zero (m)
    real(dp) :: inv_hs = 1.0_dp
    real(dp) :: inv_hs2 = 1.0_dp   !< 1/l^2 (the poly6 weight from r^2: one product per pair)
    real(dp) :: cw = 0.0_dp        !< depth kernel constant
    real(dp) :: cg = 0.0_dp        !< gradient kernel constant
    real(dp) :: cl = 0.0_dp        !< Laplacian kernel constant
    real(dp) :: inv_a2 = 0.0_dp    !< Gaussian 1/a^2
  end type kernel_t

contains

  !> Kernel of the given family (KERNEL_POLY6 or KERNEL_GAUSSIAN), dims 1 or 2, length hs (m).
  pure function make_kernel(family, dims, hs) result(k)
    integer, intent(in) :: family, dims
    real(dp), intent(in) :: hs
    type(kernel_t) :: k
    real(dp) :: a

    k%family = family
    k%dims = dims
    k%hs = hs
    k%inv_hs = 1.0_dp / hs
    k%inv_hs2 = k%inv_hs * k%inv_hs
    select case (family)
    case (KERNEL_GAUSSIAN)
      a = 0.5_dp * hs
      k%support = 3.0_dp * a
      k%inv_a2 = 1.0_dp / (a * a)
      if (dims == 1) then
        k%cw = 1.0_dp / (sqrt(pi) * a * erf(3.0_dp))
      else
        k%cw = 1.0_dp / (pi * a * a * (1.0_dp - exp(-9.0_dp)))
      end if
    case default
      k%support = hs
      if (dims == 1) then
        k%cw = 35.0_dp / (32.0_dp * hs)
        k%cg = -6.0_dp / hs**2
        k%cl = 12.0_dp / hs**3
      else
        k%cw = 4.0_dp / (pi * hs**2)
        k%cg = -30.0_dp / (pi * hs**3)
        k%cl = 40.0_dp / (pi * hs**4)
      end if
    end select
  end function make_kernel

  include "kernel_eval.inc"

end module kernels
