"""Artificial viscosity (&numerics artificial_viscosity; docs/physics.md, Shock capturing):
the pair sum against a brute-force evaluation of Monaghan's form, exact momentum
conservation (random sets, a periodic channel), Stoker's wet-bed dam break with and
without it, and that without it nothing is composed."""
import math

import numpy as np
import pytest

from dasph import _core, engine
from dasph.analytic import stoker_depth, stoker_state
from dasph.config import InputError, build_scene
from dasph.scene import Particles
from dasph.solver import Simulation
from dasph.terms import ArtificialViscosity

G = 9.81
ALPHA = 1.0


def brute_force(x, y, u, v, vol, h, c, kern, alpha, eps):
    """a_i = -sum_j V_j Pi_ij grad_i W_ij over every ordered pair, Pi_ij = -alpha cbar mu / hbar
    for v_ij . r_ij < 0, mu = l v.r / (r^2 + eps l^2), with the pressure term's gradient kernel."""
    dx, dy = x[:, None] - x[None, :], y[:, None] - y[None, :]
    r = np.hypot(dx, dy)
    vr = (u[:, None] - u[None, :]) * dx + (v[:, None] - v[None, :]) * dy
    l = kern.hs
    mu = l * vr / (r * r + eps * l * l)
    pi = np.where(vr < 0, -alpha * 0.5 * (c[:, None] + c[None, :]) * mu / (0.5 * (h[:, None] + h[None, :])), 0.0)
    # (dW/dr)/r of the pressure term's gradient kernel (its constants are tested in test_kernels)
    w, f, lap = (np.zeros(r.size) for _ in range(3))
    _core.kernel_values(np.ascontiguousarray(r.ravel()), kern.family, kern.dims, kern.hs, w, f, lap)
    f = np.where(r > 0, f.reshape(r.shape), 0.0)
    return -(vol[None, :] * pi * f * dx).sum(axis=1), -(vol[None, :] * pi * f * dy).sum(axis=1)


@pytest.mark.parametrize("dims, kernel", [(1, "poly6"), (2, "poly6"), (1, "gaussian"), (2, "gaussian")])
def test_pair_sum_is_monaghans_form_and_conserves_momentum(rng, dims, kernel):
    n = 300
    x = rng.uniform(0.0, 6.0, n)
    y = np.zeros(n) if dims == 1 else rng.uniform(0.0, 3.0, n)
    vol = rng.uniform(0.5, 1.5, n) * (0.02 if dims == 1 else 0.005)
    u = rng.normal(0.0, 1.0, n)
    v = np.zeros(n) if dims == 1 else rng.normal(0.0, 1.0, n)
    kern = engine.Kernel(kernel, dims, 0.6)
    nb = engine.Neighbours()
    nb.build(x, y, n, kern.support)
    h = np.zeros(n)
    engine.depth_sum(nb, vol, kern, h)
    c = np.sqrt(G * h) * rng.uniform(1.0, 2.0, n)  # k g_n h with k between 1 and 4
    ax, ay = np.zeros(n), np.zeros(n)
    engine.artificial_viscosity(nb, u, v, vol, h, c, kern, ALPHA, 0.01, ax, ay, n)
    bx, by = brute_force(x, y, u, v, vol, h, c, kern, ALPHA, 0.01)
    scale = np.abs(bx).max() + np.abs(by).max()
    assert scale > 0
    np.testing.assert_allclose(ax, bx, rtol=1e-10, atol=1e-12 * scale)
    np.testing.assert_allclose(ay, by, rtol=1e-10, atol=1e-12 * scale)
    # pair forces rho V_i a_i cancel: total momentum change zero to round-off
    assert abs(np.sum(vol * ax)) <= 1e-13 * np.sum(vol * np.abs(ax))
    if dims == 2:
        assert abs(np.sum(vol * ay)) <= 1e-13 * np.sum(vol * np.abs(ay))
    # a uniformly expanding field (every pair receding) feels nothing
    ax[:] = 0.0
    ay[:] = 0.0
    engine.artificial_viscosity(nb, x.copy(), y.copy(), vol, h, c, kern, ALPHA, 0.01, ax, ay, n)
    assert np.all(ax == 0.0) and np.all(ay == 0.0)


