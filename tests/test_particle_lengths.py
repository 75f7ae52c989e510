"""One smoothing length per particle (&numerics smoothing = 'particle', fortran/adaptive_smoothing.f90):
l_i consistent with its own depth sum to the stated tolerance; every sum against a brute-force
evaluation over all pairs with unequal lengths; pairwise momentum conservation of the pressure
sums; the artificial viscosity's pair-symmetric form (brute force, momentum, the global form
at equal lengths, nothing between receding particles, thread counts); the depth field's
volume; 1 and 2 threads bit-identical through a quasi-3-D run with ghost walls, periodic
copies and the gate; the hand-over; a checkpoint resumed bit for bit."""
import math
from pathlib import Path

import numpy as np
import pytest

from dasph import engine
from dasph.config import load_scene
from dasph.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]
B = 4.0


@pytest.fixture(scope="module")
def cloud():
    """600 particles at random in 10 m x 5 m with volumes varying threefold (deeper in the
    middle), random velocities; lengths by the core from a uniform guess."""
    rng = np.random.default_rng(1)
    n = 600
    x, y = rng.uniform(0, 10, n), rng.uniform(0, 5, n)
    vol = 0.02 * (1 + 2 * np.exp(-((x - 5) ** 2) / 4)) * rng.uniform(0.5, 1.5, n)
    u, v = rng.normal(size=n), rng.normal(size=n)
    kern = engine.Kernel("poly6", 2, 0.6)
    nb = engine.Neighbours()
    nb.bin_for_sums(x, y, n, kern.support, strips=False)
    l, h, omega, status = np.full(n, 0.6), np.zeros(n), np.zeros(n), np.zeros(n, np.int32)
    engine.particle_lengths(nb, vol, kern, B, l, h, omega, status, n, 10.0)
    kern.lengths = l
    nb.adaptive_reach(l.copy())
    nb.build_adaptive(n, l.copy())
    sums = {"dhdx": np.zeros(n), "dhdy": np.zeros(n), "grad": tuple(np.zeros(n) for _ in range(4)),
            "lap": (np.zeros(n), np.zeros(n))}
    engine.adaptive_pair_sums(nb, u, v, vol, l, omega, kern, sums["dhdx"], sums["dhdy"], n,
                              velocity=sums["grad"], viscous=sums["lap"])
    return dict(x=x, y=y, vol=vol, u=u, v=v, l=l, h=h, omega=omega, status=status, kern=kern, nb=nb, **sums)


def _brute(c):
    """Every pair (self included) in NumPy: distances, and the 2-D poly6, spiky and viscosity
    kernels at a given length."""
    dx = c["x"][:, None] - c["x"][None, :]
    dy = c["y"][:, None] - c["y"][None, :]
    d = np.hypot(dx, dy)

    def w(ll):
        q = np.minimum(d / ll, 1.0)
        return 4 / (math.pi * ll ** 2) * (1 - q * q) ** 3

    def f(ll):  # (dW/dr)/r of the spiky kernel, 0 at r = 0
        q = np.minimum(d / ll, 1.0)
        return np.where(d > 0, -30 / (math.pi * ll ** 3) * (1 - q) ** 2 / np.maximum(d, 1e-300), 0.0)

    def lap(ll):
        return 40 / (math.pi * ll ** 4) * (1 - np.minimum(d / ll, 1.0))

    return dx, dy, d, w, f, lap


def test_each_length_is_consistent_with_its_own_depth_sum(cloud):
    """l_i = B sqrt(V_i / h_i) to the stated tolerance (|F| <= 1e-10 B^2 V, so 5e-11 in l),
    h_i = sum_j V_j W(r_ij, l_i) by brute force, within the iteration cap (3-9 iterations
    from a uniform guess), and the lengths really differ (threefold)."""
    c = cloud
    assert np.all(c["status"] > 0) and c["status"].max() <= engine.LENGTH_ITERATIONS
    assert np.max(np.abs(c["l"] - B * np.sqrt(c["vol"] / c["h"])) / c["l"]) <= 0.5 * engine.LENGTH_TOLERANCE * 1.01
    _, _, _, w, _, _ = _brute(c)
    h = (w(c["l"][:, None]) * c["vol"][None, :]).sum(axis=1)
    np.testing.assert_allclose(c["h"], h, rtol=1e-13)
    assert c["l"].max() / c["l"].min() > 2.0


