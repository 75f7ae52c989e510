"""The model against the observations, under both readings of eq. 26 (&material turbulence),
with Table 1's values; and the calibrations of docs/validation.md.

    python benchmarks/validation.py runs        [--jobs 2]   # the table (a few CPU minutes)
    python benchmarks/validation.py calibrate   [--jobs 2]   # dasph calibrate, 4 times (CPU tens of minutes)
    python benchmarks/validation.py docs                      # rewrite the Observations section only

`runs`: lab water (viscous: no turbulent term, one form), lab sand and the USGS flume
under 'hungr' and 'printed'.  Every case is run REPLICAS times with the particle spacing
changed by 0, +-1 %, +-2 % (the USGS flow is chaotic, docs/calibrate.md), and the table
gives the mean and the standard deviation over those runs.  The lab scenes run as shipped
(their spacing and smoothing, B = 4) to t = 1.0 s, the last observation.  The USGS observations all lie in
the channel (gauges at 2, 32, 66 m and the mouth), so the USGS case runs the channel phase of
inputs/usgs_flume.nml (quasi-2-D, B = B_channel = 10, as the scene's run up to the hand-over)
at the paper's count, about 1500 particles (spacing 0.003125 m: 1504).

`calibrate`: `dasph calibrate` on USGS (r_u; fitted to the arrival times, and to all the
observations) and the lab sand (xi, under each form), each command recorded in its
calibrated scene; the calibrated scenes are copied to inputs/*.calibrated.nml.

Results: benchmarks/results/validation.json, benchmarks/results/calibration_*.json, and the
section "## Observations" of docs/validation.md (other sections of that file are kept).
"""
from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

from dasph import calibrate as cal
from dasph.config import load_scene
from dasph.runner import run_scene

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
DOC = ROOT / "docs" / "validation.md"
HEADING = "## Observations"
FORMS = ("hungr", "printed")
SPACING_FACTORS = (1.0, 1.01, 0.99, 1.02, 0.98)
USGS_SPACING = 0.003125
CHANNEL_PHASE = ["scene.dims=1", "scene.handover=.false.", "boundaries.periodic_sides=.false.", "numerics.B=10.0",
                 "scene.t_end=25.0", "output.times=25.0", "monitor.free_field=.false.", "monitor.animation=.false.",
                 "monitor.barrier_lines=0.0"]
LAB = ["scene.t_end=1.0", "output.times=0.5, 1.0"]
CASES = {  # name: (scene, --set list, forms, base spacing; None: the scene's own, shown converged)
    "lab water": ("inputs/lab_water.nml", LAB, (None,), None),
    "lab sand": ("inputs/lab_sand.nml", LAB, FORMS, None),
    "USGS flume": ("inputs/usgs_flume.nml", CHANNEL_PHASE, FORMS, USGS_SPACING),
}


def one_run(task):
    name, form, factor = task
    path, sets, _, spacing = CASES[name]
    spacing = spacing or load_scene(ROOT / path).release.spacing
    sets = [*sets, f"release.spacing={spacing * factor!r}", "numerics.threads=1", "output.plots=.false."]
    if form is not None:
        sets.append(f"material.turbulence='{form}'")
    sc = load_scene(ROOT / path, sets)
    obs = cal.observables(sc)
    with TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_scene(sc, Path(tmp), progress=False, log=lambda *a: None)
        values, notes = cal.model_values(obs, Path(tmp))
        wall = time.perf_counter() - t0
    return {"case": name, "form": form, "spacing": spacing * factor, "particles": res.summary["particles"],
            "status": res.summary["status"], "settle_s": res.summary.get("settle_duration_s"),
            "labels": [o.label for o in obs], "units": [o.units for o in obs],
            "observed": [o.observed for o in obs], "model": [float(v) for v in values], "notes": notes,
            "misfit": float(cal.misfit(values, [o.observed for o in obs])), "wall_s": wall}


