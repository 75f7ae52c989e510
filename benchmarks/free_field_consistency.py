"""Why the two free fields of the USGS scene part at the far barrier lines.

Experiments on the confined quasi-3-D free field (docs/validation.md, "Why the two free
fields part at 10 m").

The confined free field is the scene's quasi-3-D particle set kept in a periodic 2 m channel
to the end of the pad; the quasi-2-D free field is the same flow in 1-D.  In the continuum
they are the same flow (the confined one is uniform across the width).  Runs (confined free
field only, one thread each, the shipped scene otherwise):
- rows: the hand-over's slices across the channel refined at the paper's spacing along s
  (13, 26, 52 slices): does the confined load approach the quasi-2-D one when only the
  discretisation across the width is refined?
- frozen: the paper's counts and 2x with the transverse velocity removed after every kick
  (an experiment, not a model option: the particles then stay on their hand-over slices);
- quasi2d: the quasi-2-D free field at the paper's spacing, the reference.
Each run's snapshots give the kernel moments M_ab / h_i = sum_j V_j (x_j - x_i)_a dW_ij/dx_b / h_i
(the identity where the particle set samples the kernel isotropically; it scales the SPH
depth and velocity gradients along s and across), the spread of the along-flow strain rate
and the rms transverse velocity where the 10 m load is set (8-12 m past the mouth at 12 s).

Runs are kept under out/free_field_consistency/<name>/ and reused when finished; results go to
benchmarks/results/free_field_consistency.json and the tables are printed (Markdown).

Usage: OMP_NUM_THREADS=1 nice -n 5 python benchmarks/free_field_consistency.py [--runs NAME ...]
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "inputs" / "usgs_flume.nml"
OUT = ROOT / "out" / "free_field_consistency"
RESULTS = ROOT / "benchmarks" / "results" / "free_field_consistency.json"
DISTANCES = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)
WIDTH = 2.0
DS_PAPER = 0.003133  # spacing along s in the head box at the paper's counts (benchmarks/barrier_loads.py)
RUNS = {  # name: (what runs, spacing along s, spacing across (m), transverse motion removed);
    # "scene" is the whole scene (spreading run and both free fields), a companion name runs that alone
    "slices13": ("scene", DS_PAPER, 0.1538, False),           # the shipped scene (barrier_loads.py's "paper")
    "slices26": ("scene", DS_PAPER, WIDTH / 26, False),
    "slices52": ("free_field", DS_PAPER, WIDTH / 52, False),
    "slices36_2x": ("free_field", DS_PAPER / math.sqrt(2), WIDTH / 36, False),
    "frozen_paper": ("free_field", DS_PAPER, 0.1538, True),
    "frozen_2x": ("free_field", DS_PAPER / math.sqrt(2), WIDTH / 18, True),   # barrier_loads.py's "2x"
    "quasi2d_2x": ("free_field_2d", DS_PAPER / math.sqrt(2), WIDTH / 18, False),
}
MOUTH = 83.06  # m along s: inputs/usgs_flume.nml's &topography channel_end (checked in main)
FRONT_ZONE = (8.0, 12.0)     # m past the mouth at 12 s: the decelerating front that sets the 10 m load
CHANNEL_ZONE = (0.0, 8.0)    # m past the mouth at 10 s: just after the hand-over, before any disorder


def run_one(name: str) -> None:
    """Runs one companion in this process (called in a subprocess by main)."""
    from dasph import runner, solver
    from dasph.config import load_scene
    companion, ds, dy, frozen = RUNS[name]
    if frozen:
        kick = solver.Simulation._kick

        def kick_without_transverse_motion(self, dt):
            kick(self, dt)
            if self.dims == 2:
                self.p.v[:self.p.n_fluid] = 0.0
        solver.Simulation._kick = kick_without_transverse_motion
    sc = load_scene(SCENE, ["numerics.threads=1", f"release.spacing={ds:.7g}",
                            f"release.spacing_y={dy:.7g}"])
    run = sc if companion == "scene" else runner.free_field_scenes(sc)[companion]
    runner.run_scene(run, OUT / name, progress=False, log=lambda *a: None)


def kernel_moments(z, zone, kernel: str) -> tuple[float, float]:
    """Mean M_xx/h and M_yy/h (the solver's gradient kernel, from the core) over the fluid
    particles of a snapshot between zone = (a, b) m past the mouth, with the periodic images
    across the width."""
    from scipy.spatial import cKDTree
    from dasph import engine
    fl = z["kind"] == 0
    l = float(z["hs"])
    s, y, vol, h = (z[k][fl] for k in ("s", "y", "V", "h"))
    pts = np.column_stack([s, y])
    images = np.vstack([pts, pts + [0.0, WIDTH], pts - [0.0, WIDTH]])
    vol3 = np.tile(vol, 3)
    tree = cKDTree(images)
    sel = np.where((s > MOUTH + zone[0]) & (s < MOUTH + zone[1]))[0]
    sel = sel[:: max(1, len(sel) // 400)]
    mxx, myy = [], []
    for i in sel:
        js = np.array(tree.query_ball_point(pts[i], l))
        d = images[js] - pts[i]
        r = np.hypot(d[:, 0], d[:, 1])
        keep = r > 0
        js, d, r = js[keep], d[keep], r[keep]
        w, f, lap = np.zeros(len(r)), np.zeros(len(r)), np.zeros(len(r))
        engine._core.kernel_values(np.ascontiguousarray(r), engine.KERNEL_CODES[kernel], 2, l, w, f, lap)
        # grad_i W = f (x_i - x_j), f = (dW/dr)/r; M_ab = sum_j V_j (x_j - x_i)_a (grad_i W)_b
        mxx.append(np.sum(vol3[js] * d[:, 0] * f * (-d[:, 0])) / h[i])
        myy.append(np.sum(vol3[js] * d[:, 1] * f * (-d[:, 1])) / h[i])
    return float(np.mean(mxx)), float(np.mean(myy))


def front_state(z) -> dict:
    """Where the 10 m load is set (FRONT_ZONE at the snapshot's time): volume-weighted mean k_x,
    its passive share, rms transverse velocity, and the spread of the along-flow velocity
    across the width (rms of u minus its mean over the width in 0.1 m bins along s)."""
    fl = z["kind"] == 0
    s, u, vol, kx = (z[k][fl] for k in ("s", "u", "V", "kx"))
    m = (s > MOUTH + FRONT_ZONE[0]) & (s < MOUTH + FRONT_ZONE[1])
    w = vol[m] / vol[m].sum()
    out = {"kx_mean": float(np.sum(w * kx[m])), "passive_share": float(np.sum(w * (kx[m] > kx.max() - 0.05)))}  # within 0.05 of the bound
    if int(z["dims"]) == 2:
        v = z["v"][fl]
        out["v_rms"] = float(np.sqrt(np.sum(w * v[m] ** 2)))
        bins = np.floor((s[m] - MOUTH) / 0.1).astype(int)
        mean = {b: np.average(u[m][bins == b], weights=vol[m][bins == b]) for b in np.unique(bins)}
        dev = u[m] - np.array([mean[b] for b in bins])
        out["u_across_rms"] = float(np.sqrt(np.sum(w * dev ** 2)))
    return out


def snapshot_at(folder: Path, t: float):
    for f in sorted((folder / "snapshots").glob("*.npz")):
        z = np.load(f)
        if abs(float(z["t"]) - t) < 1e-9:
            return z
    return None


def _loads(folder: Path) -> tuple[list[float], dict]:
    s = json.loads((folder / "summary.json").read_text())
    by = {r["distance"]: r["F_per_width_max"] / 1e3 for r in s["impact_force"]}
    return [by[d] for d in DISTANCES], s


def collect(name: str) -> dict:
    """Loads (kN/m) of each run in the folder and the confined run's particle-set state."""
    from dasph.config import load_scene
    kernel = load_scene(SCENE).numerics.kernel
    what, ds, dy, _ = RUNS[name]
    folder = OUT / name
    runs = {"spreading": folder, "confined": folder / "free_field", "quasi2d": folder / "free_field_2d"} \
        if what == "scene" else {"confined" if what == "free_field" else "quasi2d": folder}
    row = {"name": name, "spacing": ds, "spacing_y": dy, "loads_kN_per_m": {}, "wall_time_s": 0.0}
    for key, f in runs.items():
        row["loads_kN_per_m"][key], s = _loads(f)
        row["wall_time_s"] += s["wall_time_s"]
        row[f"particles_{key}"] = s["particles"]
    if "confined" in runs:
        z10, z12 = snapshot_at(runs["confined"], 10.0), snapshot_at(runs["confined"], 12.0)
        row["front_12s"] = front_state(z12)
        row["moments_10s_channel"] = kernel_moments(z10, CHANNEL_ZONE, kernel)
        row["moments_12s_front"] = kernel_moments(z12, FRONT_ZONE, kernel)
        row["length_over_slice_10s"] = float(z10["hs"]) / dy
    return row


def reference(results: list[dict], ds: float) -> list[float] | None:
    """The quasi-2-D free field at the spacing along s ds, from whichever run has it."""
    for r in results:
        if abs(r["spacing"] - ds) < 1e-12 and "quasi2d" in r["loads_kN_per_m"]:
            return r["loads_kN_per_m"]["quasi2d"]
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="*", default=list(RUNS))
    ap.add_argument("--one", help=argparse.SUPPRESS)
    a = ap.parse_args()
    from dasph.config import load_scene
    if load_scene(SCENE).topography.channel_end != MOUTH:
        sys.exit(f"free_field_consistency: {SCENE.name}'s channel_end is not {MOUTH} m: update MOUTH")
    if a.one:
        run_one(a.one)
        return
    results = []
    for name in a.runs:
        done = OUT / name / "summary.json"
        if not (done.exists() and json.loads(done.read_text()).get("status") == "finished"):
            print(f"free_field_consistency: running {name}", flush=True)
            subprocess.run([sys.executable, __file__, "--one", name], check=True, cwd=ROOT)
        results.append(collect(name))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1))
    print("| run | spacing along s (m), slices across | run | particles | "
          + " | ".join(f"{d:g} m" for d in DISTANCES) + " |")
    print("|---|---|---|---|" + "---|" * len(DISTANCES))
    for r in results:
        ref = reference(results, r["spacing"])
        for key, loads in r["loads_kN_per_m"].items():
            cells = [f"{f:.2f}" + (f" ({(f / ref[k] - 1) * 100:+.1f}%)" if ref and key == "confined" else "")
                     for k, f in enumerate(loads)]
            print(f"| {r['name']} | {r['spacing']:.5g}, {round(WIDTH / r['spacing_y'])} | {key} | "
                  f"{r[f'particles_{key}']} | " + " | ".join(cells) + " |")
    print()
    print("| run | l/dy at 10 s | M_xx/h, M_yy/h at 10 s, 0-8 m | at 12 s, 8-12 m | k_x mean, passive share "
          "(12 s, 8-12 m) | rms v (m/s) | rms u across the width (m/s) |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        if "front_12s" not in r:
            continue
        f, m10, m12 = r["front_12s"], r["moments_10s_channel"], r["moments_12s_front"]
        print(f"| {r['name']} | {r['length_over_slice_10s']:.2f} | {m10[0]:.3f}, {m10[1]:.3f} | "
              f"{m12[0]:.3f}, {m12[1]:.3f} | {f['kx_mean']:.2f}, {f['passive_share']:.2f} | {f['v_rms']:.3f} | "
              f"{f['u_across_rms']:.3f} |")


if __name__ == "__main__":
    main()
