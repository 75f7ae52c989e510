"""Thin layer over the compiled Fortran core (``dasph._core``).

The core's argument lists (explicit sizes, kernel codes, output buffers) stop
here: the rest of the driver calls these functions with NumPy arrays.  Every
array handed to the core is float64 (or int32) and contiguous, so f2py passes
it without a copy; :func:`require` enforces that instead of letting f2py copy
silently.  Buffers are owned by :class:`Neighbours` and the solver and reused
across steps.
"""
from __future__ import annotations

import numpy as np

from . import _core

KERNEL_CODES = {"poly6": 1, "gaussian": 2}


def require(*arrays: np.ndarray) -> None:
    """Fail loudly if an array would make f2py copy at the boundary."""
    for a in arrays:
        if not (a.flags.f_contiguous and a.dtype in (np.float64, np.int32)):
            raise TypeError(
                f"array of dtype {a.dtype} (contiguous={a.flags.f_contiguous}) would be "
                "copied at the Fortran boundary; pass contiguous float64/int32 arrays")


def set_threads(nthreads: int) -> None:
    """Number of OpenMP threads used by the core; 0 means OMP_NUM_THREADS if it is set (the
    user's limit, e.g. when several runs share a machine), else all available cores."""
    if nthreads <= 0:
        nthreads = default_threads()
    _core.set_threads(int(nthreads))


def default_threads() -> int:
    """What `numerics threads = 0` means: OMP_NUM_THREADS (its first entry) when set to a
    positive integer, else the cores this process may run on."""
    import os
    env = os.environ.get("OMP_NUM_THREADS", "").split(",")[0].strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def max_threads() -> int:
    return int(_core.max_threads())


class Kernel:
    """Kernel family, dimension and smoothing length, as the core expects them.  With
    `lengths` (one smoothing length per particle, numerics smoothing = 'particle') the point
    sums weight each particle with its own kernel, and hs is the reference length that sizes
    the cells."""

    def __init__(self, name: str, dims: int, hs: float, lengths: np.ndarray | None = None):
        self.name = name
        self.family = KERNEL_CODES[name]
        self.dims = int(dims)
        self.hs = float(hs)
        self.lengths = lengths

    @property
    def support_factor(self) -> float:
        """Support radius per smoothing length (Gaussian: 3 a, a = l/2)."""
        return 1.5 if self.name == "gaussian" else 1.0

    @property
    def support(self) -> float:
        """Radius beyond which the kernel is zero (Gaussian: 3 a, a = l/2)."""
        return self.support_factor * self.hs

    def lengths_for(self, n: int) -> np.ndarray:
        """The per-particle lengths of a set of n particles (they must be the same set)."""
        if len(self.lengths) != n:
            raise ValueError(f"{len(self.lengths)} smoothing lengths for {n} particles")
        return np.ascontiguousarray(self.lengths, dtype=np.float64)

    def shape_args(self) -> dict:
        return {"family": self.family, "dims": self.dims}

    def args(self) -> dict:
        return {"family": self.family, "dims": self.dims, "hs": self.hs}


CELLS_PER_SUPPORT = int(_core.cells_per_support_value())  # binning::cells_per_support
COLUMNS_PER_CELL = int(_core.columns_per_cell_value())    # binning::columns_per_cell


# The pair sums' cells are half the support: their sweep clips each row to columns
# (binning::columns_per_cell), so taller rows cost little in candidates and save a row
# of search a particle (3 rows instead of 4: 10.8 -> 10.2 ms at 2-D 1e5, docs/performance.md).
# The other searches keep a third.
SUMS_CELLS_PER_SUPPORT = 2


def cell_side(support: float, per: int = CELLS_PER_SUPPORT) -> float:
    """Cell side for a support radius: support / per (at most CELLS_PER_SUPPORT), enlarged
    by a relative 1e-12 so that rounding in the cell index can never put a pair one cell
    further apart."""
    return support / per * (1.0 + 1.0e-12)