def runs(jobs):
    tasks = [(name, form, f) for name, (_, _, forms, _) in CASES.items() for form in forms for f in SPACING_FACTORS]
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        rows = list(ex.map(one_run, tasks))
    git = subprocess.run(["git", "-C", str(ROOT), "log", "-1", "--format=%h"], capture_output=True, text=True)
    data = {"commit": git.stdout.strip(), "spacing_factors": SPACING_FACTORS, "runs": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "validation.json").write_text(json.dumps(data, indent=1) + "\n")
    return data


# ---------------------------------------------------------------------------
# calibrations

def calibrations():
    """name: (scene, arguments, shipped calibrated file or None, calibration whose runs it shares).
    Calibrations that differ only in --fit run the same scenes: their run folders are shared."""
    usgs = [f"--set {s}" for s in [*CHANNEL_PHASE, f"release.spacing={USGS_SPACING}"]]
    lab = [f"--set '{s}'" for s in LAB]
    return {
        "usgs_r_u_arrivals": ("inputs/usgs_flume.nml", ["--vary material.r_u=0.5:0.75", "--fit arrival,mouth", *usgs],
                              "usgs_flume.calibrated.nml", None),
        "usgs_r_u_all": ("inputs/usgs_flume.nml", ["--vary material.r_u=0.5:0.75", *usgs], None, "usgs_r_u_arrivals"),
        "lab_sand_xi_printed": ("inputs/lab_sand.nml", ["--vary material.xi=20:120",
                                                        "--set \"material.turbulence='printed'\"", *lab],
                                "lab_sand.printed.calibrated.nml", None),
        "lab_sand_xi_hungr": ("inputs/lab_sand.nml", ["--vary material.xi=500:10000",
                                                      "--set \"material.turbulence='hungr'\"", *lab],
                              "lab_sand.hungr.calibrated.nml", None),
        "usgs_r_u_arrivals_hungr": ("inputs/usgs_flume.nml", ["--vary material.r_u=0.5:0.75", "--fit arrival,mouth",
                                                             "--set \"material.turbulence='hungr'\"", *usgs],
                                    None, None),
    }


def run_calibrations(jobs, only=None):
    for name, (scene, args, shipped, shares) in calibrations().items():
        if only and name not in only:
            continue
        out = f"out/calibrate_{name}"
        if shares:  # the same scenes: a run folder is named by the hash of its input
            for stage in ("scan", "noise", "before", "best"):
                src = ROOT / f"out/calibrate_{shares}" / stage / "runs"
                if src.is_dir():
                    shutil.copytree(src, ROOT / out / stage / "runs", dirs_exist_ok=True)
        command = f".venv/bin/dasph calibrate {scene} {' '.join(args)} --points 9 --replicas 4 --jobs {jobs} " \
                  f"--out {out} --quiet"
        print(command, flush=True)
        subprocess.run(command, shell=True, cwd=ROOT, check=True)
        result = json.loads((ROOT / out / "calibration.json").read_text())
        (RESULTS / f"calibration_{name}.json").write_text(json.dumps(
            {k: v for k, v in result.items() if k not in ("scan", "noise_runs")} | {
                "scan": [{"values": s["values"], "misfit": s["misfit"]} for s in result["scan"]]}, indent=1) + "\n")
        if shipped:
            shutil.copy(ROOT / out / f"{Path(scene).stem}.calibrated.nml", ROOT / "inputs" / shipped)
        for img in ("misfit.png",):
            shutil.copy(ROOT / out / img, ROOT / "docs" / "img" / f"calibrate_{name}.png")


# ---------------------------------------------------------------------------
# the document

def _stat(values):
    v = np.array([x for x in values if x is not None and math.isfinite(x)])
    if len(v) == 0:
        return "-"
    if len(v) == 1:
        return f"{v[0]:.3g}"
    return f"{v.mean():.3g} ± {v.std(ddof=1):.2g}"


