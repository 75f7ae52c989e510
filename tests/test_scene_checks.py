"""Scene files that would otherwise go silently wrong: missing groups, unterminated groups,
keys given twice (also on one line), values in the wrong units, typos given through
--set, a folder that holds another run; and what `dasph check` prints about the geometry
it built.  Every input error exits with status 2 and a message naming where it is."""
import json
import math
import re
from pathlib import Path

import pytest

from dasph.cli import main

ROOT = Path(__file__).resolve().parents[1]
RITTER = ROOT / "inputs" / "ritter.nml"
QUICK = ["release.n_particles=200", "scene.t_end=0.2", "output.times=0.1", "numerics.threads=1"]

SCENE = """&scene
  dims = 1, t_end = 1.0
/
&material
  rheology = 'voellmy', phi_bed = 30.0, rho = 2000.0
/
&topography
  seg_length = 100.0
  seg_slope = 10.0
  s_start = -50.0
/
&release
  s_min = -10.0, s_max = 0.0, depth = 1.0, spacing = 0.1
/
"""


def check(tmp_path, capsys, text, *args, name="s.nml"):
    f = tmp_path / name
    f.write_text(text)
    code = main(["check", str(f), *args])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return code, out.out, out.err, f


def test_several_keys_on_one_line_are_read(tmp_path, capsys):
    code, out, err, _ = check(tmp_path, capsys, SCENE)
    assert code == 0, err
    assert "release volume: 10 m^2" in out  # 10 m x 1 m deep per metre of width


def test_a_key_given_twice_on_one_line_names_both_lines(tmp_path, capsys):
    code, _, err, f = check(tmp_path, capsys, SCENE.replace("rho = 2000.0", "rho = 2000.0, phi_bed = 32.0"))
    assert code == 2 and f"{f}: &material phi_bed: is given twice (lines 5 and 5)" in err, err


@pytest.mark.parametrize("group", ["scene", "material", "topography", "release"])
def test_a_missing_required_group_is_named(tmp_path, capsys, group):
    start = SCENE.index(f"&{group}")
    text = SCENE[:start] + SCENE[SCENE.index("/\n", start) + 2:]
    code, _, err, f = check(tmp_path, capsys, text)
    assert code == 2 and f"{f}: &{group}: is missing" in err, err


def test_a_group_not_closed_before_the_next_is_a_syntax_error_naming_group_and_line(tmp_path, capsys):
    code, _, err, f = check(tmp_path, capsys, SCENE.replace("phi_bed = 30.0, rho = 2000.0\n/\n",
                                                            "phi_bed = 30.0, rho = 2000.0\n"))
    assert code == 2, err
    assert (f"{f}: &material: namelist syntax error: the group opened on line 4 is not closed: line 6 starts "
            "&topography before the '/' that ends &material") in err, err


def test_a_group_not_closed_at_the_end_of_the_file_is_a_syntax_error(tmp_path, capsys):
    code, _, err, f = check(tmp_path, capsys, SCENE[:-2])
    assert code == 2 and f"{f}: &release: namelist syntax error: the group opened on line 12 is not closed" in err


def test_keys_outside_any_group_are_an_error(tmp_path, capsys):
    code, _, err, f = check(tmp_path, capsys, SCENE + "xi = 500.0\n")
    assert code == 2 and "syntax error on line 15: 'xi' outside any group" in err, err


@pytest.mark.parametrize("rho,hint", [("2.0", "looks like t/m^3 (or g/cm^3): densities are in kg/m^3, so give 2000"),
                                      ("19620.0", "unit weight in N/m^3, the density is 2000 kg/m^3")])
def test_a_density_in_other_units_is_refused_with_the_likely_slip(tmp_path, capsys, rho, hint):
    code, _, err, f = check(tmp_path, capsys, SCENE.replace("rho = 2000.0", f"rho = {rho}"))
    assert code == 2 and f"{f}: &material rho: must be" in err and hint in err and "(line 5)" in err, err


def test_an_angle_out_of_range_says_angles_are_in_degrees(tmp_path, capsys):
    code, _, err, _ = check(tmp_path, capsys, SCENE.replace("seg_slope = 10.0", "seg_slope = 75.0"))
    assert code == 2 and "&topography seg_slope: must be <= 60 (deg), got 75; angles are in degrees" in err, err


