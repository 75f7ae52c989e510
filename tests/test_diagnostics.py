"""Diagnostics (PHYSICS.md s. 9) against values computed by hand on small particle sets."""
import math

import numpy as np
import pytest

from dasph import diagnostics as dg


def test_froude_is_mean_speed_over_root_of_mean_g_h_cos():
    speed = np.array([2.0, 4.0])
    h = np.array([0.1, 0.3])
    cos_t = np.array([1.0, 0.5])
    # mean U = 3; mean g h cos = (0.981 + 1.4715) / 2 = 1.22625
    assert dg.froude(speed, h, cos_t, 9.81) == pytest.approx(3.0 / math.sqrt(1.22625), rel=1e-12)
    assert math.isnan(dg.froude([], [], []))


def test_spreading_angle_from_the_mouth_edges_beyond_the_cutoff():
    mouth, half = 100.0, 1.0
    s = np.array([101.0, 104.0, 105.0, 106.0])
    y = np.array([5.0, 3.0, -5.0, 0.5])
    # particle 1 is inside the 2 m cut-off; particle 3: atan(4 / 5) = 38.66 deg is the largest
    assert dg.spreading_angle(s, y, mouth, half, 2.0) == pytest.approx(math.degrees(math.atan2(4, 5)))
    assert dg.spreading_angle(s[:1], y[:1], mouth, half, 2.0) == 0.0
    assert dg.spreading_angle(np.array([110.0]), np.array([0.3]), mouth, half, 2.0) == 0.0


def test_lateral_force_split_averages_both_sides_with_outward_positive():
    y = np.array([1.0, 2.0, -1.0, -3.0])
    fp = np.array([10.0, 5.0, -12.0, -1.0])   # outward on both sides
    ff = np.array([-2.0, -1.0, 4.0, 0.0])     # inward on both sides
    ft = np.zeros(4)
    out = dg.lateral_force_split(y, fp, ff, ft)
    assert out["pressure"] == pytest.approx(0.5 * (15.0 + 13.0))
    assert out["friction"] == pytest.approx(0.5 * (-3.0 - 4.0))
    assert out["turbulence"] == 0.0


def test_deposit_summary_extent_peak_and_share_beside_mouth():
    gs = 0.5
    S, Y = np.meshgrid(np.arange(0, 10 + gs / 2, gs), np.arange(-4, 4 + gs / 2, gs))
    H = np.zeros_like(S)
    H[(S >= 2) & (S <= 6) & (np.abs(Y) <= 1)] = 0.1     # 9 x 5 nodes in front of the mouth
    H[(S == 2.5) & (np.abs(Y) == 2.0)] = 0.05           # two nodes beside the mouth
    H[(S == 4.0) & (Y == 0.0)] = 0.3
    out = dg.deposit_summary(S, Y, H, mouth=2.0, half_width=1.0, threshold=0.02)
    assert out["length"] == pytest.approx(4.0) and out["width"] == pytest.approx(4.0)
    assert out["max_depth"] == pytest.approx(0.3) and out["s_of_max_depth"] == pytest.approx(4.0)
    total = (44 * 0.1 + 0.3 + 2 * 0.05) * gs * gs
    assert out["volume"] == pytest.approx(total)
    assert out["share_beside_mouth"] == pytest.approx(2 * 0.05 * gs * gs / total)


