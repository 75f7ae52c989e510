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
SPACING = {1500: 0.003133, 2121: 0.0022155, 3000: 0.0015665}
QUASI_2D = ["scene.dims=1", "scene.handover=.false.", "boundaries.periodic_sides=.false.", "numerics.B=10.0"]
COMMON = ["monitor.free_field=.false.", "monitor.animation=.false.", "numerics.threads=1"]
CONFINED = ["monitor.free_field=.true.", "monitor.free_field_form='confined'", "release.spacing=0.00625",
            "release.spacing_y=0.2"]
# the confined quasi-3-D free field alone at the paper's counts (1500 / 19,500): runner.free_field_scenes'
# companion run as the scene itself (periodic sides to the end of the bed at s = 183.06 m)
CONFINED_PAPER = ["boundaries.periodic_until=183.06", "monitor.free_field=.false.", "output.peak_fields=.false."]
LINES = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)
MOUTH = 83.06  # s of the channel mouth (usgs_flume.nml channel_end)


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
    """The late growth of the kinetic energy: from the first time it falls below 10 % of its
    peak (the mass nearly at rest), the largest ratio of KE to its running minimum since then,
    with the times of that minimum and maximum (1 where it only decays), and the largest
    speed after the mass first fell below 10 %."""
    k_peak = max(range(len(ke)), key=ke.__getitem__)
    k10 = next((k for k in range(k_peak, len(ke)) if ke[k] < 0.1 * ke[k_peak]), None)
    out = {"ke_peak_J": ke[k_peak], "t_peak_s": t[k_peak], "t_end_s": t[-1]}
    if k10 is None:
        return {**out, "late_growth": None}
    best, k_min, k_best, k_low = 1.0, k10, k10, k10
    for k in range(k10, len(ke)):
        if ke[k] < ke[k_low]:
            k_low = k
        if ke[k] / max(ke[k_low], 1e-300) > best:
            best, k_min, k_best = ke[k] / max(ke[k_low], 1e-300), k_low, k
    return {**out, "t_below_10pc_s": t[k10], "t_first_min_s": t[k_min], "ke_first_min_J": ke[k_min],
            "t_late_max_s": t[k_best], "ke_late_max_J": ke[k_best], "late_growth": best,
            "max_speed_after_min": max(speed[k10:])}


def measures(folder: Path, prefix: str = "") -> dict:
    summary = json.loads((folder / "summary.json").read_text())
    out = surge(*energy_history(folder))
    loads = {f"{row['distance']:g}": row for row in summary.get("impact_force", []) if row["distance"] in LINES}
    out["mouth_arrival_s"] = summary.get("mouth_arrival_s")
    out["came_to_rest"] = summary.get("came_to_rest")
    out["runout_s"] = summary.get("runout_s")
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


def table(results: dict) -> str:
    """The markdown tables of docs/shock_capturing.md from the results file."""
    rows = ["| run | alpha | KE low before the rise (J, s) | late KE max (J, s) | late max / peak | late growth | max speed after (m/s) "
            "| at rest | mouth (s) | front at the end (m past the mouth) | " + " | ".join(f"{d:g} m" for d in LINES) + " |",
            "|---" * (10 + len(LINES)) + "|"]
    for name, r in sorted(results["runs"].items(), key=lambda kv: kv[0]):
        if "error" in r:
            continue
        for label, m in [(name, r)] + ([(name + " free field", r["free_field"])] if "free_field" in r else []):
            g = m.get("late_growth")
            low = f"{m['ke_first_min_J']:.3g} at {m['t_first_min_s']:.2f}" if g and g > 1.0 else "-"
            high = f"{m['ke_late_max_J']:.3g} at {m['t_late_max_s']:.2f}" if g and g > 1.0 else "-"
            loads = [m["loads"].get(f"{d:g}") for d in LINES]
            cells = [f"{q['F_per_width_max'] / 1e3:.1f} ({q['t_of_max']:.1f} s)" if q else "-" for q in loads]
            mouth = m.get("mouth_arrival_s")
            kind, _, alpha = label.partition("_a")
            alpha, _, part = alpha.partition(" ")
            late = m["ke_late_max_J"] / m["ke_peak_J"] if g and g > 1.0 else None
            kind = {"confined": "quasi-3-D coarse, spreading", "confined_paper": "quasi-3-D 1500 / 19,500, confined"}.get(
                kind, kind.replace("q2d_", "quasi-2-D, "))
            if part:
                kind = kind.replace("spreading", "confined")
            rows.append(f"| {kind} | {alpha} | {low} | {high} | {'-' if late is None else format(late, '.2g')} | {'-' if g is None else format(g, '.3g')} | {m.get('max_speed_after_min', 0):.1f} | "
                        f"{'yes, ' + format(m['t_end_s'], '.1f') + ' s' if m.get('came_to_rest') else 'no'} | "
                        f"{'-' if mouth is None else format(mouth, '.2f')} | "
                        f"{'-' if m.get('runout_s') is None else format(m['runout_s'] - MOUTH, '.1f')} | "
                        + " | ".join(cells) + " |")
    return "\n".join(rows)


