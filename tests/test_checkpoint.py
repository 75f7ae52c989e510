"""Checkpoints and resuming: an interrupted run continued with `dasph run --resume DIR`
ends bit for bit in the state of an uninterrupted one (snapshots, records, summary
physics); SIGINT/SIGTERM stop cleanly with a checkpoint; a run killed with SIGKILL
leaves only complete files."""
import csv
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import f90nml
import numpy as np
import pytest

from dasph.cli import main
from dasph.config import load_scene
from dasph.runner import run_scene

INPUTS = Path(__file__).resolve().parents[1] / "inputs"
USGS = ["release.spacing=0.02", "release.spacing_y=0.5", "scene.t_end=16.0", "output.times=8.0",
        "monitor.animation=.false.", "output.plots=.false.", "numerics.threads=1"]
LAB = ["numerics.threads=1", "scene.t_end=4.0", "output.times=0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5",
       "output.plots=.false."]
# the signalled run: long enough to be stopped in flight (the scene's former 3200 particles, not its 6498)
LAB_SIGNAL = ["release.spacing=0.005", *LAB]


def quiet(*args):
    pass


def assert_same_outputs(a: Path, b: Path):
    """Every file of run a equals run b's: arrays bit for bit, summaries except wall times
    (a companion's run.log, with wall times and a resumed run's own lines, only exists)."""
    files = sorted(f.relative_to(a) for f in a.rglob("*") if f.is_file())
    assert files == sorted(f.relative_to(b) for f in b.rglob("*") if f.is_file())
    assert any(f.suffix == ".npz" for f in files)
    for f in files:
        if f.suffix == ".npz":
            with np.load(a / f) as za, np.load(b / f) as zb:
                assert za.files == zb.files
                for k in za.files:
                    np.testing.assert_array_equal(za[k], zb[k], err_msg=f"{f}: {k}")
        elif f.name == "summary.json":
            sa, sb = (json.loads((d / f).read_text()) for d in (a, b))
            sa.pop("wall_time_s"), sb.pop("wall_time_s")
            for s in (sa, sb):
                s.get("peak_fields", {}).pop("sampling_wall_time_s", None)
            assert sa == sb
        elif f.name == "run.log":
            continue
        else:
            assert (a / f).read_bytes() == (b / f).read_bytes(), f


class Interrupter:
    """A stop request for run_scene that fires a given number of steps after each marker
    appears in the log: [(marker, steps), ...], one stop per entry, in order."""

    def __init__(self, plan):
        self.plan, self.countdown, self.lines = list(plan), None, []

    def log(self, message):
        self.lines.append(message)
        if self.plan and self.countdown is None and self.plan[0][0] in message:
            self.countdown = self.plan[0][1]

    def __call__(self):
        if self.countdown is None:
            return False
        self.countdown -= 1
        if self.countdown > 0:
            return False
        self.plan.pop(0)
        self.countdown = None
        return True


@pytest.fixture(scope="module")
def usgs_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("usgs_ref")
    res = run_scene(load_scene(INPUTS / "usgs_flume.nml", USGS), out, progress=False, log=quiet)
    assert res.summary["status"] == "finished" and res.summary["handover_time_s"] is not None
    return out


def test_resume_through_settling_handover_and_free_field_is_bit_identical(tmp_path, usgs_reference):
    """Stopped four times: behind the closed gate, in the quasi-2-D channel phase, just after
    the hand-over and in the free-field companion run; each resume starts from the checkpoint."""
    out = tmp_path / "run"
    # (the companion logs to its own file: its 100 steps are counted from the main run's end)
    stop = Interrupter([("active terms", 5), ("gate opened", 300), ("hand-over", 20), ("dasph: finished in", 100)])
    res = run_scene(load_scene(INPUTS / "usgs_flume.nml", USGS), out, progress=False, log=stop.log, stop=stop)
    times = []
    while res.summary["status"] == "interrupted":
        assert res.summary["resume"] == f"dasph run --resume {out}"
        assert stop.lines[-1].endswith(f"Resume with: dasph run --resume {out}")
        times.append(res.summary["t_final"])
        res = run_scene(load_scene(out / "resolved.nml"), out, progress=False, log=stop.log, resume=True, stop=stop)
    assert res.summary["status"] == "finished" and not stop.plan
    assert times[0] < 0 < times[1] < res.summary["handover_time_s"] < times[2]  # settling, channel, 3-D
    assert not (out / "checkpoint.npz").exists()  # a finished run has nothing to resume
    assert_same_outputs(usgs_reference, out)


def test_resume_from_the_last_periodic_checkpoint_after_a_crash(tmp_path):
    """A crash (an exception in the middle of the loop) leaves the last periodic checkpoint;
    resuming from it repeats the steps since then and ends in the same state."""
    sets = ["release.spacing=0.02", *LAB]
    ref = run_scene(load_scene(INPUTS / "lab_water.nml", sets), tmp_path / "ref", progress=False, log=quiet)
    out = tmp_path / "run"
    sc = load_scene(INPUTS / "lab_water.nml", sets + ["output.checkpoint_every=0.3"])
    crash = Interrupter([("gate opened", 200)])

    def stop():
        if crash():
            raise RuntimeError("simulated crash")
        return False

    with pytest.raises(RuntimeError, match="simulated crash"):
        run_scene(sc, out, progress=False, log=crash.log, stop=stop)
    with np.load(out / "checkpoint.npz") as z:
        t_checkpoint = float(json.loads(str(z["meta"]))["sim"]["t"])
    assert 0 < t_checkpoint < 4.0
    res = run_scene(load_scene(out / "resolved.nml"), out, progress=False, log=quiet, resume=True)
    assert res.summary["status"] == "finished"
    for f in sorted((tmp_path / "ref" / "snapshots").glob("*.npz")):
        with np.load(f) as za, np.load(out / "snapshots" / f.name) as zb:
            for k in za.files:
                np.testing.assert_array_equal(za[k], zb[k])
    assert (out / "sensors.csv").read_bytes() == (tmp_path / "ref" / "sensors.csv").read_bytes()
    assert res.summary["steps"] == ref.summary["steps"]


