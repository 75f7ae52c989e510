"""Barrier line loads from kernel-interpolated fields (PHYSICS.md s. 9): hand-computed
values on small synthetic particle sets, periodic images, the running mean and the design
value, and the recorded series of a run."""
import dataclasses
import json
import math

import numpy as np
import pytest

from dasph import diagnostics as dg
from dasph.engine import Kernel

RHO, ALPHA = 2000.0, 1.5


def poly6_1d(r, l):
    return np.where(np.abs(r) < l, 35 / (32 * l) * (1 - np.minimum(np.abs(r) / l, 1) ** 2) ** 3, 0.0)


def poly6_2d(r, l):
    return np.where(r < l, 4 / (math.pi * l**2) * (1 - np.minimum(r / l, 1) ** 2) ** 3, 0.0)


def test_1d_line_load_by_hand_only_oncoming_flow_loads():
    # three particles near the line s = 10 (l = 1): at 9.5 (V 0.2, u 3), 10.25 (V 0.1, u -1), 11.5 (out of reach)
    s, u, vol = np.array([9.5, 10.25, 11.5]), np.array([3.0, -1.0, 7.0]), np.array([0.2, 0.1, 0.3])
    k = Kernel("poly6", 1, 1.0)
    h, un, q = dg.line_loads(s, np.zeros(3), u, vol, k, [10.0, 20.0], 0.0, 0.1, 1, RHO, ALPHA)
    w1 = 35 / 32 * (1 - 0.25) ** 3          # r = 0.5
    w2 = 35 / 32 * (1 - 0.0625) ** 3        # r = 0.25
    h_want = 0.2 * w1 + 0.1 * w2
    u_want = (0.2 * w1 * 3 - 0.1 * w2) / h_want
    assert h[0, 0] == pytest.approx(h_want, rel=1e-13)
    assert un[0, 0] == pytest.approx(u_want, rel=1e-13)
    assert q[0, 0] == pytest.approx(ALPHA * RHO * h_want * u_want**2, rel=1e-13)
    assert h[1, 0] == 0.0 and q[1, 0] == 0.0  # nothing within reach of s = 20
    # flow away from the barrier does not load it
    _, un2, q2 = dg.line_loads(s, np.zeros(3), -u, vol, k, [10.0], 0.0, 0.1, 1, RHO, ALPHA)
    assert un2[0, 0] == pytest.approx(-u_want) and q2[0, 0] == 0.0


def test_2d_line_load_at_sample_points_equals_brute_force_with_periodic_images(rng=np.random.default_rng(5)):
    n, l, w = 60, 0.4, 1.0
    s, y = rng.uniform(1.5, 2.5, n), rng.uniform(-0.5, 0.5, n)
    u, vol = rng.normal(2.0, 1.5, n), rng.uniform(0.001, 0.003, n)
    k = Kernel("poly6", 2, l)
    lines = np.array([2.0, 2.3])
    ny, dy = 10, 0.1
    y0 = -0.45
    ys = y0 + dy * np.arange(ny)
    # periodic sides hold upstream of s = 2.2: those particles also act through images at y +- w
    h, un, q = dg.line_loads(s, y, u, vol, k, lines, y0, dy, ny, RHO, ALPHA, period=w, s_periodic=2.2)
    periodic = s < 2.2
    S = np.concatenate([s, s[periodic], s[periodic]])
    Y = np.concatenate([y, y[periodic] + w, y[periodic] - w])
    U = np.concatenate([u, u[periodic], u[periodic]])
    V = np.concatenate([vol, vol[periodic], vol[periodic]])
    for kl, line in enumerate(lines):
        W = poly6_2d(np.hypot(line - S[None, :], ys[:, None] - Y[None, :]), l)
        hb = (V * W).sum(1)
        ub = (V * U * W).sum(1) / hb
        np.testing.assert_allclose(h[kl], hb, rtol=1e-12)
        np.testing.assert_allclose(un[kl], ub, rtol=1e-12)
        np.testing.assert_allclose(q[kl], ALPHA * RHO * hb * np.maximum(ub, 0) ** 2, rtol=1e-12)
    # without the images the samples near the sides lose the particles beyond the seam
    h0, _, _ = dg.line_loads(s, y, u, vol, k, lines, y0, dy, ny, RHO, ALPHA)
    assert h0[0, 0] < h[0, 0]