def table(data):
    rows = data["runs"]
    lines = ["| scene | observation | observed | " + " | ".join(
        "model, Hungr" if f == "hungr" else "model, printed" for f in FORMS) + " |",
             "|---|---|---|---|---|"]
    for name, (_, _, forms, _) in CASES.items():
        mine = [r for r in rows if r["case"] == name]
        labels, units, observed = mine[0]["labels"], mine[0]["units"], mine[0]["observed"]
        for j, (label, u, o) in enumerate(zip(labels, units, observed)):
            cells = []
            for f in FORMS:
                got = [r["model"][j] for r in mine if r["form"] == f or (forms == (None,) and f == "hungr")]
                cells.append(_stat(got) if got else "(no turbulent term)")
            lines.append(f"| {name} | {label} ({u}) | {o:g} | " + " | ".join(cells) + " |")
        cells = []
        for f in FORMS:
            got = [r["misfit"] for r in mine if r["form"] == f or (forms == (None,) and f == "hungr")]
            cells.append(_stat(got) if got else "-")
        lines.append(f"| {name} | **misfit J** (RMS relative difference) | 0 | " + " | ".join(
            f"**{c}**" if c != "-" else c for c in cells) + " |")
    return "\n".join(lines)


def _reading(r) -> str:
    """The turbulence reading a calibration ran under: its --set, else the scene's."""
    for o in r["overrides"]:
        if o.replace(" ", "").startswith("material.turbulence="):
            return o.split("=", 1)[1].strip().strip("'\"")
    return load_scene(ROOT / r["scene"]).material.turbulence


def calibration_table():
    lines = ["| calibration | reading | parameter | Table 1 | best | stated range | misfit before | misfit after | "
             "noise of J | command |", "|---|---|---|---|---|---|---|---|---|---|"]
    found = False
    for name in calibrations():
        f = RESULTS / f"calibration_{name}.json"
        if not f.exists():
            continue
        found = True
        r = json.loads(f.read_text())
        q = r["parameters"][0]
        lines.append(f"| {name} ({', '.join(r['fit'])}) | {_reading(r)} | `{q['name']}` | {q['scene_value']:g} | "
                     f"{q['best']:.4g} | {cal._range_text(q)} | {r['misfit_before_run']:.3f} | "
                     f"{r['misfit_after_run']:.3f} | {r['misfit_noise']:.3f} | `{r['command']}` |")
    if not found:
        return "(not yet run: `python benchmarks/validation.py calibrate`)"
    lines += ["", "Runs at the scene's and at the calibrated values (each a run and 4 replicas), and what the "
              "fit left out:", ""]
    for name in calibrations():
        f = RESULTS / f"calibration_{name}.json"
        if f.exists():
            r = json.loads(f.read_text())
            lines.append(f"- {name}: misfits before {', '.join(f'{j:.3f}' for j in r['misfit_before_runs'])}; after "
                         f"{', '.join(f'{j:.3f}' for j in r['misfit_after_runs'])}"
                         + "".join(f"; {n}" for n in r["notes"] if "regime" in n) + ".")
    lines.append("")
    lines += [f"![{name}](img/calibrate_{name}.png)" for name in calibrations()
              if (ROOT / "docs" / "img" / f"calibrate_{name}.png").exists()]
    return "\n".join(lines)


def write_doc(data):
    text = DOC.read_text() if DOC.exists() else "# Validation\n"
    body = SECTION.format(commit=data["commit"], table=table(data), calibrations=calibration_table(),
                          usgs_particles=_counts(data, "USGS flume"), lab_particles=_counts(data, "lab sand"),
                          lab_water_particles=_counts(data, "lab water"),
                          notes=_notes(data), choice=_choice(data))
    pattern = re.compile(rf"^{re.escape(HEADING)}\n.*?(?=^## |\Z)", re.S | re.M)
    text = pattern.sub(lambda _: body, text) if pattern.search(text) else text.rstrip("\n") + "\n\n" + body
    DOC.write_text(text)


def _counts(data, case):
    n = [r["particles"] for r in data["runs"] if r["case"] == case]
    return f"{min(n)}-{max(n)}"


def _choice(data):
    """Which reading fits each debris scene better, by the mean misfit over its runs."""
    out = []
    for name, (path, _, forms, _) in CASES.items():
        if forms == (None,):
            continue
        J = {f: np.mean([r["misfit"] for r in data["runs"] if r["case"] == name and r["form"] == f]) for f in forms}
        best = min(J, key=J.get)
        other = [f for f in forms if f != best][0]
        out.append(f"- {name} (`{path}`): `turbulence = '{best}'`, misfit {J[best]:.2f} against {J[other]:.2f} "
                   f"under '{other}'.")
    return "\n".join(out)