@pytest.mark.parametrize("turbulence", ["hungr", "printed"])
def test_lateral_forces_are_the_accelerations_the_solver_applied(turbulence):
    """diagnostics.lateral_forces after a step equals, per side, the pressure acceleration the
    pressure term added in that step and the velocity change basal friction made (captured
    inside the step), times the particle masses; its Coulomb part is gn tan(phi) against the
    tentative velocity and its turbulent part the implicit step of the Voellmy drag c |U|^2
    (c = g/(xi h) or gn/xi)."""
    from dasph.config import build_scene
    from dasph.solver import Simulation
    from dasph.terms import BasalFriction, EarthPressure

    sc = build_scene({
        "scene": {"dims": 2, "t_end": 1.0},
        "material": {"rheology": "voellmy", "rho": 2000.0, "phi_bed": [20.0], "r_u": 0.2, "xi": 200.0,
                     "turbulence": turbulence, "earth_pressure": True, "phi_int": 35.0},
        "topography": {"seg_length": [20.0], "seg_slope": [30.0], "s_start": -5.0},
        "release": {"s_min": -1.0, "s_max": 0.0, "y_min": -0.5, "y_max": 0.5, "depth": 0.3, "spacing": 0.05},
        "numerics": {"B": 3.0, "threads": 1},
    })
    sim = Simulation(sc)
    sim.reorder_every = 10 ** 9  # keep the particle order, so the captured arrays stay aligned
    pg = next(t for t in sim.terms if isinstance(t, EarthPressure))
    fric = next(t for t in sim.terms if isinstance(t, BasalFriction))
    seen = {}
    drive, resist = pg.drive, fric.resist

    def capture_drive(s, dt):
        before = s.ay.copy()
        drive(s, dt)
        seen["ay"] = s.ay - before

    def capture_resist(s, dt):
        nf = s.p.n_fluid
        u0, v0 = s.p.u[:nf].copy(), s.p.v[:nf].copy()
        resist(s, dt)
        seen.update(u0=u0, v0=v0, dv=(s.p.v[:nf] - v0) / dt, dt=dt)

    pg.drive, fric.resist = capture_drive, capture_resist
    for _ in range(40):
        sim.step()
    nf = sim.p.n_fluid
    mass = sc.material.rho * sim.p.vol[:nf]
    y = sim.p.y[:nf]
    mask = sim.p.x[:nf] > np.median(sim.p.x[:nf])  # the front half, as the monitor passes the mouth's
    got = dg.lateral_forces(sim, mask)
    want_p = dg.lateral_force_split(y[mask], (mass * seen["ay"])[mask], np.zeros(mask.sum()), np.zeros(mask.sum()))
    assert abs(want_p["pressure"]) > 1e-3  # the check has something to compare
    assert got["pressure"] == pytest.approx(want_p["pressure"], rel=1e-12, abs=1e-12)
    total = dg.lateral_force_split(y[mask], np.zeros(mask.sum()), (mass * seen["dv"])[mask], np.zeros(mask.sum()))
    assert abs(total["friction"]) > 1e-3
    assert got["friction"] + got["turbulence"] == pytest.approx(total["friction"], rel=1e-9)
    # the parts against the Voellmy law on the tentative velocity U*
    (_, ay_c), (_, ay_t) = fric.accelerations(sim)
    u0, v0, dt = seen["u0"], seen["v0"], seen["dt"]
    speed = np.hypot(u0, v0)
    dw = dt * sim.gn * fric.tan_phi
    moving = speed > 2 * dw
    assert moving.sum() > 0.9 * nf
    np.testing.assert_allclose(ay_c[moving], (-sim.gn * fric.tan_phi * v0 / speed)[moving], rtol=0, atol=1e-8)
    w = (speed - dw)[moving]
    c = (sim.gn[moving] / 200.0 if turbulence == "printed" else 9.81 / (200.0 * sim.p.h[:nf][moving]))
    # the implicit drag step w' = w - dt c w'^2 of PHYSICS.md s. 5 (solved here in closed form),
    # which is c w^2 to first order
    w_new = 2 * w / (1 + np.sqrt(1 + 4 * dt * c * w))
    np.testing.assert_allclose(ay_t[moving], -(w - w_new) / dt * (v0 / speed)[moving], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ay_t[moving], -c * w ** 2 * (v0 / speed)[moving], rtol=0.1, atol=1e-9)


def test_energy_regrowth_flags_a_stopped_mass_that_surges_and_nothing_else():
    t = np.linspace(0.0, 20.0, 401)
    ke = 1e6 * np.exp(-0.5 * (t - 5.0) ** 2)              # a flow that peaks at 5 s and stops
    speed = np.sqrt(ke / 1e4)
    assert dg.energy_regrowth(t, ke, speed) is None        # decays to rest: no surge
    # the same flow that surges at 14 s: 1 % of the peak grows to 20 % after it had nearly stopped
    surged = ke + 2e5 * np.exp(-((t - 14.0) / 0.3) ** 2) + 1e4
    r = dg.energy_regrowth(t, surged, speed)
    assert r is not None and r["t_high"] == pytest.approx(14.0, abs=0.05)
    low = np.argmin(np.where((t > 5.0) & (t < 14.0), surged, np.inf))
    assert r["kinetic_low"] == pytest.approx(surged[low], rel=1e-12) and r["t_low"] == pytest.approx(t[low])
    assert r["growth"] == pytest.approx(surged.max(where=t > 10, initial=0) / surged[low], rel=1e-9)
    # a rise below the factor, or before the mass has slowed to rest_fraction of its peak, is no surge
    small = ke + 1.5e4 * np.exp(-((t - 14.0) / 0.3) ** 2) + 1e4
    assert dg.energy_regrowth(t, small, speed) is None     # 1e4 -> 2.5e4: 2.5-fold, below 3
    assert dg.energy_regrowth(t, surged, speed, rest_fraction=1e-3) is None  # never below 0.1 % of the peak
    # a last flicker of a deposit at rest, 20-fold but at 1e-8 of the peak, is not counted
    flicker = np.where(t < 12.0, ke, 1e-3) + np.where(t > 15.0, 2e-2, 0.0)
    assert dg.energy_regrowth(t, flicker, speed) is None
    unfloored = dg.energy_regrowth(t, flicker, speed, floor=0.0)   # what the floor leaves out
    assert unfloored is not None and unfloored["growth"] > 20 and unfloored["kinetic_high"] < 1e-7 * ke.max()


