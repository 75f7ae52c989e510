"""Peak-field maps: the running maxima on the grid equal the brute-force maxima of the
kernel-interpolated fields over the states the flow passed through (in 2-D, in a
channelised 1-D phase, across periodic channel sides, without the ghosts); the GeoTIFF
files round-trip through rasterio with their transform, units and nodata; the sampling
rule and the designer's distances; bad &output keys are input errors."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
import rasterio

from dasph import engine
from dasph.config import InputError, build_scene, peak_fields_wanted as wanted
from dasph.peak_fields import NODATA, PeakFields, distance_below, peak_field_grids
from dasph.plots import peak_field_maps
from dasph.scene import Particles

ALPHA, RHO = 1.3, 1800.0
# a channel 0.4 m wide to its mouth at s = 1 m, then a basin 1.2 m wide and 1 m long
RAW = {
    "scene": {"dims": 2, "t_end": 1.0},
    "material": {"rheology": "frictionless", "rho": RHO},
    "topography": {"seg_length": [3.0], "seg_slope": [10.0], "s_start": -1.0, "channel_end": 1.0,
                   "channel_width": 0.4, "basin_width": 1.2, "basin_length": 1.0},
    "release": {"s_min": -0.5, "s_max": 0.0, "y_min": -0.2, "y_max": 0.2, "depth": 0.1, "spacing": 0.02},
    "boundaries": {"periodic_sides": True},
    "numerics": {"B": 4.0},
    "output": {"peak_spacing": 0.05, "peak_min_depth": 0.002},
    "monitor": {"alpha": ALPHA},
}


def scene(**changes):
    raw = {g: dict(v) for g, v in RAW.items()}
    for key, value in changes.items():
        group, k = key.split("__")
        raw.setdefault(group, {})[k] = value
    return build_scene(raw)


def poly6(r, l, dims):
    c = 35 / (32 * l) if dims == 1 else 4 / (math.pi * l ** 2)
    return np.where(r < l, c * (1 - np.minimum(r / l, 1.0) ** 2) ** 3, 0.0)


def brute_fields(px, py, x, y, vol, u, v, l, dims):
    """h, |U| and alpha rho h |U|^2 at points from the particles, by NumPy (wet: h > min depth)."""
    r = np.hypot(px[:, None] - x[None, :], py[:, None] - y[None, :])
    w = poly6(r, l, dims)
    h, qx, qy = w @ vol, w @ (vol * u), w @ (vol * v)
    wet = h > RAW["output"]["peak_min_depth"]
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.where(wet, np.hypot(qx, qy) / h, 0.0)
        load = np.where(wet, ALPHA * RHO * (qx ** 2 + qy ** 2) / h, 0.0)
    return h, speed, load


def random_state(rng, n, s_range, y_range):
    x = rng.uniform(*s_range, n)
    y = rng.uniform(*y_range, n)
    return x, y, rng.uniform(0.5, 1.5, n) * 2e-4, rng.normal(2.0, 1.0, n), rng.normal(0.0, 0.5, n)


def test_2d_maxima_equal_brute_force_maxima_over_the_states():
    rng = np.random.default_rng(3)
    sc = scene(boundaries__periodic_sides=False)
    pk = PeakFields(sc)
    g = pk.grid
    kern = engine.Kernel("poly6", 2, 0.12)
    S, Y = np.meshgrid(g.s, g.y)
    ref = [np.zeros(S.shape) for _ in range(3)]
    for k in range(4):  # the particles move through the mouth into the basin
        x, y, vol, u, v = random_state(rng, 300, (0.3 + 0.3 * k, 1.0 + 0.3 * k), (-0.18, 0.18))
        y = np.where(x > 1.0, y * (1 + 2 * k), y)  # spreading past the mouth
        pk.update(2, kern, x, y, vol, u, v)
        for a, b in zip(ref, brute_fields(S.ravel(), Y.ravel(), x, y, vol, u, v, kern.hs, 2)):
            np.maximum(a, np.where(g.bed, b.reshape(S.shape), 0.0), out=a)
    for got, want in zip(pk.maxima(), ref):
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)
    assert pk.maxima()[2].max() > 0 and (pk.maxima()[0][~g.bed] == 0).all()
    grids = pk.grids()
    reached = ref[0] > RAW["output"]["peak_min_depth"]
    assert reached.any() and (~reached).any()
    assert np.isnan(grids["peak_depth"][~reached]).all() and np.isfinite(grids["peak_line_load"][reached]).all()


def test_1d_phase_fills_the_channel_width_and_the_handover_continues_the_grid():
    rng = np.random.default_rng(4)
    pk = PeakFields(scene())
    g = pk.grid
    k1 = engine.Kernel("poly6", 1, 0.1)
    x = np.sort(rng.uniform(-0.4, 0.8, 60))
    vol, u = rng.uniform(0.5, 1.5, 60) * 2e-3, rng.uniform(1, 3, 60)
    pk.update(1, k1, x, np.zeros(60), vol, u, np.zeros(60))
    h1, sp1, q1 = brute_fields(g.s, np.zeros(g.ns), x, np.zeros(60), vol, u, np.zeros(60), k1.hs, 1)
    rows = np.abs(g.y) < 0.2
    assert rows.sum() == 8  # 0.4 m / 0.05 m
    for got, want in zip(pk.maxima(), (h1, sp1, q1)):
        np.testing.assert_allclose(got[rows], np.broadcast_to(want, (rows.sum(), g.ns)), rtol=1e-10, atol=1e-13)
        assert (got[~rows] == 0).all()  # nothing outside the channel width
    # the quasi-3-D phase after the hand-over adds to the same grid
    k2 = engine.Kernel("poly6", 2, 0.12)
    x2, y2, v2, u2, w2 = random_state(rng, 200, (0.6, 1.4), (-0.19, 0.19))
    before = pk.maxima()[0]
    pk.update(2, k2, x2, y2, v2, u2, w2)
    S, Y = np.meshgrid(g.s, g.y)
    h2 = brute_fields(S.ravel(), Y.ravel(), x2, y2, v2, u2, w2, k2.hs, 2)[0].reshape(S.shape)
    np.testing.assert_allclose(pk.maxima()[0], np.maximum(before, np.where(g.bed, h2, 0.0)), rtol=1e-10, atol=1e-13)


def test_periodic_copies_count_and_ghosts_do_not():
    """A sample of a simulation state: fluid near one periodic side shows at the other (its
    copies shifted by the width, in the channel only); a ghost wall adds nothing."""
    sc = scene()
    pk = PeakFields(sc)
    g = pk.grid
    l = 0.1
    # fluid near y = +0.2 (the upper side) in the channel, and a ghost wall block upstream
    xf, yf = np.array([0.0, 0.02, 0.5]), np.array([0.19, 0.17, 0.18])
    xg, yg = np.array([-0.3, -0.3]), np.array([0.0, 0.1])
    n_f = len(xf)
    p = Particles(x=np.r_[xf, xg], y=np.r_[yf, yg], vol=np.full(5, 1e-3), n_fluid=n_f,
                  wall=np.array([0, 0, 0, 1, 1], np.int8))
    p.u[:] = [1.0, 2.0, 3.0, 0.0, 0.0]
    sim = SimpleNamespace(p=p, dims=2, kernel=engine.Kernel("poly6", 2, l))
    pk.sample(sim)
    S, Y = np.meshgrid(g.s, g.y)
    w = 0.4
    xs, ys = np.r_[xf, xf], np.r_[yf, yf - w]  # every fluid particle is within l of the upper side
    h = brute_fields(S.ravel(), Y.ravel(), xs, ys, np.full(6, 1e-3), np.r_[p.u[:n_f], p.u[:n_f]],
                     np.zeros(6), l, 2)[0].reshape(S.shape)
    np.testing.assert_allclose(pk.h_max, np.where(g.bed, h, 0.0), rtol=1e-10, atol=1e-13)
    lower = (np.abs(S - 0.0) < 0.05) & (np.abs(Y + 0.175) < 0.03)
    assert pk.h_max[lower].min() > 0  # the copy's depth beside the lower side
    ghost_cells = np.hypot(S + 0.3, Y - 0.05) < 0.05
    assert (pk.h_max[ghost_cells] == 0).all()


def fake_sim(x, y, u, hs, dims=2, t=0.0):
    """A simulation's state as PeakFields reads it: fluid particles, dims, kernel, time."""
    n = len(x)
    p = Particles(x=np.asarray(x, float), y=np.asarray(y, float), vol=np.full(n, 1e-3), n_fluid=n,
                  wall=np.zeros(n, np.int8))
    p.u[:] = u
    return SimpleNamespace(p=p, dims=dims, kernel=engine.Kernel("poly6", dims, hs), t=t)


