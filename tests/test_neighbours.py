"""Cell-list neighbour search returns exactly the brute-force pair set r < support."""
import numpy as np
import pytest

from dasph.engine import Neighbours


def brute_pairs(x, y, nt, support):
    dx = x[:nt, None] - x[None, :]
    dy = y[:nt, None] - y[None, :]
    i, j = np.nonzero(dx * dx + dy * dy < support * support)
    return set(zip(i.tolist(), j.tolist()))


def listed_pairs(x, y, nt, support):
    nb = Neighbours()
    nb.build(np.ascontiguousarray(x), np.ascontiguousarray(y), nt, support)
    i, j = nb.pairs()
    pairs = list(zip(i.tolist(), j.tolist()))
    assert len(pairs) == len(set(pairs)), "a pair is listed twice"
    return set(pairs)


def particle_sets(rng):
    n = 600
    yield "random-2d", rng.uniform(0, 10, n), rng.uniform(-3, 3, n)
    centres = rng.uniform(0, 10, (5, 2))
    pts = np.concatenate([c + rng.normal(0, 0.15, (n // 5, 2)) for c in centres])
    yield "clustered-2d", pts[:, 0], pts[:, 1]
    g = np.arange(25) * 0.5  # lattice whose spacing is a multiple of the cell side
    X, Y = np.meshgrid(g, g[:12])
    yield "lattice-2d", X.ravel(), Y.ravel()
    yield "random-1d", rng.uniform(-5, 5, n), np.zeros(n)
    yield "lattice-1d", np.arange(400) * 0.25, np.zeros(400)
    same = np.repeat(rng.uniform(0, 3, 40), 3)  # coincident particles
    yield "coincident-1d", same, np.zeros_like(same)


@pytest.mark.parametrize("support", [0.5, 1.0, 1.37])
def test_neighbour_lists_equal_brute_force(rng, support):
    for name, x, y in particle_sets(rng):
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        nt = len(x) - 7  # the last particles act as neighbours only (ghosts, periodic copies)
        assert listed_pairs(x, y, nt, support) == brute_pairs(x, y, nt, support), name


def test_particles_exactly_on_cell_edges():
    """Spacing equal to the support: pairs at r = support are excluded, r < support kept."""
    support = 0.5
    x = np.arange(41) * 0.5
    x = np.concatenate([x, x[:-1] + 0.5 - 1e-13, x[:-1] + 1e-13])
    y = np.zeros_like(x)
    assert listed_pairs(x, y, len(x), support) == brute_pairs(x, y, len(x), support)
    X, Y = np.meshgrid(np.arange(11) * 0.5, np.arange(9) * 0.5)
    x, y = X.ravel(), Y.ravel()
    assert listed_pairs(x, y, len(x), support) == brute_pairs(x, y, len(x), support)


def test_far_flung_particles_enlarge_cells_but_keep_pairs(rng):
    x = np.concatenate([rng.uniform(0, 1, 300), [1e6, -1e6]])
    y = np.concatenate([rng.uniform(0, 1, 300), [1e6, 0.0]])
    assert listed_pairs(x, y, len(x), 0.1) == brute_pairs(x, y, len(x), 0.1)


def test_rebuild_from_last_counts_equals_brute_force_also_when_slots_overflow(rng):
    """The second build reuses the first one's counts as slot sizes (one pass); moving the
    particles changes the counts, and clustering them overflows the slots (two passes)."""
    n, support = 800, 0.4
    x = rng.uniform(0, 8, n)
    y = rng.uniform(0, 4, n)
    nb = Neighbours()
    nb.build(x, y, n, support)
    for step, scale in enumerate((0.02, 0.05, 0.5)):
        x = x + rng.normal(0, scale, n)
        y = y + rng.normal(0, scale, n)
        if step == 2:  # squeeze half the particles together: many more neighbours than slots
            x[: n // 2] *= 0.2
        nb.build(np.ascontiguousarray(x), np.ascontiguousarray(y), n, support)
        i, j = nb.pairs()
        assert set(zip(i.tolist(), j.tolist())) == brute_pairs(x, y, n, support)
        lo = nb.nstart[:n].astype(np.int64)
        hi = lo + nb.counts[:n]
        o = np.argsort(lo)
        assert np.all(hi[o][:-1] <= lo[o][1:]) and hi.max() <= len(nb.nbr) + 1  # lists never overlap


@pytest.mark.parametrize("dims", [1, 2])
def test_every_pair_is_owned_once_and_reaches_only_the_next_strip(rng, dims):
    """The pair sums rely on this: each pair r < support is listed once, by the particle
    that comes first in cell order, and the pairs owned in strip s reach strips s and
    s + 1 only, so strips of one colour touch disjoint particles."""
    n, nt, support = 3000, 2700, 0.35
    x = rng.uniform(0, 12, n)
    y = np.zeros(n) if dims == 1 else rng.uniform(-3, 3, n)
    nb = Neighbours()
    nb.build(x, y, nt, support)
    members = nb.cell_members[:n]  # a strip is a range of the cell order
    first = nb.strip_first[: nb.nstrip + 1] - 1
    assert first[0] == 0 and first[-1] == n and np.all(np.diff(first) >= 0)  # every particle in one strip
    strip = np.empty(n, int)
    for s in range(nb.nstrip):
        block = members[first[s]: first[s + 1]]
        strip[block - 1] = s
    assert nb.nstrip >= 2
    a, b = nb.owned_pairs()
    assert np.all(np.isin(strip[b] - strip[a], (0, 1)))
    owned = set(zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist()))
    assert len(owned) == len(a)  # no pair twice
    dx, dy = x[:, None] - x[None, :], y[:, None] - y[None, :]
    ii, jj = np.nonzero(np.triu(dx * dx + dy * dy < support * support, k=1))
    assert owned == set(zip(ii.tolist(), jj.tolist()))


def test_a_sparse_set_keeps_its_columns_within_sixteen_entries_a_particle():
    """On a set far sparser than its support (cells enlarged), the column index of the sums'
    binning holds at most 16 entries a particle (+64), as the cells of a binning without
    columns do; and the sums over those larger cells still equal brute force."""
    import numpy as np
    from dasph import engine
    rng = np.random.default_rng(7)
    n = 500
    x, y = rng.uniform(0, 400, n), rng.uniform(0, 400, n)
    support = 2.0
    nb = Neighbours()
    nb.bin_for_sums(x, y, n, support)
    assert len(nb.column_start) - 1 <= Neighbours.max_cells_per_particle * n + 64
    plain = Neighbours()
    plain.bin(x, y, support / 2)
    assert len(plain.cell_start) - 1 <= Neighbours.max_cells_per_particle * n + 64
    kern = engine.Kernel("poly6", 2, support)
    vol = np.ones(n)
    h, gx, gy = np.zeros(n), np.zeros(n), np.zeros(n)
    engine.pair_sums(nb, vol, vol, vol, kern, h, gx, gy, n)
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    q = np.minimum(d / support, 1.0)
    np.testing.assert_allclose(h, (4 / (np.pi * support ** 2) * (1 - q * q) ** 3).sum(1), rtol=1e-13)
