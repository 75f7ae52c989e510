"""The design report of a user's scene (inputs/example_site.nml, coarse: 120 particles, at
rest after about 20 s): per barrier line the load series with its depth and speed, the
volume past the line, the deposit; the deposit grid's volume; summary.json strict and
honest about what was written; and the small figure defects (sensor legend, empty ratio
axis)."""
import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from dasph import plots
from dasph.cli import main
from dasph.config import load_scene

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "inputs" / "example_site.nml"
COARSE = ["release.spacing=0.5", "numerics.B=3.0", "numerics.threads=1", "output.every=4.0"]


def run(out, *extra):
    sets = [a for s in COARSE + list(extra) for a in ("--set", s)]
    return main(["run", str(SITE), "--out", str(out), "--quiet", "--no-plots", *sets])


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site") / "run"
    assert run(out) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_the_deposit_grid_of_a_run_at_rest_holds_the_released_volume(site):
    out, summary = site
    assert summary["came_to_rest"] and summary["deposit"]["at_rest"]
    released = 10.0 * 3.0 * 1.6667  # the box of the scene file
    assert summary["initial_volume"] == pytest.approx(released, rel=1e-9)
    assert summary["deposit"]["volume"] == pytest.approx(released, rel=2e-3)  # the grid's Riemann sum


def test_summary_is_strict_json_and_lists_the_snapshots_written(site):
    out, summary = site
    text = (out / "summary.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    written = sorted((out / "snapshots").glob("*.npz"))
    assert len(summary["snapshot_times"]) == len(written)
    with np.load(written[-1]) as z:
        assert float(z["t"]) == pytest.approx(summary["snapshot_times"][-1]) == pytest.approx(summary["t_final"])
    assert summary["t_final"] < 60.0  # stopped at rest, before t_end


def test_particles_held_on_the_mouth_line_are_counted_once(site):
    _, summary = site
    assert 0 <= summary["particles_held_on_mouth_line"] <= summary["particles"]
    assert summary["mouth_line_hold_events"] >= summary["particles_held_on_mouth_line"]


def test_the_design_report_gives_per_line_loads_with_depth_speed_and_crossed_volume(site):
    out, summary = site
    d = np.genfromtxt(out / "design_report.csv", delimiter=",", names=True)
    report = summary["barrier_design"]
    assert [r["distance_m"] for r in report] == [5.0, 10.0, 15.0]
    with np.load(sorted((out / "snapshots").glob("*.npz"))[-1]) as z:
        fluid = z["kind"] == 0
        s, V = z["s"][fluid], z["V"][fluid]
    mouth = 31.745
    for r in report:
        sel = d["distance_m"] == r["distance_m"]
        q = d["line_load_running_mean_kN_per_m"][sel]  # the design value is its maximum
        assert r["line_load_max_kN_per_m"] == pytest.approx(q.max(), rel=1e-5)
        impact = next(x for x in summary["impact_force"] if x["distance"] == r["distance_m"])
        assert r["line_load_max_kN_per_m"] * 1000 == pytest.approx(impact["F_per_width_max"], rel=1e-5)
        if q.max() > 0:
            i = int(np.argmax(q))
            assert r["t_of_max_s"] == pytest.approx(d["t_s"][sel][i], rel=1e-5)
            assert r["depth_at_max_m"] == pytest.approx(d["depth_m"][sel][i], rel=1e-5)
            assert r["speed_at_max_m_per_s"] == pytest.approx(d["speed_m_per_s"][sel][i], rel=1e-5)
        # the volume past the line at rest, summed over the final snapshot's particles
        assert r["volume_crossed_m3"] == pytest.approx(V[s > mouth + r["distance_m"]].sum(), rel=1e-6, abs=1e-9)
        assert r["at_rest"]
        # the static load of the deposit height: 0.5 rho g cos(5 deg) h^2
        h = r["deposit_height_m"]
        assert r["static_load_kN_per_m"] == pytest.approx(0.5 * 2000 * 9.81 * math.cos(math.radians(5)) * h * h / 1e3,
                                                          rel=1e-9)
    near, far = report[0], report[2]
    assert near["line_load_max_kN_per_m"] > 0 and near["volume_crossed_m3"] > far["volume_crossed_m3"]


def test_a_run_that_ends_before_rest_says_so(tmp_path, capsys):
    assert run(tmp_path / "short", "scene.t_end=3.0") == 0
    summary = json.loads((tmp_path / "short" / "summary.json").read_text())
    assert not summary["came_to_rest"] and not summary["deposit"]["at_rest"]
    assert any("shows a flow, not its deposit" in w for w in summary["warnings"])
    assert "dasph: warning: the run ended at t = 3 s" in capsys.readouterr().out


def test_the_sensor_legend_gives_the_sensor_position_in_metres(tmp_path, monkeypatch):
    sc = load_scene(SITE, ["output.sensor_s=33.49", "output.sensor_y=0.0"])
    (tmp_path / "sensors.csv").write_text("t,h_s33.49_y0\n0,0\n1,0.25\n")
    seen = {}
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, **kw: seen.setdefault("labels", [
        t.get_text() for t in fig.axes[0].get_legend().get_texts()]))
    plots.sensor_depths(sc, tmp_path)
    assert seen["labels"] == ["s = 33.49 m, y = 0 m (peak 0.25 m)"]