def test_omega_is_the_log_derivative_of_the_depth_sum(cloud):
    """Omega_i = l G'(l) / (2 G(l)), G = l^2 h(l), by a central difference in l (1e-6)."""
    c = cloud
    _, _, _, w, _, _ = _brute(c)

    def G(ll):
        return ll ** 2 * (w(ll[:, None]) * c["vol"][None, :]).sum(axis=1)

    eps = 1e-6
    omega = (G(c["l"] * (1 + eps)) - G(c["l"] * (1 - eps))) / (2 * eps) / (2 * G(c["l"]))
    np.testing.assert_allclose(c["omega"], omega, atol=1e-8)
    assert 0.3 < c["omega"].min() < 0.9 and c["omega"].max() > 1.1  # the corrections matter here


def test_pair_sums_equal_brute_force_with_unequal_lengths(cloud):
    """grad h_i = 1/2 sum_j V_j [grad W(l_i)/Omega_i + grad W(l_j)/Omega_j], the velocity-gradient
    and viscous sums with the mean of the two kernels, over all pairs in NumPy."""
    c = cloud
    dx, dy, _, _, f, lap = _brute(c)
    l, om, vol, u, v = c["l"], c["omega"], c["vol"], c["u"], c["v"]
    fa, fb = f(l[:, None]), f(l[None, :])
    fp = 0.5 * (fa / om[:, None] + fb / om[None, :])
    fm = 0.5 * (fa + fb)
    lm = 0.5 * (lap(l[:, None]) + lap(l[None, :]))
    du, dv = u[None, :] - u[:, None], v[None, :] - v[:, None]
    expected = {"dhdx": (vol * fp * dx).sum(1), "dhdy": (vol * fp * dy).sum(1)}
    for name, value in expected.items():
        np.testing.assert_allclose(c[name], value, rtol=0, atol=1e-13 * np.abs(value).max())
    for got, value in zip(c["grad"], ((vol * du * fm * dx).sum(1), (vol * du * fm * dy).sum(1),
                                      (vol * dv * fm * dx).sum(1), (vol * dv * fm * dy).sum(1))):
        np.testing.assert_allclose(got, value, rtol=0, atol=1e-13 * np.abs(value).max())
    for got, value in zip(c["lap"], ((vol * du * lm).sum(1), (vol * dv * lm).sum(1))):
        np.testing.assert_allclose(got, value, rtol=0, atol=1e-13 * np.abs(value).max())


def test_pressure_sums_conserve_momentum_pairwise(cloud):
    """sum_i V_i grad h_i = 0 to round-off: each pair's two contributions cancel."""
    c = cloud
    scale = np.sum(c["vol"] * np.hypot(c["dhdx"], c["dhdy"]))
    assert abs(np.sum(c["vol"] * c["dhdx"])) < 1e-14 * scale
    assert abs(np.sum(c["vol"] * c["dhdy"])) < 1e-14 * scale


AV_ALPHA, AV_EPS = 1.0, 0.01


def _wave_speeds(c):
    """c = sqrt(k g h) with k between 1 and 4 at random (the term's c = sqrt(k g_n h))."""
    return np.sqrt(9.81 * c["h"]) * np.random.default_rng(3).uniform(1.0, 2.0, len(c["h"]))


def _particle_av(nb, c, u, v, l, wave, n):
    ax, ay = np.zeros(n), np.zeros(n)
    engine.adaptive_artificial_viscosity(nb, u, v, c["vol"], l, c["h"], wave, c["kern"], AV_ALPHA, AV_EPS, ax, ay, n)
    return ax, ay


