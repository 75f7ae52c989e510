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


def _slot_starts(slot: np.ndarray, starts: np.ndarray) -> None:
    """starts[0] = 1 and starts[k] = 1 + slot[0] + ... + slot[k-1]: the first entries of
    consecutive slots of the given sizes (1-based, for the core's 32-bit indices)."""
    if int(slot.sum()) >= np.iinfo(np.int32).max:
        raise MemoryError("candidate neighbours exceed 2**31; reduce B or the particle count")
    starts[0] = 1
    np.cumsum(slot, out=starts[1:])
    starts[1:] += 1


class Neighbours:
    """Cell lists and owned-pair lists for one particle set (with per-particle lengths, the
    skin's candidate lists, whose tails the sums sweep: build_adaptive).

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
        self._skin_key = self._next_key = None  # the skin's candidate lists (build_adaptive)
        self._skin_n = 0
        self.skin_usable = False
        self.cand = np.zeros(1024, np.int32)
        self._widen = np.ones(0)
        self._tail_lists = False  # the sums' lists are the skin's tails (tstart, tcount in cand)
        self.skin_builds = self.skin_rebuilds_short = 0  # candidate builds, and those because a list fell short

    def _grid(self, x, y, support, per):
        cs = cell_side(support, per)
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
        self.xmin, self.ymin, self.cs, self.ncx, self.ncy = self._grid(x, y, support, per)
        ncell = self.ncx * self.ncy
        if len(self.cell_start_buf) < ncell + 1:
            self.cell_start_buf = np.zeros(int(1.5 * ncell) + 2, np.int32)
            self.column_start_buf = np.zeros(COLUMNS_PER_CELL * (len(self.cell_start_buf) - 1) + 1, np.int32)
        self.cell_start = self.cell_start_buf[: ncell + 1]
        self.nsub = COLUMNS_PER_CELL if columns else 1
        self.column_start = self.column_start_buf[: self.nsub * ncell + 1]
        _core.build_cells(x, y, self.xmin, self.ymin, self.cs, self.ncx, self.ncy, self.cell_of, self.cell_start,
                          self.column_start, self.cell_members, self.xs, self.ys, self.place, n=n, nsub=self.nsub)
        self.x, self.y, self.n, self.support = x, y, n, support
        self.skin_usable = False  # the reach is of the last positions: skin_ready measures it again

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
        self._tail_lists = False
        self._strips(support)
        self.lists_current = True

    def bin_for_sums(self, x: np.ndarray, y: np.ndarray, nt: int, support: float) -> None:
        """Cells and strips for the pair sums of the first nt of x, y (engine.pair_sums
        works from the cells alone): no neighbour lists.  owned_pairs() and pairs() list
        the pairs of this binning (at the positions binned) when asked."""
        require(x, y)
        self.bin(x, y, support, SUMS_CELLS_PER_SUPPORT, columns=True)
        self.nt = nt
        self._strips(support)
        self.lists_current = False

    def build_adaptive(self, nt: int, sup: np.ndarray, skin: bool = False) -> None:
        """Owned-pair lists for per-particle supports sup (adaptive_smoothing): a pair is
        listed once, by the particle with the larger support, when r is below it; the set
        binned last (bin) with cells from a reference support.  With skin, the candidate
        lists' tails instead (reused while skin_ready found them reaching, else built anew
        from the cells), each pair by its lower index: the same pairs and sums to the bit
        whether kept or built anew."""
        require(sup)
        n = self.n
        if skin:
            self._skin_lists(nt, sup)
        else:
            self._tail_lists = False
            self.nstart = self._buffer("nstart", n + 1, np.int32)
            self.counts = self._buffer("counts", max(n, 1), np.int32)
            self.nbr, ntot = self._scan(nt, sup, True, self.nstart, self.counts, self.nbr)
            self.nt, self.ntot = nt, ntot
        self.lists_current = True
        nfirst = max(self.ncx, self.ncy) + 2
        if len(self.strip_first) < nfirst:
            self.strip_first = np.zeros(int(1.5 * nfirst) + 2, np.int32)
        # strips as high as the largest support (binning::build_strips), summed in three colours
        self.nstrip = int(_core.build_strips(self.cs, float(sup.max()) if n else self.cs, self.ncx, self.ncy,
                                             self.cell_start, self.strip_first, nfirst=len(self.strip_first)))

    def _scan(self, nt: int, radius: np.ndarray, owned_only: bool, start, counts, out, presized=False):
        """adaptive_neighbour_list into start, counts and out (replaced by a larger array
        when too small); returns (out, number of entries).  presized: one pass into the
        slots of start (and out) given; returns (out, -1) if a list is longer than its slot."""
        n = self.n
        while True:
            needed, ntot = _core.adaptive_neighbour_list(nt, self.xs, self.ys, self.place, self.cell_of, self.cs,
                                                         self.ncx, self.ncy, self.cell_start, self.cell_members,
                                                         radius[:n], int(owned_only), int(presized), start, out,
                                                         counts[:n], n=n, cap=len(out))
            if presized:  # needed: the number of lists longer than their slot
                return out, (-1 if needed else int(ntot))
            if ntot < 0:
                raise MemoryError("neighbour pairs exceed 2**31; reduce B or the particle count")
            if needed <= len(out):
                return out, int(ntot)
            out = np.zeros(int(needed * 1.1) + 1024, np.int32)

    # The skin (a Verlet list): candidate lists of every particle within SKIN times its
    # support when built, made symmetric (b listed for a iff within either's radius), in
    # index order, kept while they still hold every neighbour within the support
    # (candidate_reach: exact, whatever the particles did); each step's lengths gather from
    # them and its sums sweep their tails (the candidates b > a: each pair owned by its
    # lower index), equal to the bit to lists built from the cells that step.  1.2
    # measured best (docs/performance.md).
    SKIN = 1.2
    WIDEN, WIDEN_MAX = 1.25, 2.0  # a list that fell short: its skin widened by WIDEN, up to WIDEN_MAX times

    def _skin_widen(self, n: int) -> np.ndarray:
        """Each particle's skin factor over SKIN (1 for a new particle set)."""
        if len(self._widen) != n:
            self._widen = np.ones(n)
        return self._widen

    def skin_ready(self, key) -> bool:
        """Whether the candidate lists serve the set binned last (the same particles and
        periodic copies as when built: key equal, and not forgotten since), and if so each
        particle's reach now.  The next skin build records key as its set's."""
        self._next_key = key
        if self._skin_key is None or key != self._skin_key or self.n != self._skin_n:
            self._skin_key = None
            self.skin_usable = False
            return False
        self._reach()
        self.skin_usable = True
        return True

    def _skin_lists(self, nt: int, sup: np.ndarray) -> None:
        n = self.n
        widen = self._skin_widen(n)
        if self.skin_usable:
            fell = sup[:n] > self.reach[:n]
            if not fell.any():
                self._use_tails(nt, sup)
                return
            self.skin_rebuilds_short += 1
            # the lists that fell short are those of particles moving against their
            # neighbours (a front): theirs get a wider skin, the rest keep theirs
            widen[fell] = np.minimum(self.WIDEN * widen[fell], self.WIDEN_MAX)
        self.skin_builds += 1
        radius = sup[:n] * self.SKIN * widen
        self.cstart = self._buffer("cstart", n + 1, np.int32)
        self.ccount = self._buffer("ccount", max(n, 1), np.int32)
        kept = False
        if self._skin_n == n:
            # one pass: slots from the last build's counts, scaled by the radii's ratio squared
            # (a list longer than its slot: the two passes below)
            slot = (1.05 * self.ccount[:n] * (radius / self.radius[:n]) ** 2).astype(np.int64) + 3
            _slot_starts(slot, self.cstart[: n + 1])
            if self.cstart[n] - 1 > len(self.cand):
                self.cand = None  # its entries are not needed: freed before the larger one is made
                self.cand = np.zeros(int(1.05 * self.cstart[n]) + 1024, np.int32)
            self.cand, ntot = self._scan(nt, radius, False, self.cstart, self.ccount, self.cand, presized=True)
            kept = ntot >= 0
        if not kept:
            if len(self.cand) > 1024:  # counted first: the larger buffer is made after this one is freed
                self.cand = np.zeros(1024, np.int32)
            self.cand, _ = self._scan(nt, radius, False, self.cstart, self.ccount, self.cand)
        received = self._mirror(n)
        self.radius = self._buffer("skin_radius", n, np.float64)
        self.radius[:] = radius
        self._sort_candidates(n, received)
        self.x0, self.y0 = self._buffer("skin_x0", n, np.float64), self._buffer("skin_y0", n, np.float64)
        self.x0[:], self.y0[:] = self.x[:n], self.y[:n]
        # at the positions of the build no particle has moved: candidate_reach's bound is
        # radius (1 - 1e-9) exactly, without its pass over the cells
        self.reach = self._buffer("skin_reach", n, np.float64)
        self.reach[:] = radius * (1.0 - 1e-9)
        self._skin_key, self._skin_n = self._next_key, n
        self.skin_usable = True
        self._use_tails(nt, sup)

    def _mirror(self, n: int) -> np.ndarray:
        """The candidate relation made symmetric (mirror_candidates), the lists spread into
        larger slots first where the entries they receive do not fit; returns how many
        entries each list received (appended last)."""
        inc = self._buffer("skin_inc", max(n, 1), np.int32)
        marked = self._buffer("skin_marked", max(n, 1), np.int32)
        for counted in range(2):  # counted: the second call has inc and marked from the first
            over = _core.mirror_candidates(counted, self.cstart[: n + 1], self.ccount[:n], self.cand, inc[:n],
                                           marked[:n], n=n, ncand=len(self.cand))
            if not over:
                return inc
            slot = np.maximum(np.diff(self.cstart[: n + 1]), self.ccount[:n] + inc[:n] + 3).astype(np.int64)
            fresh = np.empty(n + 1, np.int64)
            _slot_starts(slot, fresh)
            if fresh[n] - 1 > len(self.cand):
                grown = np.zeros(int(1.05 * fresh[n]) + 1024, np.int32)
                grown[: self.cstart[n] - 1] = self.cand[: self.cstart[n] - 1]
                self.cand = grown
            _core.spread_candidates(self.cstart[:n], fresh[:n].astype(np.int32), self.ccount[:n], self.cand, n=n,
                                    ncand=len(self.cand))
            self.cstart[: n + 1] = fresh
        raise RuntimeError("candidate lists spread into larger slots still lack room")  # cannot happen

    def _sort_candidates(self, n: int, run: np.ndarray | None = None) -> None:
        """The candidate lists in index order, and their tails (sort_candidates); run: the
        entries each list received from _mirror, last in it."""
        self.tstart = self._buffer("skin_tstart", max(n, 1), np.int32)
        self.tcount = self._buffer("skin_tcount", max(n, 1), np.int32)
        if run is None:
            run = np.zeros(max(n, 1), np.int32)
        _core.sort_candidates(self.cstart[:n], self.ccount[:n], run[:n], self.cand, self.tstart[:n],
                              self.tcount[:n], n=n, ncand=len(self.cand))

    def _reach(self) -> None:
        """How far each candidate list still holds every neighbour (candidate_reach), the
        fine boxes over the reference support's skin."""
        _core.candidate_reach(self.x, self.y, self.x0, self.y0, self.radius, self.SKIN * self.support, self.cell_of,
                              self.cs, self.ncx, self.ncy, self.reach, n=self.n)

    def _use_tails(self, nt: int, sup: np.ndarray) -> None:
        """The sums take the candidates' tails, each pair owned by its lower index and
        summed where r < the larger support (every such pair is in the tail while each
        support is within its reach: docs/physics.md)."""
        n = self.n
        self.sup = self._buffer("skin_sup", max(n, 1), np.float64)
        self.sup[:n] = sup[:n]
        self._tail_lists = True
        self.nt, self.ntot = nt, -1  # counted by owned_pairs when asked

    def owned_list_args(self) -> dict:
        """The owned-pair lists and strips of build_adaptive, as the adaptive sums take them:
        the skin's tails (candidates; the sums skip those beyond both supports) or the lists
        by the larger support."""
        n = self.n
        start, counts, nbr = ((self.tstart, self.tcount, self.cand) if self._tail_lists
                              else (self.nstart, self.counts, self.nbr))
        return {"nstart": start[:n], "counts": counts[:n], "nbr": nbr, "ncap": len(nbr),
                "nstrip": self.nstrip, "strip_first": self.strip_first[: self.nstrip + 1],
                "strip_members": self.cell_members}

    def forget_skin(self) -> None:
        """The candidate lists no longer describe the particles (replaced or permuted)."""
        self._skin_key = None
        self.skin_usable = False
        self._widen = np.ones(0)

    def _buffer(self, name: str, n: int, dtype) -> np.ndarray:
        """A view of n entries of the named buffer, grown by half when too small."""
        buf = self._buffers.get(name)
        if buf is None or len(buf) < n:
            buf = np.zeros(int(1.5 * n) + 16, dtype)
            self._buffers[name] = buf
        return buf[:n]

    def _strips(self, support: float) -> None:
        """Strips of cell rows (binning::build_strips): ranges of the cell order."""
        nfirst = max(self.ncx, self.ncy) + 2
        if len(self.strip_first) < nfirst:
            self.strip_first = np.zeros(int(1.5 * nfirst) + 2, np.int32)
        self.nstrip = int(_core.build_strips(self.cs, support, self.ncx, self.ncy, self.cell_start,
                                             self.strip_first, nfirst=len(self.strip_first)))

    def forget(self) -> None:
        """Drop last build's counts (the particles were permuted or replaced)."""
        self.counts[:] = -1
        self.forget_skin()

    def permute_targets(self, order: np.ndarray, keep_skin: bool = False) -> None:
        """Keep last build's counts in step with a permutation of the first len(order) particles
        (and the skin's candidate lists and cells: they stay the pairs of the permuted set,
        for sums between this and the next step, e.g. the monitor's).  keep_skin: the
        candidate lists, renumbered and sorted again, serve the next steps too (the caller
        knows the set is otherwise the same: no periodic copies, whose sources the
        permutation renumbers); they are the same relation, so the sums are unchanged."""
        k = len(order)
        tails = self._tail_lists
        keep = keep_skin and tails and self._skin_key is not None and self._skin_n == self.n
        if tails:
            self._permute_lists(order)
        elif len(self.counts) >= k:
            self.counts[:k] = self.counts[:k][order]
        self.lists_current = tails
        widen = self._widen
        if keep:
            for a in (self.x0, self.y0):
                a[:k] = a[:k][order]
        else:
            self.forget_skin()
        if len(widen) >= k:  # the skins learnt and the list lengths go with their particles
            widen[:k] = widen[:k][order]
            self._widen = widen
            if not tails:
                self.ccount[:k] = self.ccount[:k][order]
            self.radius[:k] = self.radius[:k][order]

    def _permute_lists(self, order: np.ndarray) -> None:
        """The skin's candidate lists, strips and cells renumbered for particle i -> the
        position of i in order (a list keeps its slot; gaps between lists are not read),
        sorted again to index order with their tails."""
        k, n = len(order), self.n
        new = np.arange(1, n + 1, dtype=np.int32)
        new[order] = np.arange(1, k + 1, dtype=np.int32)  # one-based: new[old - 1]
        for a in (self.cstart, self.ccount, self.sup, self.place, self.cell_of):
            a[:k] = a[:k][order]
        end = int((self.cstart[:n] + self.ccount[:n]).max()) if n else 0
        for first in range(0, end, 1 << 20):  # in pieces: temporaries of the whole lists were the run's peak memory
            used = self.cand[first: min(first + (1 << 20), end)]
            ok = (used >= 1) & (used <= n)
            used[ok] = new[used[ok] - 1]
        self.cell_members[:] = new[self.cell_members - 1]
        self._sort_candidates(n)

    def owned_pairs(self, first: int = 0, last: int | None = None):
        """(a, b) zero-based index arrays of the pairs owned by particles first..last-1: from
        the skin's tails those within the larger support now (a < b), else the owned-pair
        lists."""
        if not self.lists_current:
            self._lists(self.nt, self.support)
        last = self.n if last is None else last
        start, counts, nbr = ((self.tstart, self.tcount, self.cand) if self._tail_lists
                              else (self.nstart, self.counts, self.nbr))
        counts = counts[first:last]
        a = np.repeat(np.arange(first, last), counts)
        start = np.repeat(start[first:last] - 1, counts)
        within = np.arange(len(a)) - np.repeat(np.cumsum(counts) - counts, counts)
        b = nbr[start + within] - 1
        if self._tail_lists:
            dx, dy = self.x[a] - self.x[b], self.y[a] - self.y[b]
            s = np.maximum(self.sup[a], self.sup[b])
            keep = dx * dx + dy * dy < s * s
            a, b = a[keep], b[keep]
        return a, b

    @property
    def ntot(self) -> int:
        """The number of owned pairs (each pair once)."""
        if self._tail_lists and self._ntot < 0:  # counted when asked, in chunks small beside the lists
            self._ntot = sum(len(self.owned_pairs(f, min(f + 2048, self.n))[0]) for f in range(0, self.n, 2048))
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


