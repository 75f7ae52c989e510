"""The per-particle lengths' lists kept across steps (engine.Neighbours.SKIN, a Verlet skin):
the bound on how far a kept candidate list still reaches holds against a brute-force search
after arbitrary motions; runs that keep the lists equal runs that build them every step, bit
for bit (tolerance zero), through a spreading layer whose particles move many supports and
through the lab sand scene's settling, gate removal, ghost walls and periodic copies, and
the lists are in fact kept there."""
from pathlib import Path

import numpy as np
import pytest

from dasph import engine
from dasph.config import load_scene
from dasph.solver import Simulation
from conftest import make_scene

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("motion", ["shear", "random", "translation"])
def test_the_reach_of_a_kept_list_holds_every_neighbour(motion):
    """Candidate lists built at one set of positions, the particles moved (a shear, random
    kicks of up to 0.3 supports, a translation by 40 supports): every pair closer than a
    particle's reach now is in its list (brute force over all pairs), a translation costs no
    reach, and with the supports changed by up to +-10 % (within reach) the owned-pair lists
    filtered from the kept candidates equal those of fresh candidates."""
    rng = np.random.default_rng(7)
    n = 900
    x, y = rng.uniform(0, 6, n), rng.uniform(0, 3, n)
    sup = 0.3 * rng.uniform(0.7, 1.6, n)
    nb = engine.Neighbours()
    nb.bin(x, y, 0.3)
    nb.skin_ready(key=1)
    nb.build_adaptive(n, sup.copy(), skin=True)
    if motion == "shear":
        x2, y2 = x + 0.05 * y, y.copy()
    elif motion == "random":
        x2, y2 = x + rng.uniform(-0.09, 0.09, n), y + rng.uniform(-0.09, 0.09, n)
    else:
        x2, y2 = x + 12.0, y - 3.0
    nb.bin(x2, y2, 0.3)
    assert nb.skin_ready(key=1)
    reach = nb.reach[:n].copy()
    if motion == "translation":
        np.testing.assert_allclose(reach, engine.Neighbours.SKIN * sup, rtol=1e-8)
    d = np.hypot(x2[:, None] - x2[None, :], y2[:, None] - y2[None, :])
    for i in range(n):
        listed = set(nb.cand[nb.cstart[i] - 1: nb.cstart[i] - 1 + nb.ccount[i]] - 1) | {i}
        close = set(np.flatnonzero(d[i] < reach[i]))
        assert close <= listed, (i, sorted(close - listed))
    # the owned lists filtered from the kept candidates (supports changed, within reach) are
    # the ones built afresh
    sup2 = np.minimum(sup * rng.uniform(0.9, 1.1, n), reach)
    fresh = engine.Neighbours()
    fresh.bin(x2, y2, 0.3)
    fresh.skin_ready(key=2)
    fresh.build_adaptive(n, sup2.copy(), skin=True)
    builds = nb.skin_builds
    nb.build_adaptive(n, sup2.copy(), skin=True)
    assert nb.skin_builds == builds  # kept
    for a, b in zip(nb.pairs(), fresh.pairs()):
        np.testing.assert_array_equal(a, b)
    assert len(nb.pairs()[0]) > 10 * n


def _plane(side, n):
    """A square of fluid 1 m deep, side x side, on a 10 deg frictionless plane, per-particle lengths."""
    return make_scene(scene={"dims": 2, "t_end": 1.0}, material={"rheology": "frictionless"},
                      topography={"seg_length": [400.0], "seg_slope": [10.0], "s_start": -200.0},
                      release={"s_min": -side, "s_max": 0.0, "y_min": -side / 2, "y_max": side / 2, "depth": 1.0,
                               "n_particles": n},
                      numerics={"B": 4.0, "smoothing": "particle", "threads": 1})


def _run(sc, reuse, until=None, steps=None):
    Simulation.reuse_lists = reuse
    try:
        sim = Simulation(sc)
        if steps is not None:
            for _ in range(steps):
                sim.step()
        else:
            sim.run_until(0.0)
            sim.open_gate()
            sim.run_until(until)
    finally:
        Simulation.reuse_lists = True
    return sim


def _same(a, b):
    nf = a.p.n_fluid
    assert b.p.n_fluid == nf and a.steps == b.steps
    for k in ("x", "y", "u", "v", "h", "l"):
        np.testing.assert_array_equal(getattr(a.p, k)[:nf], getattr(b.p, k)[:nf])


def test_a_spreading_layer_with_kept_lists_equals_one_with_lists_built_every_step():
    """A square of fluid spreading on a 10 deg frictionless plane (its front moves at twice the
    wave speed, its lengths grow up to 5x): 150 steps keeping the lists equal 150 steps building
    them every step, bit for bit; the fastest particles move more than 10 supports, and the
    lists are built anew (they fall short) and kept (most steps)."""
    engine.set_threads(1)
    sc = _plane(4.0, 1600)
    kept = _run(sc, True, steps=150)
    built = _run(sc, False, steps=150)
    _same(kept, built)
    nf = kept.p.n_fluid
    start = Simulation(sc)
    i0, i1 = np.argsort(start.p.ident[:nf]), np.argsort(kept.p.ident[:nf])  # particles are re-sorted by cell
    moved = np.hypot(kept.p.x[i1] - start.p.x[i0], kept.p.y[i1] - start.p.y[i0])
    assert moved.max() > 10 * start.max_support()
    assert 3 <= kept.nb.skin_builds <= 150 // 2
    assert kept.nb.skin_rebuilds_short >= 1
    assert built.nb.skin_builds >= 150


def test_the_lab_sand_scene_with_kept_lists_equals_one_with_lists_built_every_step():
    """The lab sand scene at a coarse spacing (ghost back wall and gate, periodic sides,
    earth pressure, friction): settling, the gate removed, 0.15 s of flow; keeping the lists
    equals building them every step, bit for bit, and they are kept on most steps."""
    engine.set_threads(1)
    sc = load_scene(ROOT / "inputs" / "lab_sand.nml",
                    ["release.spacing=0.01", "numerics.smoothing='particle'", "numerics.threads=1",
                     "scene.t_end=0.15", "output.times=0.15", "boundaries.settle_time=0.1"])
    kept = _run(sc, True, until=0.15)
    built = _run(sc, False, until=0.15)
    _same(kept, built)
    assert kept.gate_open and "periodic_sides" in kept.active
    assert kept.nb.skin_builds < 0.5 * kept.steps


def test_the_lists_follow_the_particles_when_they_are_re_sorted():
    """After sort_by_cell permutes the particles (every reorder_every steps), the kept lists
    name the permuted particles: the pairs the monitor's sums see between two steps are
    those of lists built afresh at the same positions and supports."""
    engine.set_threads(1)
    sc = _plane(2.0, 400)
    sim = Simulation(sc)
    permuted = 0
    for _ in range(2 * sim.reorder_every):
        before = sim.p.ident.copy()
        sim.step()
        if np.array_equal(before, sim.p.ident):
            continue
        permuted += 1
        fresh = engine.Neighbours()
        fresh.bin(sim.all_particles("x"), sim.all_particles("y"), sim.kernel.support)
        fresh.build_adaptive(sim.p.n_fluid, sim.kernel.support_factor * sim.all_particles("l"))
        got = sorted(zip(*(a.tolist() for a in sim.nb.pairs())))
        assert got == sorted(zip(*(a.tolist() for a in fresh.pairs())))
    assert permuted >= 1