@pytest.mark.parametrize("dims", [1, 2])
def test_cells_are_evaluated_again_once_a_particle_near_them_moved_a_quarter_cell(dims):
    """Two particles far apart; one moves 0.004 m a step (a quarter of the 0.05 m cells is
    0.0125 m), the other rests: the cells near the mover are evaluated every fourth step,
    the resting one's only at the first, and the maxima equal those of evaluating every
    cell at the steps where the mover's cells were evaluated."""
    sc = scene(boundaries__periodic_sides=False)
    pk, every = PeakFields(sc), PeakFields(sc)
    hs = 0.1
    S, _ = np.meshgrid(pk.grid.s, pk.grid.y)
    evaluated = []
    for k in range(13):
        sim = fake_sim([0.2 + 0.004 * k, 1.5], [0.0, 0.3 if dims == 2 else 0.0], [4.0, 0.0], hs, dims, t=0.001 * k)
        before = pk.maxima()[0]
        if pk.step(sim):
            evaluated.append(k)
            changed = pk.maxima()[0] != before
            # after the first, only cells within a few blocks of the mover change
            assert k == 0 or (np.abs(S[changed] - sim.p.x[0]) < 2 * (hs + 0.0125) + 0.1).all()
        if k in (0, 4, 8, 12):
            every.sample(sim)
    assert evaluated == [0, 4, 8, 12]  # 0.016 m >= 0.0125 m after four steps
    for a, b in zip(pk.maxima(), every.maxima()):
        np.testing.assert_array_equal(a, b)
    # the resting particle's cells were evaluated once: its depth is there
    y_rest = 0.3 if dims == 2 else 0.0
    assert pk.maxima()[0][np.abs(pk.grid.y - y_rest).argmin(), np.abs(pk.grid.s - 1.5).argmin()] > 0


