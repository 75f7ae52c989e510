"""Whole runs at full size: the USGS scene at four times the paper's particle count, where
its time goes, and the parametric study's wall time (`make bench-usgs`).

1. inputs/usgs_flume.nml as shipped (channel phase in quasi-2-D, hand-over, quasi-3-D
   phase, free-field companion, snapshots, records and the run's figures), with the
   particle spacing halved along and across the slope from the paper's resolution
   (`make run-full`: 1,500 particles in the channel, about 20,000 after the hand-over):
   about 3,000 and 80,000 (--scale 4).  Run once on 1 thread and once on 2; wall time,
   CPU time, steps and particle-steps (fluid particles summed over every step of the
   main and the free-field run), particle-steps per second.
2. Where the time goes, from timers wrapped around the driver's functions (a few
   microseconds per call): the neighbour search (`Neighbours.build`), the pair sums
   (`engine.pair_sums`), every other call into the compiled core (the pointwise physics,
   the time step, the bed, depth at points), the monitor and sensor records (Python and
   NumPy around core calls), the peak-field maps (their sampling of the grid), the output
   (snapshots, checkpoints, records), the figures
   (`dasph.plots.run_figures`) and the rest, which is the Python of the time loop.
3. `dasph sweep inputs/sweep_paper.nml` (40 runs), its wall time with the sweep's own
   parallelism (--jobs 1 and the default), unless --no-study.

Writes benchmarks/results/usgs.json.  Takes tens of minutes (more on a busy machine).
Usage: python benchmarks/bench_usgs.py [--scale S] [--threads 1 2] [--no-study] [--study-only]
       (--scale 0: the scene's own spacing, as shipped)
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_common import RESULTS, ROOT, LoadMonitor, markdown_table, say, write_record

PAPER_SPACING, PAPER_SPACING_Y = 0.003133, 0.1538  # make run-full: the paper's particle counts
OTHER_CORE = "other compiled calls"


class Timers:
    """Seconds spent in wrapped functions, by category; nested calls count once, in the outer."""

    def __init__(self):
        self.seconds, self.calls, self._depth = {}, {}, 0

    def wrap(self, owner, name: str, category: str):
        fn = getattr(owner, name)

        @functools.wraps(fn)
        def timed(*a, **k):
            if self._depth:
                return fn(*a, **k)
            self._depth += 1
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.seconds[category] = self.seconds.get(category, 0.0) + time.perf_counter() - t0
                self.calls[category] = self.calls.get(category, 0) + 1
                self._depth -= 1

        setattr(owner, name, timed)
        return fn


def instrument(timers: Timers, tally: dict) -> None:
    """Wrap the driver's functions (once per process)."""
    from dasph import _core, engine, monitor, output, peak_fields, plots, runner, solver
    timers.wrap(engine.Neighbours, "build", "neighbour search")
    timers.wrap(engine, "pair_sums", "pair sums")
    for name in dir(_core):
        if not name.startswith("_") and callable(getattr(_core, name)):
            timers.wrap(_core, name, f"core:{name}")
    for cls, names in ((monitor.Monitor, ("step", "record")), (runner.Sensors, ("record",))):
        for n in names:
            timers.wrap(cls, n, "monitor and sensor records")
    for n in ("write_npz", "atomic_write_text", "atomic_write_bytes", "write_json", "snapshot_arrays"):
        if hasattr(runner, n):
            timers.wrap(runner, n, "output (snapshots, checkpoints, records)")
    timers.wrap(peak_fields.PeakFields, "step", "peak-field maps (sampling the grid)")
    timers.wrap(plots, "run_figures", "figures")
    step = solver.Simulation.step

    def counted(sim, *a, **k):
        dt = step(sim, *a, **k)
        tally["steps"] += 1
        tally["particle_steps"] += sim.p.n_fluid
        return dt

    solver.Simulation.step = counted
    del output  # imported so that its names are bound before runner's are wrapped


def run_once(scale: float, threads: int, timers: Timers, tally: dict, tmp: Path) -> dict:
    from dasph.config import load_scene
    from dasph.plots import run_figures
    from dasph.runner import run_scene
    f = math.sqrt(scale)  # spacing divided by sqrt(scale) in each direction: scale times the particles
    sets = [f"release.spacing={PAPER_SPACING / f:.7g}", f"release.spacing_y={PAPER_SPACING_Y / f:.7g}"] if scale > 0 else []
    sets.append(f"numerics.threads={threads}")
    sc = load_scene(ROOT / "inputs" / "usgs_flume.nml", sets)
    timers.seconds.clear(), timers.calls.clear()
    tally.update(steps=0, particle_steps=0)
    out = tmp / f"usgs-{threads}t"
    with LoadMonitor() as m:
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_scene(sc, out, progress=False, log=lambda *a, **k: None)
        t_run = time.perf_counter() - t0
        run_figures(res, log=lambda *a, **k: None)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = res.summary
    core = {k[5:]: v for k, v in timers.seconds.items() if k.startswith("core:")}
    parts = {k: v for k, v in timers.seconds.items() if not k.startswith("core:")}
    parts[OTHER_CORE] = sum(core.values())
    parts["Python of the time loop (the rest of the run)"] = t_run - sum(v for k, v in parts.items() if k != "figures")
    return {"threads": threads, "overrides": sets, "wall_s": wall, "run_wall_s": t_run, "cpu_s": cpu,
            "other_cores": m.result.get("other_cores"), "steps": tally["steps"],
            "particle_steps": tally["particle_steps"], "particle_steps_per_s": tally["particle_steps"] / t_run,
            "particles_final": s["particles"], "ghosts_final": s["ghosts"], "main_steps": s["steps"],
            "status": s["status"], "t_final": s["t_final"], "handover_s": s.get("handover_time_s"),
            "parts_s": parts, "core_calls_s": dict(sorted(core.items(), key=lambda kv: -kv[1])),
            "calls": dict(timers.calls)}


