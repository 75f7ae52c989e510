"""The flow's outline (dasph.runner.outline_extent): the front and lateral spread that the
observations are compared with are the contour h = outline_depth of the kernel-interpolated
depth, checked against a root solve of the depth along a line (one particle: the contour is
a circle) and against a dense brute-force evaluation of the depth (a random set)."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from dasph import engine
from dasph.runner import outline_extent

MOUTH, HALF = 1.0, 0.1


def fake_sim(x, y, vol, hs, dims=2, lengths=None):
    """What outline_extent reads of a Simulation: the fluid's depth at points and the kernel."""
    kern = engine.Kernel("poly6", dims, hs, lengths)
    p = SimpleNamespace(x=x, y=y, vol=vol, n_fluid=len(x))
    sc = SimpleNamespace(topography=SimpleNamespace(channel_width=2 * HALF))

    def depth_at(s, yy=None):
        s = np.asarray(s, float)
        yy = np.zeros_like(s) if yy is None or dims == 1 else np.asarray(yy, float)
        return engine.depth_at_points(s.ravel(), yy.ravel(), x, y if dims == 2 else np.zeros_like(x), vol, kern)
    return SimpleNamespace(sc=sc, p=p, dims=dims, kernel=kern, point_kernel=lambda: kern, depth_at=depth_at)


@pytest.mark.parametrize("dims", [1, 2])
def test_one_particle_outline_is_the_kernel_contour(dims):
    hs, vol, depth = 0.05, 1e-4 if dims == 2 else 2e-3, 0.001
    x0, y0 = 1.3, 0.12
    x, y = np.array([x0]), np.array([y0 if dims == 2 else 0.0])
    sim = fake_sim(x, y, np.array([vol]), hs, dims)
    h = lambda s, yy: float(sim.depth_at(np.array([s]), np.array([yy]))[0]) - depth
    r = brentq(lambda d: h(x0 + d, y[0]), 0.0, hs, xtol=1e-14)  # the contour's radius
    assert 0.2 * hs < r < hs  # the threshold cuts the kernel well inside its support
    out = outline_extent(sim, x, y, depth, MOUTH)
    step = hs / 32
    # linear interpolation on a grid of support/32 across a smooth kernel: within 1 % of a step
    assert out["outline_front_s"] == pytest.approx(x0 + r, abs=0.01 * step)
    assert out["outline_front_past_mouth"] == pytest.approx(x0 + r - MOUTH, abs=0.01 * step)
    if dims == 2:
        assert out["outline_spread"] == pytest.approx(y0 + r - HALF, abs=0.01 * step)
    else:
        assert "outline_spread" not in out


def test_random_set_outline_matches_a_dense_evaluation():
    rng = np.random.default_rng(7)
    n, hs, depth = 400, 0.04, 0.002
    x = MOUTH - 0.3 + 0.6 * rng.random(n)
    y = 0.25 * rng.standard_normal(n) * (x > MOUTH) + 0.08 * (2 * rng.random(n) - 1)
    vol = 2e-5 * (0.5 + rng.random(n))
    sim = fake_sim(x, y, vol, hs)
    out = outline_extent(sim, x, y, depth, MOUTH)
    d = hs / 400  # brute force: every point of a dense grid over the whole set
    gs = np.arange(x.min() - hs, x.max() + hs, d)
    gy = np.arange(y.min() - hs, y.max() + hs, d)
    S, Y = np.meshgrid(gs, gy)
    wet = sim.depth_at(S.ravel(), Y.ravel()).reshape(S.shape) > depth
    front = S[wet].max()
    spread = np.abs(Y[wet & (S > MOUTH)]).max() - HALF
    # the dense grid resolves the contour to d; the search's grid, linearly interpolated, to a
    # small part of hs/32 (a contour's tip between two rows of that grid is missed by at most
    # the contour's sagitta over half a row)
    assert out["outline_front_s"] == pytest.approx(front, abs=2 * d + 0.02 * hs)
    assert out["outline_spread"] == pytest.approx(spread, abs=2 * d + 0.02 * hs)
    # the outline lies beyond the particles' own edge by less than one support
    assert x.max() - hs < out["outline_front_s"] < x.max() + hs


def test_nothing_thicker_than_the_outline_depth():
    x, y = np.array([1.5]), np.array([0.0])
    sim = fake_sim(x, y, np.array([1e-9]), 0.05)
    out = outline_extent(sim, x, y, 0.001, MOUTH)
    assert out["outline_front_s"] is None and out["outline_spread"] == 0.0