def test_uniform_lattice_gives_the_uniform_line_load():
    """A uniform layer (depth 0.3 m, 2 m/s) on a lattice: q = alpha rho h U^2 within the
    lattice sum's error (l = 4 spacings)."""
    d = 0.05
    g = np.arange(-40, 41) * d
    S, Y = np.meshgrid(g, g, indexing="ij")
    vol = np.full(S.size, 0.3 * d * d)
    h, un, q = dg.line_loads(S.ravel(), Y.ravel(), np.full(S.size, 2.0), vol, Kernel("poly6", 2, 4 * d),
                             [0.0, 0.013], -0.5, 0.1, 11, RHO, ALPHA)
    np.testing.assert_allclose(h, 0.3, rtol=2e-3)
    np.testing.assert_allclose(un, 2.0, rtol=1e-12)
    np.testing.assert_allclose(q, ALPHA * RHO * 0.3 * 4.0, rtol=2e-3)


def test_running_mean_and_design_value_by_hand():
    # interval means over (0, 0.1], (0.1, 0.2], ...: a spike of 3 in (0.2, 0.3], then 1 from 0.8 on
    t = np.round(np.arange(1, 16) * 0.1, 12)
    v = np.zeros(15)
    v[2] = 3.0
    v[8:] = 1.0
    m = dg.running_mean(t, v, 0.4)
    assert m[2] == pytest.approx(3 * 0.1 / 0.4)  # (-0.1, 0.3]: before t0 = 0 the load is 0
    assert m[5] == pytest.approx(3 * 0.1 / 0.4)  # (0.2, 0.6]
    assert m[6] == pytest.approx(0.0, abs=1e-12)  # (0.3, 0.7]: the spike is gone
    assert m[9] == pytest.approx(2 * 0.1 / 0.4)  # (0.6, 1.0]
    assert m[14] == pytest.approx(1.0)
    # a window that is not a multiple of the interval: (0.15, 0.3] holds half of (0.1, 0.2]
    assert dg.running_mean(t, v, 0.15)[2] == pytest.approx(3 * 0.1 / 0.15)
    assert dg.running_mean(t, v, 0.25)[3] == pytest.approx(3 * 0.1 / 0.25)  # (0.15, 0.4]
    f, tf = dg.design_load(t, v, 0.4)
    assert f == pytest.approx(1.0) and tf > 1.2 - 1e-9  # the spike (0.75) does not set it
    f, tf = dg.design_load(t, v, 0.1)
    assert f == pytest.approx(3.0) and tf == pytest.approx(0.3)  # it does with a window as short as a record
    # along the other axes independently
    m2 = dg.running_mean(t, np.stack([v, 2 * v], axis=1), 0.4)
    np.testing.assert_allclose(m2[:, 1], 2 * m)
    f, tf = dg.design_load([], [], 0.5)
    assert f == 0.0 and math.isnan(tf)


def channel_scene(y_min, y_max, free_field=True):
    """A 0.6 m periodic channel on 20 deg ending at s = 1.5 m, with a release off its centre."""
    from dasph.config import build_scene
    return build_scene({
        "scene": {"dims": 2, "t_end": 1.8},
        "material": {"rheology": "voellmy", "phi_bed": [5.0], "xi": 500.0},
        "topography": {"seg_length": [12.0], "seg_slope": [20.0], "s_start": -1.0, "channel_end": 1.5,
                       "channel_width": 0.6, "basin_width": 6.0},
        "release": {"s_min": -0.5, "s_max": 0.0, "y_min": y_min, "y_max": y_max, "depth": 0.1, "spacing": 0.025},
        "boundaries": {"periodic_sides": True},
        "numerics": {"B": 4.0, "threads": 1},
        "monitor": {"barrier_lines": [0.0, 1.0], "free_field": free_field, "free_field_form": "confined"},
        "output": {"plots": False},
    })


def test_confined_free_field_keeps_the_channel_and_agrees_with_its_mirror_image(tmp_path):
    from dasph.runner import free_field_scenes, run_scene
    runs = []
    for k, (lo, hi) in enumerate([(-0.3, 0.1), (-0.1, 0.3)]):
        sc = free_field_scenes(channel_scene(lo, hi))["free_field"]
        assert sc.boundaries.periodic_until == pytest.approx(11.0)  # to the end of the bed
        res = run_scene(sc, tmp_path / str(k), progress=False, log=lambda *a: None)
        assert "basin_edge" not in res.summary["active_terms"]
        runs.append(res)
    for res in runs:
        sim = res.sim
        nf = sim.p.n_fluid
        assert sim.p.x[:nf].max() > 1.5 + 1.0  # the flow passed both lines ...
        assert np.abs(sim.p.y[:nf]).max() <= 0.3 + 1e-12  # ... confined to the channel's width
    a, b = (r.loads.series() for r in runs)
    assert len(a["t"]) == len(b["t"]) and len(a["t"]) > 10
    scale = a["q"].max()
    assert scale > 0
    assert np.abs(a["q"] - a["q"][:, :, ::-1]).max() > 0.05 * scale  # the release off centre: q(y) is not even
    # the mirror image's local loads are this run's with y reversed (the sample points are symmetric)
    np.testing.assert_allclose(b["q"][:, :, ::-1], a["q"], rtol=0, atol=1e-9 * scale)
    for fa, fb in zip(runs[0].summary["impact_force"], runs[1].summary["impact_force"]):
        assert fb["F_per_width_max"] == pytest.approx(fa["F_per_width_max"], rel=1e-9)
        assert fa["F_per_width_max"] > 0


