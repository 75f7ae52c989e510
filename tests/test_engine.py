"""The compiled core: no copies at the boundary, results independent of the thread count,
and the viscous sum converges to nu times the Laplacian."""
import math
from pathlib import Path

import numpy as np
import pytest

from dasph import _core, engine
from dasph.config import load_scene
from dasph.solver import Simulation

INPUTS = Path(__file__).resolve().parents[1] / "inputs"


def run_ritter(threads, t=1.0, n=800):
    sets = [f"numerics.threads={threads}", f"release.n_particles={n}"]
    sc = load_scene(INPUTS / "ritter.nml", sets)
    engine.set_threads(threads)
    sim = Simulation(sc)
    sim.run_until(t)
    return sim


def test_no_array_is_copied_at_the_fortran_boundary(capfd):
    """The core is built with F2PY_REPORT_ON_ARRAY_COPY: any copy would print a report."""
    sim = run_ritter(1, t=0.3)
    assert sim.steps > 10
    err = capfd.readouterr().err
    assert "copied an array" not in err
    # positive control: a strided (non-contiguous) input does get reported
    x = np.zeros(20)[::2]
    _core.count_nonfinite(x)
    assert "copied an array" in capfd.readouterr().err


def test_buffers_are_updated_in_place():
    u = np.zeros(5)
    v = np.zeros(5)
    ax = np.ones(5)
    ay = np.full(5, 2.0)
    before = (u.ctypes.data, v.ctypes.data)
    _core.predict_velocity(0.5, ax, ay, u, v)
    assert (u.ctypes.data, v.ctypes.data) == before
    np.testing.assert_array_equal(u, 0.5)
    np.testing.assert_array_equal(v, 1.0)
    with pytest.raises(TypeError):
        engine.require(np.zeros(4, np.float32))


def test_one_and_two_threads_give_bit_identical_results():
    """Large enough (24000 particles) that every loop runs threaded (parallel.f90 thresholds)."""
    a = run_ritter(1, t=0.05, n=24000)
    b = run_ritter(2, t=0.05, n=24000)
    assert a.steps > 20
    engine.set_threads(0)
    assert a.steps == b.steps
    for name in ("x", "u", "h", "vol"):
        np.testing.assert_array_equal(getattr(a.p, name), getattr(b.p, name))
    assert a.kernel.hs == b.kernel.hs


@pytest.mark.parametrize("dims, dx, B", [(1, 0.005, 10.0), (2, 0.01, 6.0)])
def test_viscous_sum_converges_to_nu_laplacian(dims, dx, B):
    """Shear wave: along-s velocity U = sin(k s) (1-D) or sin(k y) (2-D) on a uniform lattice.
    The viscous acceleration must be -nu k^2 U, the rate at which a shear wave decays.
    The remaining error is the kernel's consistency error, O((k l)^2 + 1/B^2): 1.3 % (1-D,
    k l = 0.31, B = 10) and 0.9 % (2-D, k l = 0.38, B = 6) here, so 2 % catches any wrong
    constant (the paper's 24/l^3 in 1-D would be 100 % off)."""
    nu, k = 1.3e-3, 2 * math.pi
    g = np.arange(-1.0, 1.0, dx) + dx / 2
    if dims == 1:
        x, y = g.copy(), np.zeros_like(g)
        phase, vol = x, np.full(len(x), 0.5 * dx)
    else:
        X, Y = np.meshgrid(g, g, indexing="ij")
        x, y = X.ravel(), Y.ravel()
        phase, vol = y, np.full(len(x), 0.5 * dx * dx)
    l = B * dx
    U = np.sin(k * phase)
    u, v = U.copy(), np.zeros_like(U)
    kern = engine.Kernel("poly6", dims, l)
    nb = engine.Neighbours()
    nb.build(x, y, len(x), kern.support)
    h = np.zeros(len(x))
    engine.depth_sum(nb, vol, kern, h)
    ax, ay = np.zeros(len(x)), np.zeros(len(x))
    engine.viscous_sum(nb, u, v, vol, h, nu, kern, ax, ay, len(x))
    inner = (np.abs(x) < 1 - 2 * l) & (np.abs(y) < 1 - 2 * l)
    err = np.max(np.abs(ax[inner] + nu * k**2 * U[inner])) / (nu * k**2)
    assert err < 0.02
    assert np.max(np.abs(ay[inner])) < 1e-12 * nu * k**2


@pytest.mark.parametrize("integrator", ["central", "symplectic"])
def test_position_update_energy_growth_on_an_oscillator(integrator):
    """x'' = -omega^2 x with the core's velocity and position updates.  Eq. 39's central
    position update after the explicit eq. 38 multiplies the energy by 1 + (omega dt)^2/2
    per step (the determinant of its update matrix); x += dt U_new (symplectic Euler) keeps
    it bounded within (omega dt) of its start.  This is why settling masses use 'symplectic'."""
    omega, dt, steps = 2.0, 0.05, 2000
    x, v = np.array([1.0]), np.array([0.0])
    y, w = np.zeros(1), np.zeros(1)
    for _ in range(steps):
        ax = -omega**2 * x
        u_old, v_old = v.copy(), w.copy()
        _core.predict_velocity(dt, ax, np.zeros(1), v, w)
        if integrator == "central":
            _core.advance_positions(dt, u_old, v_old, v, w, x, y)
        else:
            _core.drift_positions(dt, v, w, x, y)
    energy = 0.5 * v[0] ** 2 + 0.5 * omega**2 * x[0] ** 2
    e0 = 0.5 * omega**2
    if integrator == "central":
        assert energy / e0 == pytest.approx((1 + (omega * dt) ** 2 / 2) ** steps, rel=0.02)
    else:
        assert abs(energy / e0 - 1) < omega * dt


def test_threads_zero_honours_omp_num_threads(monkeypatch):
    """`numerics threads = 0` takes the user's OMP_NUM_THREADS (several runs sharing a machine
    must not each start a thread per core), and all cores of the process when it is unset."""
    import os
    try:
        monkeypatch.setenv("OMP_NUM_THREADS", "1")
        engine.set_threads(0)
        assert engine.max_threads() == 1
        monkeypatch.delenv("OMP_NUM_THREADS")
        engine.set_threads(0)
        assert engine.max_threads() == len(os.sched_getaffinity(0))
    finally:
        engine.set_threads(0)
