"""The USGS flume with an evolving pore pressure against the constant ratio (issue 16).

Runs, at the scenes' own resolution (the paper's 1500 channel particles, 19,500 after the hand-over,
since 1c0ff3f; the record in docs was taken at 752 / 7520: --set release.spacing=0.00625
--set release.spacing_y=0.2):
  constant   inputs/usgs_flume.nml            r_u = 0.6 throughout (the paper, Table 1)
  evolving   inputs/usgs_dynamic_pore.nml     r_u 0.6 -> 0.5 at pi^2 D / (4 h^2), D = 0.1 m^2/s
  effective  the same with &material effective_stress = .true. (k = r_u + (1 - r_u) k')
each with its free-field companion, and prints (and writes to
benchmarks/results/usgs_pore_pressure.json) front arrivals, runout, deposit, when the front
stopped, the barrier loads and their ratios, and the pore-pressure ratio at the end; copies
the evolving run's pore_pressure.png and deposit_map.png to docs/img/ and draws the D sweep
(out/sweep_usgs_diffusivity, from inputs/sweep_usgs_diffusivity.nml) into
docs/img/usgs_diffusivity_sweep.png.

"Time to rest": the time the run stopped at rest (every particle slower than &scene
rest_speed = 1 cm/s), or "not by t_end"; with it the time after which every particle stays
below 5 cm/s and the time after which the front moves less than 1 cm (from monitor.csv).

Usage: python benchmarks/usgs_pore_pressure.py [--out out/pore_study] [--only NAME ...]
"""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "constant": ("usgs_flume.nml", []),
    "evolving": ("usgs_dynamic_pore.nml", []),
    "effective": ("usgs_dynamic_pore.nml", ["material.effective_stress=.true."]),
}
COMMON = ["monitor.animation=.false.", "numerics.threads=1"]  # one thread per run: the cases can share the cores


def front_stop_time(monitor_csv: Path, tol=0.01) -> float | None:
    """First monitor time after which the front advances less than tol (m) until the end;
    None if it was still doing so over the last second."""
    m = np.genfromtxt(monitor_csv, delimiter=",", names=True)
    t, front = m["t"], m["front"]
    moving = np.flatnonzero(front[-1] - front > tol)  # records still more than tol behind the final front
    if len(moving) == 0:
        return float(t[0])
    stop = float(t[moving[-1] + 1])
    return None if stop > t[-1] - 1.0 else stop


def slow_from(monitor_csv: Path, speed=0.05) -> float | None:
    """First monitor time after which every particle stays slower than speed (m/s)."""
    m = np.genfromtxt(monitor_csv, delimiter=",", names=True)
    fast = np.flatnonzero(m["max_speed"] >= speed)
    if len(fast) == 0:
        return float(m["t"][0])
    return None if fast[-1] + 1 >= len(m) else float(m["t"][fast[-1] + 1])


def kinetic_share(monitor_csv: Path) -> float:
    m = np.genfromtxt(monitor_csv, delimiter=",", names=True)
    return float(m["kinetic_energy"][-1] / m["kinetic_energy"].max())


def collect(out: Path) -> dict:
    s = json.loads((out / "summary.json").read_text())
    return {
        "arrivals": {f"{g['s']:g}": g["t_arrival"] for g in s["front_arrival"]},
        "runout_s": s["runout_s"], "t_final": s["t_final"], "came_to_rest": s["came_to_rest"],
        "front_stopped_s": front_stop_time(out / "monitor.csv"), "kinetic_share_end": kinetic_share(out / "monitor.csv"),
        "slower_than_5cm_s_from": slow_from(out / "monitor.csv") or (s["t_final"] if s["came_to_rest"] else None),
        "handover_time_s": s.get("handover_time_s"), "settle_duration_s": s.get("settle_duration_s"),
        "spreading_angle_max_deg": s.get("spreading_angle_max_deg"),
        "deposit": s["deposit"], "impact": s.get("impact_force_ratio", []), "pore_pressure": s.get("pore_pressure"),
    }


