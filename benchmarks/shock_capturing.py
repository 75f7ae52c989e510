"""Late surges of the channelised USGS deposit and the artificial viscosity
(docs/shock_capturing.md).

Runs the quasi-2-D free field of inputs/usgs_flume.nml (dims = 1, no hand-over, no
periodic sides, B = 10) at the paper's 1500 channel particles (spacing 0.003133 m) and at
2121 (0.0022155 m) with &numerics artificial_viscosity = 0, 0.1, 0.5 and 1.0, each on one
thread, and reports per run: the kinetic energy's first minimum after its peak (the mass
first nearly at rest) and the largest kinetic energy after it (their ratio is the late
growth), the largest speed after that minimum, the mouth arrival time, and the design line
loads at 0-10 m past the mouth (summary.json impact_force).  Optionally (--confined) the
confined quasi-3-D free field at a coarse spacing.

    python benchmarks/shock_capturing.py [--alphas 0 0.1 0.5 1] [--levels 1500 2121] [--confined]

Results go to benchmarks/results/shock_capturing.json (merged by run name, so parts can
run in separate processes).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "shock_capturing.json"
SCENE = ROOT / "inputs" / "usgs_flume.nml"
SPACING = {1500: 0.003133, 2121: 0.0022155}
QUASI_2D = ["scene.dims=1", "scene.handover=.false.", "boundaries.periodic_sides=.false.", "numerics.B=10.0"]
COMMON = ["monitor.free_field=.false.", "monitor.animation=.false.", "numerics.threads=1"]
CONFINED = ["monitor.free_field=.true.", "monitor.free_field_form='confined'", "release.spacing=0.00625",
            "release.spacing_y=0.2"]
LINES = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)


def run(name: str, overrides: list[str], out_root: Path) -> dict:
    out = out_root / name
    cmd = [sys.executable, "-m", "dasph", "run", str(SCENE), "--out", str(out), "--overwrite", "--no-plots"]
    for o in overrides:
        cmd += ["--set", o]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    t0 = time.time()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.time() - t0
    if proc.returncode != 0:
        return {"name": name, "overrides": overrides, "error": proc.stderr[-2000:]}
    return {"name": name, "overrides": overrides, "wall_s": wall, **measures(out)}


def energy_history(folder: Path):
    with open(folder / "monitor.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(line for line in fh if not line.startswith("#"))]
    t = [float(r["t"]) for r in rows]
    ke = [float(r["kinetic_energy"]) for r in rows]
    speed = [float(r["max_speed"]) for r in rows]
    return t, ke, speed


def surge(t, ke, speed) -> dict:
    """The first minimum of KE after its peak below 10 % of the peak (the mass first nearly at
    rest), the largest KE and speed after it, and their ratio."""
    k_peak = max(range(len(ke)), key=ke.__getitem__)
    k_min = None
    for k in range(k_peak + 1, len(ke) - 1):
        if ke[k] < 0.1 * ke[k_peak] and ke[k] <= ke[k - 1] and ke[k] <= ke[k + 1]:
            k_min = k
            break
    if k_min is None:
        return {"ke_peak_J": ke[k_peak], "t_peak_s": t[k_peak], "first_minimum": None}
    k_late = max(range(k_min, len(ke)), key=ke.__getitem__)
    return {"ke_peak_J": ke[k_peak], "t_peak_s": t[k_peak], "t_first_min_s": t[k_min], "ke_first_min_J": ke[k_min],
            "t_late_max_s": t[k_late], "ke_late_max_J": ke[k_late], "late_growth": ke[k_late] / max(ke[k_min], 1e-300),
            "max_speed_after_min": max(speed[k_min:]), "t_end_s": t[-1]}


def measures(folder: Path, prefix: str = "") -> dict:
    summary = json.loads((folder / "summary.json").read_text())
    out = surge(*energy_history(folder))
    loads = {f"{row['distance']:g}": row for row in summary.get("impact_force", []) if row["distance"] in LINES}
    out["mouth_arrival_s"] = summary.get("mouth_arrival_s")
    out["came_to_rest"] = summary.get("came_to_rest")
    out["loads"] = loads
    out["steps"] = summary.get("steps")
    return out


def merge(results: list[dict]) -> None:
    old = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    old.setdefault("runs", {})
    for r in results:
        old["runs"][r["name"]] = r
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    old["commit"] = commit.stdout.strip()
    RESULTS.write_text(json.dumps(old, indent=1) + "\n")


def stoker_table(alphas) -> list[dict]:
    """Stoker's wet-bed dam break of tests/test_artificial_viscosity.py (h0 = 1 m, h1 = 0.1 m,
    1000 particles, B = 10, t = 1.5 s) at each alpha: bore position, plateau depth, overshoot,
    total variation behind the bore and E, against Stoker's bore at S t and h_m."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("stoker_case", ROOT / "tests" / "test_artificial_viscosity.py")
    case = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(case)
    from dasph.analytic import stoker_state
    hm, um, S = stoker_state(case.H0, case.H1, case.G)
    rows = []
    for alpha in alphas:
        t0 = time.time()
        sim = case.stoker_run(alpha if alpha > 0 else None)
        rows.append({"alpha": alpha, **case.plateau_measures(sim), "E": case.stoker_error(sim), "steps": sim.steps,
                     "wall_s": time.time() - t0, "bore_exact": S * case.T, "hm_exact": hm})
        print(rows[-1], flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alphas", type=float, nargs="+", default=[0.0, 0.1, 0.5, 1.0])
    ap.add_argument("--levels", type=int, nargs="+", default=[1500, 2121])
    ap.add_argument("--confined", action="store_true", help="the confined quasi-3-D free field (coarse) instead")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "shock_capturing")
    ap.add_argument("--stoker", action="store_true", help="Stoker's wet-bed dam break at each alpha instead")
    args = ap.parse_args(argv)
    if args.stoker:
        old = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        old["stoker"] = stoker_table(args.alphas)
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(old, indent=1) + "\n")
        return
    for alpha in args.alphas:
        av = [f"numerics.artificial_viscosity={alpha}"] if alpha > 0 else []
        if args.confined:
            r = run(f"confined_a{alpha:g}", CONFINED + ["monitor.animation=.false.", "numerics.threads=1"] + av,
                    args.out)
            if "error" not in r:  # the confined free field's own folder
                r["free_field"] = measures(args.out / r["name"] / "free_field")
            merge([r])
            print(json.dumps(r)[:400], flush=True)
            continue
        for level in args.levels:
            r = run(f"q2d_{level}_a{alpha:g}", QUASI_2D + COMMON + [f"release.spacing={SPACING[level]}"] + av,
                    args.out)
            merge([r])
            print(json.dumps(r)[:400], flush=True)


if __name__ == "__main__":
    main()