class Neighbours:
    """Cell lists and owned-pair lists for one particle set (with per-particle lengths, the
    cells and their reach for the adaptive sums: bin_for_sums with strips=False, adaptive_reach).

    Every particle (targets, ghosts and periodic copies alike) lists the particles after
    it in cell order within the support, so each pair is listed once, by its owner:
    particle i's (zero-based) are nbr[nstart[i] - 1 : nstart[i] - 1 + counts[i]] (one-based
    indices), in a slot a little longer than the list, so that the next step's lists fit
    in place (binning::build_neighbour_list).  The targets are the first nt particles:
    the pair sums fill them only."""

    max_cells_per_particle = 16  # beyond this the cells are enlarged (sparse, far-flung sets)

    def __init__(self):
        self._buffers = {}
        self.cell_of = np.zeros(0, np.int32)
        self.cell_members = np.zeros(0, np.int32)
        self.place = np.zeros(0, np.int32)
        self.xs, self.ys = np.zeros(0), np.zeros(0)  # coordinates in cell order
        self.cell_start_buf = np.zeros(0, np.int32)
        self.column_start_buf = np.zeros(0, np.int32)
        self.nstart = np.zeros(1, np.int32)
        self.counts = np.full(1, -1, np.int32)
        self.strip_first = np.zeros(2, np.int32)   # strips for the pair sums
        self.nstrip = 0
        self.nbr = np.zeros(1024, np.int32)
        self.n = 0
        self.nt = 0
        self._ntot = 0
        self.lists_current = False  # the lists describe the particles binned last
        self.reach_current = False  # cell_reach holds the reach of the cells binned last (adaptive_reach)

    def _grid(self, x, y, support, per, nsub=1):
        cs = cell_side(support, per)
        xmin, xmax = float(x.min()), float(x.max())
        ymin, ymax = float(y.min()), float(y.max())
        ncx = int((xmax - xmin) / cs) + 1
        ncy = int((ymax - ymin) / cs) + 1
        # the columns count: column_start holds nsub entries a cell (at most 64 B a particle)
        limit = self.max_cells_per_particle * len(x) + 64
        while nsub * ncx * ncy > limit:  # larger cells stay correct, only slower
            cs *= 2.0
            ncx = int((xmax - xmin) / cs) + 1
            ncy = int((ymax - ymin) / cs) + 1
        return xmin, ymin, cs, ncx, ncy

    def bin(self, x: np.ndarray, y: np.ndarray, support: float, per: int = CELLS_PER_SUPPORT,
            columns: bool = False) -> None:
        """Sort all particles into cells of side >= support / per; columns: each cell also
        cut into COLUMNS_PER_CELL columns, its particles sorted by column (the pair sums'
        binning, which clips its rows to columns); otherwise in index order."""
        n = len(x)
        if len(self.cell_of) != n:  # views of exactly n entries onto buffers that only grow
            self.cell_of, self.cell_members, self.place = (self._buffer(k, n, np.int32)
                                                            for k in ("cell_of", "cell_members", "place"))
            self.xs, self.ys = self._buffer("xs", n, np.float64), self._buffer("ys", n, np.float64)
        self.nsub = COLUMNS_PER_CELL if columns else 1
        self.xmin, self.ymin, self.cs, self.ncx, self.ncy = self._grid(x, y, support, per, self.nsub)
        ncell = self.ncx * self.ncy
        if len(self.cell_start_buf) < ncell + 1:
            self.cell_start_buf = np.zeros(int(1.5 * ncell) + 2, np.int32)
            self.column_start_buf = np.zeros(COLUMNS_PER_CELL * (len(self.cell_start_buf) - 1) + 1, np.int32)
        self.cell_start = self.cell_start_buf[: ncell + 1]
        self.column_start = self.column_start_buf[: self.nsub * ncell + 1]
        _core.build_cells(x, y, self.xmin, self.ymin, self.cs, self.ncx, self.ncy, self.cell_of, self.cell_start,
                          self.column_start, self.cell_members, self.xs, self.ys, self.place, n=n, nsub=self.nsub)
        self.x, self.y, self.n, self.support = x, y, n, support
        self.reach_current = False  # the cells changed: adaptive_reach measures their reach again

    def build(self, x: np.ndarray, y: np.ndarray, nt: int, support: float) -> None:
        """Owned-pair lists (r < support) of all of x, y, for sums over the first nt.
        Last build's counts (kept in self.counts) size the lists, so they are usually
        gathered in one pass; forget() makes the next build count first."""
        require(x, y)
        self.bin(x, y, support, SUMS_CELLS_PER_SUPPORT, columns=True)  # the cells of the sums (bin_for_sums)
        self._lists(nt, support)

    def _lists(self, nt: int, support: float) -> None:
        """The owned-pair lists of the particles binned last (at their positions then)."""
        n = self.n
        if len(self.nstart) != n + 1:
            # The particle count changes with the number of periodic copies, which sit last;
            # the lists of the particles before them keep last step's counts as size hints,
            # and new entries get the mean (a slot that turns out too small is relocated).
            old = self.counts[: min(len(self.counts), n)].copy()
            self.nstart = self._buffer("nstart", n + 1, np.int32)
            self.counts = self._buffer("counts", max(n, 1), np.int32)
            self.counts[: len(old)] = old
            known = old[old >= 0]
            self.counts[len(old):] = int(known.mean()) if len(known) == len(old) and len(old) else -1
            if len(known) < len(old):
                self.counts[:] = -1
        while True:
            needed, ntot = _core.neighbour_list(self.xs, self.ys, self.place, self.cell_of, self.cs, self.ncx,
                                                self.ncy, self.cell_start, self.cell_members, support,
                                                self.nstart, self.nbr, self.counts[:n],
                                                nl=n, n=n, cap=len(self.nbr))
            if ntot == -2:
                raise RuntimeError(f"cells of {self.cs:g} m are smaller than support / {CELLS_PER_SUPPORT}")
            if ntot < 0:
                raise MemoryError("neighbour pairs exceed 2**31; reduce B or the particle count")
            if needed <= len(self.nbr):
                break
            self.nbr = np.zeros(int(needed * 1.1) + 1024, np.int32)  # the counts are known now
        self.nt, self.ntot = nt, int(ntot)
        self._strips(support)
        self.lists_current = True

    def bin_for_sums(self, x: np.ndarray, y: np.ndarray, nt: int, support: float, strips: bool = True) -> None:
        """Cells and strips for the pair sums of the first nt of x, y (engine.pair_sums
        works from the cells alone): no neighbour lists.  owned_pairs() and pairs() list
        the pairs of this binning (at the positions binned) when asked.  strips False: the
        cells alone, for per-particle lengths (support the reference one), whose strips
        adaptive_reach sets from the lengths (particle_lengths, then the adaptive sums)."""
        require(x, y)
        self.bin(x, y, support, SUMS_CELLS_PER_SUPPORT, columns=True)
        self.nt = nt
        if strips:
            self._strips(support)
        self.lists_current = False

    def adaptive_reach(self, sup: np.ndarray) -> None:
        """Each cell's reach for per-particle supports sup (adaptive_smoothing::cell_reach:
        the largest support whose disc meets the cell; each particle sweeps the candidates
        after it within its cell's), and strips as high as the rows it spans (reach_and_strips),
        for the adaptive pair sums of the set binned last."""
        require(sup)
        n, ncell = self.n, self.ncx * self.ncy
        self.sup = self._buffer("sup", max(n, 1), np.float64)
        self.sup[:n] = sup[:n]
        self.cell_reach = self._buffer("cell_reach", ncell, np.float64)
        self._strip_room()
        # the strips as high as the rows the sweeps take for this reach (the one radius in cells
        # of adaptive_smoothing::radius_in_cells)
        self.nstrip = int(_core.reach_and_strips(self.sup[:n], self.cell_members, self.cs, self.ncx, self.ncy,
                                                 self.cell_start, self.cell_reach, self.strip_first, n=n,
                                                 ncell=ncell, nfirst=len(self.strip_first)))
        self.reach_current = True

    def build_adaptive(self, nt: int, sup: np.ndarray) -> None:
        """Owned-pair lists for per-particle supports sup (adaptive_smoothing::
        adaptive_neighbour_list), for owned_pairs and pairs (tests and diagnostics; the step's
        sums sweep the cells): a pair is listed once, by the particle with the larger support,
        when r is below it; the set binned last (bin)."""
        require(sup)
        n = self.n
        self.nstart = self._buffer("nstart", n + 1, np.int32)
        self.counts = self._buffer("counts", max(n, 1), np.int32)
        while True:
            needed, ntot = _core.adaptive_neighbour_list(nt, self.xs, self.ys, self.place, self.cell_of, self.cs,
                                                         self.ncx, self.ncy, self.cell_start, self.cell_members,
                                                         sup[:n], self.nstart, self.nbr, self.counts[:n],
                                                         n=n, cap=len(self.nbr))
            if ntot < 0:
                raise MemoryError("neighbour pairs exceed 2**31; reduce B or the particle count")
            if needed <= len(self.nbr):
                break
            self.nbr = np.zeros(int(needed * 1.1) + 1024, np.int32)
        self.nt, self.ntot = nt, int(ntot)
        self.lists_current = True

    def adaptive_args(self) -> dict:
        """The cells, their reach and strips, as the adaptive pair sums take them."""
        if not self.reach_current:
            raise RuntimeError("the adaptive pair sums need Neighbours.adaptive_reach after the binning")
        return {"xs": self.xs, "ys": self.ys, "cell_members": self.cell_members, "xmin": self.xmin,
                "ymin": self.ymin, "cs": self.cs, "ncx": self.ncx, "ncy": self.ncy, "nsub": self.nsub,
                "column_start": self.column_start, "ncol": len(self.column_start), "reach": self.cell_reach,
                "ncell": len(self.cell_reach), "nstrip": self.nstrip,
                "strip_first": self.strip_first[: self.nstrip + 1], "n": self.n}

    def _buffer(self, name: str, n: int, dtype) -> np.ndarray:
        """A view of n entries of the named buffer, grown by half when too small."""
        buf = self._buffers.get(name)
        if buf is None or len(buf) < n:
            buf = np.zeros(int(1.5 * n) + 16, dtype)
            self._buffers[name] = buf
        return buf[:n]

    def _strip_room(self) -> None:
        """strip_first large enough for the strips of the grid binned last."""
        nfirst = max(self.ncx, self.ncy) + 2
        if len(self.strip_first) < nfirst:
            self.strip_first = np.zeros(int(1.5 * nfirst) + 2, np.int32)

    def _strips(self, support: float) -> None:
        """Strips of cell rows (binning::build_strips): ranges of the cell order."""
        self._strip_room()
        self.nstrip = int(_core.build_strips(self.cs, support, self.ncx, self.ncy, self.cell_start,
                                             self.strip_first, nfirst=len(self.strip_first)))

    def forget(self) -> None:
        """Drop last build's counts (the particles were permuted or replaced)."""
        self.counts[:] = -1

    def permute_targets(self, order: np.ndarray) -> None:
        """Particle i -> the position of i in order, for the first len(order) particles: last
        build's counts, and the cells renumbered, so that sums between this and the next
        binning (the monitor's) still find each particle's place and support."""
        k, n = len(order), self.n
        if len(self.counts) >= k:
            self.counts[:k] = self.counts[:k][order]
        self.lists_current = False
        if n >= k and len(self.cell_members) == n:
            new = np.arange(1, n + 1, dtype=np.int32)
            new[order] = np.arange(1, k + 1, dtype=np.int32)  # one-based: new[old - 1]
            self.cell_members[:] = new[self.cell_members - 1]
            for a in (self.place, self.cell_of) + ((self.sup,) if self.reach_current else ()):
                a[:k] = a[:k][order]

    def owned_pairs(self, first: int = 0, last: int | None = None):
        """(a, b) zero-based index arrays of the pairs owned by particles first..last-1 (the
        owned-pair lists of build or build_adaptive; when the lists are not current, those
        of the supports adaptive_reach measured, else of the binning's support)."""
        if not self.lists_current:
            if self.reach_current:
                self.build_adaptive(self.nt, self.sup)
            else:
                self._lists(self.nt, self.support)
        last = self.n if last is None else last
        counts = self.counts[first:last]
        a = np.repeat(np.arange(first, last), counts)
        start = np.repeat(self.nstart[first:last] - 1, counts)
        within = np.arange(len(a)) - np.repeat(np.cumsum(counts) - counts, counts)
        return a, self.nbr[start + within] - 1

    @property
    def ntot(self) -> int:
        """The number of owned pairs (each pair once)."""
        return self._ntot

    @ntot.setter
    def ntot(self, value: int) -> None:
        self._ntot = value

    def pairs(self):
        """(i, j) zero-based index arrays of every ordered pair r < support with i a target,
        self included (for tests and diagnostics)."""
        a, b = self.owned_pairs()
        t = np.arange(self.nt)
        i = np.concatenate([t, a[a < self.nt], b[b < self.nt]])
        j = np.concatenate([t, b[a < self.nt], a[b < self.nt]])
        return i, j

    def ordered_pair_count(self, chunk: int = 200_000) -> int:
        """len(pairs()[0]) without holding the pairs (the throughput benchmarks' unit)."""
        total = self.nt
        for first in range(0, self.n, chunk):
            a, b = self.owned_pairs(first, min(first + chunk, self.n))
            total += int(np.count_nonzero(a < self.nt) + np.count_nonzero(b < self.nt))
        return total