def test_a_smoothing_length_below_the_cell_side_sets_the_distance():
    pk = PeakFields(scene(boundaries__periodic_sides=False))
    evaluated = [k for k in range(9) if pk.step(fake_sim([0.2 + 0.004 * k], [0.0], [4.0], 0.03, t=0.001 * k))]
    assert evaluated == [0, 2, 4, 6, 8]  # a quarter of l = 0.03 m is 0.0075 m: every second step


def test_geotiff_round_trip_transform_units_nodata(tmp_path):
    rng = np.random.default_rng(5)
    sc = scene()
    pk = PeakFields(sc)
    g = pk.grid
    x, y, vol, u, v = random_state(rng, 200, (0.4, 1.3), (-0.19, 0.19))
    pk.update(2, engine.Kernel("poly6", 2, 0.12), x, y, vol, u, v)
    paths = pk.write(tmp_path)
    assert [p.name for p in paths] == ["peak_depth.tif", "peak_speed.tif", "peak_line_load.tif"]
    reached = pk.maxima()[0] > RAW["output"]["peak_min_depth"]
    for path, a, unit in zip(paths, pk.maxima(), ("m", "m/s", "N/m")):
        with rasterio.open(path) as src:
            assert src.count == 1 and src.dtypes[0] == "float32" and src.crs is None
            assert src.nodata == NODATA
            t = src.transform
            assert (t.a, t.e, t.c, t.f) == pytest.approx((0.05, -0.05, -1.0, 0.6))
            assert (src.width, src.height) == (g.ns, g.ny) == (60, 24)
            assert src.units[0] == unit and src.tags(1)["units"] == unit
            assert "bed coordinates" in src.tags()["coordinates"] and unit in src.descriptions[0]
            band = src.read(1)[::-1]  # rows are stored from the largest y down
            # the cell whose centre is (s, y) lies at row, col of the inverse transform
            assert rasterio.transform.rowcol(t, g.s[7], g.y[3]) == (g.ny - 1 - 3, 7)
        np.testing.assert_array_equal(band[~reached], NODATA)
        np.testing.assert_allclose(band[reached], a[reached].astype(np.float32), rtol=0)
    back = peak_field_grids(tmp_path)
    np.testing.assert_allclose(back["s"], g.s, atol=1e-12)
    np.testing.assert_allclose(back["y"], g.y, atol=1e-12)
    np.testing.assert_allclose(back["peak_line_load"], pk.grids()["peak_line_load"].astype(np.float32),
                               rtol=1e-7)
    assert back["units"] == {"peak_depth": "m", "peak_speed": "m/s", "peak_line_load": "N/m"}
    pk.write(tmp_path / "again")
    assert (tmp_path / "again" / "peak_depth.tif").read_bytes() == paths[0].read_bytes()  # deterministic


def test_distance_past_the_mouth_below_a_load_level():
    d = np.arange(6) * 1.0
    profile = np.array([30.0, 12.0, 15.0, 4.0, 6.0, 0.5])
    assert distance_below(d, profile, 20.0) == 1.0
    assert distance_below(d, profile, 10.0) == 3.0  # 15 at 2 m: below 10 only from 3 m on
    assert distance_below(d, profile, 5.0) == 5.0
    assert distance_below(d, profile, 100.0) == 0.0
    assert distance_below(d, profile, 0.1) is None


def test_which_scenes_compute_them():
    assert wanted(scene())                                   # quasi-3-D with a mouth
    assert not wanted(scene(output__peak_fields=False))
    assert not wanted(scene(scene__dims=1, boundaries__periodic_sides=False))
    assert wanted(scene(scene__dims=1, boundaries__periodic_sides=False, output__peak_fields=True))


