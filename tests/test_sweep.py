"""Sweep runner: expansion, hashing, results table, resume, failures, local pool versus
Dask, bad sweep files.  References are independent of dasph.sweep: runs made directly
with run_scene, hashes recomputed from the resolved.nml those runs write."""
import csv
import hashlib
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import f90nml
import numpy as np
import pytest

from dasph import sweep as sw
from dasph.cli import main
from dasph.config import InputError, load_scene
from dasph.runner import run_scene

ROOT = Path(__file__).resolve().parents[1]
RITTER = ROOT / "inputs" / "ritter.nml"
QUICK = ["release.n_particles=200", "scene.t_end=0.3", "output.times=0.3", "output.plots=.false."]
# the same, as a &fixed group
QUICK_FIXED = "&fixed\n" + "".join(f"  {s.replace('.', '%', 1)}\n" for s in QUICK) + "/\n"
TIMING = {"wall_s", "wall_time_s"}


def write_sweep(path, vary, mode=None, sweep_extra="", fixed=QUICK_FIXED, base=RITTER):
    """A sweep file; vary is a list of (key, values as namelist text)."""
    head = f"&sweep\n  base = '{base}'\n" + (f"  mode = '{mode}'\n" if mode else "") + sweep_extra + "/\n"
    body = "".join(f"&vary\n  key = '{k}'\n  values = {v}\n/\n" for k, v in vary)
    path.write_text(head + body + fixed)
    return path


def direct_run(folder, extra):
    """A run made without the sweep runner: (summary, bytes of its resolved.nml below
    the line that names the dasph build)."""
    sc = load_scene(RITTER, ["numerics.threads=1", *QUICK, *extra])
    res = run_scene(sc, folder, progress=False, log=lambda m: None)
    stamp, body = (Path(folder) / "resolved.nml").read_text().split("\n", 1)
    assert stamp.startswith("! written by dasph ")
    return res.summary, body.encode()


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def physics(path):
    """results.csv without the timing columns, which differ from run to run."""
    header, rows = read_csv(path)
    keep = [i for i, c in enumerate(header) if c not in TIMING]
    return [header[i] for i in keep], [[r[i] for i in keep] for r in rows]


def mtimes(out):
    return {p.parent.name: p.stat().st_mtime_ns for p in Path(out).glob("runs/*/summary.json")}


# ---------------------------------------------------------------------------
# expansion and hashing

def test_grid_expansion_is_the_cartesian_product_and_each_run_gets_its_values(tmp_path):
    f = write_sweep(tmp_path / "g.nml", [("release.depth", "5.0, 10.0"), ("numerics.B", "8, 12, 16"),
                                         ("output.times", "'0.1, 0.3', '0.2'")],
                    fixed=QUICK_FIXED.replace("  output%times=0.3\n", ""))
    s = sw.load_sweep(f)
    expected = list(itertools.product([5.0, 10.0], [8, 12, 16], ["0.1, 0.3", "0.2"]))
    assert [r.values for r in s.runs] == expected
    assert [r.index for r in s.runs] == list(range(1, 13))
    for r, (depth, B, times) in zip(s.runs, expected):
        nml = f90nml.reads(r.text)
        assert nml["release"]["depth"] == depth and nml["numerics"]["b"] == B
        assert nml["output"]["times"] == ([0.1, 0.3] if times == "0.1, 0.3" else 0.2)
        assert nml["release"]["spacing"] == pytest.approx(1.0)  # the &fixed 200 particles over 200 m
        assert nml["numerics"]["threads"] == 1 and nml["scene"]["t_end"] == 0.3
    assert len({r.hash for r in s.runs}) == 12


def test_zip_expansion_pairs_the_values_and_quotes_strings(tmp_path):
    f = write_sweep(tmp_path / "z.nml", [("release.depth", "5.0, 10.0, 15.0"),
                                         ("scene.title", "'a', 'it''s', 'c, d'")], mode="zip")
    s = sw.load_sweep(f)
    assert [r.values for r in s.runs] == [(5.0, "a"), (10.0, "it's"), (15.0, "c, d")]
    titles = [f90nml.reads(r.text)["scene"]["title"] for r in s.runs]
    assert titles == ["a", "it's", "c, d"]