def _poly6_2d(r, l):
    """The 2-D poly6 depth kernel, written out: 4 (l^2 - r^2)^3 / (pi l^8) inside r < l."""
    return np.where(r < l, 4.0 * np.clip(l * l - r * r, 0.0, None) ** 3 / (math.pi * l ** 8), 0.0)


@pytest.mark.parametrize("own_lengths", [False, True])
def test_deposit_depth_stays_between_the_channel_walls_and_keeps_the_volume(rng, own_lengths):
    """A channel 3 m wide with walls up to s = 10 m (periodic sides), particles in it within a
    support of its walls and more beside the mouth whose kernels reach behind the walls:
    no depth behind the walls, the volume of the plain kernel sum kept to rounding, and against brute force the depth
    in the channel is the periodic-image sum and the basin's the kernel sum with each
    particle beside the mouth weighted by the share of its kernel in front of the walls;
    with one global smoothing length and with each particle's own."""
    from dasph import engine
    w, s_wall, gs = 3.0, 10.0, 0.1
    n_in, n_out = 300, 60
    s = np.concatenate([rng.uniform(6.0, s_wall, n_in), rng.uniform(s_wall, s_wall + 1.0, n_out)])
    y = np.concatenate([rng.uniform(-0.5 * w, 0.5 * w, n_in),
                        rng.choice([-1, 1], n_out) * rng.uniform(0.5 * w, 0.5 * w + 2.0, n_out)])
    vol = rng.uniform(0.01, 0.02, len(s))
    lengths = rng.uniform(0.6, 0.9, len(s)) if own_lengths else np.full(len(s), 0.9)
    kernel = engine.Kernel("poly6", 2, 0.9, lengths if own_lengths else None)
    S, Y = np.meshgrid(np.arange(4.0, 13.0, gs), (np.arange(-50, 50) + 0.5) * gs)
    H = dg.walled_depth(S, Y, s, y, vol, kernel, s_wall, w)
    behind = (S < s_wall) & (np.abs(Y) > 0.5 * w)
    assert H[behind].max() == 0.0
    plain = engine.depth_at_points(S.ravel(), Y.ravel(), s, y, vol, kernel).reshape(S.shape)
    # the volume the plain kernel sum holds on this grid (the volume to its quadrature), to rounding
    assert H.sum() == pytest.approx(plain.sum(), rel=1e-12)
    assert H.sum() * gs * gs == pytest.approx(vol.sum(), rel=1e-4)
    # brute force, particle by particle on every node
    ref = np.zeros_like(S)
    for j, l in enumerate(lengths):
        if j < n_in:  # in the channel: the particle and its images across the walls
            ref += vol[j] * np.where(~behind, _poly6_2d(np.hypot(S - s[j], Y - y[j]), l), 0.0)
            for m in (-1, 1):  # the images act in the channel only (no walls past s_wall)
                k = _poly6_2d(np.hypot(S - s[j], Y - (y[j] + m * w)), l)
                ref += vol[j] * np.where((S < s_wall) & ~behind, k, 0.0)
        else:
            k = _poly6_2d(np.hypot(S - s[j], Y - y[j]), l)
            ref += vol[j] * np.where(~behind, k, 0.0) * k.sum() / k[~behind].sum()
    np.testing.assert_allclose(H, ref, rtol=1e-9, atol=1e-12 * ref.max())
    # the plain kernel sum, which this replaces, puts depth behind the walls
    assert plain[behind].max() > 0.1 * plain.max()