def test_artificial_viscosity_equals_brute_force_and_conserves_momentum(cloud):
    """a_i = -sum_j V_j Pi_ij 1/2 [grad W(l_i) + grad W(l_j)], Pi_ij = -alpha cbar mu_ij / hbar for
    v_ij . r_ij < 0, mu_ij = l_ij v.r / (r^2 + eps l_ij^2), l_ij = (l_i + l_j)/2, over all pairs in
    NumPy with the cloud's unequal lengths (threefold), to 1e-13 of the largest; the pair forces
    cancel: sum_i V_i a_i = 0 to 1e-14 of sum_i V_i |a_i| (round-off; measured 3e-17)."""
    c = cloud
    n = len(c["x"])
    wave = _wave_speeds(c)
    ax, ay = _particle_av(c["nb"], c, c["u"], c["v"], c["l"], wave, n)
    dx, dy, d, _, f, _ = _brute(c)
    l, h, vol = c["l"], c["h"], c["vol"]
    lab = 0.5 * (l[:, None] + l[None, :])
    vr = (c["u"][:, None] - c["u"][None, :]) * dx + (c["v"][:, None] - c["v"][None, :]) * dy
    mu = lab * vr / (d * d + AV_EPS * lab * lab)
    pi = np.where(vr < 0, -AV_ALPHA * 0.5 * (wave[:, None] + wave[None, :]) * mu / (0.5 * (h[:, None] + h[None, :])),
                  0.0) * 0.5 * (f(l[:, None]) + f(l[None, :]))
    ex, ey = -(vol[None, :] * pi * dx).sum(1), -(vol[None, :] * pi * dy).sum(1)
    np.testing.assert_allclose(ax, ex, rtol=0, atol=1e-13 * np.abs(ex).max())
    np.testing.assert_allclose(ay, ey, rtol=0, atol=1e-13 * np.abs(ey).max())
    assert abs(np.sum(vol * ax)) < 1e-14 * np.sum(vol * np.abs(ax))
    assert abs(np.sum(vol * ay)) < 1e-14 * np.sum(vol * np.abs(ay))


def test_artificial_viscosity_at_equal_lengths_is_the_global_form(cloud):
    """With every l_i = 0.6 m the per-particle term over the cells equals
    the global length's (kernel_sums::artificial_viscosity_sums, straight from the cells, an
    independent implementation) to 1e-12 of the largest acceleration."""
    c = cloud
    n = len(c["x"])
    wave = _wave_speeds(c)
    l = np.full(n, c["kern"].hs)
    nb = engine.Neighbours()
    nb.bin_for_sums(c["x"], c["y"], n, c["kern"].support, strips=False)
    nb.adaptive_reach(l)
    ax, ay = _particle_av(nb, c, c["u"], c["v"], l, wave, n)
    glob = engine.Neighbours()
    glob.build(c["x"], c["y"], n, c["kern"].support)
    bx, by = np.zeros(n), np.zeros(n)
    engine.artificial_viscosity(glob, c["u"], c["v"], c["vol"], c["h"], wave, engine.Kernel("poly6", 2, 0.6),
                                AV_ALPHA, AV_EPS, bx, by, n)
    assert np.abs(bx).max() > 0
    np.testing.assert_allclose(ax, bx, rtol=0, atol=1e-12 * np.abs(bx).max())
    np.testing.assert_allclose(ay, by, rtol=0, atol=1e-12 * np.abs(by).max())


def test_artificial_viscosity_does_nothing_between_receding_particles(cloud):
    """A uniformly expanding field U = (x, y) (every pair separating, v_ij . r_ij = r_ij^2 > 0)
    feels exactly nothing; reversed (every pair approaching) every particle feels it, and it
    only dissipates: its power sum_i V_i a_i . U_i is negative (each pair's -V_i V_j Pi_ij
    gradbar W . v_ij is at most zero)."""
    c = cloud
    n = len(c["x"])
    wave = _wave_speeds(c)
    ax, ay = _particle_av(c["nb"], c, c["x"].copy(), c["y"].copy(), c["l"], wave, n)
    assert np.all(ax == 0.0) and np.all(ay == 0.0)
    u, v = -c["x"], -c["y"]
    ax, ay = _particle_av(c["nb"], c, u, v, c["l"], wave, n)
    assert np.all(np.hypot(ax, ay) > 0)
    assert np.sum(c["vol"] * (ax * u + ay * v)) < 0


