"""Barrier loads of the USGS scene (inputs/usgs_flume.nml): convergence with resolution and
the spread of an ensemble, for docs/validation.md ("Barrier loads").

Every run is the scene's own (spreading quasi-3-D run, the confined quasi-3-D free field and
the quasi-2-D free field, &monitor free_field_form = 'both'), without plots:
- convergence: half the paper's counts (752 / 10 slices: the parametric study's level), the
  paper's particle counts (1500 in the channel phase, 13 slices across the
  2 m channel: 19,500 after the hand-over), 2x and 4x in the 3-D phase (the spacing along s
  and across both divided by sqrt(2) and 2): the design line loads at 0-10 m past the mouth;
  the two finest must differ by less than 10 % wherever the load exceeds 10 % of its peak;
- ensemble: the default resolution with both spacings scaled by 0.96 .. 1.04; the coefficient
  of variation of each design load above 10 % of its peak must be below 15 %;
- consistency: confined quasi-3-D against quasi-2-D free field at the finest resolution;
- lab: the laboratory scenes (inputs/lab_water.nml, lab_sand.nml) at the spacings LAB_SPACINGS:
  the front past the mouth and the lateral spread they report against the observations.

Runs are kept under out/barrier_loads/<name>/ and reused when their resolved input is
unchanged (so the script can be stopped and rerun); results go to
benchmarks/results/barrier_loads.json, the tables into docs/validation.md under
"## Barrier loads" (the rest of the file is kept) and the figure into
docs/img/barrier_loads.png.

Usage: OMP_NUM_THREADS=1 nice -n 5 python benchmarks/barrier_loads.py [--part convergence|ensemble|all]
       [--members 11] [--levels 3] [--docs-only]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "inputs" / "usgs_flume.nml"
OUT = ROOT / "out" / "barrier_loads"
RESULTS = ROOT / "benchmarks" / "results" / "barrier_loads.json"
DOC = ROOT / "docs" / "validation.md"
FIGURE = ROOT / "docs" / "img" / "barrier_loads.png"
HEADING = "## Barrier loads"
DISTANCES = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)
WIDTH = 2.0
PAPER = (0.003133, 13)   # spacing along s in the head box (1500 particles), slices across the channel
LEVELS = {"half": (0.00625, 0.2),                       # 752 x 10 = 7520: the parametric study's level
          "paper": (PAPER[0], 0.1538),                  # the shipped scene: 1500 x 13 = 19,500
          "2x": (PAPER[0] / math.sqrt(2), WIDTH / 18),     # 2121 x 18 = 38,178 in 3-D (1.96x)
          "4x": (PAPER[0] / 2, WIDTH / 26)}                # 3000 x 26 = 78,000 (4.0x)
COMMON = ["numerics.threads=1"]  # the scene as shipped (free_field_form = 'both'), one thread per run: two runs share the 2 cores (results are bit-identical across thread counts)


def run(name: str, spacing: float, spacing_y: float) -> dict:
    """One scene run (with both free fields), reused if already finished with the same input."""
    out = OUT / name
    sets = COMMON + [f"release.spacing={spacing:.7g}", f"release.spacing_y={spacing_y:.7g}"]
    summary = out / "summary.json"
    args = [sys.executable, "-m", "dasph", "run", str(SCENE), "--out", str(out), "--no-plots"]
    for s in sets:
        args += ["--set", s]
    if summary.exists():
        old = json.loads(summary.read_text())
        same = (out / "resolved.nml").exists() and _resolved(sets) == namelist_body((out / "resolved.nml").read_text())
        if old.get("status") == "finished" and "impact_force_ratio" in old and same:
            return _collect(out, name, spacing, spacing_y)
    if out.exists() and "--overwrite" in _run_help():
        args.append("--overwrite")
    print(f"barrier_loads: running {name} (spacing {spacing:.6g} m, across {spacing_y:.4g} m)", flush=True)
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return _collect(out, name, spacing, spacing_y)


def _run_help() -> str:
    return subprocess.run([sys.executable, "-m", "dasph", "run", "--help"], capture_output=True, text=True).stdout


def namelist_body(text: str) -> str:
    from dasph.config import namelist_body as body  # the scene without its version stamp
    return body(text)


def _resolved(sets) -> str:
    from dasph.config import load_scene
    from dasph.runner import resolved_text
    return resolved_text(load_scene(SCENE, sets))


RUNS = {"F3d": "", "Ffree": "free_field", "Ffree_2d": "free_field_2d"}  # each load and the folder of its run


def _surge(folder: Path) -> dict | None:
    """The run's late surge (dasph.diagnostics.energy_regrowth over its monitor.csv), if any."""
    from dasph.diagnostics import energy_regrowth
    m = np.genfromtxt(folder / "monitor.csv", delimiter=",", names=True)
    return energy_regrowth(m["t"], m["kinetic_energy"], m["max_speed"])