def _check_cells(nb: Neighbours, status: int) -> None:
    """The cell sweeps' status: the binning did not suit them (a bug in the caller)."""
    if status == -2:
        raise RuntimeError(f"cells of {nb.cs:g} m are smaller than support / {CELLS_PER_SUPPORT}")
    if status == -3:
        raise RuntimeError("the cells have no columns: the pair sums need Neighbours.bin_for_sums' binning")


def _cells(nb: Neighbours) -> dict:
    """Arguments of the point sums (the cells of the last binning)."""
    return {"xs": nb.xs, "ys": nb.ys, "xmin": nb.xmin, "ymin": nb.ymin, "cs": nb.cs, "ncx": nb.ncx,
            "ncy": nb.ncy, "cell_start": nb.cell_start, "cell_members": nb.cell_members, "n": nb.n}


_NONE = np.zeros(1)  # stands for the sums not asked for (never touched)


def pair_sums(nb: Neighbours, u, v, vol, kern: Kernel, h, dhdx, dhdy, nt, velocity=None, viscous=None) -> None:
    """Every pair sum of a step in one sweep, each pair once, straight from nb's cells
    (kernel_sums::pair_sums; nb binned by bin_for_sums or build with a support at
    least the kernel's): h[:nt] and grad h[:nt]; with velocity = (Sxx, Sxy, Syx, Syy)
    buffers also the raw velocity-gradient sums, with viscous = (Lu, Lv) the raw viscous
    sums (finished by velocity_gradient_from_sums and add_viscous_acceleration)."""
    if nt > nb.nt:
        raise ValueError(f"the cells were binned for {nb.nt} targets, {nt} requested")
    g = [a[:nt] for a in velocity] if velocity is not None else [_NONE] * 4
    lap = [a[:nt] for a in viscous] if viscous is not None else [_NONE] * 2
    status = _core.pair_sums(
        u=u, v=v, vol=vol, h=h[:nt], dhdx=dhdx[:nt], dhdy=dhdy[:nt], gxx=g[0], gxy=g[1], gyx=g[2], gyy=g[3],
        lu=lap[0], lv=lap[1], with_velocity=int(velocity is not None), with_viscous=int(viscous is not None),
        nts=nt if velocity is not None else 1, ntl=nt if viscous is not None else 1, nt=nt,
        ncol=len(nb.column_start), nstrip=nb.nstrip, strip_first=nb.strip_first[: nb.nstrip + 1],
        xs=nb.xs, ys=nb.ys, xmin=nb.xmin, ymin=nb.ymin, cs=nb.cs, ncx=nb.ncx, ncy=nb.ncy,
        column_start=nb.column_start, cell_members=nb.cell_members, n=nb.n, **kern.args())
    _check_cells(nb, status)