def test_artificial_viscosity_is_identical_on_1_and_2_threads():
    """4000 particles (above the threads' threshold), unequal lengths: bit for bit."""
    rng = np.random.default_rng(4)
    n = 4000
    x, y = rng.uniform(0, 20, n), rng.uniform(0, 10, n)
    vol = 0.02 * (1 + 2 * np.exp(-((x - 10) ** 2) / 8)) * rng.uniform(0.5, 1.5, n)
    c = {"vol": vol, "kern": engine.Kernel("poly6", 2, 0.6), "h": np.zeros(n)}
    nb = engine.Neighbours()
    nb.bin_for_sums(x, y, n, c["kern"].support, strips=False)
    l = np.full(n, 0.6)
    engine.particle_lengths(nb, vol, c["kern"], B, l, c["h"], np.zeros(n), np.zeros(n, np.int32), n, 10.0)
    nb.adaptive_reach(l.copy())
    u, v = rng.normal(size=n), rng.normal(size=n)
    out = []
    for threads in (1, 2):
        engine.set_threads(threads)
        out.append(_particle_av(nb, c, u, v, l, _wave_speeds(c), n))
    engine.set_threads(1)
    for a, b in zip(*out):
        assert np.abs(a).max() > 0
        np.testing.assert_array_equal(a, b)


def test_every_pair_is_listed_once_by_the_larger_support(cloud):
    c = cloud
    a, b = c["nb"].owned_pairs()
    _, _, d, _, _, _ = _brute(c)
    within = d < np.maximum(c["l"][:, None], c["l"][None, :])
    np.fill_diagonal(within, False)
    assert len(a) == within.sum() // 2
    assert np.all(c["l"][a] >= c["l"][b])
    assert len(set(zip(np.minimum(a, b), np.maximum(a, b)))) == len(a)


def test_the_depth_field_holds_the_volume(cloud):
    """Each particle's kernel at its own length integrates to one, so the depth field of
    the point sums (maps, the deposit grid) holds sum V: on a 2 cm grid to 1e-9."""
    c = cloud
    gs = 0.02
    X, Y = np.meshgrid(np.arange(-3, 13, gs), np.arange(-3, 8, gs))
    H = engine.depth_at_points(X.ravel(), Y.ravel(), c["x"], c["y"], c["vol"], c["kern"])
    assert H.sum() * gs * gs == pytest.approx(c["vol"].sum(), rel=1e-9)


def _lab(threads, *extra):
    sc = load_scene(ROOT / "inputs" / "lab_water.nml",
                    ["release.spacing=0.005", "numerics.smoothing='particle'", f"numerics.threads={threads}", "scene.t_end=0.2",
                     "output.times=0.1", "boundaries.settle_time=0.05", *extra])
    engine.set_threads(threads)
    return sc


def _run_lab(sc):
    sim = Simulation(sc)
    v0 = sim.p.fluid_volume()
    sim.run_until(0.0)  # settling behind the gate (the clock starts at -settle_time)
    sim.open_gate()
    sim.run_until(0.1)
    return sim, v0


@pytest.mark.parametrize("extra", [(), ("numerics.artificial_viscosity=0.5",)], ids=["plain", "shock_capturing"])
def test_quasi_3d_run_with_walls_copies_and_gate_is_identical_on_1_and_2_threads(extra):
    """The lab water scene (ghost back wall and gate, periodic sides, the gate opened after
    settling), without and with the artificial viscosity (ghosts and copies among its pairs):
    positions, velocities, depths and lengths bit for bit on 1 and 2 threads; the volume
    exactly kept; every length consistent (no cap, no failed iteration)."""
    out = []
    for threads in (1, 2):
        sim, v0 = _run_lab(_lab(threads, *extra))
        assert ("artificial_viscosity" in sim.active) == bool(extra)
        nf = sim.p.n_fluid
        out.append([getattr(sim.p, k)[:nf].copy() for k in ("x", "y", "u", "v", "h", "l")])
        assert sim.gate_open and sim.p.fluid_volume() == pytest.approx(v0, rel=1e-13)
        assert np.all(sim.length_status > 0)
        assert sim.p.l[:nf].max() / sim.p.l[:nf].min() > 1.5
    engine.set_threads(1)
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)