def test_hash_is_sha256_of_the_resolved_input_a_direct_run_writes(tmp_path):
    f = write_sweep(tmp_path / "h.nml", [("release.depth", "10.0, 5.0")])
    s = sw.load_sweep(f)
    for r, depth in zip(s.runs, (10.0, 5.0)):
        _, resolved = direct_run(tmp_path / f"direct{depth}", [f"release.depth={depth}"])
        assert r.hash == hashlib.sha256(resolved).hexdigest()[:12]
        assert r.text.encode() == resolved


def test_hash_does_not_depend_on_key_or_group_order(tmp_path):
    # the base scene with its groups and the keys in each group reversed
    nml = f90nml.read(RITTER)
    shuffled = tmp_path / "shuffled.nml"
    shuffled.write_text(str(f90nml.Namelist(
        [(g, f90nml.Namelist(list(nml[g].items())[::-1])) for g in reversed(list(nml))])))
    assert shuffled.read_text().index("&output") < shuffled.read_text().index("&scene")
    assert load_scene(shuffled).given() == load_scene(RITTER).given()
    fixed_reversed = "&fixed\n" + "".join(f"  {s.replace('.', '%', 1)}\n" for s in reversed(QUICK)) + "/\n"
    a = sw.load_sweep(write_sweep(tmp_path / "a.nml", [("release.depth", "5.0, 10.0"), ("numerics.B", "8, 12")]))
    b = sw.load_sweep(write_sweep(tmp_path / "b.nml", [("numerics.B", "8, 12"), ("release.depth", "5.0, 10.0")],
                                  base=shuffled, fixed=fixed_reversed))
    by_values_a = {r.values: r.hash for r in a.runs}
    by_values_b = {(depth, B): r.hash for r, (B, depth) in ((r, r.values) for r in b.runs)}
    assert by_values_a == by_values_b


def test_any_change_to_the_input_changes_the_hash(tmp_path):
    def hashes(name, **kw):
        return [r.hash for r in sw.load_sweep(write_sweep(tmp_path / name, **kw)).runs]
    ref = hashes("ref.nml", vary=[("release.depth", "10.0")])
    assert ref == hashes("again.nml", vary=[("release.depth", "10.0")])
    # varying a key to its base value is the same input, so the same run
    assert ref == hashes("default.nml", vary=[("numerics.dt_growth", "1.1")])
    changed = [
        hashes("tiny.nml", vary=[("release.depth", "10.000000001")]),
        hashes("title.nml", vary=[("release.depth", "10.0")], fixed=QUICK_FIXED.replace("/", "  scene%title = 'x'\n/")),
        hashes("threads.nml", vary=[("release.depth", "10.0")], sweep_extra="  threads_per_run = 2\n"),
    ]
    assert len({h[0] for h in changed + [ref]}) == 4


# ---------------------------------------------------------------------------
# running, results table, resume

def test_results_table_holds_the_values_and_the_summary_scalars_of_direct_runs(tmp_path):
    f = write_sweep(tmp_path / "t.nml", [("release.depth", "5.0, 10.0"), ("numerics.B", "8, 12")])
    assert main(["sweep", str(f), "--out", str(tmp_path / "out"), "--jobs", "2", "--quiet"]) == 0
    header, rows = read_csv(tmp_path / "out" / "results.csv")
    assert header[:7] == ["run", "hash", "release.depth", "numerics.B", "status", "wall_s", "error"]
    assert header[7:] == sorted(header[7:], key=str.lower)
    assert not any(c.startswith("snapshot_times") for c in header)
    col = {c: i for i, c in enumerate(header)}
    for row, (depth, B) in zip(rows, itertools.product([5.0, 10.0], [8, 12])):
        summary, resolved = direct_run(tmp_path / f"d_{depth}_{B}", [f"release.depth={depth}", f"numerics.B={B}"])
        assert row[col["hash"]] == hashlib.sha256(resolved).hexdigest()[:12]
        assert (float(row[col["release.depth"]]), int(row[col["numerics.B"]])) == (depth, B)
        assert row[col["status"]] == "finished" and row[col["error"]] == ""
        for key, value in summary.items():  # every top-level number, exactly
            if isinstance(value, (int, float)) and not isinstance(value, bool) and key not in TIMING:
                assert float(row[col[key]]) == value, key
        assert float(row[col["error_E[-1].E"]]) == summary["error_E"][-1]["E"]
        assert float(row[col["extent[-1].front_s"]]) == summary["extent"][-1]["front_s"]
        folder = tmp_path / "out" / "runs" / row[col["hash"]]
        assert (folder / "resolved.nml").read_bytes().split(b"\n", 1)[1] == resolved
        with np.load(folder / "snapshots" / "0001.npz") as z, \
                np.load(tmp_path / f"d_{depth}_{B}" / "snapshots" / "0001.npz") as zd:
            np.testing.assert_array_equal(z["h"], zd["h"])
        assert json.loads((folder / "run.json").read_text())["pid"] != os.getpid()  # ran in its own process


