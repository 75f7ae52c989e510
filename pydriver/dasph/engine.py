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
    """Number of OpenMP threads used by the core; 0 means all available cores."""
    if nthreads <= 0:
        import os
        nthreads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    _core.set_threads(int(nthreads))


def max_threads() -> int:
    return int(_core.max_threads())


class Kernel:
    """Kernel family, dimension and smoothing length, as the core expects them."""

    def __init__(self, name: str, dims: int, hs: float):
        self.name = name
        self.family = KERNEL_CODES[name]
        self.dims = int(dims)
        self.hs = float(hs)

    @property
    def support(self) -> float:
        """Radius beyond which the kernel is zero (Gaussian: 3 a, a = l/2)."""
        return 1.5 * self.hs if self.name == "gaussian" else self.hs

    def args(self) -> dict:
        return {"family": self.family, "dims": self.dims, "hs": self.hs}


CELLS_PER_SUPPORT = 3  # must match binning::cells_per_support


def cell_side(support: float) -> float:
    # Must match binning::cell_side.
    return support / CELLS_PER_SUPPORT * (1.0 + 1.0e-12)


class Neighbours:
    """Cell lists and neighbour lists for one particle set.  The neighbours of target i
    (zero-based) are nbr[nstart[i] - 1 : nstart[i] - 1 + counts[i]] (one-based indices):
    each list sits in a slot a little longer than itself, so that the next step's lists
    fit in place (binning::build_neighbour_list)."""

    max_cells_per_particle = 16  # beyond this the cells are enlarged (sparse, far-flung sets)

    def __init__(self):
        self.cell_of = np.zeros(0, np.int32)
        self.cell_members = np.zeros(0, np.int32)
        self.xs, self.ys = np.zeros(0), np.zeros(0)  # coordinates in cell order
        self.cell_start_buf = np.zeros(0, np.int32)
        self.nstart = np.zeros(1, np.int32)
        self.counts = np.full(1, -1, np.int32)
        self.strip_first = np.zeros(2, np.int32)   # strips for the pairs-once sums
        self.strip_members = np.zeros(1, np.int32)
        self.nstrip = 0
        self.nbr = np.zeros(1024, np.int32)
        self.n = 0
        self.nt = 0
        self.ntot = 0

    def _grid(self, x, y, support):
        cs = cell_side(support)
        xmin, xmax = float(x.min()), float(x.max())
        ymin, ymax = float(y.min()), float(y.max())
        ncx = int((xmax - xmin) / cs) + 1
        ncy = int((ymax - ymin) / cs) + 1
        limit = self.max_cells_per_particle * len(x) + 64
        while ncx * ncy > limit:  # larger cells stay correct, only slower
            cs *= 2.0
            ncx = int((xmax - xmin) / cs) + 1
            ncy = int((ymax - ymin) / cs) + 1
        return xmin, ymin, cs, ncx, ncy

    def bin(self, x: np.ndarray, y: np.ndarray, support: float) -> None:
        """Sort all particles into cells of side >= support / CELLS_PER_SUPPORT."""
        n = len(x)
        if len(self.cell_of) != n:
            self.cell_of = np.zeros(n, np.int32)
            self.cell_members = np.zeros(n, np.int32)
            self.xs, self.ys = np.zeros(n), np.zeros(n)
        self.xmin, self.ymin, self.cs, self.ncx, self.ncy = self._grid(x, y, support)
        ncell = self.ncx * self.ncy
        if len(self.cell_start_buf) < ncell + 1:
            self.cell_start_buf = np.zeros(int(1.5 * ncell) + 2, np.int32)
        self.cell_start = self.cell_start_buf[: ncell + 1]
        _core.build_cells(x, y, self.xmin, self.ymin, self.cs, self.ncx, self.ncy,
                          self.cell_of, self.cell_start, self.cell_members, self.xs, self.ys, n=n)
        self.x, self.y, self.n, self.support = x, y, n, support

    def build(self, x: np.ndarray, y: np.ndarray, nt: int, support: float) -> None:
        """Neighbour lists (r < support) of the first nt particles among all of x, y.
        Last build's neighbour counts (kept in self.counts) size the lists, so they are
        usually gathered in one pass; forget() makes the next build count first."""
        require(x, y)
        self.bin(x, y, support)
        if len(self.nstart) != nt + 1:
            self.nstart = np.zeros(nt + 1, np.int32)
            self.counts = np.full(max(nt, 1), -1, np.int32)
        while True:
            needed, ntot = _core.neighbour_list(x, y, self.xs, self.ys, self.xmin, self.ymin, self.cs, self.ncx,
                                                self.ncy, self.cell_start, self.cell_members, support,
                                                self.nstart, self.nbr, self.counts[:nt],
                                                nt=nt, n=self.n, cap=len(self.nbr))
            if ntot < 0:
                raise MemoryError("neighbour pairs exceed 2**31; reduce B or the particle count")
            if needed <= len(self.nbr):
                break
            self.nbr = np.zeros(int(needed * 1.1) + 1024, np.int32)  # the counts are known now
        self.nt, self.ntot = nt, int(ntot)
        self._strips(nt, support)

    def _strips(self, nt: int, support: float) -> None:
        """Targets grouped by strips of cell rows (binning::build_strips)."""
        nfirst = max(self.ncx, self.ncy) + 2
        if len(self.strip_first) < nfirst:
            self.strip_first = np.zeros(int(1.5 * nfirst) + 2, np.int32)
        if len(self.strip_members) < nt:
            self.strip_members = np.zeros(nt, np.int32)
        self.nstrip = 0
        if nt > 0:
            self.nstrip = int(_core.build_strips(self.cell_of[:nt], self.cs, support, self.ncx, self.ncy,
                                                 self.strip_first, self.strip_members[:nt], nt=nt,
                                                 nfirst=len(self.strip_first)))

    def forget(self) -> None:
        """Drop last build's counts (the particles were permuted or replaced)."""
        self.counts[:] = -1

    def permute_targets(self, order: np.ndarray) -> None:
        """Keep last build's counts in step with a permutation of the first len(order) targets."""
        k = len(order)
        self.counts[:k] = self.counts[:k][order]

    def pairs(self):
        """(i, j) zero-based index arrays of all listed pairs (for tests and diagnostics)."""
        counts = self.counts[: self.nt]
        i = np.repeat(np.arange(self.nt), counts)
        first = np.repeat(self.nstart[: self.nt] - 1, counts)
        within = np.arange(len(i)) - np.repeat(np.cumsum(counts) - counts, counts)
        j = self.nbr[first + within] - 1
        return i, j