def figure(out_root: Path, path: Path) -> None:
    """Kinetic energy against time of the quasi-2-D free fields, one panel per level."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    levels = sorted({int(f.name.split("_")[1]) for f in out_root.glob("q2d_*_a*") if (f / "monitor.csv").exists()})
    fig, axes = plt.subplots(1, len(levels), figsize=(5 * len(levels), 3.6), sharey=True, squeeze=False)
    for ax, level in zip(axes[0], levels):
        for folder in sorted(out_root.glob(f"q2d_{level}_a*"), key=lambda f: float(f.name.split("_a")[1])):
            if (folder / "monitor.csv").exists():
                t, ke, _ = energy_history(folder)
                ax.semilogy(t, ke, lw=1, label=f"alpha = {folder.name.split('_a')[1]}")
        ax.set_title(f"quasi-2-D free field, {level} particles")
        ax.set_xlabel("t (s)")
        ax.set_xlim(5, 30)
        ax.set_ylim(1e2, 2e6)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("kinetic energy (J, monitor.csv)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alphas", type=float, nargs="+", default=[0.0, 0.1, 0.5, 1.0])
    ap.add_argument("--levels", type=int, nargs="+", default=[1500, 2121])
    ap.add_argument("--confined", action="store_true", help="the confined quasi-3-D free field (coarse) instead")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "shock_capturing")
    ap.add_argument("--stoker", action="store_true", help="Stoker's wet-bed dam break at each alpha instead")
    ap.add_argument("--confined-paper", action="store_true",
                    help="the confined quasi-3-D free field alone at the paper's counts instead")
    ap.add_argument("--figure", action="store_true", help="docs/img/shock_capturing_ke.png from the runs in --out")
    ap.add_argument("--table", action="store_true", help="print the markdown tables from the results file")
    ap.add_argument("--remeasure", action="store_true", help="measure the finished runs in --out again")
    args = ap.parse_args(argv)
    if args.figure:
        figure(args.out, ROOT / "docs" / "img" / "shock_capturing_ke.png")
        return
    if args.table:
        print(table(json.loads(RESULTS.read_text())))
        return
    if args.remeasure:
        old = json.loads(RESULTS.read_text())
        for name, r in old["runs"].items():
            folder = args.out / name
            if "error" not in r and (folder / "summary.json").exists():
                r.update(measures(folder))
                if (folder / "free_field" / "summary.json").exists():
                    r["free_field"] = measures(folder / "free_field")
        RESULTS.write_text(json.dumps(old, indent=1) + "\n")
        return
    if args.stoker:
        old = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        old["stoker"] = stoker_table(args.alphas)
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(old, indent=1) + "\n")
        return
    for alpha in args.alphas:
        av = [f"numerics.artificial_viscosity={alpha}"]  # 0 too: the scene itself sets 0.5
        if args.confined_paper:
            r = run(f"confined_paper_a{alpha:g}", CONFINED_PAPER + COMMON + av, args.out)
            merge([r])
            print(json.dumps(r)[:400], flush=True)
            continue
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