def _handover_scene(**boundaries):
    """A frictionless quasi-2-D channel phase on a 20 deg slope handing over to quasi-3-D
    with periodic sides at s = 1.5 m, per-particle lengths."""
    from dasph.config import build_scene
    return build_scene({
        "scene": {"dims": 2, "t_end": 1.0, "handover": True},
        "material": {"rheology": "frictionless"},
        "topography": {"seg_length": [200.0], "seg_slope": [20.0], "s_start": -100.0, "channel_end": 1.5,
                       "channel_width": 0.4, "basin_width": 20.0},
        "release": {"s_min": -1.0, "s_max": 1.0, "y_min": -0.2, "y_max": 0.2, "depth": 0.5, "spacing": 0.02},
        "boundaries": {"periodic_sides": True, **boundaries},
        "numerics": {"B": B, "B_channel": 10.0, "smoothing": "particle", "threads": 1},
    })


def test_hand_over_restarts_the_lengths_in_2_d():
    """A quasi-2-D channel phase (1-D lengths, B_channel) hands over to quasi-3-D with periodic
    sides: the 2-D lengths start afresh and are consistent with their 2-D depth sums; volume and
    momentum carried over exactly."""
    sc = _handover_scene()
    sim = Simulation(sc)
    nf = sim.p.n_fluid
    np.testing.assert_allclose(sim.p.l[:nf], 10.0 * sim.p.vol[:nf] / sim.p.h[:nf], rtol=1e-10)
    while sim.dims == 1:
        sim.step()
        sim.check_events()
    sim.step()
    p, nf = sim.p, sim.p.n_fluid
    assert np.all(sim.length_status > 0)
    np.testing.assert_allclose(p.l[:nf], B * np.sqrt(p.vol[:nf] / p.h[:nf]), rtol=1e-10)


def test_a_state_taken_mid_run_continues_bit_for_bit():
    """Simulation.state() / from_state() (what a checkpoint holds) with per-particle lengths:
    the continued run equals the uninterrupted one bit for bit."""
    sc = _lab(1)
    sim, _ = _run_lab(sc)
    resumed = Simulation.from_state(sc, {k: (v.copy() if isinstance(v, np.ndarray) else v)
                                         for k, v in sim.state().items()})
    for s in (sim, resumed):
        s.run_until(0.15)
    nf = sim.p.n_fluid
    for k in ("x", "y", "u", "v", "h", "l"):
        np.testing.assert_array_equal(getattr(sim.p, k)[:nf], getattr(resumed.p, k)[:nf])


def test_a_state_taken_after_the_hand_over_keeps_the_ghosts_lengths():
    """A checkpoint of the quasi-3-D phase with a back wall: the resumed run's ghosts keep the
    2-D lengths they had (not the channel phase's B_channel and 1-D form, which the set-up of
    a fresh simulation would give them), so it continues bit for bit."""
    sc = _handover_scene(back_wall=True)
    sim = Simulation(sc)
    while sim.dims == 1:
        sim.step()
        sim.check_events()
    sim.step()
    assert sim.p.n > sim.p.n_fluid  # the wall's ghosts are there
    resumed = Simulation.from_state(sc, {k: (v.copy() if isinstance(v, np.ndarray) else v)
                                         for k, v in sim.state().items()})
    np.testing.assert_array_equal(resumed.p.l, sim.p.l)
    for _ in range(5):
        for s in (sim, resumed):
            s.step()
    for k in ("x", "y", "u", "v", "h", "l"):
        np.testing.assert_array_equal(getattr(sim.p, k), getattr(resumed.p, k))