def _lists(nb: Neighbours, nt: int | None = None) -> dict:
    """Neighbour-list arguments for the first nt listed particles (default: all)."""
    nt = nb.nt if nt is None else nt
    if nt > nb.nt:
        raise ValueError(f"neighbour lists cover {nb.nt} particles, {nt} requested")
    return {"nstart": nb.nstart[:nt], "counts": nb.counts[:nt], "nbr": nb.nbr, "nt": nt, "ncap": len(nb.nbr)}


def depth_sum(nb: Neighbours, vol, kern: Kernel, h, nt=None) -> None:
    """h[:nt] = sum_j V_j W(r_ij) for the first nt listed particles: the depth of the
    step's pass (depth_and_gradient_sum), bit for bit, with the gradient discarded."""
    nt = nb.nt if nt is None else nt
    depth_and_gradient_sum(nb, vol, kern, h, np.empty(nt), np.empty(nt), nt)


def depth_and_gradient_sum(nb: Neighbours, vol, kern: Kernel, h, dhdx, dhdy, nt) -> None:
    """h[:nt] and grad h[:nt] in one pass, each pair of targets evaluated once."""
    args = _lists(nb, nt)
    _core.depth_and_gradient_sum(x=nb.x, y=nb.y, vol=vol, h=h[:nt], dhdx=dhdx[:nt], dhdy=dhdy[:nt],
                                 nlisted=nb.nt, nstrip=nb.nstrip, strip_first=nb.strip_first[: nb.nstrip + 1],
                                 strip_members=nb.strip_members[: nb.nt], n=nb.n, **args, **kern.args())


def depth_gradient_sum(nb: Neighbours, vol, kern: Kernel, dhdx, dhdy, nt) -> None:
    """grad h[:nt] alone (the depth of that pass is discarded)."""
    depth_and_gradient_sum(nb, vol, kern, np.zeros(nt), dhdx, dhdy, nt)


def velocity_gradient_sum(nb: Neighbours, u, v, vol, h, kern: Kernel, grad, nt) -> None:
    """grad = (dudx, dudy, dvdx, dvdy) buffers for the first nt particles."""
    args = _lists(nb, nt)
    dudx, dudy, dvdx, dvdy = grad
    _core.velocity_gradient_sum(x=nb.x, y=nb.y, u=u, v=v, vol=vol, h=h[:nt], n=nb.n,
                                dudx=dudx[:nt], dudy=dudy[:nt], dvdx=dvdx[:nt], dvdy=dvdy[:nt],
                                **args, **kern.args())


def viscous_sum(nb: Neighbours, u, v, vol, h, nu, kern: Kernel, ax, ay, nt) -> None:
    args = _lists(nb, nt)
    _core.viscous_sum(x=nb.x, y=nb.y, u=u, v=v, vol=vol, h=h[:nt], nu=nu, n=nb.n,
                      ax=ax[:nt], ay=ay[:nt], **args, **kern.args())


def fluid_mean_depth(nb: Neighbours, i0: int, i1: int, nfluid: int, h, kern: Kernel, hbar) -> None:
    """hbar[i0:i1] (zero-based, half-open) = kernel-weighted mean depth of fluid neighbours."""
    args = _lists(nb)
    _core.fluid_mean_depth(i0=i0 + 1, i1=i1, nfluid=nfluid, x=nb.x, y=nb.y, h=h[: nb.nt],
                           hbar=hbar[i0:i1], n=nb.n, **args, **kern.args())


def depth_at_points(px, py, x, y, vol, kern: Kernel) -> np.ndarray:
    """Kernel-sum depth sum_j V_j W(|p - x_j|) at arbitrary points (m)."""
    px = np.ascontiguousarray(px, dtype=np.float64)
    py = np.ascontiguousarray(py, dtype=np.float64)
    nb = Neighbours()
    nb.bin(x, y, kern.support)
    hp = np.zeros(len(px))
    _core.depth_at_points(px, py, x, y, nb.xs, nb.ys, vol, kern.family, kern.dims, kern.hs, nb.xmin, nb.ymin,
                          nb.cs, nb.ncx, nb.ncy, nb.cell_start, nb.cell_members, hp,
                          np=len(px), n=len(x))
    return hp
