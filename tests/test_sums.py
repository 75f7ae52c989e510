"""Kernel sums equal a brute-force NumPy evaluation on the same particles (round-off)."""
import math

import numpy as np
import pytest

from dasph import engine


def poly6(r, l, dims):
    q = np.minimum(r / l, 1.0)
    c = 35 / (32 * l) if dims == 1 else 4 / (math.pi * l**2)
    return np.where(r < l, c * (1 - q**2) ** 3, 0.0)


def spiky_dwdr(r, l, dims):
    q = np.minimum(r / l, 1.0)
    c = -6 / l**2 if dims == 1 else -30 / (math.pi * l**3)
    return np.where(r < l, c * (1 - q) ** 2, 0.0)


def visc_lap(r, l, dims):
    c = 12 / l**3 if dims == 1 else 40 / (math.pi * l**4)
    return np.where(r < l, c * (1 - r / l), 0.0)


def particles(rng, dims, n=500, layout="random", support=0.6):
    """Random positions; or on the pair sums' column and row edges (x on multiples of an
    eighth of their cells, y on the cell rows' edges), where the sweep's clipping of each
    row to columns must not lose a pair; or a lattice of spacing support / 3, whose pairs at
    r = support lie exactly on the kernels' edge."""
    if layout == "random":
        x = rng.uniform(0, 8, n)
        y = np.zeros(n) if dims == 1 else rng.uniform(0, 3, n)
    elif layout == "edges":
        cs = engine.cell_side(support, engine.SUMS_CELLS_PER_SUPPORT)
        nx, ny = int(8 / cs * engine.COLUMNS_PER_CELL), int(3 / cs)
        places = nx if dims == 1 else nx * (ny + 1)
        n = min(n, places)
        cells = rng.choice(places, n, replace=False)
        x = (cells % nx) * cs / engine.COLUMNS_PER_CELL
        y = np.zeros(n) if dims == 1 else (cells // nx) * cs
    else:
        d = support / 3
        if dims == 1:
            x, y = np.arange(n) * d, np.zeros(n)
        else:
            k = np.arange(n)
            x, y = (k % 25) * d, (k // 25) * d
    vol = rng.uniform(0.5, 1.5, n) * (0.02 if dims == 1 else 0.005)
    u, v = rng.normal(0, 1, n), (np.zeros(n) if dims == 1 else rng.normal(0, 1, n))
    return x, y, vol, u, v


@pytest.mark.parametrize("layout", ["random", "edges", "lattice"])
@pytest.mark.parametrize("dims", [1, 2])
def test_depth_gradient_strain_and_viscous_sums_match_brute_force(rng, dims, layout):
    l = 0.6
    x, y, vol, u, v = particles(rng, dims, layout=layout, support=l)
    n, nt = len(x), len(x) - 20
    kern = engine.Kernel("poly6", dims, l)
    nb = engine.Neighbours()
    nb.build(x, y, nt, kern.support)

    dx = x[:nt, None] - x[None, :]
    dy = y[:nt, None] - y[None, :]
    r = np.hypot(dx, dy)
    h_ref = (vol[None, :] * poly6(r, l, dims)).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(r > 0, spiky_dwdr(r, l, dims) / r, 0.0)
    gx_ref = (vol * f * dx).sum(1)
    gy_ref = (vol * f * dy).sum(1)

    h = np.zeros(n)
    engine.depth_sum(nb, vol, kern, h, nt=nt)
    np.testing.assert_allclose(h[:nt], h_ref, rtol=1e-12)
    gx, gy = np.zeros(nt), np.zeros(nt)
    engine.depth_gradient_sum(nb, vol, kern, gx, gy, nt)
    scale = np.abs(gx_ref).max()
    np.testing.assert_allclose(gx, gx_ref, rtol=1e-11, atol=1e-13 * scale)
    np.testing.assert_allclose(gy, gy_ref, rtol=1e-11, atol=1e-13 * scale)

    du = u[None, :] - u[:nt, None]
    dv = v[None, :] - v[:nt, None]
    hh = h[:nt]
    ref = [(vol * du * f * dx).sum(1) / hh, (vol * du * f * dy).sum(1) / hh,
           (vol * dv * f * dx).sum(1) / hh, (vol * dv * f * dy).sum(1) / hh]
    grad = tuple(np.zeros(nt) for _ in range(4))
    engine.velocity_gradient_sum(nb, u, v, vol, h, kern, grad, nt)
    for got, want in zip(grad, ref):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())

    nu = 0.3
    lap = visc_lap(r, l, dims)
    ax_ref = nu * (vol * du * lap).sum(1) / hh
    ay_ref = nu * (vol * dv * lap).sum(1) / hh
    ax, ay = np.full(nt, 1.5), np.zeros(nt)  # the viscous sum adds to what is there
    engine.viscous_sum(nb, u, v, vol, h, nu, kern, ax, ay, nt)
    np.testing.assert_allclose(ax - 1.5, ax_ref, rtol=1e-9, atol=1e-12 * np.abs(ax_ref).max())
    np.testing.assert_allclose(ay, ay_ref, rtol=1e-10, atol=1e-12 * max(np.abs(ay_ref).max(), 1))


def test_ghost_depth_is_the_weighted_mean_of_fluid_neighbours(rng):
    x, y, vol, u, v = particles(rng, 1, 300)
    nfluid = 250
    l = 0.5
    kern = engine.Kernel("poly6", 1, l)
    nb = engine.Neighbours()
    nb.build(x, y, len(x), l)
    h = rng.uniform(0.2, 2.0, len(x))
    hbar = np.zeros(len(x))
    engine.fluid_mean_depth(nb, nfluid, len(x), nfluid, h, kern, hbar)
    r = np.abs(x[nfluid:, None] - x[None, :nfluid])
    w = poly6(r, l, 1)
    ref = np.where(w.sum(1) > 0, (w * h[None, :nfluid]).sum(1) / np.maximum(w.sum(1), 1e-300), 0.0)
    np.testing.assert_allclose(hbar[nfluid:], ref, rtol=1e-12)


@pytest.mark.parametrize("dims", [1, 2])
def test_depth_at_points_equals_particle_depth_sum(rng, dims):
    x, y, vol, _, _ = particles(rng, dims, 300)
    kern = engine.Kernel("poly6", dims, 0.7)
    px = rng.uniform(-1, 9, 50)
    py = np.zeros(50) if dims == 1 else rng.uniform(-1, 4, 50)
    got = engine.depth_at_points(px, py, x, y, vol, kern)
    r = np.hypot(px[:, None] - x[None, :], py[:, None] - y[None, :])
    np.testing.assert_allclose(got, (vol * poly6(r, 0.7, dims)).sum(1), rtol=1e-12, atol=1e-15)




def test_pair_sums_are_the_same_on_one_and_two_threads(rng):
    """Each pair is evaluated once and scattered to both ends; the strips' two colours fix
    the order in which every particle receives its contributions, whatever the threads."""
    n, nt = 12000, 11000  # the last 1000 are no targets (like ghosts and periodic copies)
    x, y = rng.uniform(0, 30, n), rng.uniform(0, 12, n)
    u, v = rng.normal(0, 1, n), rng.normal(0, 1, n)
    vol = rng.uniform(0.5, 1.5, n) * 0.01
    kern = engine.Kernel("poly6", 2, 0.3)
    nb = engine.Neighbours()
    nb.build(x, y, nt, kern.support)
    out = []
    try:
        for threads in (1, 2):
            engine.set_threads(threads)
            h, gx, gy = np.zeros(nt), np.zeros(nt), np.zeros(nt)
            engine.depth_and_gradient_sum(nb, vol, kern, h, gx, gy, nt)
            grad = tuple(np.zeros(nt) for _ in range(4))
            engine.velocity_gradient_sum(nb, u, v, vol, h, kern, grad, nt)
            ax, ay = np.zeros(nt), np.zeros(nt)
            engine.viscous_sum(nb, u, v, vol, h, 0.1, kern, ax, ay, nt)
            out.append((h, gx, gy, *grad, ax, ay))
    finally:
        engine.set_threads(0)
    for a, b in zip(*out):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("rheology", ["voellmy", "viscous"])
def test_the_steps_one_sweep_feeds_the_terms_their_sums(rng, rheology):
    """The solver computes every pair sum in one sweep (engine.pair_sums) and the earth
    pressure and viscous terms finish them: their velocity gradient and viscous
    acceleration equal brute force on the particles of a real 2-D scene."""
    from dasph.config import build_scene
    from dasph.solver import Simulation
    material = ({"rheology": "voellmy", "phi_bed": [20.0], "earth_pressure": True, "phi_int": 30.0}
                if rheology == "voellmy" else {"rheology": "viscous", "mu": 5.0, "rho": 1000.0})
    sc = build_scene({"scene": {"dims": 2, "t_end": 1.0}, "material": material,
                      "topography": {"seg_length": [100.0], "seg_slope": [5.0], "s_start": -50.0},
                      "release": {"s_min": -2.0, "s_max": 0.0, "y_min": -1.0, "y_max": 1.0, "depth": 0.5,
                                  "n_particles": 900},
                      "numerics": {"B": 4.0, "smoothing": "global"}})  # the one sweep of the global length
    sim = Simulation(sc)
    p = sim.p
    nf = p.n_fluid
    p.u[:nf] = rng.normal(0, 1, nf)
    p.v[:nf] = rng.normal(0, 1, nf)
    sim.neighbours_and_depth()
    x, y, vol, u, v = p.x[:nf], p.y[:nf], p.vol[:nf], p.u[:nf], p.v[:nf]
    l = sim.kernel.hs
    dx, dy = x[:, None] - x[None, :], y[:, None] - y[None, :]
    r = np.hypot(dx, dy)
    h = (vol * poly6(r, l, 2)).sum(1)
    np.testing.assert_allclose(p.h[:nf], h, rtol=1e-12)
    du, dv = u[None, :] - u[:, None], v[None, :] - v[:, None]
    term = next(t for t in sim.terms if t.name in ("earth_pressure", "viscosity"))
    if rheology == "voellmy":
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(r > 0, spiky_dwdr(r, l, 2) / r, 0.0)
        ref = [(vol * du * f * dx).sum(1) / h, (vol * du * f * dy).sum(1) / h,
               (vol * dv * f * dx).sum(1) / h, (vol * dv * f * dy).sum(1) / h]
        term.prepare(sim)
        for got, want in zip(term.grad, ref):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-11 * np.abs(want).max())
    else:
        lap = visc_lap(r, l, 2)
        sim.ax[:] = 0.0
        sim.ay[:] = 0.0
        term.drive(sim, 1e-3)
        nu = 5.0 / 1000.0
        for got, want in ((sim.ax, nu * (vol * du * lap).sum(1) / h), (sim.ay, nu * (vol * dv * lap).sum(1) / h)):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-11 * np.abs(want).max())


def test_the_pair_sums_refuse_cells_without_columns(rng):
    """The cell sweeps clip their rows to the binning's columns: a binning of whole cells
    (the searches' kind, Neighbours.bin without columns) is refused, not read wrongly."""
    x, y, vol, *_ = particles(rng, 2)
    kern = engine.Kernel("poly6", 2, 0.6)
    nb = engine.Neighbours()
    nb.bin_for_sums(x, y, len(x), kern.support)
    h = np.zeros(len(x))
    engine.depth_sum(nb, vol, kern, h, nt=len(x))
    assert h.min() > 0
    nb.bin(x, y, kern.support, engine.SUMS_CELLS_PER_SUPPORT)  # the same cells, no columns
    with pytest.raises(RuntimeError, match="no columns"):
        engine.depth_sum(nb, vol, kern, h, nt=len(x))
