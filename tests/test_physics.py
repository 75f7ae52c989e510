"""Quasi-2-D physics against analytic answers (PHYSICS.md ss. 4-6)."""
import math

import numpy as np
import pytest

from dasph import _core
from dasph.config import build_scene
from dasph.solver import Simulation

G = 9.81


def layer(slope=0.0, rheology="frictionless", length=100.0, depth=1.0, spacing=0.25, u0=0.0, **material):
    return build_scene({
        "scene": {"dims": 1, "t_end": 10.0},
        "material": {"rheology": rheology, **material},
        "topography": {"seg_length": [4000.0], "seg_slope": [slope], "s_start": -2000.0},
        "release": {"s_min": -length / 2, "s_max": length / 2, "depth": depth, "spacing": spacing, "u0": u0},
        "numerics": {"B": 10.0},
    })


def middle(sim):
    """Index of the particle nearest the centre of the layer."""
    nf = sim.p.n_fluid
    return int(np.argmin(np.abs(sim.p.x[:nf] - np.median(sim.p.x[:nf]))))


def test_frictionless_mass_on_incline_accelerates_at_g_sin_theta():
    theta = 25.0
    sim = Simulation(layer(slope=theta))
    i = middle(sim)
    s0 = sim.p.x[i]
    sim.run_until(1.5)
    a = G * math.sin(math.radians(theta))
    assert sim.p.u[i] == pytest.approx(a * sim.t, rel=1e-10)
    # the central-difference update is exact for a constant acceleration
    assert sim.p.x[i] - s0 == pytest.approx(0.5 * a * sim.t**2, rel=1e-10)


def test_coulomb_layer_on_flat_bed_stops_after_u0_over_g_tan_phi():
    phi, u0 = 20.0, 5.0
    sim = Simulation(layer(rheology="voellmy", phi_bed=[phi], u0=u0, length=200.0))
    i = middle(sim)
    s0 = sim.p.x[i]
    decel = G * math.tan(math.radians(phi))
    t_stop = u0 / decel
    sim.run_until(0.5 * t_stop)
    assert sim.p.u[i] == pytest.approx(u0 - decel * sim.t, rel=1e-10)
    sim.run_until(t_stop - 0.02)
    assert sim.p.u[i] > 0
    sim.run_until(t_stop + 0.02)
    assert sim.p.u[i] == 0.0
    sim.run_until(t_stop + 1.0)  # and it stays stopped
    assert sim.p.u[i] == 0.0
    assert sim.p.x[i] - s0 == pytest.approx(u0**2 / (2 * decel), rel=2e-3)


def test_uniform_voellmy_flow_reaches_terminal_velocity():
    theta, phi, xi = 30.0, 20.0, 200.0
    sim = Simulation(layer(slope=theta, rheology="voellmy", phi_bed=[phi], xi=xi, length=600.0,
                           spacing=0.5))
    i = middle(sim)
    sim.run_until(25.0)
    h = sim.p.h[i]
    drive = math.sin(math.radians(theta)) - math.cos(math.radians(theta)) * math.tan(math.radians(phi))
    u_terminal = math.sqrt(xi * h * drive)
    assert sim.p.u[i] == pytest.approx(u_terminal, rel=2e-3)


def test_layer_gentler_than_its_friction_angle_never_moves(tmp_path):
    """A trapezoidal pile (surface slopes 0.3) on a 10 deg bed with 30 deg friction."""
    spacing = 0.1
    s = np.arange(-10.0, 10.0, spacing) + spacing / 2
    h = np.clip(np.minimum(s + 10.0, 10.0 - s) * 0.3, 0, 1.5)
    (tmp_path / "pile.csv").write_text("s,h\n" + "\n".join(f"{a},{b}" for a, b in zip(s, h)))
    sc = build_scene({
        "scene": {"dims": 1, "t_end": 5.0},
        "material": {"rheology": "voellmy", "phi_bed": [30.0]},
        "topography": {"seg_length": [400.0], "seg_slope": [10.0], "s_start": -200.0},
        "release": {"kind": "file", "file": "pile.csv", "spacing": spacing},
    }, tmp_path / "scene.nml")
    sim = Simulation(sc)
    x0 = sim.p.x.copy()
    sim.run_until(5.0)
    assert sim.steps > 100
    assert np.max(np.abs(sim.p.x - x0)) == 0.0
    assert np.max(np.abs(sim.p.u)) == 0.0


def bounds(phi_int, phi_b, kx=1.0):
    tan_b = np.array([math.tan(math.radians(phi_b))])
    out = [np.zeros(1) for _ in range(4)]
    _core.earth_pressure_bounds(math.cos(math.radians(phi_int)) ** 2, tan_b, np.array([kx]), *out)
    return [o[0] for o in out]


@pytest.mark.parametrize("phi", [20.0, 32.0, 40.0])
def test_earth_pressure_bounds_reduce_to_rankine_without_basal_friction(phi):
    ka, kp, kya, kyp = bounds(phi, 0.0)
    s = math.sin(math.radians(phi))
    assert ka == pytest.approx((1 - s) / (1 + s), rel=1e-12)
    assert kp == pytest.approx((1 + s) / (1 - s), rel=1e-12)
    # across the motion with k_x = 1 and phi_b = 0 both bounds are 1 (isotropic)
    assert kya == pytest.approx(1.0) and kyp == pytest.approx(1.0)


def test_earth_pressure_bounds_match_savage_hutter_with_basal_friction():
    phi_int, phi_b = 40.0, 30.0
    ci, cb = math.cos(math.radians(phi_int)), math.cos(math.radians(phi_b))
    root = math.sqrt(1 - ci**2 / cb**2)
    ka, kp, _, _ = bounds(phi_int, phi_b)
    assert ka == pytest.approx(2 * (1 - root) / ci**2 - 1, rel=1e-12)
    assert kp == pytest.approx(2 * (1 + root) / ci**2 - 1, rel=1e-12)
    kx = 1.7
    _, _, kya, kyp = bounds(phi_int, phi_b, kx)
    r = math.sqrt((kx - 1) ** 2 + 4 * math.tan(math.radians(phi_b)) ** 2)
    assert kya == pytest.approx(0.5 * (kx + 1 - r)) and kyp == pytest.approx(0.5 * (kx + 1 + r))


@pytest.mark.parametrize("rate, which", [(+0.5, "active"), (-0.5, "passive")])
def test_kx_reaches_active_in_extension_and_passive_in_compression(rate, which):
    phi_int, phi_b, C, dt = 35.0, 25.0, 200.0, 1e-3
    n = 3
    kx, ky = np.ones(n), np.ones(n)
    tan_b = np.full(n, math.tan(math.radians(phi_b)))
    ex, ey = np.ones(n), np.zeros(n)
    dudx = np.full(n, rate)
    zero = np.zeros(n)
    ka, kp, _, _ = bounds(phi_int, phi_b)
    history = []
    for _ in range(200):
        _core.earth_pressure_update(dt, C, math.cos(math.radians(phi_int)) ** 2, tan_b, ex, ey,
                                    dudx, zero, zero, zero, kx, ky)
        history.append(kx[0])
    # the approach is gradual (k changes by C * rate * dt per step), then held at the bound
    assert history[0] == pytest.approx(1.0 - C * rate * dt)
    assert kx[0] == pytest.approx(ka if which == "active" else kp, rel=1e-12)
    assert np.all(np.diff(history) * -np.sign(rate) >= 0)