def _collect(out: Path, name, spacing, spacing_y) -> dict:
    s = json.loads((out / "summary.json").read_text())
    f = {k: json.loads((out / k / "summary.json").read_text()) for k in ("free_field", "free_field_2d")}
    summaries = {key: (s if not sub else f[sub]) for key, sub in RUNS.items()}
    surges = {key: _surge(out / sub if sub else out) for key, sub in RUNS.items()}
    rows = []
    for r in s["impact_force_ratio"]:
        if r["distance"] not in DISTANCES:
            continue
        row = {"distance": r["distance"], "F3d": r["F3d"], "Ffree": r["Ffree"], "Ffree_2d": r.get("Ffree_2d"),
               "ratio": r["ratio"], "ratio_2d": r.get("ratio_2d"), "q3d_peak": r["q3d_peak"],
               "qfree_peak": r["qfree_peak"]}
        for key in RUNS:  # whether the design load was reached after the run's late surge began
            line = next(x for x in summaries[key]["impact_force"] if x["distance"] == r["distance"])
            row[f"{key}_t"] = line.get("t_of_max")
            row[f"{key}_surge"] = bool(surges[key] is not None and line.get("t_of_max") is not None
                                       and line["F_per_width_max"] > 0 and line["t_of_max"] >= surges[key]["t_low"])
        rows.append(row)
    return {"name": name, "spacing": spacing, "spacing_y": spacing_y, "particles_1d": f["free_field_2d"]["particles"],
            "particles_3d": s["particles"], "mouth_arrival_s": s.get("mouth_arrival_s"),
            "smoothing_length_final": s["smoothing_length_final"],
            "wall_time_s": s["wall_time_s"] + sum(v["wall_time_s"] for v in f.values()),
            "surges": surges, "rows": rows}


LAB_SPACINGS = (0.007, 0.005, 0.0035, 0.0025)   # 1653, 3200, about 6500 and 12,800 particles
# each scene's shipped smoothing first, then the other one (its spacings: all but the finest)
LAB_SMOOTHING = {"lab_water": ("global", "particle"), "lab_sand": ("particle", "global")}
LAB_TOLERANCE = 0.10  # the finest two spacings of the shipped smoothing: the barrier loads' criterion


