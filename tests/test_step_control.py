"""Step control (PHYSICS.md s. 7): a step that produces a non-finite value is undone and
retried with half the step; when no step above dt_min is finite, or the stable step
itself is below dt_min, the run stops with a message and failure.npz holds the
offending particles."""
import json
from pathlib import Path

import numpy as np
import pytest

from dasph.cli import main
from dasph.config import load_scene
from dasph.runner import run_scene
from dasph.solver import Simulation, StepFailure
from dasph.terms import EarthPressure, PressureGradient

RITTER = Path(__file__).resolve().parents[1] / "inputs" / "ritter.nml"
QUICK = ["release.n_particles=200", "scene.t_end=0.5", "output.times=0.25", "numerics.threads=1"]


def poison(monkeypatch, particle, calls, term=PressureGradient):
    """Make the pressure term put NaN into one particle's acceleration on the given calls."""
    drive = term.drive
    count = {"n": 0}

    def bad_drive(self, sim, dt):
        drive(self, sim, dt)
        count["n"] += 1
        if calls is None or count["n"] in calls:
            sim.ax[particle] = np.nan

    monkeypatch.setattr(term, "drive", bad_drive)


def test_a_non_finite_step_is_retried_with_half_the_step_and_the_run_goes_on(monkeypatch):
    sc = load_scene(RITTER, QUICK)
    clean = Simulation(sc)
    dt_full = clean.step()
    halved = Simulation(sc)
    halved.step(0.5 * dt_full)  # what the retry must reproduce: the same state, half the step
    poison(monkeypatch, particle=7, calls={1})
    sim = Simulation(sc)
    assert sim.step() == 0.5 * dt_full
    assert sim.rejected == 1
    for name in ("x", "u"):
        np.testing.assert_array_equal(getattr(sim.p, name), getattr(halved.p, name))
    sim.run_until(0.5)
    nf = sim.p.n_fluid
    assert sim.t == pytest.approx(0.5) and sim.rejected == 1
    assert np.isfinite(sim.p.x[:nf]).all() and np.isfinite(sim.p.u[:nf]).all()


def test_a_step_that_stays_non_finite_stops_the_run_with_the_offending_particle(monkeypatch, tmp_path):
    poison(monkeypatch, particle=7, calls=None)
    sc = load_scene(RITTER, QUICK)
    sim = Simulation(sc)
    ident, s0 = sim.p.ident[7], sim.p.x[7]
    with pytest.raises(StepFailure, match=r"halved to .* below dt_min = 1e-08 s, still made 1 particles non-finite"):
        sim.step()
    # halvings from the CFL step down to dt_min: log2(dt / dt_min) of them, and nothing moved
    assert sim.rejected == int(np.ceil(np.log2(sim.stable_dt() / sim.dt_min)))
    assert sim.p.x[7] == s0 and sim.t == 0.0
    out = tmp_path / "run"
    assert main(["run", str(RITTER), "--out", str(out), "--quiet", *[a for s in QUICK for a in ("--set", s)]]) == 1
    with np.load(out / "failure.npz") as z:
        assert list(z["index"]) == [7] and list(z["ident"]) == [ident]
        assert z["s"][0] == s0 and z["dt"] < 2 * sc.numerics.dt_min
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "dt_min" in summary["failure"]
    assert (out / "snapshots" / "0000.npz").is_file()  # the snapshot before the failure is kept


def test_a_stable_step_below_dt_min_stops_the_run_and_names_the_fast_particles(tmp_path, capsys):
    """A velocity so large that the CFL step is below dt_min: nothing non-finite happens,
    but the run could not advance, so it stops instead of crawling."""
    out = tmp_path / "run"
    sets = QUICK + ["release.u0=1e12"]
    assert main(["run", str(RITTER), "--out", str(out), "--quiet", *[a for s in sets for a in ("--set", s)]]) == 1
    log = capsys.readouterr().out
    assert "the stable time step" in log and "fell below dt_min" in log and "failure.npz" in log
    with np.load(out / "failure.npz") as z:
        assert len(z["index"]) == 200 and np.all(z["u"] == 1e12)


def test_a_2d_run_that_fails_in_its_first_step_stops_with_its_diagnostic_and_draws_what_it_can(tmp_path):
    """The plan views need a snapshot after t = 0; without one the run still ends with
    status 'failed', failure.npz and exit status 1 (the plots used to raise)."""
    scene = Path(__file__).resolve().parents[1] / "inputs" / "lab_water.nml"
    out = tmp_path / "run"
    code = main(["run", str(scene), "--out", str(out), "--set", "release.spacing=0.02",
                 "--set", "numerics.dt_min=1.0", "--set", "numerics.dt_max=2.0"])
    assert code == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and "dt_min" in s["failure"]
    assert (out / "failure.npz").is_file()


def test_a_retried_step_with_per_particle_lengths_and_earth_pressure_restores_every_array(monkeypatch):
    """A 2-D granular layer with per-particle lengths and earth pressure, its step made
    non-finite at the accelerations after the drift (when the lengths, k_x and k_y have
    already moved on): the retry with half the step equals a clean half step in every
    particle array within 1e-14 of each array's scale (the retry evaluates the step's start
    again, its lengths' Newton step from converged lengths, over chords of another radius,
    moving the lengths and depths at round-off: 3e-16 of the largest length; with the
    lengths not restored the retry started from the drifted state's lengths: up to 7e-11)."""
    from conftest import make_scene
    sc = make_scene(scene={"dims": 2, "t_end": 1.0}, material={"rheology": "voellmy", "phi_bed": 20.0, "xi": 500.0, "earth_pressure": True,
                                                  "phi_int": 32.0, "stiffness": 200.0},
                    topography={"seg_length": [400.0], "seg_slope": [30.0], "s_start": -200.0},
                    release={"s_min": -2.0, "s_max": 0.0, "y_min": -1.0, "y_max": 1.0, "depth": 0.5,
                             "n_particles": 400},
                    numerics={"B": 4.0, "smoothing": "particle", "threads": 1})
    clean = Simulation(sc)
    assert clean.adaptive and any(type(t) is EarthPressure for t in clean.terms)
    dt_full = clean.step()
    halved = Simulation(sc)
    halved.step(0.5 * dt_full)
    poison(monkeypatch, particle=7, calls={2}, term=EarthPressure)  # 1: the step's start, 2: after the drift
    sim = Simulation(sc)
    assert sim.step() == 0.5 * dt_full and sim.rejected == 1
    nf = sim.p.n_fluid
    for name in sim.p.array_names():
        got, want = getattr(sim.p, name)[:nf], getattr(halved.p, name)[:nf]
        assert np.max(np.abs(got - want)) <= 1e-14 * max(1.0, float(np.max(np.abs(want)))), name