def depth_sum(nb: Neighbours, vol, kern: Kernel, h, nt=None) -> None:
    """h[:nt] = sum_j V_j W(r_ij) for the first nt particles: the depth of the step's sweep,
    bit for bit, with the gradient discarded."""
    nt = nb.nt if nt is None else nt
    depth_and_gradient_sum(nb, vol, kern, h, np.empty(nt), np.empty(nt), nt)


def depth_and_gradient_sum(nb: Neighbours, vol, kern: Kernel, h, dhdx, dhdy, nt) -> None:
    """h[:nt] and grad h[:nt] (pair_sums without the velocity sums)."""
    pair_sums(nb, vol, vol, vol, kern, h, dhdx, dhdy, nt)  # u, v are not read


def depth_gradient_sum(nb: Neighbours, vol, kern: Kernel, dhdx, dhdy, nt) -> None:
    """grad h[:nt] alone (the depth of that sweep is discarded)."""
    depth_and_gradient_sum(nb, vol, kern, np.zeros(nt), dhdx, dhdy, nt)


def velocity_gradient_sum(nb: Neighbours, u, v, vol, h, kern: Kernel, grad, nt) -> None:
    """grad = (dudx, dudy, dvdx, dvdy) buffers for the first nt particles, alone (the step
    gets them from its one sweep, pair_sums)."""
    pair_sums(nb, u, v, vol, kern, np.zeros(nt), np.zeros(nt), np.zeros(nt), nt, velocity=grad)
    velocity_gradient_from_sums(h, grad, nt)