@pytest.mark.parametrize("key, value, message", [
    ("output__peak_fields", "yes", "&output peak_fields: expected a logical"),
    ("output__peak_spacing", 0.0, "&output peak_spacing: must be > 0"),
    ("output__peak_spacing", 1e-4, "&output peak_spacing: 0.0001 m makes"),
    ("output__peak_min_depth", -0.01, "&output peak_min_depth: must be > 0"),
    ("output__peak_load_levels", [1000.0, -5.0], "&output peak_load_levels: must be > 0"),
    ("output__peak_load_levels", "high", "&output peak_load_levels: expected one or more numbers"),
])
def test_bad_peak_field_keys(key, value, message):
    with pytest.raises(InputError) as exc:
        scene(**{key: value})
    assert message in str(exc.value), str(exc.value)


def test_peak_fields_need_a_channel_mouth():
    with pytest.raises(InputError) as exc:
        scene(topography__channel_end=1e30, boundaries__periodic_sides=False, output__peak_fields=True)
    assert "&output peak_fields: needs a channel mouth" in str(exc.value)


def test_maps_are_drawn_from_the_files(tmp_path):
    rng = np.random.default_rng(6)
    sc = scene(monitor__barrier_lines=[0.2, 0.5])
    pk = PeakFields(sc)
    x, y, vol, u, v = random_state(rng, 300, (0.4, 1.5), (-0.19, 0.19))
    y = np.where(x > 1.0, 2 * y, y)
    pk.update(2, engine.Kernel("poly6", 2, 0.12), x, y, vol, u, v)
    pk.write(tmp_path)
    paths = peak_field_maps(sc, tmp_path)
    assert [p.name for p in paths] == ["peak_depth.png", "peak_speed.png", "peak_line_load.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


@pytest.mark.parametrize("until, copied", [(None, False), (2.0, True)])
def test_copies_past_the_mouth_only_where_the_sides_stay_periodic(until, copied):
    """A particle past the mouth beside the upper side: its copy shows beside the lower side
    only where the confinement continues (&boundaries periodic_until, the confined free field)."""
    changes = {} if until is None else {"boundaries__periodic_until": until}
    pk = PeakFields(scene(**changes))
    pk.sample(fake_sim([1.5], [0.19], [1.0], 0.1))
    g = pk.grid
    below = pk.maxima()[0][np.abs(g.y + 0.175).argmin(), np.abs(g.s - 1.5).argmin()]
    assert (below > 0) == copied


def test_per_particle_smoothing_lengths_weight_each_particle_with_its_own_kernel():
    """&numerics smoothing = 'particle': the maps are the kernel sums with each particle's own
    length, as the solver's point sums are (brute force per particle)."""
    rng = np.random.default_rng(8)
    pk = PeakFields(scene(boundaries__periodic_sides=False))
    g = pk.grid
    x, y, vol, u, v = random_state(rng, 150, (0.4, 1.4), (-0.18, 0.18))
    lengths = rng.uniform(0.06, 0.15, 150)
    pk.update(2, engine.Kernel("poly6", 2, 0.15, lengths), x, y, vol, u, v)
    S, Y = np.meshgrid(g.s, g.y)
    r = np.hypot(S.ravel()[:, None] - x[None, :], Y.ravel()[:, None] - y[None, :])
    w = np.where(r < lengths, 4 / (math.pi * lengths ** 2) * (1 - np.minimum(r / lengths, 1) ** 2) ** 3, 0.0)
    h, qx = w @ vol, w @ (vol * u)
    np.testing.assert_allclose(pk.maxima()[0], np.where(g.bed, h.reshape(S.shape), 0.0), rtol=1e-10, atol=1e-13)
    wet = (h > RAW["output"]["peak_min_depth"]).reshape(S.shape) & g.bed
    assert wet.any()
    speed = np.hypot(qx, w @ (vol * v)).reshape(S.shape)[wet] / h.reshape(S.shape)[wet]
    np.testing.assert_allclose(pk.maxima()[1][wet], speed, rtol=1e-10)
    # with an active subset (a run's sampling once part of the flow rests): the cells near it,
    # summed over the particles near those, each with its own length (they were all lengths)
    part = PeakFields(scene(boundaries__periodic_sides=False))
    part.update(2, engine.Kernel("poly6", 2, 0.15, lengths), x, y, vol, u, v, active=x > 1.1, reach=0.2)
    got = part.maxima()[0]
    assert 0 < (got > 0).sum() < (pk.maxima()[0] > 0).sum()
    np.testing.assert_allclose(got[got > 0], pk.maxima()[0][got > 0], rtol=1e-10)