GATHERS = {"cells": 0, "index": 1, "lists": 2}  # adaptive_smoothing::GATHER_CELLS, _INDEX, _LISTS


def particle_lengths(nb: Neighbours, vol, kern: Kernel, B: float, l, h, omega, status, nt: int, l_cap: float,
                     gather: str = "cells"):
    """One smoothing length per particle for the first nt of the set binned last:
    l_i = B (V_i / h_i)^(1/D) with h_i = sum_j V_j W(r_ij, l_i), by safeguarded Newton from
    the l given (adaptive_smoothing::particle_lengths); h[:nt], Omega[:nt] (the grad-h
    factor) and status[:nt] (iterations, -1 capped at l_cap, -2 not converged) with it.
    Each particle's neighbours summed in cell order (gather "cells"), or in index order
    ("index", the order of the skin's lists), or from nb's candidate lists where they reach
    ("lists": nb.skin_ready true), the same lengths as "index" to the bit."""
    require(vol, l)
    if gather == "lists":
        sk = {"mode": GATHERS[gather], "x": nb.x, "y": nb.y, "cstart": nb.cstart[: nb.n], "ccount": nb.ccount[: nb.n],
              "cand": nb.cand, "reach": nb.reach, "nl": nb.n, "ncand": len(nb.cand)}
    else:
        one = np.zeros(1, np.int32)
        sk = {"mode": GATHERS[gather], "x": _NONE, "y": _NONE, "cstart": one, "ccount": one, "cand": one, "reach": _NONE,
              "nl": 1, "ncand": 1}
    _core.particle_lengths(xs=nb.xs, ys=nb.ys, place=nb.place, cell_of=nb.cell_of, cs=nb.cs, ncx=nb.ncx,
                           ncy=nb.ncy, cell_start=nb.cell_start, cell_members=nb.cell_members, vol=vol[: nb.n],
                           family=kern.family, dims=kern.dims, b=B, l_cap=l_cap, tol=LENGTH_TOLERANCE,
                           max_iter=LENGTH_ITERATIONS, l=l[: nb.n], h=h[:nt], omega=omega[:nt],
                           status=status[:nt], nt=nt, n=nb.n, **sk)