def test_a_scene_with_every_angle_below_2_degrees_warns_of_radians(tmp_path, capsys):
    text = SCENE.replace("phi_bed = 30.0", "phi_bed = 0.5236").replace("seg_slope = 10.0", "seg_slope = 0.436")
    code, _, err, _ = check(tmp_path, capsys, text)
    assert code == 0
    assert "every angle of the scene is below 2 deg" in err and "0.5236 rad = 30 deg, 0.436 rad = 25 deg" in err, err


@pytest.mark.parametrize("option,message", [
    ("material.rhoo=2000.0", "--set material.rhoo=2000.0: &material rhoo: unknown key (did you mean 'rho'?)"),
    ("material.rho=2.0", "--set material.rho=2.0: &material rho: must be >= 100"),
    ("materal.rho=2000.0", "--set materal.rho=2000.0: &materal: unknown group (did you mean 'material'?)"),
    ("release.s_max=-20.0", "--set release.s_max=-20.0: &release s_max: must exceed s_min"),
])
def test_a_mistake_given_through_set_is_blamed_on_the_option(tmp_path, capsys, option, message):
    code, _, err, f = check(tmp_path, capsys, SCENE, "--set", option)
    assert code == 2 and message in err and str(f) not in err, err


def test_a_sweep_file_with_an_unclosed_group_is_refused(tmp_path, capsys):
    (tmp_path / "base.nml").write_text(SCENE)
    f = tmp_path / "sw.nml"
    f.write_text("&sweep\n base = 'base.nml'\n&vary\n key = 'release.depth'\n values = 1.0, 2.0\n/\n")
    assert main(["sweep", str(f), "--dry-run"]) == 2
    assert "&sweep: namelist syntax error: the group opened on line 1 is not closed: line 3" in capsys.readouterr().err


def test_check_prints_the_geometry_it_built(tmp_path, capsys):
    """A 25 deg channel joined to a 5 deg basin by a 10 m arc, mouth at the arc's end: the
    printed arc span is R |dtheta| centred on the joint, the volume is depth x length x width."""
    text = """&scene
  dims = 2, t_end = 1.0
/
&material
  rheology = 'voellmy', phi_bed = 30.0, rho = 2000.0
/
&topography
  seg_length = 30.0, 20.0, seg_slope = 25.0, 5.0, s_start = -5.0, radius = 10.0,
  channel_end = 26.745, channel_width = 3.0, basin_width = 12.0
/
&release
  s_min = -5.0, s_max = 0.0, y_min = -1.5, y_max = 1.5, depth = 1.0, spacing = 0.25
/
&boundaries
  periodic_sides = .true., back_wall = .true.
/
&numerics
  B = 4.0
/
"""
    code, out, err, _ = check(tmp_path, capsys, text)
    assert code == 0, err
    half = 0.5 * 10.0 * math.radians(20.0)
    assert f"spans s = {25 - half:.4g} .. {25 + half:.4g} m" in out, out
    assert "centred on the joint at s = 25 m" in out and "25 -> 5 deg" in out
    assert "channel mouth: s = 26.745 m, on segment 2 (5 deg); channel 3 m wide" in out, out
    assert "release volume: 15 m^3" in out, out
    assert f"particles: {20 * 12} fluid particles" in out, out
    l0 = float(re.search(r"smoothing length: l0 = ([0-9.]+) m \(B = 4 spacings; &numerics smoothing = "
                         r"'particle': one per particle", out).group(1))  # the 2-D default, named
    assert l0 == pytest.approx(4 * 0.25, rel=0.03)  # B spacings (the edges' smaller depths add a little)
    assert "warning" not in err, err
    # the mouth put at the joint falls in the middle of the arc: a warning says so
    code, out, err, _ = check(tmp_path, capsys, text.replace("channel_end = 26.745", "channel_end = 25.0"))
    assert code == 0 and "the mouth (s = 25 m) lies inside the arc between segments 1 and 2" in err, err