def _notes(data):
    notes = sorted({f"{r['case']}, {r['form']}: {n}" for r in data["runs"] for n in r["notes"]})
    return "\n".join(f"- {n}" for n in notes) if notes else "- none"


SECTION = """{heading}

Written by `python benchmarks/validation.py runs` and `... calibrate` (runs on commit `{commit}`;
the turbulence key is set per run, so the scene files' choice does not enter).
Table 1's values throughout (SCENES.md); each model value is the mean ± standard deviation
of 5 runs with the particle spacing changed by 0, ±1 %, ±2 % (the flow is chaotic: see the
noise column of the calibrations). The lab scenes run as shipped (quasi-3-D, B = 4) to t = 1 s, at the
resolution shown converged in "Laboratory scenes: resolution" (in "Barrier loads"): the water at 0.0035 m
({lab_water_particles} particles in the ensemble) with one global smoothing length, the sand at 0.005 m
({lab_particles}) with one length per particle; their fronts and spreads are the flow's outline
(`&observations outline_depth`, 1 mm; docs/physics.md, "Diagnostics"). The USGS case runs the channel phase of `inputs/usgs_flume.nml`
(quasi-2-D, B = 10, as the scene's run up to the hand-over; every USGS observation lies in
the channel) at the paper's count of about 1500 particles (1504, {usgs_particles} in the ensemble), where the mouth arrival
agrees with the 2x and 4x levels of "Barrier loads" within 0.1 s (9.01, 8.98, 8.96 s with the scene's shock
capturing); the arrivals at the gauges (2, 32, 66 m) and the peak depths have no resolution study of their own. "Hungr" is `&material turbulence =
'hungr'`, the turbulent deceleration `g |U|^2/(xi h)`; "printed" is eq. 26 as printed,
`g_n |U|^2/xi` (docs/physics.md). Water is viscous and has no turbulent term. Misfit `J` as
in `dasph calibrate`: the RMS of (model - observed)/observed over the scene's observations.

{table}

Which reading each scene file uses, from this table (Table 1's values unchanged; the scene
files say so next to the key):
{choice}
- lab water (`inputs/lab_water.nml`): viscous, no turbulent term.

Runs that did not reach a gauge within t_end (the arrival counted as t_end):
{notes}

### Calibrations (`dasph calibrate`, docs/calibrate.md)

The USGS printed-reading calibrations (usgs_r_u_arrivals, usgs_r_u_all) were run on main e793664 (before the
USGS scenes took shock capturing, which leaves the printed reading's channel phase unchanged: mouth arrival
9.01 s, misfit 0.195 then, 0.194 now); the lab sand's and the USGS Hungr-reading calibration were rerun on
22 Dec 2026 (main 234e7d0's code: the lab sand at its converged resolution, 3200 particles with one smoothing
length per particle, and its outline's front and spread; the USGS scene with its shock capturing). Each is a grid scan of 9 real runs over the range, 4 noise replicas at the best grid point,
and a run with 4 replicas each at the scene's and at the calibrated values (misfits before and
after: their medians; the runs' spread is in out/calibrate_*/calibration.md); the best value minimises the
misfit of the smoothly fitted observables, and the stated range is where that misfit is within
10 % of its minimum (or of the measured noise, if wider). The calibrated scenes are results,
not defaults: `inputs/*.calibrated.nml` say so in their first lines, with the command.

{calibrations}

What they say (as measured for this text; the tables above are rewritten by the script):

- **USGS, printed reading.** Table 1's `r_u = 0.6` is inside the stated range of the arrival
  fit (0.58-0.72): the arrivals hardly distinguish it from the best value 0.72 (median misfit
  0.223 against 0.210). No `r_u` fixes the shape of the model's arrivals: about 30 % early at
  2 m, 18-31 % late at 32 m, 10-20 % early at the mouth. Above about `r_u = 0.7` a lead particle breaks
  away in some runs (1 of the 5 runs at 0.72, every run at 0.71 and 0.75) and the arrival
  times halve, so the fit stops at 0.72 (the front is the most downstream particle; a front
  defined by a volume fraction would not see one particle). With the peak depths in the misfit the fitted best,
  0.71, falls in that regime: its runs fit worse than Table 1's value (0.656 against 0.195) and
  the calibrated scene of that fit is not shipped.
- **USGS, Hungr's reading** (with the scene's shock capturing). The arrivals want more pore
  pressure than any plausible value: the best `r_u` is the scan's end, 0.75 (0.72-0.75, open),
  misfit 0.595 -> 0.355, the front still 21 % late at the mouth (12.1 s against about 10 s).
  Without shock capturing (e793664) the same fit had found 0.73 and 0.508 -> 0.189: the tail's
  bores that the viscosity now holds had carried the Hungr-reading front forward.
- **Lab sand** (3200 particles, per-particle smoothing, the 1 mm outline). Neither reading makes
  Table 1's `xi = 12` fit: the printed reading wants `xi` 45 (34-64; misfit 0.311 -> 0.120; front
  2.04 m, spread 0.166 m at 1 s against 2.0 and 0.2 m), Hungr's 3410 (3110-3740; 1.012 -> 0.043;
  front 1.92 m, spread 0.191 m), 280 times Table 1's value, where its turbulent term hardly acts.
  At the unconverged resolutions used before (global smoothing, the outermost particle), the
  printed reading had wanted 229 at 800 particles and 65 at 3200, Hungr's 5950 and 7120: the
  calibrated `xi` moved with the resolution as the spread did.
""".replace("{heading}", HEADING)