def lab_run(name: str, spacing: float, smoothing: str) -> dict:
    """A laboratory scene at one spacing and smoothing, to t = 1 s (its last observation): what
    it reports (front past the mouth, lateral spread: the flow's outline, &observations
    outline_depth)."""
    out = OUT / f"{name}_{smoothing}_{spacing:g}"
    sets = [f"release.spacing={spacing:g}", f"numerics.smoothing='{smoothing}'", "monitor.animation=.false.",
            "numerics.threads=1", "scene.t_end=1.0", "output.times=0.5, 1.0"]
    args = [sys.executable, "-m", "dasph", "run", str(ROOT / "inputs" / f"{name}.nml"), "--out", str(out),
            "--no-plots"]
    for s in sets:
        args += ["--set", s]
    summary = out / "summary.json"
    if not (summary.exists() and json.loads(summary.read_text()).get("status") == "finished"):
        if out.exists() and "--overwrite" in _run_help():
            args.append("--overwrite")
        print(f"barrier_loads: running {name} at {spacing:g} m ({smoothing} smoothing)", flush=True)
        subprocess.run(args, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    s = json.loads(summary.read_text())
    final = s["extent"][-1]
    return {"spacing": spacing, "smoothing": smoothing, "particles": s["particles"], "wall_time_s": s["wall_time_s"],
            "particle_front": final.get("front_past_mouth"), "particle_spread": final.get("spread"),
            "observations": [{k: r[k] for k in ("t", "quantity", "observed", "model")} for r in s["observations"]]}


def lab_runs(name: str) -> list[dict]:
    shipped, other = LAB_SMOOTHING[name]
    return [lab_run(name, ds, shipped) for ds in LAB_SPACINGS] + [lab_run(name, ds, other) for ds in LAB_SPACINGS[:-1]]


def lab_converged(runs: list[dict]) -> list[dict]:
    """Relative change of each reported quantity between the finest two spacings of the
    shipped smoothing."""
    mine = [r for r in runs if r["smoothing"] == runs[0]["smoothing"]]
    a, b = mine[-2], mine[-1]
    out = []
    for oa, ob in zip(a["observations"], b["observations"]):
        diff = (ob["model"] - oa["model"]) / abs(oa["model"]) if oa["model"] else math.nan
        out.append({"quantity": f"{oa['quantity']} at {oa['t']:g} s", "coarser": oa["model"], "finer": ob["model"],
                    "difference": diff, "holds": bool(np.isfinite(diff) and abs(diff) < LAB_TOLERANCE)})
    return out


def converged_check(a: dict, b: dict, key: str, tol=0.10, floor=0.10) -> list[dict]:
    """Relative difference of the finest two levels per line, where the finest load exceeds
    floor of its peak over the lines."""
    va = np.array([r[key] for r in a["rows"]], float)
    vb = np.array([r[key] for r in b["rows"]], float)
    peak = np.nanmax(vb) if np.any(np.isfinite(vb)) else 0.0
    out = []
    for d, x, y in zip(DISTANCES, va, vb):
        loaded = bool(y > floor * peak) if key != "ratio" else True
        diff = (y - x) / x if x and np.isfinite(x) and x != 0 else math.nan
        out.append({"distance": d, "coarser": x, "finer": y, "difference": diff, "loaded": loaded,
                    "holds": (not loaded) or (np.isfinite(diff) and abs(diff) < tol)})
    return out


def ensemble_stats(members: list[dict], key: str) -> list[dict]:
    v = np.array([[r[key] for r in m["rows"]] for m in members], float)
    mean, sd = np.nanmean(v, axis=0), np.nanstd(v, axis=0, ddof=1)
    peak = np.nanmax(mean)
    out = []
    for k, d in enumerate(DISTANCES):
        cv = sd[k] / mean[k] if mean[k] > 0 else math.nan
        loaded = bool(mean[k] > 0.1 * peak)
        out.append({"distance": d, "mean": float(mean[k]), "sd": float(sd[k]), "cv": float(cv),
                    "min": float(np.nanmin(v[:, k])), "max": float(np.nanmax(v[:, k])), "loaded": loaded,
                    "holds": (not loaded) or (np.isfinite(cv) and cv < 0.15)})
    return out


def _num(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def _fmt(x, digits=3):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x / 1000:.{digits}g}" if abs(x) >= 1 else f"{x:.2g}"


def _surged(row: dict, key: str) -> bool:
    if key == "ratio":
        return bool(row.get("F3d_surge") or row.get("Ffree_surge"))
    return bool(row.get(f"{key}_surge"))


def _surge_text(sg) -> str:
    if not sg:
        return "none"
    return f"x{sg['growth']:.0f} ({sg['t_low']:.1f} -> {sg['t_high']:.1f} s, {sg['max_speed']:.1f} m/s)"


def _provenance(res: dict) -> str:
    """Which commit and date each part of the record was measured at."""
    prov = res.get("provenance")
    if not prov:  # a record written before parts kept their own
        return f"{res.get('commit', '?')}, {res.get('date', '?')}"
    names = {"convergence": "USGS convergence", "ensemble": "USGS ensemble", "lab": "the laboratory scenes"}
    return "; ".join(f"{names[p]}: main {v['commit']}, {v['date']}" for p, v in prov.items() if p in names)


def markdown(res: dict) -> str:
    lines = [HEADING, "",
             "Written by `benchmarks/barrier_loads.py` (rerun it to re-measure; numbers from "
             f"{_provenance(res)}). USGS scene, 10 m^3 of debris; every "
             "load is the design line load of docs/physics.md (\"Barrier line loads\"), from the scene as shipped "
             f"(shock capturing: `artificial_viscosity = {res.get('artificial_viscosity', 0):g}`): the maximum over time "
             f"of the {res.get('load_window', 0.5):g} s running mean of the kernel-interpolated line load "
             "`q = alpha rho h U_n^2` averaged over the channel width (kN/m). Ratio: with spreading over the "
             "confined quasi-3-D free field (the same particles and numerics, the channel continued to the end "
             "of the pad); the quasi-2-D free field is the cross-check.", ""]
    conv = res.get("convergence", [])
    if conv:
        lines += ["### Convergence", "",
                  "| resolution | particles (channel / 3-D) | l final (m) | mouth arrival (s) | " +
                  " | ".join(f"{d:g} m" for d in DISTANCES) + " |",
                  "|---|---|---|---|" + "---|" * len(DISTANCES)]
        for key, label in (("F3d", "spreading"), ("Ffree", "free field, confined"),
                           ("Ffree_2d", "free field, quasi-2-D"), ("ratio", "ratio")):
            for lv in conv:
                vals = [r[key] for r in lv["rows"]]
                cells = [f"{v:.3f}" if key == "ratio" and v is not None and np.isfinite(v) else
                         ("-" if key == "ratio" else _fmt(v)) for v in vals]
                cells = [c + (" *" if _surged(r, key) else "") for c, r in zip(cells, lv["rows"])]
                lines.append(f"| {label}, {lv['name']} | {lv['particles_1d']} / {lv['particles_3d']} | "
                             f"{lv['smoothing_length_final']:.3f} | {lv['mouth_arrival_s']:.2f} | " +
                             " | ".join(cells) + " |")
        lines += ["", "\\* the design load was reached after the run's late surge had begun (the kinetic energy of a mass "
                  "that had nearly stopped grew again, `dasph.diagnostics.energy_regrowth`; \"Late surges\" below); "
                  "for a ratio, in either run.", "",
                  "Late surges (kinetic-energy growth after the mass had slowed below 10 % of its peak, from the low "
                  "to the high, with their times):", "",
                  "| resolution | spreading | free field, confined | free field, quasi-2-D |", "|---|---|---|---|"]
        for lv in conv:
            lines.append(f"| {lv['name']} | " + " | ".join(_surge_text(lv.get("surges", {}).get(k)) for k in RUNS) + " |")
        lines.append("")
        if len(conv) < len(LEVELS):
            missing = ", ".join(list(LEVELS)[len(conv):])
            lines += [f"**The {missing} level(s) are not in this record** (`python benchmarks/barrier_loads.py --part "
                      "convergence` runs them; each level costs about 2-8x the one before): the check below is "
                      "between the finest two levels recorded; a finer level measured by hand, if any, is in \"With "
                      "shock capturing: the shipped USGS scene, and its finest level\" below.", ""]
        if len(conv) >= 2:
            lines += [f"Finest two ({conv[-2]['name']} -> {conv[-1]['name']}), relative change where the finer "
                      "load exceeds 10 % of its peak (criterion: below 10 %):", "",
                      "| quantity | " + " | ".join(f"{d:g} m" for d in DISTANCES) + " | holds |",
                      "|---|" + "---|" * len(DISTANCES) + "---|"]
            for key, label in (("F3d", "spreading"), ("Ffree", "free field, confined"),
                               ("Ffree_2d", "free field, quasi-2-D")):
                c = res["converged"][key]
                cells = [(f"{x['difference']:+.1%}" if np.isfinite(x['difference']) else "-") +
                         ("" if x["loaded"] else " (unloaded)") for x in c]
                lines.append(f"| {label} | " + " | ".join(cells) + f" | {'yes' if all(x['holds'] for x in c) else 'no'} |")
            lines.append("")
        cons = res.get("consistency")
        if cons:
            lines += [f"Consistency at {conv[-1]['name']}: confined quasi-3-D against quasi-2-D free field "
                      "(relative difference where the load exceeds 10 % of its peak):", "",
                      "| distance (m) | confined (kN/m) | quasi-2-D (kN/m) | difference |", "|---|---|---|---|"]
            for c in cons:
                d = f"{c['relative_difference']:+.1%}" if np.isfinite(c["relative_difference"]) else "-"
                lines.append(f"| {c['distance']:g} | {_fmt(c['F_confined'])} | {_fmt(c['F_quasi2d'])} | "
                             f"{d}{'' if c['loaded'] else ' (unloaded)'} |")
            lines.append("")
    ens = res.get("ensemble")
    if not ens:
        lines += ["### Ensemble", "", "**Not yet measured** at the default resolution (`python benchmarks/barrier_loads.py "
                  "--part ensemble`, 11 runs of `make run`'s cost, or `dasph sweep inputs/sweep_usgs_ensemble.nml`). "
                  "Until it is, the spread of these loads is not known.", ""]
    if ens:
        lines += ["### Ensemble", "",
                  f"{len(ens['members'])} runs at the default resolution ({ens['members'][0]['particles_1d']} "
                  "channel particles nominal) with both spacings scaled by "
                  + ", ".join(f"{f:g}" for f in ens["factors"]) +
                  ". Mean, standard deviation, coefficient of variation (criterion: below 15 % where the "
                  "mean exceeds 10 % of its peak) and range:", "",
                  "| quantity | distance (m) | mean | sd | CV | min - max | members set by a late surge | holds |",
                  "|---|---|---|---|---|---|---|---|"]
        for key, label in (("F3d", "spreading (kN/m)"), ("Ffree", "free field, confined (kN/m)"),
                           ("Ffree_2d", "free field, quasi-2-D (kN/m)"), ("ratio", "ratio")):
            for s in ens["stats"][key]:
                if key == "ratio":
                    m, sd, rng = f"{s['mean']:.3f}", f"{s['sd']:.3f}", f"{s['min']:.3f} - {s['max']:.3f}"
                else:
                    m, sd, rng = _fmt(s["mean"]), _fmt(s["sd"]), f"{_fmt(s['min'])} - {_fmt(s['max'])}"
                cv = f"{s['cv']:.1%}" if np.isfinite(s["cv"]) else "-"
                k = DISTANCES.index(s["distance"])
                n_surged = sum(_surged(mb["rows"][k], key) for mb in ens["members"])
                lines.append(f"| {label} | {s['distance']:g} | {m} | {sd} | {cv} | {rng} | {n_surged} | "
                             f"{'yes' if s['holds'] else 'no'}{'' if s['loaded'] else ' (unloaded)'} |")
        lines.append("")
    if conv or ens:
        lines += ["![barrier loads](img/barrier_loads.png)", ""]
    else:
        lines += ["### Convergence", "", "**Not yet measured** (`python benchmarks/barrier_loads.py --part "
                  "convergence`: the paper's counts, 2x and 4x in the quasi-3-D phase).", ""]
    lab = res.get("lab")
    if lab and "smoothing" in next(iter(lab.values()))[0]:
        lines += ["### Laboratory scenes: resolution", "",
                  "What each laboratory scene reports (front past the mouth and lateral spread beyond each channel "
                  "side, m: the flow's outline, where the kernel-interpolated depth exceeds `&observations "
                  "outline_depth` = 1 mm) at four particle spacings under the scene's smoothing and at three under "
                  "the other one; the shipped spacing is marked *. The outermost particle's position (last two "
                  "columns) is not what is compared: it lies up to a smoothing length inside the outline and moves "
                  "with the resolution.", ""]
        for name, runs in lab.items():
            obs = runs[0]["observations"]
            lines += [f"| {name}: smoothing, spacing (m) | particles | " + " | ".join(
                f"{o['quantity']} at {o['t']:g} s" for o in obs) + " | outermost particle: front, spread at 1 s | wall (s) |",
                "|---|---|" + "---|" * (len(obs) + 2)]
            for r in runs:
                shipped = r["spacing"] == res.get("lab_default", {}).get(name) and r["smoothing"] == runs[0]["smoothing"]
                mark = "*" if shipped else ""
                cells = " | ".join("-" if o["model"] is None else f"{o['model']:.3f}" for o in r["observations"])
                part = f"{_num(r.get('particle_front'))}, {_num(r.get('particle_spread'))}"
                lines.append(f"| {r['smoothing']}, {r['spacing']:g}{mark} | {r['particles']} | {cells} | {part} | "
                             f"{r['wall_time_s']:.0f} |")
            lines += ["| observed | | " + " | ".join(f"{o['observed']:.3f}" for o in obs) + " | | |", ""]
            conv = lab_converged(runs)
            lines += [f"{name}, {runs[0]['smoothing']} smoothing, finest two spacings: " + "; ".join(
                f"{c['quantity']} {c['difference']:+.1%}" for c in conv) +
                f" (criterion: below {LAB_TOLERANCE:.0%}: {'holds' if all(c['holds'] for c in conv) else 'fails'}).", ""]
    return "\n".join(lines)


def figure(res: dict):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for lv in res.get("convergence", []):
        d = [r["distance"] for r in lv["rows"]]
        lab = f"{lv['name']} ({lv['particles_3d']})"
        axes[0].plot(d, [r["F3d"] / 1000 for r in lv["rows"]], "o-", label=lab)
        axes[1].plot(d, [r["Ffree"] / 1000 for r in lv["rows"]], "s-", label=lab + ", confined")
        axes[1].plot(d, [(r["Ffree_2d"] or np.nan) / 1000 for r in lv["rows"]], "^:", label=lab + ", quasi-2-D")
        axes[2].plot(d, [r["ratio"] for r in lv["rows"]], "o-", label=lab)
    ens = res.get("ensemble")
    if ens:
        for ax, key in ((axes[0], "F3d"), (axes[1], "Ffree"), (axes[2], "ratio")):
            st = ens["stats"][key]
            scale = 1 if key == "ratio" else 1000
            ax.errorbar([s["distance"] for s in st], [s["mean"] / scale for s in st],
                        yerr=[s["sd"] / scale for s in st], fmt="k_", capsize=4, label="ensemble mean +- sd")
    axes[0].set_title("with spreading", fontsize=9)
    axes[1].set_title("free field", fontsize=9)
    axes[2].set_title("ratio (spreading / confined free field)", fontsize=9)
    for ax in axes:
        ax.set_xlabel("barrier distance past the mouth (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    axes[0].set_ylabel("design line load (kN/m)")
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=120)


def write_doc(res: dict):
    text = DOC.read_text() if DOC.exists() else "# Validation\n\n"
    section = markdown(res)
    if HEADING in text:
        a = text.index(HEADING)
        nxt = text.find("\n## ", a + len(HEADING))
        text = text[:a] + section.rstrip("\n") + "\n\n" + (text[nxt + 1:] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    DOC.write_text(text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("convergence", "ensemble", "lab", "all"), default="all")
    ap.add_argument("--levels", type=int, default=len(LEVELS), help=f"resolutions from the coarsest up (1-{len(LEVELS)})")
    ap.add_argument("--members", type=int, default=11, help="ensemble size (odd: the default is the middle)")
    ap.add_argument("--docs-only", action="store_true", help="rewrite docs from the results file")
    a = ap.parse_args(argv)
    res = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    if not a.docs_only:
        from dasph.config import load_scene
        sc = load_scene(SCENE)
        res["load_window"] = sc.monitor.load_window
        res["artificial_viscosity"] = sc.numerics.artificial_viscosity or 0.0
        res["lab_default"] = {n: load_scene(ROOT / "inputs" / f"{n}.nml").release.spacing
                              for n in ("lab_water", "lab_sand")}
        res["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                       cwd=ROOT).stdout.strip()
        res["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        if a.part in ("convergence", "all"):
            conv = [run(f"conv_{name}", *LEVELS[name]) for name in list(LEVELS)[:a.levels]]
            res["convergence"] = conv
            if len(conv) >= 2:
                res["converged"] = {k: converged_check(conv[-2], conv[-1], k) for k in ("F3d", "Ffree", "Ffree_2d")}
            ff = json.loads((OUT / conv[-1]["name"] / "summary.json").read_text())
            res["consistency"] = [c for c in ff.get("free_field_consistency", []) if c["distance"] in DISTANCES]
        if a.part in ("ensemble", "all"):
            ds = sc.release.spacing
            factors = list(np.round(np.linspace(0.96, 1.04, a.members), 4))
            # both spacings scaled (the slice spacing need not divide the channel width)
            members = [run(f"ens_{f:.4f}", ds * f, sc.release.spacing_y * f) for f in factors]
            res["ensemble"] = {"factors": factors, "members": members,
                               "stats": {k: ensemble_stats(members, k) for k in ("F3d", "Ffree", "Ffree_2d", "ratio")}}
        if a.part in ("lab", "all"):
            res["lab"] = {name: lab_runs(name) for name in LAB_SMOOTHING}
        # merge into the file as it is now, so that parts run at the same time in two processes
        # (one per core) each keep the other's results
        parts = {"convergence": ("convergence", "converged", "consistency"), "ensemble": ("ensemble",),
                 "lab": ("lab",)}
        mine = [k for p, keys in parts.items() if a.part in (p, "all") for k in keys if k in res]
        current = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        # each part records the commit and date it was measured at: a part not rerun keeps its own
        provenance = current.get("provenance", {})
        for part in parts:
            if a.part in (part, "all"):
                provenance[part] = {"commit": res["commit"], "date": res["date"]}
        current.update({k: res[k] for k in mine + ["load_window", "artificial_viscosity", "lab_default"]})
        current["provenance"] = provenance
        res = current
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(res, indent=1, default=float))
    figure(res)
    write_doc(res)
    print(f"barrier_loads: wrote {RESULTS.relative_to(ROOT)}, {DOC.relative_to(ROOT)}, {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