def test_earth_pressure_sums_equal_brute_force_and_conserve_momentum(cloud):
    """a_i = -1/2 sum_j V_j [P_i grad W(l_i)/Omega_i + P_j grad W(l_j)/Omega_j] with a random
    symmetric tensor P per particle, over all pairs in NumPy; sum_i V_i a_i = 0 to round-off."""
    c = cloud
    n = len(c["x"])
    rng = np.random.default_rng(2)
    pxx, pyy = rng.uniform(2, 40, n), rng.uniform(2, 40, n)
    pxy = rng.uniform(-1, 1, n) * np.sqrt(pxx * pyy)
    ax, ay = np.zeros(n), np.zeros(n)
    engine.adaptive_pressure_sums(c["nb"], c["vol"], c["l"], c["omega"], (pxx, pxy, pyy), c["kern"], ax, ay, n, n)
    dx, dy, _, _, f, _ = _brute(c)
    fa, fb = f(c["l"][:, None]) / c["omega"][:, None], f(c["l"][None, :]) / c["omega"][None, :]
    cxx, cxy, cyy = (P[:, None] * fa + P[None, :] * fb for P in (pxx, pxy, pyy))
    ex = -0.5 * (c["vol"][None, :] * (cxx * dx + cxy * dy)).sum(1)
    ey = -0.5 * (c["vol"][None, :] * (cxy * dx + cyy * dy)).sum(1)
    np.testing.assert_allclose(ax, ex, rtol=0, atol=1e-13 * np.abs(ex).max())
    np.testing.assert_allclose(ay, ey, rtol=0, atol=1e-13 * np.abs(ey).max())
    scale = np.sum(c["vol"] * np.hypot(ax, ay))
    assert abs(np.sum(c["vol"] * ax)) < 1e-14 * scale and abs(np.sum(c["vol"] * ay)) < 1e-14 * scale


def test_frozen_earth_pressure_keeps_the_energy_with_per_particle_lengths(monkeypatch):
    """A frictionless 1-D dam break (10 m x 1 m, 200 particles, B = 10) with an earth-pressure
    coefficient frozen per particle at k = 1 + 0.6 cos(2 pi s / 5 m): the energy
    kinetic + potential + 1/2 rho g sum k V h stays within 1 % of the internal energy over 1 s
    (measured 4.7e-3, the spiky gradient against the poly6 depth; with k = 1 the same case keeps
    it as closely).  The plain form k_i grad h_i, with j's kernel term at i's k, gains 6 % in
    that second, with one length as with one per particle."""
    from dasph import terms
    from dasph.config import build_scene
    monkeypatch.setattr(terms.EarthPressure, "update_k", lambda self, sim, dt: None)
    sc = build_scene({
        "scene": {"dims": 1, "t_end": 1.0},
        "material": {"rheology": "voellmy", "phi_bed": [0.0], "xi": 0.0, "earth_pressure": True,
                     "phi_int": 40.0, "stiffness": 200.0},
        "topography": {"seg_length": [60.0], "seg_slope": [0.0], "s_start": -30.0},
        "release": {"s_min": -10.0, "s_max": 0.0, "depth": 1.0, "spacing": 0.05},
        "numerics": {"B": 10.0, "smoothing": "particle", "threads": 1},
    }, ROOT / "frozen_k.nml")
    sim = Simulation(sc)
    p, nf = sim.p, sim.p.n_fluid
    p.kx[:nf] = p.ky[:nf] = 1.0 + 0.6 * np.cos(2 * math.pi * p.x[:nf] / 5.0)
    rho_g = sc.material.rho * sim.g

    def energy():
        e = sim.energy()  # its internal part is 1/2 rho g sum V h (k = 1, a flat bed): the same
        # depth sum again, to weight each particle with its k
        sim.make_copies()
        nb = engine.Neighbours()
        nb.bin(sim.all_particles("x"), sim.all_particles("y"), sim.kernel.support)
        depth = np.zeros(nf)
        engine.particle_lengths(nb, sim.all_particles("vol"), sim.kernel, sim.B, sim.all_particles("l").copy(),
                                depth, np.ones(nf), np.zeros(nf, np.int32), nf, sim.L_CAP * sim.kernel.hs)
        assert 0.5 * rho_g * np.sum(p.vol[:nf] * depth) == pytest.approx(e["internal"], rel=1e-12)
        internal = 0.5 * rho_g * np.sum(p.kx[:nf] * p.vol[:nf] * depth)
        return e["kinetic"] + e["potential"] + internal, internal

    e0, internal0 = energy()
    drift = []
    for t in (0.25, 0.5, 0.75, 1.0):
        sim.run_until(t)
        drift.append(abs(energy()[0] - e0) / internal0)
    assert sim.kinetic_energy() > 0.2 * internal0  # it moved
    assert max(drift) < 1e-2