def test_summary_flattening_keeps_every_scalar_and_the_last_record_of_time_series():
    summary = {
        "status": "finished", "title": "x", "failure": None, "steps": 7, "came_to_rest": False,
        "snapshot_times": [0.0, 1.0], "active_terms": ["gravity"],
        "error_E": [{"t": 1.0, "E": 0.02}, {"t": 2.0, "E": 0.01}],
        "impact_force": [{"distance": 10.0, "F_per_width_max": 5.0e4}, {"distance": 20.0, "F_per_width_max": 3.0e4}],
        "front_arrival": [{"s": 1.0, "t_arrival": None}],
        "sizes": [1.5, 2.5], "nested": {"a": {"b": 3}, "c": "text"},
    }
    assert sw.flatten_summary(summary) == {
        "steps": 7, "came_to_rest": False, "error_E[-1].t": 2.0, "error_E[-1].E": 0.01,
        "impact_force[0].distance": 10.0, "impact_force[0].F_per_width_max": 5.0e4,
        "impact_force[1].distance": 20.0, "impact_force[1].F_per_width_max": 3.0e4,
        "front_arrival[0].s": 1.0, "sizes[0]": 1.5, "sizes[1]": 2.5, "nested.a.b": 3,
    }


def test_resume_skips_finished_runs_and_reruns_the_others(tmp_path, capsys):
    f = write_sweep(tmp_path / "r.nml", [("release.depth", "4.0, 6.0, 8.0, 10.0, 12.0")])
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "2"]) == 0
    assert "5/5 runs done, 0 failed, 0 skipped" in capsys.readouterr().err
    table = physics(out / "results.csv")
    before = mtimes(out)
    runs = sorted(before)
    deleted, failed, interrupted, edited, kept = runs
    (out / "runs" / deleted / "summary.json").unlink()
    summary = json.loads((out / "runs" / failed / "summary.json").read_text())
    (out / "runs" / failed / "summary.json").write_text(json.dumps({**summary, "status": "failed"}))
    for name in ("summary.json", "run.json"):  # as if killed mid-run
        (out / "runs" / interrupted / name).unlink()
    (out / "runs" / interrupted / "snapshots" / "0001.npz").unlink()
    with open(out / "runs" / edited / "resolved.nml", "a") as fh:
        fh.write("! edited\n")
    status = {r["hash"]: r["status"] for r in sw.results_table(out)[1]}
    assert (status[interrupted], status[failed], status[kept]) == ("interrupted", "finished", "finished")
    time.sleep(0.02)
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "2"]) == 0
    assert "5/5 runs done, 0 failed, 1 skipped" in capsys.readouterr().err
    after = mtimes(out)
    assert after[kept] == before[kept]
    assert all(after[h] != before.get(h) for h in (deleted, failed, interrupted, edited))
    assert physics(out / "results.csv") == table