def test_a_ratio_with_no_load_on_either_side_draws_no_empty_axis_and_no_warning(tmp_path):
    sc = load_scene(SITE)
    (tmp_path / "impact_force_ratio.csv").write_text(
        "distance_m,F_per_width_3d_N_per_m,F_per_width_free_field_N_per_m,ratio,q_peak_3d_N_per_m,"
        "q_peak_free_field_N_per_m,F_per_width_free_field_2d_N_per_m,ratio_2d\n5,0,0,nan,0,0,0,nan\n10,0,0,nan,0,0,0,nan\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert plots.impact_force_ratio(sc, tmp_path).is_file()


def test_deposit_contours_are_fine_where_shallow_and_coarser_where_deep():
    levels, stated = plots.contour_levels(0.15, 0.02)
    assert np.allclose(levels, np.arange(0.02, 0.15, 0.02)) and stated == "contours every 0.02 m"
    levels, stated = plots.contour_levels(2.4, 0.02)
    assert np.allclose(levels[:10], np.arange(1, 11) * 0.02) and len(levels) <= 20
    assert stated == "contours every 0.02 m up to 0.2 m, then every 0.25 m"  # (2.4 - 0.2) / 0.25 <= 10 lines
    assert np.allclose(np.diff(levels[9:]), 0.25)


def test_every_record_names_the_dasph_version_and_commit_that_wrote_it(site):
    """resolved.nml opens with a comment line naming the build; the CSV records stay plain
    (a '#' line above the header is taken as the header by np.genfromtxt(names=True)), and
    run_files.json names the build for each of them."""
    import subprocess
    from dasph import __version__
    out, summary = site
    first = (out / "resolved.nml").read_text().splitlines()[0]
    if not (ROOT / ".git").exists():  # not a git checkout: no commit to name
        assert first == f"! written by dasph {__version__} (git commit unknown)"
        return
    m = re.fullmatch(rf"! written by dasph {re.escape(__version__)} \(git commit ([0-9a-f]{{40}})(-modified)?\)", first)
    assert m, first
    commit = m.group(1)  # the checkout's HEAD when the run started, or before it (if HEAD has moved since)
    assert subprocess.run(["git", "-C", str(ROOT), "merge-base", "--is-ancestor", commit, "HEAD"]).returncode == 0
    assert load_scene(out / "resolved.nml").material.rho == load_scene(SITE).material.rho
    listed = json.loads((out / "run_files.json").read_text())
    assert listed["dasph_version"] == summary["dasph_version"] == __version__
    assert listed["git_commit"].startswith(commit)
    csvs = sorted(f.relative_to(out).as_posix() for f in out.rglob("*.csv"))
    assert {"design_report.csv", "monitor.csv", "impact_force.csv"} <= set(csvs)
    assert set(csvs) <= set(listed["written"])
    for name in csvs:
        header = (out / name).read_text().splitlines()[0]
        assert not header.startswith("#") and header.split(",")[0] in ("t", "t_s", "distance_m"), (name, header)