@pytest.mark.parametrize("smoothing", ["global", "particle"])
def test_momentum_conserved_across_periodic_sides(rng, smoothing):
    """Quasi-3-D channel with periodic sides: the copies carry their sources' depth, wave
    speed, velocity (and with per-particle lengths their length), so the pairs across the
    seam cancel as well."""
    sc = build_scene({
        "scene": {"dims": 2, "t_end": 1.0},
        "material": {"rheology": "frictionless"},
        "topography": {"seg_length": [40.0], "seg_slope": [0.0], "s_start": -20.0, "channel_width": 1.0,
                       "channel_end": 20.0},
        "release": {"s_min": -2.0, "s_max": 2.0, "y_min": -0.5, "y_max": 0.5, "depth": 0.5, "spacing": 0.05},
        "boundaries": {"periodic_sides": True},
        "numerics": {"B": 4.0, "artificial_viscosity": ALPHA, "smoothing": smoothing},
    })
    sim = Simulation(sc)
    p, nf = sim.p, sim.p.n_fluid
    p.u[:nf] = rng.normal(0.0, 1.0, nf)
    p.v[:nf] = rng.normal(0.0, 1.0, nf)
    sim.neighbours_and_depth()
    sim.bed_state()
    assert sim.n_all > p.n  # there are periodic copies
    term = next(t for t in sim.terms if isinstance(t, ArtificialViscosity))
    sim.ax[:] = 0.0
    sim.ay[:] = 0.0
    term.drive(sim, 0.0)
    V = p.vol[:nf]
    assert np.sum(V * np.abs(sim.ay)) > 0
    assert abs(np.sum(V * sim.ax)) <= 1e-13 * np.sum(V * np.abs(sim.ax))
    assert abs(np.sum(V * sim.ay)) <= 1e-13 * np.sum(V * np.abs(sim.ay))


# Stoker's wet-bed dam break: h0 = 1 m at x < 0, h1 = 0.1 m beyond, frictionless, 1-D, B = 10.
H0, H1, DS, T = 1.0, 0.1, 0.02, 1.5
LEFT, RIGHT = -12.0, 8.0  # far enough that neither end's own collapse reaches the compared region by T


def stoker_run(alpha, smoothing="global"):
    raw = {
        "scene": {"dims": 1, "t_end": T},
        "material": {"rheology": "frictionless"},
        "topography": {"seg_length": [100.0], "seg_slope": [0.0], "s_start": -50.0},
        "release": {"s_min": LEFT, "s_max": RIGHT, "depth": H0, "spacing": DS},
        "numerics": {"B": 10.0, "smoothing": smoothing},
    }
    if alpha is not None:
        raw["numerics"]["artificial_viscosity"] = alpha
    sc = build_scene(raw)
    x = LEFT + (np.arange(round((RIGHT - LEFT) / DS)) + 0.5) * DS
    h = np.where(x < 0.0, H0, H1)
    p = Particles(x=x, y=np.zeros_like(x), vol=h * DS, n_fluid=len(x), wall=np.zeros(len(x), np.int8),
                  spacing=DS, v_initial=DS, h_initial=1.0)
    sim = Simulation(sc, p)
    sim.run_until(T)
    return sim


def plateau_measures(sim):
    """Particle depths between the rarefaction's foot and the bore: the bore position
    (where h falls through (h_m + h1)/2), the median plateau depth, the largest overshoot
    of h above h_m behind the bore and the total variation of h on the plateau."""
    hm, um, S = stoker_state(H0, H1, G)
    cm = math.sqrt(G * hm)
    p, nf = sim.p, sim.p.n_fluid
    order = np.argsort(p.x[:nf])
    x, h = p.x[:nf][order], p.h[:nf][order]
    l = sim.kernel.hs
    ahead = (x > (um - cm) * T) & (h < 0.5 * (hm + H1))
    bore = float(x[ahead][0])
    behind = (x > (um - cm) * T + 2 * l) & (x < bore - l)
    return {"bore": bore, "hm": float(np.median(h[behind])), "overshoot": float(h[behind].max() - hm),
            "tv": float(np.abs(np.diff(h[behind])).sum()), "l": l}


@pytest.fixture(scope="module")
def stoker_pair():
    return stoker_run(None), stoker_run(ALPHA)


def test_stoker_reference_satisfies_the_jump_conditions():
    """The analytic state: u_m + 2 c_m = 2 c0 (rarefaction) and mass and momentum across
    the bore (independent of how stoker_state solves them); the profile's pieces join."""
    hm, um, S = stoker_state(H0, H1, G)
    assert um + 2 * math.sqrt(G * hm) == pytest.approx(2 * math.sqrt(G * H0), rel=1e-12)
    assert S * (hm - H1) == pytest.approx(hm * um, rel=1e-12)
    assert S * hm * um == pytest.approx(hm * um**2 + 0.5 * G * (hm**2 - H1**2), rel=1e-12)
    assert hm == pytest.approx(0.3962, abs=1e-4)  # Stoker's 10:1 case, h_m / h0 = 0.396
    x = np.array([-10.0, (um - math.sqrt(G * hm)) * T - 1e-9, S * T - 1e-9, S * T + 1e-9])
    np.testing.assert_allclose(stoker_depth(x, T, H0, H1), [H0, hm, hm, H1], rtol=1e-6)