def velocity_gradient_from_sums(h, grad, nt) -> None:
    """The raw sums S_ab of pair_sums divided by the depth, in place: dU_a/dx_b (1/s)."""
    _core.velocity_gradient_from_sums(h[:nt], *(a[:nt] for a in grad), nt=nt)


def viscous_sum(nb: Neighbours, u, v, vol, h, nu, kern: Kernel, ax, ay, nt) -> None:
    """Adds nu/h_i sum_j V_j (U_j - U_i) lap W_ij to ax, ay, alone (the step gets the sums
    from its one sweep, pair_sums)."""
    lap = (np.zeros(nt), np.zeros(nt))
    pair_sums(nb, u, v, vol, kern, np.zeros(nt), np.zeros(nt), np.zeros(nt), nt, viscous=lap)
    add_viscous_acceleration(nu, h, lap, ax, ay, nt)


def add_viscous_acceleration(nu, h, lap, ax, ay, nt) -> None:
    _core.add_viscous_acceleration(nu, h[:nt], lap[0][:nt], lap[1][:nt], ax[:nt], ay[:nt], nt=nt)


def artificial_viscosity(nb: Neighbours, u, v, vol, h, c, kern: Kernel, alpha: float, eps: float, ax, ay,
                         nt) -> None:
    """Adds the Monaghan-type artificial viscosity of the approaching pairs to ax[:nt], ay[:nt],
    straight from nb's cells as pair_sums (kernel_sums::artificial_viscosity_sums; nb binned
    with a support at least the kernel's); u, v, vol, h (depth) and c (wave speed) of every
    particle binned."""
    require(h, c)
    if nt > nb.nt:
        raise ValueError(f"the cells were binned for {nb.nt} targets, {nt} requested")
    status = _core.add_artificial_viscosity(
        u=u, v=v, vol=vol, h=h[: nb.n], c=c[: nb.n], alpha=alpha, eps=eps, ax=ax[:nt], ay=ay[:nt], nt=nt,
        ncol=len(nb.column_start), nstrip=nb.nstrip, strip_first=nb.strip_first[: nb.nstrip + 1], xs=nb.xs,
        ys=nb.ys, xmin=nb.xmin, ymin=nb.ymin, cs=nb.cs, ncx=nb.ncx, ncy=nb.ncy, column_start=nb.column_start,
        cell_members=nb.cell_members, n=nb.n, **kern.args())
    _check_cells(nb, status)


