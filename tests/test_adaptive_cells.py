"""The per-particle lengths' sums straight from the cells (fortran/adaptive_smoothing.f90): each
cell's reach bounds every support whose disc meets it (brute force over the cells), so each
particle's sweep of the candidates after it finds every pair r < max(sup_i, sup_j); on sets
whose lengths differ tenfold (a dense cluster in a sparse cloud), in 1-D and 2-D and for both
kernel families, the lengths, the grad-h corrected depth gradient and the velocity-gradient and
viscous sums equal a brute-force evaluation over all pairs; 1 and 2 threads bit for bit."""
import math

import numpy as np
import pytest

from dasph import engine

B = 4.0


def _set(dims, seed=2):
    """A dense cluster in a sparse cloud: 500 particles within 1 m of the middle of a 12 m
    domain, 120 spread over it (a 1 m wide band in 2-D: x, y)."""
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(6.0, 0.4, 500), rng.uniform(0, 12, 120)])
    y = (np.concatenate([rng.normal(3.0, 0.4, 500), rng.uniform(0, 6, 120)]) if dims == 2
         else np.zeros_like(x))
    vol = np.full(len(x), 0.002 if dims == 2 else 0.004)
    u, v = rng.normal(size=len(x)), (rng.normal(size=len(x)) if dims == 2 else np.zeros(len(x)))
    return x, y, vol, u, v


def _shape(name, dims):
    """W(r, l), (dW/dr)/r and lap W of the core's kernels (module comment of
    adaptive_smoothing: the Gaussian with a = l/2, truncated at 3a and renormalised)."""
    if name == "poly6":
        cw, cg, cl = {1: (35 / 32, -6.0, 12.0), 2: (4 / math.pi, -30 / math.pi, 40 / math.pi)}[dims]

        def w(d, ll):
            q = np.minimum(d / ll, 1.0)
            return cw / ll ** dims * (1 - q * q) ** 3

        def f(d, ll):
            q = np.minimum(d / ll, 1.0)
            return np.where(d > 0, cg / ll ** (dims + 1) * (1 - q) ** 2 / np.maximum(d, 1e-300), 0.0)

        def lap(d, ll):
            return cl / ll ** (dims + 2) * (1 - np.minimum(d / ll, 1.0))
        return w, f, lap
    cw = 1 / (math.sqrt(math.pi) * math.erf(3.0)) if dims == 1 else 1 / (math.pi * (1 - math.exp(-9.0)))

    def w(d, ll):
        a = ll / 2
        return np.where(d < 1.5 * ll, cw / a ** dims * np.exp(-(d / a) ** 2), 0.0)

    def f(d, ll):
        return np.where(d > 0, -2 / (ll / 2) ** 2 * w(d, ll), 0.0)

    def lap(d, ll):
        a = ll / 2
        return w(d, ll) / a ** 2 * (4 * (d / a) ** 2 - 2 * dims)
    return w, f, lap


def _lengths(x, y, vol, kern, nt):
    nb = engine.Neighbours()
    nb.bin_for_sums(x, y, nt, kern.support, strips=False)
    n = len(x)
    l, h, omega, status = np.full(n, kern.hs), np.zeros(n), np.zeros(n), np.zeros(n, np.int32)
    engine.particle_lengths(nb, vol, kern, B, l, h, omega, status, nt, 50 * kern.hs)
    return nb, l, h, omega, status


@pytest.mark.parametrize("dims", [1, 2])
def test_each_cells_reach_bounds_every_support_that_meets_it(dims):
    """reach(c) >= sup_j for every particle j whose support disc meets cell c (the nearest
    point of the cell within sup_j of x_j), over every cell and particle."""
    x, y, vol, _, _ = _set(dims)
    kern = engine.Kernel("poly6", dims, 0.3)
    nb, l, _, _, _ = _lengths(x, y, vol, kern, len(x))
    sup = kern.support_factor * l
    nb.adaptive_reach(sup)
    reach = nb.cell_reach.reshape(nb.ncy, nb.ncx)
    cx0 = nb.xmin + nb.cs * np.arange(nb.ncx)
    cy0 = nb.ymin + nb.cs * np.arange(nb.ncy)
    gx = np.maximum(np.maximum(cx0[None, :] - x[:, None], x[:, None] - (cx0[None, :] + nb.cs)), 0.0)
    gy = np.maximum(np.maximum(cy0[None, :] - y[:, None], y[:, None] - (cy0[None, :] + nb.cs)), 0.0)
    needed = np.zeros((nb.ncy, nb.ncx))
    for j in range(len(x)):
        meets = np.hypot(gy[j][:, None], gx[j][None, :]) < sup[j]
        needed[meets] = np.maximum(needed[meets], sup[j])
    assert np.all(reach >= needed)
    assert sup.max() / sup.min() > 5  # the lengths differ several-fold