README = ROOT / "README.md"
README_START, README_END = "<!-- validation: written by benchmarks/validation.py -->", "<!-- /validation -->"


def readme_block(data) -> str:
    """The README's short form: misfit per scene and form, and the calibrations."""
    lines = [README_START, "", "| scene | misfit J, Hungr | misfit J, printed | reading the scene uses |", "|---|---|---|---|"]
    for name, (path, _, forms, _) in CASES.items():
        J = {f: [r["misfit"] for r in data["runs"] if r["case"] == name and r["form"] == f] for f in forms}
        if forms == (None,):
            lines.append(f"| {name} | {_stat(J[None])} | - | (viscous: no turbulent term) |")
            continue
        best = min(J, key=lambda f: np.mean(J[f]))
        lines.append(f"| {name} | {_stat(J['hungr'])} | {_stat(J['printed'])} | '{best}' |")
    lines += ["", "| calibration | reading | parameter | Table 1 | calibrated | range | misfit before | misfit after |",
              "|---|---|---|---|---|---|---|---|"]
    for name in calibrations():
        f = RESULTS / f"calibration_{name}.json"
        if f.exists():
            r = json.loads(f.read_text())
            q = r["parameters"][0]
            lines.append(f"| {name} ({', '.join(r['fit'])}) | {_reading(r)} | `{q['name']}` | {q['scene_value']:g} | "
                         f"{q['best']:.4g} | {cal._range_text(q)} | {r['misfit_before_run']:.3f} | "
                         f"{r['misfit_after_run']:.3f} |")
    lines += ["", README_END]
    return "\n".join(lines)


def write_readme(data):
    text = README.read_text()
    if README_START in text and README_END in text:
        a = text.index(README_START)
        b = text.index(README_END) + len(README_END)
        README.write_text(text[:a] + readme_block(data) + text[b:])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("runs", "calibrate", "docs"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", nargs="*", help="calibrate: only these calibrations")
    args = ap.parse_args()
    if args.what == "runs":
        data = runs(args.jobs)
    else:
        if args.what == "calibrate":
            run_calibrations(args.jobs, args.only)
        data = json.loads((RESULTS / "validation.json").read_text())
    write_doc(data)
    write_readme(data)
    print(table(data))


if __name__ == "__main__":
    sys.exit(main())