def test_a_killed_sweep_resumes_and_gives_the_table_of_an_uninterrupted_one(tmp_path):
    longer = "&fixed\n  release%n_particles = 2000\n  scene%t_end = 2.0\n  output%times = 2.0\n" \
             "  output%plots = .false.\n/\n"
    f = write_sweep(tmp_path / "k.nml", [("release.depth", "4.0, 6.0, 8.0, 10.0, 12.0, 14.0")], fixed=longer)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "dasph", "sweep", str(f), "--out", str(out), "--jobs", "1",
                             "--quiet"], start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not mtimes(out):
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep, its forkserver and the run in progress
    proc.wait()
    done = mtimes(out)
    assert 0 < len(done) < 6, "the kill came too late to interrupt the sweep"
    assert not (out / "results.csv").exists()
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "2", "--quiet"]) == 0
    after = mtimes(out)
    assert len(after) == 6 and all(after[h] == t for h, t in done.items())
    assert main(["sweep", str(f), "--out", str(tmp_path / "ref"), "--jobs", "2", "--quiet"]) == 0
    assert physics(out / "results.csv") == physics(tmp_path / "ref" / "results.csv")


def test_a_run_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path):
    base = tmp_path / "base.nml"
    base.write_text(RITTER.read_text().replace("kind        = 'box'", "kind = 'file', file = 'good.csv', spacing = 1.0")
                    .replace("n_particles = 2000", ""))
    s = np.arange(-199.5, 0.0, 1.0)
    (tmp_path / "good.csv").write_text("s,h\n" + "".join(f"{x},10.0\n" for x in s))
    (tmp_path / "bad.csv").write_text("s,h\n" + "".join(f"{x},0.0\n" for x in s))  # exists, so it validates
    fixed = "&fixed\n  scene%t_end = 0.3\n  output%times = 0.3\n  output%plots = .false.\n/\n"
    f = write_sweep(tmp_path / "f.nml", [("release.file", "'bad.csv', 'good.csv'")], base="base.nml", fixed=fixed)
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "1", "--quiet"]) == 1
    _, rows = sw.results_table(out)
    assert [r["status"] for r in rows] == ["error", "finished"]
    assert "has no row with h > 0" in rows[0]["error"] and rows[1]["error"] is None
    assert rows[1]["particles"] == 200
    header, csv_rows = read_csv(out / "results.csv")
    assert "has no row with h > 0" in csv_rows[0][header.index("error")]
    assert "Traceback" in (out / "runs" / rows[0]["hash"] / "run.log").read_text()
    record = out / "runs" / rows[0]["hash"] / "run.json"
    t_error, t_good = record.stat().st_mtime_ns, mtimes(out)[rows[1]["hash"]]
    time.sleep(0.02)
    assert main(["sweep", str(f), "--out", str(out), "--jobs", "1", "--quiet"]) == 1
    assert record.stat().st_mtime_ns != t_error  # the failed run is tried again
    assert mtimes(out)[rows[1]["hash"]] == t_good