@pytest.mark.parametrize("dims", [1, 2])
@pytest.mark.parametrize("name", ["poly6", "gaussian"])
def test_sums_equal_brute_force_where_the_lengths_differ_tenfold(dims, name):
    """h_i = sum_j V_j W(r_ij, l_i) with l_i = B (V_i/h_i)^(1/D) (the length's tolerance; the
    truncated Gaussian's G(l) jumps by exp(-9) of a weight where a neighbour crosses 3a, so a
    root may sit in a jump: such a length (status -2, one here) is consistent to 1e-3);
    grad h_i = 1/2 sum_j V_j [grad W(l_i)/Omega_i + grad W(l_j)/Omega_j] and the velocity and
    viscous sums with the two kernels' mean, to 1e-13 of the largest, over all pairs; the
    particles after 560 act as neighbours only (as ghosts and copies do)."""
    x, y, vol, u, v = _set(dims)
    n, nt = len(x), 560
    kern = engine.Kernel(name, dims, 0.3)
    nb, l, h, omega, status = _lengths(x, y, vol, kern, nt)
    l[nt:] = 0.5  # neighbours only: a length of their own
    om = np.ones(n)
    om[:nt] = omega[:nt]
    ok = status[:nt] > 0
    assert ok.all() if name == "poly6" else ok.mean() > 0.99
    w, f, lap = _shape(name, dims)
    dx, dy = x[:, None] - x[None, :], y[:, None] - y[None, :]
    d = np.hypot(dx, dy)
    np.testing.assert_allclose(h[:nt], (w(d, l[:, None]) * vol[None, :]).sum(1)[:nt], rtol=1e-12)
    consistent = B * (vol[:nt] / h[:nt]) ** (1 / dims)
    np.testing.assert_allclose(l[:nt][ok], consistent[ok], rtol=1e-10)
    np.testing.assert_allclose(l[:nt], consistent, rtol=1e-3)
    nb.adaptive_reach(kern.support_factor * l)
    dhdx, dhdy = np.zeros(nt), np.zeros(nt)
    grad, lapl = tuple(np.zeros(nt) for _ in range(4)), (np.zeros(nt), np.zeros(nt))
    engine.adaptive_pair_sums(nb, u, v, vol, l, om, kern, dhdx, dhdy, nt, velocity=grad, viscous=lapl)
    fa, fb = f(d, l[:, None]), f(d, l[None, :])
    fp = 0.5 * (fa / om[:, None] + fb / om[None, :])
    fm = 0.5 * (fa + fb)
    lm = 0.5 * (lap(d, l[:, None]) + lap(d, l[None, :]))
    du, dv = u[None, :] - u[:, None], v[None, :] - v[:, None]
    expected = [(dhdx, (vol * fp * dx).sum(1)), (grad[0], (vol * du * fm * dx).sum(1)),
                (lapl[0], (vol * du * lm).sum(1))]
    if dims == 2:
        expected += [(dhdy, (vol * fp * dy).sum(1)), (grad[1], (vol * du * fm * dy).sum(1)),
                     (grad[2], (vol * dv * fm * dx).sum(1)), (grad[3], (vol * dv * fm * dy).sum(1)),
                     (lapl[1], (vol * dv * lm).sum(1))]
    for got, want in expected:
        want = want[:nt]
        assert np.abs(want).max() > 0
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())


def test_pair_sums_are_identical_on_1_and_2_threads():
    """5000 particles (above the threads' threshold), lengths differing several-fold."""
    rng = np.random.default_rng(5)
    n = 5000
    x = np.concatenate([rng.normal(10, 2, 4000), rng.uniform(0, 20, 1000)])
    y = np.concatenate([rng.normal(5, 1, 4000), rng.uniform(0, 10, 1000)])
    vol = np.full(n, 0.002)
    u, v = rng.normal(size=n), rng.normal(size=n)
    kern = engine.Kernel("poly6", 2, 0.3)
    out = []
    for threads in (1, 2):
        engine.set_threads(threads)
        nb, l, h, omega, _ = _lengths(x, y, vol, kern, n)
        nb.adaptive_reach(l.copy())
        sums = [np.zeros(n) for _ in range(8)]
        engine.adaptive_pair_sums(nb, u, v, vol, l, omega, kern, sums[0], sums[1], n, velocity=sums[2:6],
                                  viscous=sums[6:8])
        out.append([l, h, omega] + sums)
    engine.set_threads(1)
    for a, b in zip(*out):
        assert np.abs(a).max() > 0
        np.testing.assert_array_equal(a, b)


def test_the_sums_refuse_cells_whose_reach_was_not_measured():
    """A binning without adaptive_reach (or after a new binning) is a caller's bug: refused."""
    x, y, vol, u, v = _set(2)
    n = len(x)
    kern = engine.Kernel("poly6", 2, 0.3)
    nb, l, h, omega, _ = _lengths(x, y, vol, kern, n)
    with pytest.raises(RuntimeError, match="adaptive_reach"):
        engine.adaptive_pair_sums(nb, u, v, vol, l, omega, kern, np.zeros(n), np.zeros(n), n)


def test_the_pairs_of_a_step_are_those_within_the_larger_support():
    """After a per-particle step, and after the re-sort by cell that ends it, Neighbours.pairs()
    (the diagnostics' and benchmarks' pair count) lists the pairs r < max(sup_i, sup_j) of the
    step's lengths, as a brute force."""
    from dasph.solver import Simulation
    from conftest import make_scene
    sc = make_scene(scene={"dims": 2, "t_end": 1.0},
                    topography={"seg_length": [40.0], "seg_slope": [10.0], "s_start": -20.0},
                    release={"s_min": -2.0, "s_max": 0.0, "y_min": -1.0, "y_max": 1.0, "depth": 0.5,
                             "n_particles": 300},
                    numerics={"B": 4.0, "smoothing": "particle", "threads": 1})
    sim = Simulation(sc)
    sim.reorder_every = 3  # the last step re-sorts the particles by cell: the pairs follow them
    for _ in range(3):
        sim.step()
    x, y = sim.all_particles("x"), sim.all_particles("y")
    sup = sim.kernel.support_factor * sim.all_particles("l")
    i, j = sim.nb.pairs()
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    within = d < np.maximum(sup[:, None], sup[None, :])
    within[sim.p.n_fluid:, :] = False  # pairs are listed for the targets
    assert len(i) == within.sum()
    assert np.all(within[i, j])