def test_resume_names_a_damaged_checkpoint_instead_of_raising(tmp_path, capsys):
    out = tmp_path / "run"
    sc = load_scene(INPUTS / "lab_water.nml", ["release.spacing=0.02", *LAB])
    assert run_scene(sc, out, progress=False, log=quiet, stop=lambda: True).summary["status"] == "interrupted"
    with np.load(out / "checkpoint.npz") as z:
        data = {k: z[k] for k in z.files if k != "sensor_rows"}
    np.savez(out / "checkpoint.npz", **data)
    assert main(["run", "--resume", str(out)]) == 2
    assert "checkpoint.npz: the checkpoint lacks 'sensor_rows'" in capsys.readouterr().err


def test_resume_refuses_a_checkpoint_of_another_scene(tmp_path, capsys):
    out = tmp_path / "run"
    sc = load_scene(INPUTS / "lab_water.nml", ["release.spacing=0.02", *LAB])
    assert run_scene(sc, out, progress=False, log=quiet, stop=lambda: True).summary["status"] == "interrupted"
    nml = f90nml.read(out / "resolved.nml")
    nml["material"]["mu"] = 0.002
    nml.write(out / "resolved.nml", force=True)
    assert main(["run", "--resume", str(out)]) == 2
    assert "checkpoint.npz: belongs to a different scene" in capsys.readouterr().err
    assert main(["run", "--resume", str(tmp_path / "nothing")]) == 2


def start(args, out):
    cmd = [sys.executable, "-m", "dasph", "run", *args, "--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=out.parent)


def wait_for(path: Path, proc, timeout=60.0):
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.01)


@pytest.fixture(scope="module")
def lab_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("lab_ref")
    run_scene(load_scene(INPUTS / "lab_water.nml", LAB_SIGNAL), out, progress=False, log=quiet)
    return out


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_run_cleanly_and_the_resumed_run_matches(tmp_path, lab_reference, signum):
    out = tmp_path / "run"
    proc = start([str(INPUTS / "lab_water.nml"), "--out", str(out), *[a for s in LAB_SIGNAL for a in ("--set", s)]], out)
    wait_for(out / "snapshots" / "0001.npz", proc)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, stderr
    assert "Traceback" not in stderr
    assert f"Resume with: dasph run --resume {out}" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0.5 <= summary["t_final"] < 4.0
    for f in sorted((out / "snapshots").glob("*.npz")):  # every completed snapshot is intact
        with np.load(f) as z, np.load(lab_reference / "snapshots" / f.name) as ref:
            for k in ref.files:
                np.testing.assert_array_equal(z[k], ref[k])
    proc = subprocess.run([sys.executable, "-m", "dasph", "run", "--resume", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert_same_outputs(lab_reference, out)


def test_a_killed_run_leaves_only_complete_files(tmp_path):
    """SIGKILL at an arbitrary moment while the run writes a checkpoint every step and a
    snapshot every 0.05 s: every file under its final name opens and is complete (a
    temporary .NAME.XXXX.tmp of the write in progress may remain; nothing reads those,
    and the next run in the folder removes them)."""
    out = tmp_path / "run"
    times = ", ".join(f"{0.05 * k:.2f}" for k in range(1, 40))
    sets = ["release.spacing=0.02", "numerics.threads=1", "scene.t_end=2.0", f"output.times={times}",
            "output.checkpoint_every=1e-9", "output.plots=.false."]
    proc = start([str(INPUTS / "lab_water.nml"), "--out", str(out), *[a for s in sets for a in ("--set", s)]], out)
    wait_for(out / "snapshots" / "0003.npz", proc)
    time.sleep(0.05)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    files = [f for f in out.rglob("*") if f.is_file()]
    temps = [f for f in files if f.name.endswith(".tmp")]
    assert all(re.fullmatch(r"\.[^/]+\.(npz|json|csv|nml)\.\w+\.tmp", f.name) for f in temps), temps
    finals = [f for f in files if f not in temps]
    assert (out / "checkpoint.npz") in finals and len(list((out / "snapshots").glob("*.npz"))) >= 4
    for f in finals:
        if f.suffix == ".npz":
            with np.load(f) as z:
                for k in z.files:
                    z[k]
        elif f.suffix == ".json":
            json.loads(f.read_text())
        elif f.suffix == ".csv":
            rows = list(csv.reader(f.open()))
            assert rows and all(len(r) == len(rows[0]) for r in rows)
        elif f.suffix == ".nml":
            load_scene(f)
        else:
            pytest.fail(f"unexpected file {f}")
    # the killed run resumes from its checkpoint, and the stale temporary files are removed
    proc = subprocess.run([sys.executable, "-m", "dasph", "run", "--resume", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert not [f for f in out.rglob("*.tmp")]