def test_run_writes_the_line_load_series_design_values_ratio_and_volume_flux(tmp_path):
    """A spreading run with both free fields: impact_force.csv holds each line's series, the
    design value is the maximum of its running mean; through the confined free field's lines
    the recorded flux (channel-width mean of h U_n, times the width, over time) carries the
    volume found past the line at the end."""
    from dasph.output import read_line_loads
    from dasph.runner import run_scene
    sc = channel_scene(-0.3, 0.3)
    sc = dataclasses.replace(sc, monitor=dataclasses.replace(sc.monitor, free_field_form="both"))
    messages = []
    res = run_scene(sc, tmp_path, progress=False, log=messages.append)
    s = res.summary
    assert {r["distance"] for r in s["impact_force_ratio"]} == {0.0, 1.0}
    # each companion's per-line loads are in its own log; the main log has its own two and one
    # line per companion
    def per_line(lines):
        return [m for m in lines if " m past the mouth: max line load" in m or "m past the mouth: no load" in m]
    assert len(per_line(messages)) == 2, messages
    for folder, name in (("free_field", "confined quasi-3-D free field"), ("free_field_2d", "quasi-2-D free field")):
        mine = [m for m in messages if m.startswith(f"dasph: {name} (")]
        assert len(mine) == 1 and mine[0].endswith(f"its log: {tmp_path / folder / 'run.log'}"), messages
        assert len(per_line((tmp_path / folder / "run.log").read_text().splitlines())) == 2
    assert (tmp_path / "impact_force_ratio.csv").exists() and (tmp_path / "free_field_2d" / "summary.json").exists()
    assert s["free_field_reference"] == "confined quasi-3-D" and len(s["free_field_consistency"]) == 2
    for folder in (tmp_path, tmp_path / "free_field", tmp_path / "free_field_2d"):
        series = read_line_loads(folder)
        summary = json.loads((folder / "summary.json").read_text())
        for row in summary["impact_force"]:
            ser = series[row["distance"]]
            assert row["F_per_width_max"] == pytest.approx(ser["q_running_mean_N_per_m"].max(), rel=1e-5)
            assert row["F_per_width_max"] > 0
            assert row["q_peak_max"] >= row["F_per_width_max"] * (1 - 1e-9)
    for r in s["impact_force_ratio"]:
        assert r["ratio"] == pytest.approx(r["F3d"] / r["Ffree"])
    # volume flux through the confined free field's lines: each particle has carried across a
    # line the share of the kernel's marginal along s behind it (the 2-D poly6 integrated over y)
    ff = read_line_loads(tmp_path / "free_field")
    with np.load(sorted((tmp_path / "free_field" / "snapshots").glob("*.npz"))[-1]) as z:
        fluid = z["kind"] == 0
        s_end, vol = z["s"][fluid], z["V"][fluid]
    l = json.loads((tmp_path / "free_field" / "summary.json").read_text())["smoothing_length_final"]
    x = np.linspace(-l, l, 2001)
    yq = np.linspace(-l, l, 4001)
    marginal = poly6_2d(np.hypot(x[:, None], yq[None, :]), l).sum(1) * (yq[1] - yq[0])
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (marginal[1:] + marginal[:-1]) * np.diff(x))])
    assert cdf[-1] == pytest.approx(1.0, rel=1e-4)
    for d in (0.0, 1.0):
        ser = ff[d]
        dt = np.diff(np.concatenate([[0.0], ser["t"]]))
        through = 0.6 * np.sum(ser["h_mean_m"] * ser["Un_mean_m_per_s"] * dt)
        past = np.sum(vol * np.interp(s_end - (1.5 + d), x, cdf, left=0.0, right=1.0))
        assert through == pytest.approx(past, rel=0.015), d  # measured 0.1 % and 0.8 % (l changes over the run)