def stoker_error(sim):
    """E = int |h - h_Stoker| dx / (h0 L) over the waves, x from -c0 T to 1 m past the bore."""
    hm, um, S = stoker_state(H0, H1, G)
    x = np.linspace(-math.sqrt(G * H0) * T, S * T + 1.0, 4001)
    return float(np.trapezoid(np.abs(sim.depth_at(x) - stoker_depth(x, T, H0, H1)), x) / (H0 * (x[-1] - x[0])))


def test_stoker_bore_with_artificial_viscosity(stoker_pair):
    """With alpha = 1 the bore runs at Stoker's speed (within one smoothing length at T), the
    plateau holds h_m within 2 % and E is at most 0.01 (measured 0.0068; 0.042 without it,
    whose plateau particles overrun the bore into the shallow layer); the overshoot above h_m
    and the total variation behind the bore are at most half those of the run without it
    (measured 0.005 against 0.044 m, 0.016 against 0.085 m)."""
    plain, av = (plateau_measures(s) for s in stoker_pair)
    hm, um, S = stoker_state(H0, H1, G)
    assert abs(av["bore"] - S * T) <= av["l"], av
    assert av["hm"] == pytest.approx(hm, rel=0.02), av
    assert stoker_error(stoker_pair[1]) <= 0.01
    assert av["overshoot"] <= 0.5 * plain["overshoot"], (plain, av)
    assert av["tv"] <= 0.5 * plain["tv"], (plain, av)


def test_stoker_bore_with_artificial_viscosity_and_per_particle_lengths():
    """The same dam break with one length per particle: with alpha = 1 the bore runs at
    Stoker's speed (within one reference length at T), the plateau's median depth holds h_m
    within 2 % and E is at most 0.01 (measured 0.0076; 0.037 without it, its bore 0.8 m
    behind Stoker's).  Its plateau is rougher than with one length (particle depths' total
    variation 0.34 against 0.016 m): the shallow layer's particles (a tenth of the volume)
    overrun by the bore take a tenth of the plateau's length (0.05 against 0.50 m) and scatter
    (depth sd 0.022 against 0.006 m), so there is no bound on that here."""
    sim = stoker_run(ALPHA, "particle")
    assert "artificial_viscosity" in sim.active and sim.adaptive
    av = plateau_measures(sim)
    hm, um, S = stoker_state(H0, H1, G)
    assert abs(av["bore"] - S * T) <= av["l"], av
    assert av["hm"] == pytest.approx(hm, rel=0.02), av
    assert stoker_error(sim) <= 0.01


def small_layer(**numerics):
    return build_scene({"scene": {"dims": 1}, "material": {"rheology": "frictionless"},
                        "topography": {"seg_length": [100.0], "s_start": -50.0},
                        "release": {"s_min": -5.0, "s_max": 0.0, "depth": 1.0, "spacing": 0.05},
                        "numerics": numerics})


def test_without_artificial_viscosity_nothing_is_composed():
    """Absent or 0: no term, so the step is the one of the code before the option (bit for
    bit; the rest of the suite checks that step)."""
    for numerics in ({}, {"artificial_viscosity": 0.0}):
        sim = Simulation(small_layer(**numerics))
        assert not any(isinstance(t, ArtificialViscosity) for t in sim.terms)
        assert "artificial_viscosity" not in sim.active
    assert "artificial_viscosity" in Simulation(small_layer(artificial_viscosity=0.5)).active


@pytest.mark.parametrize("value, match", [(-0.1, "artificial_viscosity"), (float("nan"), "finite"),
                                          (float("inf"), "finite")])
def test_bad_alpha_is_an_input_error(value, match):
    with pytest.raises(InputError, match=match) as err:
        small_layer(artificial_viscosity=value)
    assert err.value.group == "numerics" and err.value.key == "artificial_viscosity"


def test_alpha_with_particle_lengths_is_composed():
    """The per-particle form (tests/test_particle_lengths.py) is accepted and composed."""
    assert "artificial_viscosity" in Simulation(small_layer(artificial_viscosity=0.5, smoothing="particle")).active


def test_large_alpha_warns():
    with pytest.warns(UserWarning, match="artificial_viscosity: 3 is above 2"):
        small_layer(artificial_viscosity=3.0)