def markdown(results: dict) -> str:
    names = list(results)
    rows = []

    def row(label, fn, fmt="{:.2f}", missing="-"):
        vals = []
        for n in names:
            try:
                v = fn(results[n])
            except (KeyError, IndexError, TypeError):
                v = None
            vals.append(missing if v is None or (isinstance(v, float) and np.isnan(v)) else fmt.format(v))
        rows.append(f"| {label} | " + " | ".join(vals) + " |")

    for g in results[names[0]]["arrivals"]:
        row(f"front at {g} m (s)", lambda r, g=g: r["arrivals"][g])
    row("runout, front s at the end (m)", lambda r: r["runout_s"])
    row("front stopped (moves < 1 cm after) (s)", lambda r: r["front_stopped_s"], "{:.1f}",
        missing="still moving at the end")
    row("at rest, every particle below 1 cm/s (s)", lambda r: r["t_final"] if r["came_to_rest"] else None, "{:.1f}",
        missing="not by t_end")
    row("every particle below 5 cm/s from (s)", lambda r: r["slower_than_5cm_s_from"], "{:.1f}", missing="never")
    row("deposit length (m)", lambda r: r["deposit"]["length"], "{:.1f}")
    row("deposit width (m)", lambda r: r["deposit"]["width"], "{:.1f}")
    row("deposit peak depth (m)", lambda r: r["deposit"]["max_depth"], "{:.3f}")
    row("deposit peak at s (m)", lambda r: r["deposit"]["s_of_max_depth"], "{:.1f}")
    row("share beside the mouth", lambda r: r["deposit"]["share_beside_mouth"], "{:.3f}")
    row("largest spreading angle (deg)", lambda r: r["spreading_angle_max_deg"], "{:.0f}")
    for i, d in enumerate(r["distance"] for r in results[names[0]]["impact"]):
        if d > 10:
            break
        row(f"F/L 3-D at {d:g} m (kN/m)", lambda r, i=i: r["impact"][i]["F3d"] / 1e3)
        row(f"F/L free field at {d:g} m (kN/m)", lambda r, i=i: r["impact"][i]["Ffree"] / 1e3)
        row(f"ratio at {d:g} m", lambda r, i=i: r["impact"][i]["ratio"], missing="no flow")
    row("r_u at the end: mean", lambda r: r["pore_pressure"]["r_u_mean"], "{:.3f}")
    row("r_u beside the mouth", lambda r: r["pore_pressure"]["r_u_beside_mouth"], "{:.3f}")
    row("r_u on the pad in front of the mouth", lambda r: r["pore_pressure"]["r_u_pad_in_front"], "{:.3f}")
    head = "| quantity | " + " | ".join(names) + " |\n|---|" + "---|" * len(names)
    return head + "\n" + "\n".join(rows)


def sweep_figure(folder: Path, path: Path) -> Path | None:
    """Runout, mouth arrival and the impact-force ratio at 0, 2 and 4 m against D, from the
    table of inputs/sweep_usgs_diffusivity.nml (dasph report writes results.csv); D = 0 is
    drawn at the left edge."""
    import csv

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f = folder / "results.csv"
    if not f.exists():
        return None
    rows = [r for r in csv.DictReader(f.open()) if r["status"] == "finished"]
    D = np.array([float(r["material.diffusivity"]) for r in rows])
    order = np.argsort(D)
    D = D[order]
    rows = [rows[i] for i in order]
    x = np.where(D > 0, D, D[D > 0].min() / 10 if (D > 0).any() else 1e-8)

    def col(name):
        return np.array([float(r[name]) if r.get(name) not in (None, "") else np.nan for r in rows])

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    mouth = col("runout_s") - col("extent[-1].front_past_mouth")
    a1.semilogx(x, col("runout_s") - mouth, "o-", label="runout past the mouth (m)")
    a1.semilogx(x, col("mouth_arrival_s") - 10.0, "s-", label="mouth arrival - 10 s (observed) (s)")
    a1.axvspan(1e-7, 1e-4, color="0.9", zorder=0, label="SGM slurries (Major et al. 1997)")
    a1.set_xlabel("pore-pressure diffusivity D (m^2/s; leftmost point: D = 0)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    for i, d in ((0, 0), (1, 2), (2, 4), (5, 10)):
        a2.semilogx(x, col(f"impact_force_ratio[{i}].ratio"), "o-", label=f"{d} m past the mouth")
    a2.axvspan(1e-7, 1e-4, color="0.9", zorder=0)
    a2.set_xlabel("pore-pressure diffusivity D (m^2/s; leftmost point: D = 0)")
    a2.set_ylabel("impact force ratio, quasi-3-D / free field")
    a2.legend(fontsize=8, title="no point: no flow reaches the line")
    a2.grid(alpha=0.3)
    fig.suptitle("USGS flume, evolving pore pressure: sweep over D (reduced resolution, 376 / 3008 particles)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "out" / "pore_study"))
    ap.add_argument("--only", nargs="*", default=list(CASES))
    ap.add_argument("--set", action="append", default=[], help="extra GROUP.KEY=VALUE for every run")
    args = ap.parse_args(argv)
    from dasph.config import load_scene
    from dasph.plots import run_figures
    from dasph.runner import run_scene

    out = Path(args.out)
    results = {}
    for name in CASES:
        scene, sets = CASES[name]
        folder = out / name
        if name in args.only:
            sc = load_scene(ROOT / "inputs" / scene, COMMON + sets + args.set)
            res = run_scene(sc, folder, progress=False, log=lambda *a: None, overwrite=True)
            run_figures(res, log=lambda *a: None)
        if (folder / "summary.json").exists():
            results[name] = collect(folder)
    text = markdown(results)
    print(text)
    rec = ROOT / "benchmarks" / "results" / "usgs_pore_pressure.json"
    rec.write_text(json.dumps({"cases": {k: CASES[k] for k in results}, "extra_set": args.set,
                               "results": results, "table": text}, indent=1, default=float) + "\n")
    img = ROOT / "docs" / "img"
    sweep_figure(ROOT / "out" / "sweep_usgs_diffusivity", img / "usgs_diffusivity_sweep.png")
    if (out / "evolving" / "pore_pressure.png").exists() and not args.set:
        shutil.copy(out / "evolving" / "pore_pressure.png", img / "usgs_pore_pressure.png")
        shutil.copy(out / "evolving" / "deposit_map.png", img / "usgs_dynamic_pore_deposit.png")


if __name__ == "__main__":
    main()