LENGTH_TOLERANCE = 1e-10  # |G(l) - B^D V| <= tol B^D V: l consistent with its depth to 1e-10 / D
LENGTH_ITERATIONS = 50    # Newton iterations at most (from last step's l: 2-4)


def particle_lengths(nb: Neighbours, vol, kern: Kernel, B: float, l, h, omega, status, nt: int, l_cap: float):
    """One smoothing length per particle for the first nt of the set binned last:
    l_i = B (V_i / h_i)^(1/D) with h_i = sum_j V_j W(r_ij, l_i), by safeguarded Newton from
    the l given (adaptive_smoothing::particle_lengths, each sum over the chords of the
    particle's support in nb's cells); h[:nt], Omega[:nt] (the grad-h factor) and status[:nt]
    (iterations, -1 capped at l_cap, -2 not converged) with it."""
    require(vol, l)
    _core.particle_lengths(xs=nb.xs, ys=nb.ys, cell_members=nb.cell_members, xmin=nb.xmin, ymin=nb.ymin, cs=nb.cs,
                           ncx=nb.ncx, ncy=nb.ncy, nsub=nb.nsub, column_start=nb.column_start,
                           ncol=len(nb.column_start), vol=vol[: nb.n], family=kern.family, dims=kern.dims, b=B,
                           l_cap=l_cap, tol=LENGTH_TOLERANCE, max_iter=LENGTH_ITERATIONS, l=l[: nb.n], h=h[:nt],
                           omega=omega[:nt], status=status[:nt], nt=nt, n=nb.n)


