! Evaluating each pair once (adding its contribution to both particles) against evaluating
! it from both sides, on the same particles: the measurement behind the engine's choice
! (kernel_sums::pair_sums evaluates each pair once, over strips of cells in two colours, so
! that the sums stay independent of the thread count).  A stand-alone, one-thread timing
! of the depth and depth-gradient sum (poly6 / spiky, 2-D) on a jittered lattice sorted
! by cell, with
!   full: every particle gathers over its whole list (the engine's loop before the change;
!         each particle owns its accumulators), and
!   half: each unordered pair once, scattered to both ends (the engine's scheme, here
!         without the strips, on one thread).
! The lists are built once; only the sums are timed (minimum of the repeats).
! Usage (benchmarks/bench_symmetry.py compiles and runs it): pair_symmetry N B REPEATS
program pair_symmetry
  use, intrinsic :: iso_fortran_env, only: dp => real64, i8 => int64
  implicit none
  integer :: n, side, i, j, k, c, ix, iy, jx, jy, rep, repeats, nfull, nhalf, nc
  integer, allocatable :: order(:), cell(:), cstart(:), members(:), fstart(:), flist(:), hstart(:), hlist(:)
  real(dp), allocatable :: x(:), y(:), vol(:), h(:), gx(:), gy(:), h2(:), gx2(:), gy2(:), xr(:), yr(:)
  real(dp) :: B, l, cw, cg, ih, dx, dy, r, q, w, f, t_full, t_half, err, jitter(2)
  integer(i8) :: t0, t1, rate
  character(len=32) :: arg

  call get_command_argument(1, arg); read(arg, *) n
  call get_command_argument(2, arg); read(arg, *) B
  call get_command_argument(3, arg); read(arg, *) repeats
  side = int(sqrt(real(n, dp)))
  n = side * side
  allocate(x(n), y(n), vol(n), h(n), gx(n), gy(n), h2(n), gx2(n), gy2(n), xr(n), yr(n), order(n), cell(n))
  call random_seed(put=[(12345 + i, i = 1, 64)])
  do i = 1, n
    call random_number(jitter)
    xr(i) = mod(i - 1, side) + 0.3_dp * (jitter(1) - 0.5_dp)
    yr(i) = (i - 1) / side + 0.3_dp * (jitter(2) - 0.5_dp)
  end do
  l = B  ! lattice spacing 1, depth 1: l = B sqrt(V / h)
  cw = 4.0_dp / (acos(-1.0_dp) * l**2)
  cg = -30.0_dp / (acos(-1.0_dp) * l**3)
  ih = 1.0_dp / l
  vol = 1.0_dp

  ! cells of side l, particles renumbered in cell order (as the engine keeps them)
  nc = int(side / l) + 4  ! a ring of empty cells around the particles
  allocate(cstart(nc * nc + 1), members(n))
  do i = 1, n
    cell(i) = int(xr(i) / l + 2) + nc * int(yr(i) / l + 2) + 1
  end do
  cstart = 0
  do i = 1, n
    cstart(cell(i) + 1) = cstart(cell(i) + 1) + 1
  end do
  cstart(1) = 1
  do c = 1, nc * nc
    cstart(c + 1) = cstart(c + 1) + cstart(c)
  end do
  block
    integer, allocatable :: fill(:)
    fill = cstart(1:nc * nc)
    do i = 1, n
      order(fill(cell(i))) = i
      fill(cell(i)) = fill(cell(i)) + 1
    end do
  end block
  x = xr(order); y = yr(order); cell = cell(order)
  members = [(i, i = 1, n)]

  ! full lists (both directions, self included) and half lists (j > i, self included)
  allocate(fstart(n + 1), hstart(n + 1), flist(int(4 * B * B * n)), hlist(int(2.5 * B * B * n)))
  nfull = 0; nhalf = 0
  do i = 1, n
    fstart(i) = nfull + 1; hstart(i) = nhalf + 1
    ix = mod(cell(i) - 1, nc); iy = (cell(i) - 1) / nc
    do jy = iy - 1, iy + 1
      do jx = ix - 1, ix + 1
        c = jx + nc * jy + 1
        do k = cstart(c), cstart(c + 1) - 1
          j = members(k)
          if ((x(i) - x(j))**2 + (y(i) - y(j))**2 < l * l) then
            nfull = nfull + 1; flist(nfull) = j
            if (j >= i) then
              nhalf = nhalf + 1; hlist(nhalf) = j
            end if
          end if
        end do
      end do
    end do
  end do
  fstart(n + 1) = nfull + 1; hstart(n + 1) = nhalf + 1

  t_full = huge(1.0_dp); t_half = huge(1.0_dp)
  do rep = 1, repeats
    call system_clock(t0, rate)
    do i = 1, n
      h(i) = 0; gx(i) = 0; gy(i) = 0
      do k = fstart(i), fstart(i + 1) - 1
        j = flist(k)
        dx = x(i) - x(j); dy = y(i) - y(j)
        r = sqrt(dx * dx + dy * dy)
        q = min(r * ih, 1.0_dp)
        h(i) = h(i) + vol(j) * cw * (1 - q * q)**3
        f = vol(j) * merge(cg * (1 - q)**2 / max(r, 1e-30_dp), 0.0_dp, r > 0)
        gx(i) = gx(i) + f * dx; gy(i) = gy(i) + f * dy
      end do
    end do
    call system_clock(t1)
    t_full = min(t_full, real(t1 - t0, dp) / rate)

    call system_clock(t0, rate)
    h2 = 0; gx2 = 0; gy2 = 0
    do i = 1, n
      do k = hstart(i), hstart(i + 1) - 1
        j = hlist(k)
        dx = x(i) - x(j); dy = y(i) - y(j)
        r = sqrt(dx * dx + dy * dy)
        q = min(r * ih, 1.0_dp)
        w = cw * (1 - q * q)**3
        f = merge(cg * (1 - q)**2 / max(r, 1e-30_dp), 0.0_dp, r > 0)
        if (j == i) then
          h2(i) = h2(i) + vol(i) * w
        else
          h2(i) = h2(i) + vol(j) * w; h2(j) = h2(j) + vol(i) * w
          gx2(i) = gx2(i) + vol(j) * f * dx; gy2(i) = gy2(i) + vol(j) * f * dy
          gx2(j) = gx2(j) - vol(i) * f * dx; gy2(j) = gy2(j) - vol(i) * f * dy
        end if
      end do
    end do
    call system_clock(t1)
    t_half = min(t_half, real(t1 - t0, dp) / rate)
  end do
  err = max(maxval(abs(h2 - h)) / maxval(abs(h)), maxval(abs(gx2 - gx)) / maxval(abs(gx)))
  ! one line of JSON for the Python runner
  write(*, '(a,i0,a,f0.2,a,i0,a,i0,a,es12.5,a,es12.5,a,es10.3,a)') '{"N": ', n, ', "B": ', B, &
    ', "pairs_full": ', nfull, ', "pairs_half": ', nhalf, ', "full_s": ', t_full, ', "half_s": ', t_half, &
    ', "max_rel_difference": ', err, '}'
end program pair_symmetry
