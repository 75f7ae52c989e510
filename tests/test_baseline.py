"""The plain NumPy/SciPy baseline of the performance benchmarks computes the same
step as the Fortran engine: depths, depth gradients, viscous and pressure
accelerations and a whole frictionless step agree to round-off (rtol 1e-10)
on random particle sets.  The two share no code: the baseline finds its pairs
with a k-d tree and sums each unordered pair once."""
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from dasph import _core, engine
from dasph.config import build_scene
from dasph.solver import Simulation

_path = Path(__file__).resolve().parents[1] / "benchmarks" / "baseline_numpy.py"
_spec = importlib.util.spec_from_file_location("baseline_numpy", _path)
bl = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("baseline_numpy", bl)  # dataclasses look their module up
_spec.loader.exec_module(bl)

RTOL = 1e-10


def random_set(rng, dims, n=400):
    x = rng.uniform(0.0, 8.0, n)
    y = np.zeros(n) if dims == 1 else rng.uniform(0.0, 3.0, n)
    vol = rng.uniform(0.5, 1.5, n) * (0.02 if dims == 1 else 0.005)
    u = rng.normal(0.0, 1.0, n)
    v = np.zeros(n) if dims == 1 else rng.normal(0.0, 1.0, n)
    return x, y, vol, u, v


def close(a, b, rtol=RTOL):
    """Agreement to rtol, with an absolute floor at rtol times the largest value
    (for components that cancel to nearly zero)."""
    scale = max(np.abs(b).max(), 1e-300)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale)


@pytest.mark.parametrize("dims", [1, 2])
def test_sums_equal_the_engine_on_random_particles(rng, dims):
    x, y, vol, u, v = random_set(rng, dims)
    n, hs = len(x), 0.6
    kern = engine.Kernel("poly6", dims, hs)
    nb = engine.Neighbours()
    nb.build(x, y, n, kern.support)
    h = np.zeros(n)
    engine.depth_sum(nb, vol, kern, h)
    gx, gy = np.zeros(n), np.zeros(n)
    engine.depth_gradient_sum(nb, vol, kern, gx, gy, n)
    ax, ay = np.zeros(n), np.zeros(n)
    nu = 0.37
    engine.viscous_sum(nb, u, v, vol, h, nu, kern, ax, ay, n)

    pr = bl.Pairs(x, y, hs, dims)
    assert pr.count_ordered() == nb.ordered_pair_count()
    h_ref = bl.depth(pr, vol)
    close(h, h_ref)
    gx_ref, gy_ref = bl.depth_gradient(pr, vol)
    close(gx, gx_ref)
    if dims == 2:
        close(gy, gy_ref)
    else:
        assert np.all(gy == 0) and np.all(gy_ref == 0)
    vx_ref, vy_ref = bl.viscous_acceleration(pr, vol, h_ref, u, v, nu)
    close(ax, vx_ref)
    if dims == 2:
        close(ay, vy_ref)


def test_pressure_acceleration_equals_the_core(rng):
    n, theta, g = 300, math.radians(10.0), 9.81
    sin_t, cos_t = np.full(n, math.sin(theta)), np.full(n, math.cos(theta))
    dhdx, dhdy = rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)
    ax, ay, gn = np.zeros(n), np.zeros(n), np.zeros(n)
    _core.bed_normal_gravity(g, cos_t, gn)
    _core.set_gravity(g, sin_t, ax, ay)
    _core.add_hydrostatic_pressure(gn, dhdx, dhdy, ax, ay)
    close(ax, g * math.sin(theta) - g * math.cos(theta) * dhdx)
    close(ay, -g * math.cos(theta) * dhdy)


def plane(dims, n, B, integrator="leapfrog"):
    rel = {"s_min": -8.0, "s_max": 0.0, "depth": 0.5, "n_particles": n}
    if dims == 2:
        rel.update({"y_min": -2.0, "y_max": 2.0})
    return build_scene({
        "scene": {"dims": dims},
        "material": {"rheology": "frictionless"},
        "topography": {"seg_length": [400.0], "seg_slope": [10.0], "s_start": -200.0},
        "release": rel,
        "numerics": {"B": B, "integrator": integrator, "smoothing": "global"},  # the baseline's one length
    })


@pytest.mark.parametrize("dims, n, B", [(1, 300, 10.0), (2, 450, 4.0)])
def test_start_up_fixed_point_equals_the_engine(dims, n, B):
    sim = Simulation(plane(dims, n, B))
    p, nf = sim.p, sim.p.n_fluid
    st = bl.State(x=p.x[:nf].copy(), y=p.y[:nf].copy(), u=np.zeros(nf), v=np.zeros(nf),
                  vol=p.vol[:nf].copy(), hs=B * p.spacing)
    bl.initialise(st, bl.Params(dims=dims, B=B))
    assert st.hs == pytest.approx(sim.l0, rel=RTOL)
    close(st.h, p.h[:nf])


@pytest.mark.parametrize("dims, n, B", [(1, 300, 10.0), (2, 450, 4.0)])
def test_steps_equal_the_engine_on_a_disordered_layer(rng, dims, n, B):
    """The baseline implements eq. 39's central update (its one step is the cost reference)."""
    sim = Simulation(plane(dims, n, B, "central"))
    p, nf = sim.p, sim.p.n_fluid
    # disorder positions and velocities, so gradients and the CFL limit are not trivial
    p.x[:nf] += rng.uniform(-0.3, 0.3, nf) * p.spacing
    p.u[:nf] = rng.normal(0.0, 0.5, nf)
    if dims == 2:
        p.y[:nf] += rng.uniform(-0.3, 0.3, nf) * p.spacing
        p.v[:nf] = rng.normal(0.0, 0.5, nf)
    st, pm = bl.from_simulation(sim)
    for _ in range(3):  # the third step is limited by the growth of the second
        dt = sim.step()
        dt_ref = bl.step(st, pm)
        assert dt == pytest.approx(dt_ref, rel=RTOL)
        assert st.pairs == sim.nb.ordered_pair_count()
        close(p.h[:nf], st.h)
        close(sim.ax, st.ax)
        close(p.u[:nf], st.u)
        close(p.x[:nf], st.x)
        if dims == 2:
            close(sim.ay, st.ay)
            close(p.v[:nf], st.v)
            close(p.y[:nf], st.y)
        assert sim.kernel.hs == pytest.approx(st.hs, rel=RTOL)