def study(jobs: int | None, tmp: Path) -> dict:
    cmd = [sys.executable, "-m", "dasph", "sweep", str(ROOT / "inputs" / "sweep_paper.nml"),
           "--out", str(tmp / f"study-{jobs or 'default'}")] + ([f"--jobs={jobs}"] if jobs else [])
    with LoadMonitor() as m:
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"bench_usgs: the study failed:\n{p.stderr[-2000:]}")
    return {"jobs": jobs or "default (CPUs / threads_per_run)", "wall_s": wall, "runs": 40,
            "other_cores": m.result.get("other_cores")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=4.0,
                    help="particles as a multiple of the paper's (0: the scene as shipped)")
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--no-study", action="store_true")
    ap.add_argument("--study-only", action="store_true")
    ap.add_argument("--study-jobs", type=int, nargs="*", default=[1, 0], help="runs at once (0: the sweep's default)")
    args = ap.parse_args(argv)
    last = RESULTS / "usgs.json"  # read before the runs' own records overwrite it
    old = json.loads(last.read_text()) if last.is_file() else {}
    # --no-study keeps the last record's study beside the new whole runs
    kept = {"study": old.get("study", []), "study_date": old.get("study_date", old.get("date"))} if args.no_study else {}
    timers, tally = Timers(), {}
    instrument(timers, tally)
    rec = {"scale": args.scale, "runs": [], "study": []}
    with tempfile.TemporaryDirectory(prefix="dasph-bench-usgs-") as tmp, LoadMonitor() as load:
        if not args.study_only:
            for th in args.threads:
                r = run_once(args.scale, th, timers, tally, Path(tmp))
                rec["runs"].append(r)
                say(f"USGS x{args.scale:g}, {th} thread(s): {r['wall_s']:.1f} s wall ({r['run_wall_s']:.1f} s run, "
                    f"{r['cpu_s']:.1f} s CPU), {r['steps']:,} steps, {r['particles_final']:,} particles at the end, "
                    f"{r['particle_steps_per_s']:.3g} particle-steps/s, other processes {r['other_cores']:.2f} cores")
                write_record("usgs", {**rec, **kept, "loadavg": os.getloadavg()})  # kept if a later run is stopped
        if not args.no_study:
            for jobs in args.study_jobs:
                rec["study"].append(study(jobs or None, Path(tmp)))
                say(f"parametric study, jobs {rec['study'][-1]['jobs']}: {rec['study'][-1]['wall_s']:.1f} s")
    rec["load"] = load.result
    rec["loadavg"] = os.getloadavg()
    if args.study_only:  # keep the whole runs of the last record beside this study
        rec = {**rec, "scale": old.get("scale", rec["scale"]), "runs": old.get("runs", []),
               "runs_date": old.get("runs_date", old.get("date"))}
    rec.update(kept)
    write_record("usgs", rec)
    say(report(rec))
    return 0


def report(rec: dict) -> str:
    lines = []
    runs = rec.get("runs", [])
    if runs:
        cols = [("threads", "threads", "d"), ("particles_final", "fluid particles (end)", ",d"),
                ("steps", "steps (main + free field)", ",d"), ("run_wall_s", "run wall s", ".1f"),
                ("wall_s", "with figures s", ".1f"), ("cpu_s", "CPU s", ".1f"),
                ("particle_steps_per_s", "particle-steps/s", ".3g"), ("other_cores", "other processes (cores)", ".2f")]
        lines.append(markdown_table(runs, cols))
        cats = list(runs[0]["parts_s"])
        rows = []
        for c in cats:
            row = {"part": c}
            for r in runs:
                v = r["parts_s"].get(c, 0.0)
                row[f"s{r['threads']}"] = v
                row[f"p{r['threads']}"] = 100 * v / r["wall_s"]
            rows.append(row)
        cols = [("part", "part of the run", "")]
        for r in runs:
            cols += [(f"s{r['threads']}", f"s, {r['threads']} thr", ".1f"), (f"p{r['threads']}", "%", ".1f")]
        lines.append(markdown_table(rows, cols))
        top = ", ".join(f"{k} {v:.1f} s" for k, v in list(runs[0]["core_calls_s"].items())[:6])
        lines.append(f"{OTHER_CORE} ({runs[0]['threads']} thread(s)), the largest: {top}")
    for s in rec.get("study", []):
        lines.append(f"parametric study (inputs/sweep_paper.nml, {s['runs']} runs), jobs {s['jobs']}: {s['wall_s']:.1f} s")
    return "\n\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
