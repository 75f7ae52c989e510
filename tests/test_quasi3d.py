"""Quasi-3-D: 2-D sums with periodic copies and ghosts, walls, periodic channel sides,
the hand-over, symmetric collapse, curvature, static friction in 2-D (PHYSICS.md ss. 1, 4, 6, 8)."""
import dataclasses
import math

import numpy as np
import pytest

from dasph import engine
from dasph.config import NO_MOUTH, build_scene
from dasph.scene import FLUID, WALL_GATE
from dasph.solver import Simulation
from dasph.terms import BasinEdge, Curvature, GhostWalls, PeriodicSides


def channel_scene(dims=2, slope=0.0, rheology="frictionless", periodic=True, channel_end=NO_MOUTH, width=1.0,
                  length=4.0, depth=0.5, spacing=0.05, B=4.0, walls=False, gate=False, handover=False,
                  smoothing=None, **material):
    raw = {
        "scene": {"dims": dims, "t_end": 5.0, "handover": handover},
        "material": {"rheology": rheology, **material},
        "topography": {"seg_length": [200.0], "seg_slope": [slope], "s_start": -100.0,
                       "channel_end": channel_end, "channel_width": width, "basin_width": 20.0},
        "release": {"s_min": -length / 2, "s_max": length / 2, "y_min": -width / 2, "y_max": width / 2,
                    "depth": depth, "spacing": spacing},
        "boundaries": {"periodic_sides": periodic, "back_wall": walls, "gate": gate,
                       "settle_time": 1.0 if gate else 0.0},
        "numerics": {"B": B, "B_channel": 10.0, **({"smoothing": smoothing} if smoothing else {})},
    }
    return build_scene(raw)


def poly6_2d(r, l):
    return np.where(r < l, 4 / (math.pi * l**2) * (1 - np.minimum(r / l, 1) ** 2) ** 3, 0.0)


