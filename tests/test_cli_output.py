"""Command line and output folder: resolved input, snapshots, summary; reproducible runs;
clear errors for bad input (exit status 2, no traceback)."""
import json
import subprocess
import sys
from pathlib import Path

import f90nml
import numpy as np
import pytest

from dasph.cli import main
from dasph.config import SCHEMA, load_scene, schema_markdown

ROOT = Path(__file__).resolve().parents[1]
RITTER = ROOT / "inputs" / "ritter.nml"
QUICK = ["release.n_particles=400", "scene.t_end=0.5", "output.times=0.25", "numerics.threads=1"]


def run(out, *extra, scene=RITTER):
    sets = [a for s in QUICK + list(extra) for a in ("--set", s)]
    return main(["run", str(scene), "--out", str(out), "--quiet", *sets])


def test_run_writes_resolved_input_snapshots_summary_and_plot(tmp_path):
    assert run(tmp_path / "a") == 0
    out = tmp_path / "a"
    snaps = sorted((out / "snapshots").glob("*.npz"))
    assert [s.name for s in snaps] == ["0000.npz", "0001.npz", "0002.npz"]
    with np.load(snaps[-1]) as z:
        assert {"t", "s", "h", "u", "V", "kx", "kind"} <= set(z.files)
        assert float(z["t"]) == pytest.approx(0.5)
        assert (z["kind"] == 0).sum() == 400 and (z["kind"] == 1).sum() > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["title"] == "Ritter dam break"
    assert summary["active_terms"] == ["gravity", "back_wall", "pressure_gradient"]
    assert summary["particles"] == 400
    assert abs(summary["volume_relative_change"]) < 1e-12
    assert (out / "depth_profiles.png").stat().st_size > 10_000
    resolved = f90nml.read(out / "resolved.nml")
    assert resolved["release"]["spacing"] == pytest.approx(0.5)
    assert "n_particles" not in resolved["release"]
    for group, keys in SCHEMA.items():  # every key that has a value is written
        for k in keys:
            if k.default is not None and not (group == "release" and k.name == "n_particles"):
                if getattr(load_scene(out / "resolved.nml"), group).__getattribute__(k.name) is not None:
                    assert k.name.lower() in resolved[group]


def test_rerunning_the_resolved_input_reproduces_the_run_bit_for_bit(tmp_path):
    assert run(tmp_path / "a") == 0
    assert main(["run", str(tmp_path / "a" / "resolved.nml"), "--out", str(tmp_path / "b"),
                 "--quiet", "--no-plots"]) == 0
    for f in sorted((tmp_path / "a" / "snapshots").glob("*.npz")):
        with np.load(f) as za, np.load(tmp_path / "b" / "snapshots" / f.name) as zb:
            for key in za.files:
                np.testing.assert_array_equal(za[key], zb[key])


def test_frictionless_scene_computes_no_friction_or_earth_pressure():
    from dasph.solver import Simulation
    from dasph.terms import BasalFriction, EarthPressure
    sim = Simulation(load_scene(RITTER, ["release.n_particles=200"]))
    assert not any(isinstance(t, (BasalFriction, EarthPressure)) for t in sim.terms)
    assert "basal_friction" not in sim.active and "earth_pressure" not in sim.active


def test_check_validates_without_running(tmp_path, capsys):
    assert main(["check", str(RITTER)]) == 0
    assert "ok" in capsys.readouterr().out


def test_bad_input_exits_2_with_file_group_key_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.nml"
    bad.write_text(RITTER.read_text().replace("rheology = 'frictionless'", "rheolgy = 'frictionless'"))
    proc = subprocess.run([sys.executable, "-m", "dasph", "run", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert str(bad) in proc.stderr and "&material rheolgy" in proc.stderr
    assert "did you mean 'rheology'" in proc.stderr


def test_docs_input_table_is_generated_from_the_schema():
    doc = (ROOT / "docs" / "input.md").read_text()
    assert doc.strip() == schema_markdown().strip(), "run `make docs` to regenerate docs/input.md"


def test_a_file_release_travels_with_the_output_folder(tmp_path):
    """The release file is copied next to resolved.nml, which names the copy: the output
    folder alone repeats the run bit for bit, wherever the original scene was."""
    src = tmp_path / "scene"
    src.mkdir()
    s = np.arange(-5.0, 5.0, 0.1) + 0.05
    h = np.clip(1.0 - np.abs(s) / 5.0, 0.0, None)
    (src / "pile.csv").write_text("s,h\n" + "\n".join(f"{a:.6f},{b:.6f}" for a, b in zip(s, h) if b > 0))
    (src / "pile.nml").write_text("&scene\n t_end = 0.3\n/\n&material\n rheology = 'frictionless'\n/\n"
                                  "&topography\n seg_length = 200.0\n s_start = -100.0\n/\n"
                                  "&release\n kind = 'file'\n file = 'pile.csv'\n spacing = 0.1\n/\n"
                                  "&numerics\n threads = 1\n/\n&output\n plots = .false.\n/\n")
    assert main(["run", str(src / "pile.nml"), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert (tmp_path / "a" / "pile.csv").read_text() == (src / "pile.csv").read_text()
    (src / "pile.csv").unlink()  # the original is gone: the folder must be enough
    assert main(["run", str(tmp_path / "a" / "resolved.nml"), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    for f in sorted((tmp_path / "a" / "snapshots").glob("*.npz")):
        with np.load(f) as za, np.load(tmp_path / "b" / "snapshots" / f.name) as zb:
            for key in za.files:
                np.testing.assert_array_equal(za[key], zb[key])