def test_a_smoothing_length_large_for_the_flow_is_warned_with_its_fraction(tmp_path, capsys):
    code, _, err, _ = check(tmp_path, capsys, SCENE.replace("spacing = 0.1", "spacing = 0.5") + "&numerics\n B = 6\n/\n")
    assert code == 0
    found = re.search(r"the smoothing length ([0-9.]+) m is (\d+) % of the flow's length along the bed \(10 m; "
                      r"warned above 25 %\)", err)
    assert found, err
    l0, share = float(found.group(1)), int(found.group(2))
    assert l0 == pytest.approx(6 * 0.5, rel=0.15) and share == round(100 * l0 / 10)


def run(out, *extra):
    sets = [a for s in QUICK for a in ("--set", s)]
    return main(["run", str(RITTER), "--out", str(out), "--quiet", "--no-plots", *sets, *extra])


def test_a_folder_holding_another_run_is_refused_and_overwrite_deletes_only_that_runs_files(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(RITTER), "--out", str(out), "--quiet", "--no-plots",
                 *[a for s in QUICK + ["output.times=0.05, 0.1, 0.15"] for a in ("--set", s)]]) == 0
    assert len(list((out / "snapshots").glob("*.npz"))) == 5
    (out / "notes.txt").write_text("the user's own file")
    capsys.readouterr()
    assert run(out) == 2
    err = capsys.readouterr().err
    assert f"dasph: error: {out}: holds another run" in err and "--overwrite" in err, err
    assert run(out, "--overwrite") == 0
    assert sorted(f.name for f in (out / "snapshots").glob("*.npz")) == ["0000.npz", "0001.npz", "0002.npz"]
    assert (out / "notes.txt").read_text() == "the user's own file"
    listed = json.loads((out / "run_files.json").read_text())
    assert listed["before"] == ["notes.txt"] and "summary.json" in listed["written"]
    assert "notes.txt" not in listed["written"]


def test_quiet_prints_no_header(tmp_path, capsys):
    assert run(tmp_path / "q") == 0
    out = capsys.readouterr().out
    assert "active terms" not in out and "particles (" not in out and "dasph: finished" in out, out


def test_the_smoothing_default_is_per_particle_in_2d_and_resolved_nml_records_it(tmp_path, capsys):
    """&numerics smoothing left out: one length per particle in 2-D, the paper's global length
    in 1-D and with eq. 39's central update (with which per-particle lengths gain energy: asked
    for together, a warning); the run's resolved.nml states the choice, so re-running it (or a
    later default) gives the same run."""
    from dasph.config import build_scene, load_scene, write_namelist
    from dasph.solver import Simulation

    def scene(dims, **numerics):
        rel = {"s_min": -1.0, "s_max": 0.0, "depth": 0.2, "spacing": 0.05}
        if dims == 2:
            rel.update({"y_min": -0.5, "y_max": 0.5})
        return build_scene({"scene": {"dims": dims, "t_end": 0.1}, "material": {"rheology": "frictionless"},
                            "topography": {"seg_length": [20.0], "seg_slope": [0.0], "s_start": -10.0},
                            "release": rel, "numerics": {"B": 4.0 if dims == 2 else 10.0, **numerics}},
                           tmp_path / f"s{dims}.nml")

    two = scene(2)
    assert two.numerics.smoothing == "particle" and Simulation(two).adaptive
    assert scene(1).numerics.smoothing == "global" and not Simulation(scene(1)).adaptive
    with pytest.warns(UserWarning, match="with integrator = 'central' a 2-D scene takes the global length"):
        assert scene(2, integrator="central").numerics.smoothing == "global"
    assert scene(2, smoothing="global").numerics.smoothing == "global"
    with pytest.warns(UserWarning, match="central update .* gains energy"):
        scene(2, integrator="central", smoothing="particle")
    write_namelist(two, tmp_path / "resolved.nml")
    assert re.search(r"smoothing = 'particle'", (tmp_path / "resolved.nml").read_text())
    assert load_scene(tmp_path / "resolved.nml").numerics == two.numerics
    # a run says which length it used
    assert main(["run", str(tmp_path / "resolved.nml"), "--out", str(tmp_path / "run"), "--no-plots",
                 "--quiet", "--set", "numerics.threads=1"]) == 0
    assert re.search(r"finished in .* steps, smoothing length one per particle;", capsys.readouterr().out)
