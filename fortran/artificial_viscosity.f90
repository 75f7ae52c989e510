!> Monaghan-type artificial viscosity for the depth-averaged momentum balance
!> (&numerics artificial_viscosity = alpha; docs/physics.md "Shock capturing").
!>
!> The pressure term of the code is the symmetric SPH form with the depth h as the
!> density, the volume V as the mass and P = g_n h^2 / 2 as the (depth-integrated,
!> per unit density) pressure: -sum_j V_j (P_i/h_i^2 + P_j/h_j^2) grad_i W_ij
!> = -g_n sum_j V_j grad_i W_ij.  Monaghan's (1992, 2005) viscous pressure enters the same
!> bracket:
!>   a_i += -sum_j V_j Pi_ij grad_i W_ij,
!>   Pi_ij = -alpha cbar_ij mu_ij / hbar_ij   where v_ij . r_ij < 0 (approaching), else 0,
!>   mu_ij = l (v_ij . r_ij) / (r_ij^2 + eps l^2),
!> v_ij = U_i - U_j, r_ij = x_i - x_j, cbar and hbar the means of the pair's wave speeds
!> c = sqrt(k g_n h) and depths.  Pi_ij is symmetric and grad_j W_ji = -grad_i W_ij, so the
!> forces rho V_i a_i of a pair cancel: momentum is conserved exactly.
!>
!> The sweep visits the owned-pair lists of `binning` strip by strip in two colours, as
!> kernel_sums::pair_sums does, so the sums do not depend on the number of threads.  Only
!> the first nt particles (targets) receive accelerations; ghosts and periodic copies act
!> as neighbours (a ghost's velocity is zero: it brakes fluid running into the wall).
module artificial_viscosity
  use dasph_kinds, only: dp, ip
  use parallel_thresholds, only: min_pair_work
  use kernels, only: kernel_t, KERNEL_GAUSSIAN
  implicit none
  private
  public :: add_artificial_viscosity

contains

  ! private copies of the kernel functions, inlined into the pair loop
  include "kernel_eval.inc"

  !> Adds the artificial-viscosity acceleration (m/s^2) of every approaching pair to
  !> ax, ay of the targets.  x, y, u, v, vol, h (depth, m) and c (wave speed, m/s) of all n
  !> particles; alpha (-) the coefficient, eps (-) the softening of mu at r -> 0.
  subroutine add_artificial_viscosity(nt, nl, n, x, y, u, v, vol, h, c, kern, nstart, counts, nbr, nstrip, &
                                      strip_first, strip_members, alpha, eps, ax, ay)
    integer(ip), intent(in) :: nt, nl, n, nstart(nl), counts(nl), nbr(*), nstrip
    integer(ip), intent(in) :: strip_first(nstrip + 1), strip_members(nl)
    real(dp), intent(in) :: x(n), y(n), u(n), v(n), vol(n), h(n), c(n), alpha, eps
    type(kernel_t), intent(in) :: kern
    real(dp), intent(inout) :: ax(nt), ay(nt)
    integer(ip) :: work
    real(dp) :: soft

    work = 0
    if (nl > 0) work = nstart(nl) + counts(nl) - nstart(1)
    soft = eps * kern%hs * kern%hs
    if (kern%family == KERNEL_GAUSSIAN) then
      call sweep_gaussian()
    else
      call sweep_polynomial()
    end if

  contains

    ! the sweep specialised to the kernel family, so that the list loop has no branch left
    subroutine sweep_polynomial()
      logical, parameter :: polynomial = .true.
      include "artificial_viscosity_sweep.inc"
    end subroutine sweep_polynomial

    subroutine sweep_gaussian()
      logical, parameter :: polynomial = .false.
      include "artificial_viscosity_sweep.inc"
    end subroutine sweep_gaussian

  end subroutine add_artificial_viscosity

end module artificial_viscosity