def adaptive_pair_sums(nb: Neighbours, u, v, vol, l, omega, kern: Kernel, dhdx, dhdy, nt, velocity=None,
                       viscous=None) -> None:
    """The depth gradient with the grad-h correction and, where asked for, the raw
    velocity-gradient and viscous sums, with per-particle lengths (the depths come from
    particle_lengths), each pair once, straight from nb's cells (bin_for_sums with strips=False, then
    adaptive_reach with these lengths' supports)."""
    n = nb.n
    g = [a[:nt] for a in velocity] if velocity is not None else [_NONE] * 4
    lap = [a[:nt] for a in viscous] if viscous is not None else [_NONE] * 2
    _core.adaptive_pair_sums(nt=nt, u=u[:n], v=v[:n], vol=vol[:n], l=l[:n], omega=omega[:n], dhdx=dhdx[:nt],
                             dhdy=dhdy[:nt], gxx=g[0], gxy=g[1], gyx=g[2], gyy=g[3], lu=lap[0], lv=lap[1],
                             with_velocity=int(velocity is not None), with_viscous=int(viscous is not None),
                             nts=nt if velocity is not None else 1, ntl=nt if viscous is not None else 1,
                             **nb.adaptive_args(), **kern.shape_args())


def adaptive_pressure_sums(nb: Neighbours, vol, l, omega, pressure, kern: Kernel, ax, ay, nt: int,
                           nown: int) -> None:
    """Adds the earth-pressure accelerations with per-particle lengths to ax[:nt], ay[:nt]:
    each kernel's term with its own particle's pressure tensor pressure = (pxx, pxy, pyy)
    (over the neighbour set; ghosts, nt <= j < nown, take their partner's);
    adaptive_smoothing::adaptive_pressure_sums, cells as adaptive_pair_sums."""
    n = nb.n
    _core.adaptive_pressure_sums(nt=nt, nown=nown, vol=vol[:n], l=l[:n], omega=omega[:n], pxx=pressure[0][:n],
                                 pxy=pressure[1][:n], pyy=pressure[2][:n], ax=ax[:nt], ay=ay[:nt],
                                 **nb.adaptive_args(), **kern.shape_args())


def adaptive_artificial_viscosity(nb: Neighbours, u, v, vol, l, h, c, kern: Kernel, alpha: float, eps: float, ax,
                                  ay, nt: int) -> None:
    """Adds the Monaghan-type artificial viscosity of the approaching pairs with per-particle
    lengths l to ax[:nt], ay[:nt]: the global form with l_ij = (l_i + l_j)/2 in mu_ij and the
    mean of the two kernels' gradients, so that each pair's forces are equal and opposite
    (adaptive_smoothing::adaptive_artificial_viscosity); u, v, vol, h (depth) and c (wave
    speed) over the neighbour set, cells as adaptive_pair_sums."""
    require(h, c)
    n = nb.n
    _core.adaptive_artificial_viscosity(nt=nt, u=u[:n], v=v[:n], vol=vol[:n], l=l[:n], h=h[:n], c=c[:n], alpha=alpha,
                                        eps=eps, ax=ax[:nt], ay=ay[:nt], **nb.adaptive_args(), **kern.shape_args())


def adaptive_point_sums(px, py, nb: Neighbours, vals: np.ndarray, kern: Kernel, jmax: int | None = None):
    """(sum_j W_j(p), sum_j vals[j, c] W_j(p)) at points p, each particle j <= jmax of the
    set binned in nb weighted with its own kernel W(|p - x_j|, l_j) (kern.lengths)."""
    vals = np.asfortranarray(vals, dtype=np.float64).reshape(nb.n, -1, order="F")
    l = kern.lengths_for(nb.n)
    w, out = np.zeros(len(px)), np.zeros((len(px), vals.shape[1]), order="F")
    if len(px) and nb.n:
        jmax = nb.n if jmax is None else jmax
        _core.adaptive_point_sums(px=np.ascontiguousarray(px, dtype=np.float64),
                                  py=np.ascontiguousarray(py, dtype=np.float64), jmax=jmax, vals=vals, l=l,
                                  xs=nb.xs, ys=nb.ys, xmin=nb.xmin, ymin=nb.ymin, cs=nb.cs, ncx=nb.ncx, ncy=nb.ncy,
                                  cell_start=nb.cell_start, cell_members=nb.cell_members,
                                  sup_max=kern.support_factor * float(l[:jmax].max()), wsum=w, out=out,
                                  **kern.shape_args())
    return w, out