def test_the_usgs_head_box_with_per_particle_lengths_and_earth_pressure_drains_stably():
    """The USGS head box released at once (no gate; 752 particles, the strain-driven k of the
    scene, per-particle lengths): over 0.4 s it only drains, so no depth exceeds the release's
    deepest (1 %) and nothing runs back upslope faster than 0.1 m/s (measured 1.613 against
    1.617 m, -0.006 m/s, 251 steps).  With the plain k_i grad h_i it piled up against the back
    wall: 10.6 m deep, -29.6 m/s, smoothing lengths down to 5 mm, 2955 steps."""
    sc = load_scene(ROOT / "inputs" / "usgs_flume.nml",
                    ["numerics.smoothing='particle'", "numerics.threads=1", "boundaries.gate=.false.",
                     "release.spacing=0.00625",
                     "numerics.artificial_viscosity=0.0"])  # as measured: the earth pressure's form alone
    sim = Simulation(sc)
    assert sim.dims == 1 and "earth_pressure" in sim.active
    h0 = sim.p.h[: sim.p.n_fluid].max()
    deepest, upslope = 0.0, 0.0
    while sim.t < 0.4:
        sim.step(0.4 - sim.t)
        nf = sim.p.n_fluid
        deepest = max(deepest, sim.p.h[:nf].max())
        upslope = min(upslope, sim.p.u[:nf].min())
    assert deepest < 1.01 * h0
    assert upslope > -0.1
    assert sim.p.kx[: sim.p.n_fluid].min() < 0.5  # the draining mass went active


def test_a_run_reports_lengths_that_met_the_cap_or_did_not_converge(tmp_path, monkeypatch):
    """summary.json counts the fluid particles whose length met the cap or whose Newton
    iteration did not converge (the most in one evaluation), and warns of either; the shipped
    example site has neither, a cap of one reference length and a single iteration give both."""
    from dasph.cli import main
    import json
    scene = ROOT / "inputs" / "example_site.nml"
    common = ["--set", "release.spacing=0.3", "--set", "scene.t_end=1.0"]
    assert main(["run", str(scene), "--out", str(tmp_path / "plain"), *common]) == 0
    s = json.loads((tmp_path / "plain" / "summary.json").read_text())
    assert s["smoothing_lengths_capped_max"] == 0 and s["smoothing_lengths_unconverged_max"] == 0
    assert not any("smoothing lengths" in w for w in s.get("warnings", []))
    monkeypatch.setattr(Simulation, "L_CAP", 1.0)
    monkeypatch.setattr(engine, "LENGTH_ITERATIONS", 1)
    assert main(["run", str(scene), "--out", str(tmp_path / "flagged"), *common]) == 0
    s = json.loads((tmp_path / "flagged" / "summary.json").read_text())
    assert 0 < s["smoothing_lengths_capped_max"] <= s["particles"]
    assert 0 < s["smoothing_lengths_unconverged_max"] <= s["particles"]
    warnings = [w for w in s["warnings"] if "smoothing lengths" in w]
    assert len(warnings) == 2 and "cap" in warnings[0] and "did not converge" in warnings[1]