def test_local_pool_and_dask_cluster_give_identical_tables(tmp_path):
    import distributed  # a dependency of dasph (dask[distributed] in the Makefile): never skipped
    s = sw.load_sweep(write_sweep(tmp_path / "d.nml", [("release.depth", "5.0, 10.0"), ("numerics.B", "8, 12")]))
    sw.run_sweep(s, tmp_path / "local", jobs=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        columns, rows = sw.run_sweep(s, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert all(r["status"] == "finished" for r in rows)
    pids = {json.loads(p.read_text())["pid"] for p in (tmp_path / "dask").glob("runs/*/run.json")}
    assert pids <= worker_pids
    assert physics(tmp_path / "local" / "results.csv") == physics(tmp_path / "dask" / "results.csv")


def test_report_prints_an_aligned_table_writes_markdown_and_calls_the_figures(tmp_path, capsys, monkeypatch):
    f = write_sweep(tmp_path / "p.nml", [("release.depth", "5.0, 10.0")])
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--quiet"]) == 0
    drawn = []

    def figure(folder, columns, rows):
        drawn.append((columns[:3], len(rows)))
        return [folder / "fig.png"]
    monkeypatch.setattr(sw, "FIGURES", [figure])
    capsys.readouterr()
    assert main(["report", str(out), "--columns", "run,release.depth,status,steps"]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = lines[0]
    assert head.split() == ["run", "release.depth", "status", "steps"]
    for line in lines[2:4]:  # the two runs: every value ends under its (right-aligned) header
        assert line[head.index("release.depth") + len("release.depth") - 1] != " "
        assert line[head.index("status"):].startswith("finished")
    assert "wrote" in lines[-1] and str(out / "fig.png") in lines[-1]
    assert drawn == [(["run", "hash", "release.depth"], 2)]
    md = (out / "results.md").read_text()
    assert "| run | release.depth | status | steps |" in md
    table = md.split("## Results against the varied keys")[0]  # the full table (the later one has headlines only)
    assert sum(line.startswith("| 1 |") or line.startswith("| 2 |") for line in table.splitlines()) == 2
    assert "## Spread over the finished runs" in md
    columns, rows = sw.results_table(out)
    spread = {r["column"]: r for r in sw.spread_rows(columns, rows, skip={"run", "hash", "release.depth"})}
    header, body = read_csv(out / "results.csv")
    steps = np.array([float(r[header.index("steps")]) for r in body])
    assert spread["steps"]["runs"] == 2 and spread["steps"]["mean"] == pytest.approx(steps.mean(), rel=1e-12)
    assert (spread["steps"]["min"], spread["steps"]["max"]) == (steps.min(), steps.max())
    assert spread["steps"]["spread"] == pytest.approx((steps.max() - steps.min()) / steps.mean(), rel=1e-12)
    assert "release.depth" not in spread and "run" not in spread  # the varied key and the run number
    assert main(["report", str(out), "--columns", "stepz"]) == 2
    assert "did you mean 'steps'" in capsys.readouterr().err


def test_a_second_sweep_in_the_same_folder_is_refused(tmp_path):
    fcntl = pytest.importorskip("fcntl")
    s = sw.load_sweep(write_sweep(tmp_path / "l.nml", [("release.depth", "5.0")]))
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".sweep.lock", "w") as fh:  # as a running sweep holds it
        fcntl.flock(fh, fcntl.LOCK_EX)
        with pytest.raises(InputError, match="another dasph sweep is running"):
            sw.run_sweep(s, out, progress=False)
        assert not (out / "runs").exists()
    assert sw.run_sweep(s, out, progress=False)[1][0]["status"] == "finished"


def test_the_demo_sweep_file_is_valid():
    s = sw.load_sweep(ROOT / "inputs" / "sweep_demo.nml")
    assert s.base == ROOT / "inputs" / "ritter.nml"
    assert len(s.runs) == len({r.hash for r in s.runs}) == 6


@pytest.mark.parametrize("name, runs", [("sweep_paper", 40), ("sweep_quick", 2), ("sweep_usgs_ensemble", 11)])
def test_every_shipped_sweep_file_expands_into_distinct_valid_scenes(name, runs):
    s = sw.load_sweep(ROOT / "inputs" / f"{name}.nml")  # builds and validates every run's scene
    assert len(s.runs) == len({r.hash for r in s.runs}) == runs


# ---------------------------------------------------------------------------
# bad sweep files

BAD = [
    ("&sweep\n bse = 'x'\n/\n&vary key='release.depth' values=1.0 /\n", "sweep", "bse", "did you mean 'base'"),
    ("&sweep name='x' /\n&vary key='release.depth' values=1.0 /\n", "sweep", "base", "is required"),
    ("&sweep base='nowhere.nml' /\n&vary key='release.depth' values=1.0 /\n", "sweep", "base", "does not exist"),
    ("&sweep base='{base}' mode='grd' /\n&vary key='release.depth' values=1.0 /\n", "sweep", "mode", "'grid'"),
    ("&sweep base='{base}' threads_per_run=0 /\n&vary key='release.depth' values=1.0 /\n",
     "sweep", "threads_per_run", ">= 1"),
    ("&sweep base='{base}' /\n", "vary", None, "at least one &vary"),
    ("&sweep base='{base}' /\n&varry key='release.depth' values=1.0 /\n", "varry", None, "did you mean 'vary'"),
    ("&sweep base='{base}' /\n&vary key='material.rheolgy' values='voellmy' /\n",
     "vary", "key", "did you mean 'material.rheology'"),
    ("&sweep base='{base}' /\n&vary key='depth' values=1.0 /\n", "vary", "key", "'group.key'"),
    ("&sweep base='{base}' /\n&vary key='release.depth' /\n", "vary", "values", "is required"),
    ("&sweep base='{base}' /\n&vary key='release.depth' valeus=1.0 /\n", "vary", "valeus", "did you mean 'values'"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values=1.0 /\n&vary key='release.depth' values=2.0 /\n",
     "vary", "key", "two &vary groups"),
    ("&sweep base='{base}' mode='zip' /\n&vary key='release.depth' values=1.0, 2.0 /\n"
     "&vary key='numerics.B' values=8, 10, 12 /\n", "vary", "values", "has 3 values but release.depth has 2"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values=1.0, -1.0 /\n",
     "vary", "values", "release.depth = -1.0 (run 2 of 2): &release depth: must be > 0"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values='deep' /\n",
     "vary", "values", "expected a number"),
    ("&sweep base='{base}' /\n&vary key='material.rheology' values='frictionless', 'voellmy' /\n",
     "vary", "values", "run 2 of 2 (material.rheology = 'voellmy') is not a valid scene"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values=5.0, 5 /\n", "vary", "values", "same scene"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values=1.0 /\n&fixed release%deptth = 2.0 /\n",
     "fixed", "release%deptth", "did you mean 'release.depth'"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values=1.0 /\n&fixed release%depth = 2.0 /\n",
     "fixed", "release%depth", "also varied"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values=1.0 /\n&fixed numerics%cfl = 0.9 /\n",
     "fixed", "numerics%cfl", "must be <= 0.5"),
    ("&sweep base='{base}' /\n&vary key='release.depth' values=1.0 /\n&fixed cfl = 0.1 /\n",
     "fixed", "cfl", "group%key"),
]


@pytest.mark.parametrize("body, group, key, message", BAD)
def test_bad_sweep_file_names_file_group_and_key(tmp_path, body, group, key, message):
    f = tmp_path / "bad.nml"
    f.write_text(body.replace("{base}", str(RITTER)))
    with pytest.raises(InputError) as exc:
        sw.load_sweep(f)
    assert (exc.value.path, exc.value.group, exc.value.key) == (str(f), group, key)
    assert message in str(exc.value)


def test_bad_sweep_file_on_the_command_line_exits_2_before_any_run(tmp_path):
    f = tmp_path / "bad.nml"
    f.write_text(f"&sweep base='{RITTER}' /\n&vary key='release.depth' values=5.0, 0.0 /\n")
    proc = subprocess.run([sys.executable, "-m", "dasph", "sweep", str(f), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert f"{f}: &vary values: release.depth = 0.0 (run 2 of 2)" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_finished_runs_of_a_file_release_scene_are_recognised(tmp_path):
    """The run folder names its copy of the release file; the sweep's expected resolved text
    must be that same text, or resuming would redo every finished run."""
    import numpy as np
    from dasph.sweep import is_finished, load_sweep, run_sweep
    s = np.arange(-2.0, 2.0, 0.1) + 0.05
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "pile.csv").write_text("s,h\n" + "\n".join(f"{a:.6f},{1.0 - abs(a) / 2.0:.6f}" for a in s))
    (tmp_path / "pile.nml").write_text("&scene\n t_end = 0.1\n/\n&material\n rheology = 'frictionless'\n/\n"
                                       "&topography\n seg_length = 100.0\n s_start = -50.0\n/\n"
                                       "&release\n kind = 'file'\n file = 'data/pile.csv'\n spacing = 0.1\n/\n"
                                       "&output\n plots = .false.\n/\n")
    (tmp_path / "sw.nml").write_text("&sweep\n base = 'pile.nml'\n/\n&vary\n key = 'numerics.B'\n values = 6.0, 8.0\n/\n")
    sweep = load_sweep(tmp_path / "sw.nml")
    out = tmp_path / "out"
    run_sweep(sweep, out, jobs=1, progress=False)
    assert all(is_finished(run, out) for run in sweep.runs)