def adaptive_pair_sums(nb: Neighbours, u, v, vol, l, omega, kern: Kernel, dhdx, dhdy, nt, velocity=None,
                       viscous=None) -> None:
    """The depth gradient with the grad-h correction and, where asked for, the raw
    velocity-gradient and viscous sums, with per-particle lengths (the depths come from
    particle_lengths); lists from Neighbours.build_adaptive."""
    g = [a[:nt] for a in velocity] if velocity is not None else [_NONE] * 4
    lap = [a[:nt] for a in viscous] if viscous is not None else [_NONE] * 2
    _core.adaptive_pair_sums(nt=nt, n=nb.n, x=nb.x, y=nb.y, u=u, v=v, vol=vol, l=l, omega=omega,
                             dhdx=dhdx[:nt], dhdy=dhdy[:nt], gxx=g[0], gxy=g[1], gyx=g[2], gyy=g[3], lu=lap[0],
                             lv=lap[1], with_velocity=int(velocity is not None), with_viscous=int(viscous is not None),
                             nts=nt if velocity is not None else 1, ntl=nt if viscous is not None else 1,
                             **nb.owned_list_args(), **kern.shape_args())


def adaptive_pressure_sums(nb: Neighbours, vol, l, omega, pressure, kern: Kernel, ax, ay, nt: int,
                           nown: int) -> None:
    """Adds the earth-pressure accelerations with per-particle lengths to ax[:nt], ay[:nt]:
    each kernel's term with its own particle's pressure tensor pressure = (pxx, pxy, pyy)
    (over the neighbour set; ghosts, nt <= j < nown, take their partner's);
    adaptive_smoothing::adaptive_pressure_sums."""
    _core.adaptive_pressure_sums(nt=nt, nown=nown, n=nb.n, x=nb.x, y=nb.y, vol=vol, l=l, omega=omega,
                                 pxx=pressure[0], pxy=pressure[1], pyy=pressure[2], ax=ax[:nt], ay=ay[:nt],
                                 **nb.owned_list_args(), **kern.shape_args())


def adaptive_artificial_viscosity(nb: Neighbours, u, v, vol, l, h, c, kern: Kernel, alpha: float, eps: float, ax,
                                  ay, nt: int) -> None:
    """Adds the Monaghan-type artificial viscosity of the approaching pairs with per-particle
    lengths l to ax[:nt], ay[:nt]: the global form with l_ij = (l_i + l_j)/2 in mu_ij and the
    mean of the two kernels' gradients, so that each pair's forces are equal and opposite
    (adaptive_smoothing::adaptive_artificial_viscosity); u, v, vol, h (depth) and c (wave
    speed) over the neighbour set, lists from Neighbours.build_adaptive."""
    require(h, c)
    n = nb.n
    _core.adaptive_artificial_viscosity(nt=nt, n=n, x=nb.x, y=nb.y, u=u[:n], v=v[:n], vol=vol[:n], l=l[:n], h=h[:n],
                                        c=c[:n], alpha=alpha, eps=eps, ax=ax[:nt], ay=ay[:nt],
                                        **nb.owned_list_args(), **kern.shape_args())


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