def test_2d_depth_with_periodic_copies_and_ghosts_equals_brute_force():
    sc = channel_scene(walls=True, gate=True, width=0.6, length=1.0, spacing=0.05, smoothing="global")
    sim = Simulation(sc)
    p = sim.p
    rng = np.random.default_rng(3)
    nf = p.n_fluid
    p.x[:nf] += rng.uniform(-0.01, 0.01, nf)  # disorder the lattice
    p.y[:nf] += rng.uniform(-0.01, 0.01, nf)
    sim.neighbours_and_depth()
    vol = p.vol  # ghost volumes change only at the start of a step: the sums all see these
    l, w = sim.kernel.hs, 0.6
    # independent images: every particle inside the channel, shifted by -w, 0, +w
    X = np.concatenate([p.x, p.x, p.x])
    Y = np.concatenate([p.y, p.y - w, p.y + w])
    V = np.concatenate([vol, vol, vol])
    r = np.hypot(p.x[:nf, None] - X[None, :], p.y[:nf, None] - Y[None, :])
    np.testing.assert_allclose(p.h[:nf], (V * poly6_2d(r, l)).sum(1), rtol=1e-11)
    assert sim.n_all > p.n  # copies were made
    # depth gradient against the same images
    grad = [t for t in sim.terms if t.name == "pressure_gradient"][0]  # summed with the depth
    dx = p.x[:nf, None] - X[None, :]
    dy = p.y[:nf, None] - Y[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where((r > 0) & (r < l), -30 / (math.pi * l**3) * (1 - r / l) ** 2 / r, 0.0)
    np.testing.assert_allclose(grad.dhdx, (V * f * dx).sum(1), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(grad.dhdy, (V * f * dy).sum(1), rtol=1e-9, atol=1e-12)


def test_per_particle_supports_wider_than_the_channel_see_every_periodic_image():
    """A stretched stretch of a periodic layer: its per-particle lengths grow past the channel's
    width, so their supports reach the second and third images across the seams.  The depths
    equal a brute-force sum over images -3 w .. +3 w, each with the particle's own kernel."""
    w = 0.3
    sc = channel_scene(width=w, length=1.2, spacing=0.018, B=8.0, smoothing="particle")
    sim = Simulation(sc)
    p = sim.p
    nf = p.n_fluid
    rng = np.random.default_rng(5)
    x = p.x[:nf]
    p.x[:nf] = np.where(x > 0.0, 14.0 * x, x) + rng.uniform(-0.004, 0.004, nf)  # a thin layer at s > 0
    p.y[:nf] += rng.uniform(-0.004, 0.004, nf)
    for _ in range(3):  # the lengths follow the stretched layer (each call starts from the last)
        sim.neighbours_and_depth()
    l = p.l[:nf]
    assert l.max() > 1.5 * w  # supports (poly6: l) beyond the first image
    assert np.all(sim.length_status[:nf] > 0)  # every length converged, none capped
    k = np.arange(-3, 4)
    X = np.tile(p.x[:nf], len(k))
    Y = (p.y[:nf][None, :] + w * k[:, None]).ravel()
    V = np.tile(p.vol[:nf], len(k))
    r = np.hypot(p.x[:nf, None] - X[None, :], p.y[:nf, None] - Y[None, :])
    np.testing.assert_allclose(p.h[:nf], (V * poly6_2d(r, l[:, None])).sum(1), rtol=1e-11)
    # and each length is consistent with its own depth sum: l = B sqrt(V / h)
    np.testing.assert_allclose(l, sc.numerics.B * np.sqrt(p.vol[:nf] / p.h[:nf]), rtol=1e-9)


def test_reservoir_behind_closed_gate_on_slope_settles_and_stays():
    sc = channel_scene(slope=30.0, rheology="voellmy", phi_bed=[20.0], xi=50.0, earth_pressure=True, phi_int=32.0,
                       width=0.2, length=0.4, depth=0.2, spacing=0.02, walls=True, gate=True)
    sim = Simulation(sc)
    p = sim.p
    s_back, s_gate = -0.2, 0.2
    v0 = p.fluid_volume()
    ke = []
    while sim.t < 0.0 - 1e-12:
        sim.step(-sim.t)
        nf = sim.p.n_fluid
        assert sim.p.x[:nf].min() > s_back and sim.p.x[:nf].max() < s_gate, "fluid crossed a wall"
        ke.append(sim.kinetic_energy())
    assert max(ke) > 0
    assert ke[-1] < 1e-6 * max(ke)
    assert abs(sim.p.fluid_volume() - v0) <= 1e-12 * v0


def test_uniform_layer_in_periodic_channel_stays_uniform_and_crosses_seams_unchanged():
    sc = channel_scene(slope=10.0, width=0.5, length=20.0, spacing=0.05)
    sim = Simulation(sc)
    p = sim.p
    nf = p.n_fluid
    v0 = 1.0
    p.v[:nf] = v0                     # sideways drift: every particle crosses a seam
    middle = np.abs(p.x[:nf]) < 3.0   # out of reach of the ends' rarefactions (c = 2.2 m/s) by t = 1 s
    ids = p.ident[:nf][middle]
    y0 = dict(zip(p.ident[:nf], p.y[:nf].copy()))
    sim.run_until(1.0)
    nf = sim.p.n_fluid
    pos = {i: k for k, i in enumerate(sim.p.ident[:nf])}
    k = np.array([pos[i] for i in ids])
    a = 9.81 * math.sin(math.radians(10.0))
    np.testing.assert_allclose(sim.p.v[k], v0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.p.u[k], a * sim.t, rtol=1e-10)
    expected_y = (np.array([y0[i] for i in ids]) + v0 * sim.t + 0.25) % 0.5 - 0.25
    np.testing.assert_allclose(sim.p.y[k], expected_y, atol=1e-9)
    assert [t for t in sim.terms if isinstance(t, PeriodicSides)][0].wrapped >= len(ids)
    h = sim.p.h[k]
    assert h.std() < 1e-10 * h.mean()


def test_handover_conserves_volume_and_momentum_to_round_off():
    sc = channel_scene(slope=20.0, handover=True, channel_end=3.0, width=0.4, length=2.0, spacing=0.02)
    sim = Simulation(sc)
    assert sim.dims == 1
    sim.run_until(0.3)
    p1 = sim.p
    nf1 = p1.n_fluid
    width = 0.4
    vol1 = p1.vol[:nf1].sum() * width
    mom1 = (p1.vol[:nf1] * p1.u[:nf1]).sum() * width
    kx1 = p1.kx[:nf1].copy()
    sim.hand_over()
    p3 = sim.p
    nf3 = p3.n_fluid
    assert sim.dims == 2 and nf3 == nf1 * 20
    assert p3.vol[:nf3].sum() == pytest.approx(vol1, rel=1e-13)
    assert (p3.vol[:nf3] * p3.u[:nf3]).sum() == pytest.approx(mom1, rel=1e-13)
    assert np.all(p3.v[:nf3] == 0) and np.all(p3.ky[:nf3] == 1.0)
    np.testing.assert_array_equal(np.sort(p3.kx[:nf3]), np.sort(np.repeat(kx1, 20)))
    assert "periodic_sides" in sim.active and "handover" in sim.active
    # the kernel's length in slice spacings, as reported: B sqrt(mean V/h) of the new set over dy
    slices, dy, rel = sim.handover_slices
    assert (slices, dy) == (20, pytest.approx(0.02, rel=1e-12))
    assert rel == pytest.approx(4.0 * np.sqrt(np.mean(p3.vol[:nf3] / p3.h[:nf3])) / 0.02, rel=1e-3)


def test_handover_happens_when_the_front_reaches_the_channel_end():
    sc = channel_scene(slope=20.0, handover=True, channel_end=1.5, width=0.4, length=2.0, spacing=0.02)
    sim = Simulation(sc)
    sim.run_until(1.0, stop_when=lambda s: s.dims == 2)
    assert sim.dims == 2 and sim.handover_time is not None
    assert sim.front() >= 1.5 - 0.2  # the front had just reached the end when the flow was extruded


@pytest.mark.parametrize("smoothing", ["global", "particle"])
def test_periodic_3d_run_reproduces_the_quasi_2d_run(smoothing):
    """A dam break kept periodic all the way: the 2-D front equals the 1-D front within one l,
    with either smoothing length (the same choice in both runs)."""
    kw = dict(length=4.0, depth=0.5, width=0.5, spacing=0.025, B=8.0, smoothing=smoothing)
    one = Simulation(channel_scene(dims=1, periodic=False, **kw))
    two = Simulation(channel_scene(dims=2, periodic=True, **kw))
    assert one.kernel.hs == pytest.approx(two.kernel.hs, rel=0.02)  # the same l at the start
    one.run_until(0.8)
    two.run_until(0.8)
    # l then grows differently (1-D: with the stretch, 2-D: with its square root)
    assert abs(one.front() - two.front()) < min(one.kernel.hs, two.kernel.hs)
    nf = two.p.n_fluid
    assert np.abs(two.p.v[:nf]).max() < 1e-9 * np.abs(two.p.u[:nf]).max()


def test_circular_column_collapses_symmetrically(tmp_path):
    spacing, radius = 0.05, 1.0
    g = np.arange(-radius, radius, spacing) + spacing / 2
    S, Y = np.meshgrid(g, g, indexing="ij")
    inside = S**2 + Y**2 <= radius**2
    rows = "\n".join(f"{s:.6f},{y:.6f},1.0" for s, y in zip(S[inside], Y[inside]))
    (tmp_path / "column.csv").write_text("s,y,h\n" + rows + "\n")
    sc = build_scene({
        "scene": {"dims": 2, "t_end": 1.0},
        "material": {"rheology": "frictionless"},
        "topography": {"seg_length": [100.0], "seg_slope": [0.0], "s_start": -50.0},
        "release": {"kind": "file", "file": "column.csv", "spacing": spacing},
        "numerics": {"B": 4.0},
    }, tmp_path / "scene.nml")
    sim = Simulation(sc)
    v0 = sim.p.fluid_volume()
    sim.run_until(0.4)
    nf = sim.p.n_fluid
    x, y = sim.p.x[:nf], sim.p.y[:nf]
    ang = np.arctan2(y, x)
    rad = np.hypot(x, y)
    fronts = [rad[(ang >= a) & (ang < a + np.pi / 8)].max() for a in -np.pi + np.pi / 8 * np.arange(16)]
    assert max(fronts) > 1.5 * radius  # it did collapse
    assert max(fronts) - min(fronts) < sim.kernel.hs
    assert abs(sim.p.fluid_volume() - v0) <= 1e-12 * v0


def test_normal_stress_includes_centripetal_term_on_a_circular_arc():
    R, th1, th2 = 10.0, 30.0, 5.0
    arc = R * math.radians(th1 - th2)
    sc = build_scene({
        "scene": {"dims": 1, "t_end": 1.0},
        "material": {"rheology": "frictionless"},
        "topography": {"seg_length": [50.0, 50.0], "seg_slope": [th1, th2], "s_start": -50.0,
                       "transition": "arc", "radius": R},
        "release": {"s_min": -0.45 * arc, "s_max": 0.45 * arc, "depth": 0.1, "spacing": 0.01, "u0": 6.0},
    })
    sim = Simulation(sc)
    assert any(isinstance(t, Curvature) for t in sim.terms)
    sim.neighbours_and_depth()
    sim.bed_state()
    nf = sim.p.n_fluid
    s = sim.p.x[:nf]
    theta = math.radians(th1) + (s + 0.5 * arc) / arc * math.radians(th2 - th1)  # linear along the arc
    expected = 9.81 * np.cos(theta) + 6.0**2 / R
    np.testing.assert_allclose(sim.gn, expected, rtol=1e-6)


def test_plane_scene_computes_no_curvature_copies_ghosts_or_handover():
    sim = Simulation(channel_scene(periodic=False))
    names = set(sim.active)
    assert not names & {"curvature", "periodic_sides", "back_wall", "gate", "handover", "basin_edge"}
    assert not any(isinstance(t, (Curvature, PeriodicSides, GhostWalls, BasinEdge)) for t in sim.terms)
    assert sim.n_all == sim.p.n == sim.p.n_fluid


def test_granular_pile_gentler_than_friction_angle_stays_at_rest_in_2d(tmp_path):
    spacing = 0.05
    g = np.arange(-2.0, 2.0, spacing) + spacing / 2
    S, Y = np.meshgrid(g, g, indexing="ij")
    h = np.clip(0.25 * (2.0 - np.maximum(np.abs(S), np.abs(Y))), 0, 0.3)  # surface slopes 0.25
    keep = h > 0
    rows = "\n".join(f"{a:.6f},{b:.6f},{c:.6f}" for a, b, c in zip(S[keep], Y[keep], h[keep]))
    (tmp_path / "pile.csv").write_text("s,y,h\n" + rows + "\n")
    sc = build_scene({
        "scene": {"dims": 2, "t_end": 2.0},
        "material": {"rheology": "voellmy", "phi_bed": [35.0], "earth_pressure": True, "phi_int": 38.0},
        "topography": {"seg_length": [100.0], "seg_slope": [8.0], "s_start": -50.0},
        "release": {"kind": "file", "file": "pile.csv", "spacing": spacing},
        "numerics": {"B": 4.0},
    }, tmp_path / "scene.nml")
    sim = Simulation(sc)
    order = np.argsort(sim.p.ident)  # particles are sorted by cell, at the start and during the run
    x0, y0 = sim.p.x[order], sim.p.y[order]
    sim.run_until(2.0)
    assert sim.steps > 50
    order = np.argsort(sim.p.ident)
    assert np.max(np.abs(sim.p.x[order] - x0)) == 0.0 and np.max(np.abs(sim.p.y[order] - y0)) == 0.0


def test_friction_zones_decelerate_at_their_own_rates():
    sc = build_scene({
        "scene": {"dims": 1, "t_end": 1.0},
        "material": {"rheology": "voellmy", "phi_bed": [10.0, 30.0]},
        "topography": {"seg_length": [100.0, 100.0], "seg_slope": [0.0, 0.0], "s_start": -100.0,
                       "transition": "kink"},
        "release": {"s_min": -60.0, "s_max": 60.0, "depth": 0.5, "spacing": 0.1, "u0": 5.0},
    })
    sim = Simulation(sc)
    nf = sim.p.n_fluid
    up = int(np.argmin(np.abs(sim.p.x[:nf] + 30)))
    dn = int(np.argmin(np.abs(sim.p.x[:nf] - 30)))
    sim.run_until(0.2)
    assert sim.p.u[up] == pytest.approx(5.0 - 9.81 * math.tan(math.radians(10)) * 0.2, rel=1e-9)
    assert sim.p.u[dn] == pytest.approx(5.0 - 9.81 * math.tan(math.radians(30)) * 0.2, rel=1e-9)


def test_a_2d_file_release_gets_its_ghost_walls_at_the_release_ends(tmp_path):
    """The walls of a 2-D file release (columns s,y,h) sit half a spacing beyond its first
    and last rows; the file is read with its own dimension (it used to be read as s,h)."""
    spacing = 0.05
    S, Y = np.meshgrid(np.arange(-1.0, 0.0, spacing) + spacing / 2, np.arange(-0.5, 0.5, spacing) + spacing / 2,
                       indexing="ij")
    rows = "\n".join(f"{a:.6f},{b:.6f},0.2" for a, b in zip(S.ravel(), Y.ravel()))
    (tmp_path / "box.csv").write_text("s,y,h\n" + rows + "\n")
    sc = build_scene({
        "scene": {"dims": 2, "t_end": 0.1},
        "material": {"rheology": "frictionless"},
        "topography": {"seg_length": [20.0], "seg_slope": [5.0], "s_start": -10.0},
        "release": {"kind": "file", "file": "box.csv", "spacing": spacing},
        "boundaries": {"back_wall": True, "gate": True, "settle_time": 0.2},
        "numerics": {"B": 4.0},
    }, tmp_path / "scene.nml")
    sim = Simulation(sc)
    p = sim.p
    walls = next(t for t in sim.terms if t.name == "walls")
    faces = sorted(s for s, _ in walls.present)
    assert faces == pytest.approx([-1.0, 0.0], abs=1e-9)
    ghosts = p.x[p.n_fluid:]
    assert ghosts.min() < -1.0 and ghosts.max() > 0.0 and not np.any((ghosts > -1.0) & (ghosts < 0.0))


def test_the_steps_per_particle_results_follow_the_particles_through_a_re_sort():
    """The particles are re-sorted by cell every 25 steps, after the step; the monitor reads
    the step's per-particle results (cos theta, pressure gradient) before the next step, so
    they must be re-ordered with the particles: cos theta stays the bed's at each particle's
    position where the step evaluated it (the leapfrog's closing evaluation is at the step's
    end; the central update's at its start)."""
    sc = build_scene({
        "scene": {"dims": 2, "t_end": 1.0},
        "material": {"rheology": "voellmy", "phi_bed": [10.0], "earth_pressure": True, "phi_int": 30.0},
        "topography": {"seg_length": [10.0, 10.0], "seg_slope": [30.0, 5.0], "s_start": -6.0,
                       "transition": "arc", "radius": 5.0},
        "release": {"s_min": 3.0, "s_max": 5.0, "y_min": -0.5, "y_max": 0.5, "depth": 0.3, "n_particles": 1600},
        "numerics": {"B": 4.0},
    })
    for integrator in ("leapfrog", "central"):
        sim = Simulation(dataclasses.replace(sc, numerics=dataclasses.replace(sc.numerics, integrator=integrator)))
        sorted_once = False
        nf = sim.p.n_fluid
        b = sim.bed
        for _ in range(30):
            ident0, x0 = sim.p.ident[:nf].copy(), sim.p.x[:nf].copy()  # positions at the step's start
            sim.step()
            sorted_once |= not np.array_equal(ident0, sim.p.ident[:nf])
            by_ident = np.empty(int(ident0.max()) + 1)
            by_ident[ident0] = x0
            # each particle's own position where the step evaluated the bed
            x_eval = sim.p.x[:nf] if integrator == "leapfrog" else by_ident[sim.p.ident[:nf]]
            sin_t, cos_t = np.zeros(nf), np.zeros(nf)
            engine._core.bed_slope(np.ascontiguousarray(x_eval), b.tab_s0, b.tab_ds, b.theta_tab, sin_t, cos_t, n=nf)
            assert np.array_equal(cos_t, sim.cos_t)
        assert sorted_once and np.ptp(sim.cos_t) > 0.05  # re-sorted on a curved bed


def test_basin_material_beside_the_mouth_is_held_and_channel_material_is_wrapped():
    """Upstream of the mouth and outside the channel walls: a particle that came from the
    basin (past the mouth at the step's start) is held on the mouth line and keeps its y;
    one that was in the channel and crossed a side wall is moved across the channel.  The
    periodic wrap runs first, as in the solver, and must not move the basin particle
    into the channel."""
    s_end, half = 10.0, 1.0
    x_start = np.array([10.2, 9.5, 10.0, 9.0])   # basin, channel, on the mouth line (held before), channel
    x = np.array([9.9, 9.6, 9.95, 9.1])
    y = np.array([1.6, 1.05, -2.5, 0.3])
    u = np.array([-1.0, 0.5, -0.2, 1.0])
    nw = engine._core.periodic_wrap(x, x_start, y, s_end, -half, half, n=4)
    nh = engine._core.hold_at_basin_edge(x, x_start, y, u, s_end, half, n=4)
    assert (nw, nh) == (1, 2)
    np.testing.assert_allclose(y, [1.6, 1.05 - 2.0, -2.5, 0.3])
    np.testing.assert_allclose(x, [10.0, 9.6, 10.0, 9.1])
    np.testing.assert_allclose(u, [0.0, 0.5, 0.0, 1.0])


def test_flow_that_reaches_the_basin_edge_is_reported_and_kept(tmp_path):
    """INPUT.md: flow that reaches basin_width is reported in summary.json, never deleted."""
    from dasph.runner import run_scene
    base = {"scene": {"dims": 2, "t_end": 0.6}, "material": {"rheology": "frictionless"},
            "topography": {"seg_length": [20.0], "seg_slope": [0.0], "s_start": -10.0, "basin_width": 1.2},
            "release": {"s_min": -0.5, "s_max": 0.5, "y_min": -0.5, "y_max": 0.5, "depth": 0.3, "n_particles": 400},
            "numerics": {"B": 4.0}, "output": {"times": [0.3]}}
    sc = build_scene(base, tmp_path / "scene.nml")
    res = run_scene(sc, tmp_path / "run", progress=False, log=lambda *a: None)
    s = res.summary
    assert s["reached_basin_edge"] and s["max_abs_y_m"] >= 0.6
    assert s["final_volume"] == pytest.approx(s["initial_volume"], rel=1e-12)  # nothing removed
    base["topography"]["basin_width"] = 20.0
    s2 = run_scene(build_scene(base, tmp_path / "scene2.nml"), tmp_path / "run2", progress=False,
                   log=lambda *a: None).summary
    assert not s2["reached_basin_edge"] and s2["max_abs_y_m"] < 10.0