def fluid_mean_depth(nb: Neighbours, i0: int, i1: int, nfluid: int, h, kern: Kernel, hbar) -> None:
    """hbar[i0:i1] (zero-based, half-open) = kernel-weighted mean depth of fluid neighbours
    (with per-particle lengths, each fluid particle's own kernel)."""
    if i1 <= i0:
        return
    if kern.lengths is not None:
        vals = np.zeros(nb.n)
        vals[:nfluid] = h[:nfluid]
        w, out = adaptive_point_sums(np.ascontiguousarray(nb.x[i0:i1]), np.ascontiguousarray(nb.y[i0:i1]), nb,
                                     vals, kern, jmax=nfluid)
        hbar[i0:i1] = np.where(w > 0, out[:, 0] / np.where(w > 0, w, 1.0), 0.0)
        return
    _core.fluid_mean_depth(i0=i0 + 1, i1=i1, nfluid=nfluid, x=nb.x, y=nb.y, h=h[:nfluid], hbar=hbar[i0:i1],
                           **_cells(nb), **kern.args())


def depth_at_points(px, py, x, y, vol, kern: Kernel) -> np.ndarray:
    """Kernel-sum depth sum_j V_j W(|p - x_j|) at arbitrary points (m)."""
    px = np.ascontiguousarray(px, dtype=np.float64)
    py = np.ascontiguousarray(py, dtype=np.float64)
    nb = Neighbours()
    nb.bin(x, y, kern.support)
    if kern.lengths is not None:
        return adaptive_point_sums(px, py, nb, vol, kern)[1][:, 0].copy()
    hp = np.zeros(len(px))
    _core.depth_at_points(px=px, py=py, vol=vol, hp=hp, np=len(px), **_cells(nb), **kern.args())
    return hp




def fold_peak_fields(x, y, vol, u, v, kern: Kernel, origin, spacing, box, bed, blocks, block_cells: int, pad: int,
                     min_depth: float, load_coefficient: float, maxima) -> None:
    """Running maxima of the kernel-interpolated depth h = sum_j V_j W, speed |q| / h and
    line load c |q|^2 / h (q = sum_j V_j U_j W) at the cell centres
    (s0 + (i + 1/2) ds, y0 + (j + 1/2) dy) of a grid, over the cells of box (i0, i1, j0, j1)
    (i0 <= i < i1, j0 <= j < j1) with bed[j, i] and, in the blocks of block_cells cells
    (offset by pad blocks), blocks[j // block_cells + pad, i // block_cells + pad]; speed and
    line load only where h > min_depth.  maxima: the (depth, speed, line load) arrays
    (ny, ns), updated in place (grid_sums::fold_peak_fields).  A kernel with per-particle
    lengths weights each particle with its own."""
    (s0, y0), (ds, dy), (i0, i1, j0, j1) = origin, spacing, (int(k) for k in box)
    if not len(x) or i1 <= i0 or j1 <= j0:
        return
    x, y, vol, u, v = (np.ascontiguousarray(a, dtype=np.float64) for a in (x, y, vol, u, v))
    lengths = kern.lengths_for(len(x)) if kern.lengths is not None else np.full(1, kern.hs)
    h_max, speed_max, load_max = maxima
    ny, ns = h_max.shape
    nbj, nbi = blocks.shape
    _core.fold_peak_fields(x, y, vol, u, v, lengths=lengths, nl=len(lengths), s0=s0, ds=ds, y0=y0, dy=dy, ns=ns,
                           ny=ny, i0=i0 + 1, i1=i1, j0=j0 + 1,
                           j1=j1, bed=bed.T, nb=block_cells, pad=pad, nbi=nbi, nbj=nbj, blocks=blocks.T,
                           min_depth=min_depth, c=load_coefficient, h_max=h_max.T, speed_max=speed_max.T,
                           load_max=load_max.T, n=len(x), **kern.args())
