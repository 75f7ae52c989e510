"""Global against per-particle smoothing length (&numerics smoothing), at equal particle
count and B, on the cases of issue 14:

  ritter, mangeney       the 1-D dam breaks (inputs/*.nml, 2000 particles, B = 10): E at 1-4 s;
  plane30                a 2-D dam break on a 30 deg plane, 25 deg basal friction, reservoir 60 m
                         long, 80 m wide, 2 m deep (0.5 m lattice, 19,200 particles, B = 4): the
                         centre-line depth at 4 s against the 1-D Mangeney solution, E as PHYSICS.md
                         s. 10 over its wave region (the side edges, 40 m away, spread inward at
                         c0 = 4.1 m/s and have not reached the centre line);
  radial_frictionless    a frictionless cylinder (radius 10 m, 2 m deep) on a flat bed,
  radial_coulomb         the same with 30 deg Coulomb friction, until it stops:
                         the azimuthal mean depth profile h(r) at 1 and 2 s against an
                         axisymmetric finite-volume solution of the same depth-averaged equations
                         (HLL, 4000 cells; 2000 cells differ from it by 0.0016 in E at 2 s),
                         E = int |h - h_ref| dr / (h0 R(t)) with R(t) the reference's front radius.

Writes benchmarks/results/smoothing_evidence.json and docs/img/smoothing_*.png; one OpenMP
thread; wall times are noisy while other jobs run.  Usage:
python benchmarks/smoothing_evidence.py [--only CASE ...]
"""
from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from dasph import engine
from dasph.analytic import DamBreak, error_norm
from dasph.config import build_scene, load_scene
from dasph.runner import analytic_reference, dam_break_error
from dasph.solver import Simulation

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "smoothing_evidence.json"
MODES = ("global", "particle")
G = 9.81


def one_d(scene, mode):
    sc = load_scene(ROOT / "inputs" / f"{scene}.nml", [f"numerics.smoothing='{mode}'", "numerics.threads=1"])
    t0 = time.perf_counter()
    sim = Simulation(sc)
    ref = analytic_reference(sc)
    E = []
    for t in (1.0, 2.0, 3.0, 4.0):
        sim.run_until(t)
        E.append(dam_break_error(sim, ref))
    s = np.linspace(*ref.wave_region(4.0), 801)
    return {"E": E, "steps": sim.steps, "wall_s": time.perf_counter() - t0,
            "profile": {"s": s.tolist(), "h": sim.depth_at(s).tolist(), "h_ref": ref.depth(s, 4.0).tolist()}}


def plane30_scene(mode, spacing=0.5):
    return build_scene({
        "scene": {"dims": 2, "t_end": 4.0},
        "material": {"rheology": "voellmy", "phi_bed": [25.0], "xi": 0.0},
        "topography": {"seg_length": [400.0], "seg_slope": [30.0], "s_start": -150.0},
        "release": {"s_min": -60.0, "s_max": 0.0, "y_min": -40.0, "y_max": 40.0, "depth": 2.0,
                    "spacing": spacing},
        "numerics": {"B": 4.0, "smoothing": mode, "threads": 1},
    }, ROOT / "plane30.nml")


def plane30(mode):
    sc = plane30_scene(mode)
    t0 = time.perf_counter()
    sim = Simulation(sc)
    ref = DamBreak("mangeney", 2.0, G, 30.0, 25.0)
    out = {"E": []}
    for t in (2.0, 4.0):
        sim.run_until(t)
        out["E"].append(error_norm(lambda s: sim.depth_at(s, np.zeros_like(s)), ref, t))
    s = np.linspace(*ref.wave_region(4.0), 801)
    out.update(steps=sim.steps, wall_s=time.perf_counter() - t0, particles=sim.p.n_fluid,
               profile={"s": s.tolist(), "h": sim.depth_at(s, np.zeros_like(s)).tolist(),
                        "h_ref": ref.depth(s, 4.0).tolist()})
    return out


# -- axisymmetric reference -------------------------------------------------------------------
def radial_reference(h0, R0, times, tan_delta=0.0, r_max=50.0, cells=4000, cfl=0.4):
    """h(r) at the given times for a cylinder of radius R0, depth h0 on a flat bed: the
    axisymmetric depth-averaged equations h_t + (hu)_r = -hu/r, (hu)_t + (hu^2 + g h^2/2)_r =
    -hu^2/r, HLL fluxes, the geometric sources pointwise, and Coulomb friction g tan(delta)
    against the tentative velocity that can stop a cell but never reverse it (as the SPH)."""
    dr = r_max / cells
    r = (np.arange(cells) + 0.5) * dr
    h = np.where(r < R0, h0, 0.0)
    q = np.zeros(cells)
    t, out, k = 0.0, {}, 0
    times = sorted(times)
    while k < len(times):
        u = np.where(h > 1e-10, q / np.maximum(h, 1e-10), 0.0)
        c = np.sqrt(G * h)
        dt = min(cfl * dr / max(float(np.max(np.abs(u) + c)), 1e-9), times[k] - t)
        # HLL at the faces (a reflecting face at r = 0: mirror cell)
        hl = np.concatenate([[h[0]], h])
        ql = np.concatenate([[-q[0]], q])
        hr = np.concatenate([h, [0.0]])
        qr = np.concatenate([q, [0.0]])
        ul = np.where(hl > 1e-10, ql / np.maximum(hl, 1e-10), 0.0)
        ur = np.where(hr > 1e-10, qr / np.maximum(hr, 1e-10), 0.0)
        cl, cr = np.sqrt(G * hl), np.sqrt(G * hr)
        sl = np.minimum(ul - cl, ur - cr)
        sr = np.maximum(ul + cl, ur + cr)
        fl = np.stack([ql, ql * ul + 0.5 * G * hl * hl])
        fr = np.stack([qr, qr * ur + 0.5 * G * hr * hr])
        ulv, urv = np.stack([hl, ql]), np.stack([hr, qr])
        denom = np.where(sr - sl > 0, sr - sl, 1.0)
        fhll = (sr * fl - sl * fr + sl * sr * (urv - ulv)) / denom
        f = np.where(sl >= 0, fl, np.where(sr <= 0, fr, fhll))
        # area-weighted update (face radii r_f, cell radius r): d(rU)/dt = -(r_f F)_r + source
        rf = np.arange(cells + 1) * dr
        src_q = 0.5 * G * h * h  # the hoop pressure of the conservative form
        h_new = h - dt / (r * dr) * (rf[1:] * f[0, 1:] - rf[:-1] * f[0, :-1])
        q_new = q - dt / (r * dr) * (rf[1:] * f[1, 1:] - rf[:-1] * f[1, :-1]) + dt * src_q / r
        h_new = np.maximum(h_new, 0.0)
        if tan_delta > 0:
            loss = dt * G * tan_delta * h_new
            q_new = np.where(np.abs(q_new) <= loss, 0.0, q_new - np.sign(q_new) * loss)
        h, q = h_new, np.where(h_new > 1e-10, q_new, 0.0)
        t += dt
        if t >= times[k] - 1e-12:
            out[times[k]] = h.copy()
            k += 1
    return r, out


def radial_scene(mode, friction, tmp, h0=2.0, R0=10.0, spacing=0.5, t_end=2.0):
    g = np.arange(-R0, R0, spacing) + 0.5 * spacing
    S, Y = np.meshgrid(g, g, indexing="ij")
    keep = np.hypot(S, Y) < R0
    path = Path(tmp) / "cylinder.csv"
    path.write_text("s,y,h\n" + "\n".join(f"{a:.9f},{b:.9f},{h0:.9f}" for a, b in zip(S[keep], Y[keep])) + "\n")
    mat = {"rheology": "voellmy", "phi_bed": [friction], "xi": 0.0} if friction else {"rheology": "frictionless"}
    return build_scene({
        "scene": {"dims": 2, "t_end": t_end}, "material": mat,
        "topography": {"seg_length": [200.0], "seg_slope": [0.0], "s_start": -100.0},
        "release": {"kind": "file", "file": str(path), "spacing": spacing},
        "numerics": {"B": 4.0, "smoothing": mode, "threads": 1},
    }, Path(tmp) / "radial.nml")


def radial(mode, friction):
    times = (1.0, 2.0)
    r, ref = radial_reference(2.0, 10.0, times, math.tan(math.radians(friction)) if friction else 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        sc = radial_scene(mode, friction, tmp)
        t0 = time.perf_counter()
        sim = Simulation(sc)
        out = {"E": [], "particles": sim.p.n_fluid}
        rr = np.linspace(0.0, 40.0, 801)
        angles = np.linspace(0, 2 * math.pi, 16, endpoint=False)
        for t in times:
            sim.run_until(t)
            h = np.mean([sim.depth_at(rr * math.cos(a), rr * math.sin(a)) for a in angles], axis=0)
            h_ref = np.interp(rr, r, ref[t])
            front = float(r[np.nonzero(ref[t] > 1e-4)[0].max()])
            out["E"].append(float(np.trapezoid(np.abs(h - h_ref), rr) / (2.0 * front)))
        out.update(steps=sim.steps, wall_s=time.perf_counter() - t0,
                   profile={"r": rr.tolist(), "h": h.tolist(), "h_ref": h_ref.tolist()})
    return out


def usgs(mode):
    """The USGS scene (inputs/usgs_flume.nml) with its free-field companion: the flow beside
    the mouth (the paper's limitation: the global length grows to span the channel) and the
    line loads of the consistent free-field comparison."""
    from dasph.runner import run_scene
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_scene(load_scene(ROOT / "inputs" / "usgs_flume.nml",
                                   [f"numerics.smoothing='{mode}'", "numerics.threads=1",
                                    # both modes without the scene's shock capturing, which has no
                                    # per-particle form: the comparison is of the smoothing length alone
                                    "numerics.artificial_viscosity=0.0"]),
                        Path(tmp) / "run", progress=False, log=lambda *a: None)
        return usgs_fields(res.summary, time.perf_counter() - t0)


def usgs_fields(summary, wall):
    """What the comparison reads from a USGS run's summary.json."""
    dep = summary.get("deposit") or {}
    keep = ("share_beside_mouth", "max_depth", "s_of_max_depth", "width", "length", "volume")
    return {"wall_s": wall, "steps": summary.get("steps"), "mouth_arrival_s": summary.get("mouth_arrival_s"),
            "smoothing_length_final": summary.get("smoothing_length_final"),
            "deposit": {k: dep[k] for k in keep if k in dep}, "max_abs_y_m": summary.get("max_abs_y_m"),
            "impact": [{"distance_m": r["distance"], "F3d": r["F3d"], "Ffree": r["Ffree"], "ratio": r["ratio"]}
                       for r in summary.get("impact_force_ratio", [])]}


CASES = {
    "ritter": lambda m: one_d("ritter", m),
    "mangeney": lambda m: one_d("mangeney", m),
    "plane30": plane30,
    "radial_frictionless": lambda m: radial(m, 0.0),
    "radial_coulomb": lambda m: radial(m, 30.0),
    "usgs": usgs,
}
PROFILED = ("ritter", "mangeney", "plane30", "radial_frictionless", "radial_coulomb")


def plot(results):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [n for n in PROFILED if n in results]
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.6 * len(names)), squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        prof = results[name]["global"]["profile"]
        key = "r" if "r" in prof else "s"
        ax.plot(prof[key], prof["h_ref"], "k-", lw=1.2, label="reference")
        for mode, style in zip(MODES, ("C0--", "C3-")):
            p = results[name][mode]["profile"]
            E = results[name][mode]["E"][-1]
            ax.plot(p[key], p["h"], style, lw=1, label=f"{mode} l (E = {E:.4f})")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("r (m)" if key == "r" else "s (m)")
        ax.set_ylabel("h (m)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "img" / "smoothing_profiles.png", dpi=110)


TITLES = {"ritter": "Ritter (1-D, 2000 particles, B = 10)", "mangeney": "Mangeney (1-D, 2000 particles, B = 10)",
          "plane30": "2-D dam break on 30 deg, 25 deg friction: centre line against 1-D Mangeney (19,200 "
                     "particles, B = 4)",
          "radial_frictionless": "radial dam break, frictionless (1,256 particles, B = 4)",
          "radial_coulomb": "radial Coulomb collapse, 30 deg (1,256 particles, B = 4)"}


def markdown(results) -> list[str]:
    """The section of docs/accuracy_cost.md on the smoothing choice (accuracy_cost.report adds it)."""
    lines = ["## Smoothing length: global against per-particle", "",
             "Generated by `benchmarks/smoothing_evidence.py` (`benchmarks/results/smoothing_evidence.json`), "
             "equal particle count and `B`, the default leapfrog integrator, one thread; wall times were "
             "measured while other jobs shared the 2 cores (noisy; the ratio is the useful part). E as "
             "PHYSICS.md s. 10 for the 1-D cases and the centre line; for the radial cases "
             "E = int |h - h_ref| dr / (h0 R(t)) of the azimuthal mean profile against an axisymmetric "
             "finite-volume solution of the same equations (R(t) its front radius).", "",
             "| case | times (s) | E global | E per particle | change | wall global (s) | wall per particle (s) |",
             "|---|---|---|---|---|---|---|"]
    for name in PROFILED:
        if name not in results:
            continue
        g, p = results[name]["global"], results[name]["particle"]
        times = "1, 2, 3, 4" if len(g["E"]) == 4 else ("2, 4" if name == "plane30" else "1, 2")
        change = 100 * (p["E"][-1] / g["E"][-1] - 1)
        lines.append(f"| {TITLES[name]} | {times} | {' / '.join(f'{e:.4f}' for e in g['E'])} | "
                     f"{' / '.join(f'{e:.4f}' for e in p['E'])} | {change:+.0f} % at the last | "
                     f"{g['wall_s']:.1f} | {p['wall_s']:.1f} |")
    lines += ["", "![profiles](img/smoothing_profiles.png)", ""]
    if "usgs" in results:
        g, p = results["usgs"]["global"], results["usgs"]["particle"]
        where = results["usgs"].get("label", "as shipped")
        lines += [f"USGS (`inputs/usgs_flume.nml` {where}, its free-field companion):", "",
                  "| | global | per particle |", "|---|---|---|"]
        for key, label in (("share_beside_mouth", "deposit share beside the mouth"),
                           ("max_depth", "deposit peak depth (m)"), ("width", "deposit width (m)"),
                           ("length", "deposit length (m)")):
            lines.append(f"| {label} | {g['deposit'].get(key, float('nan')):.3g} | "
                         f"{p['deposit'].get(key, float('nan')):.3g} |")
        lines.append(f"| widest \\|y\\| reached (m) | {g['max_abs_y_m']:.3g} | {p['max_abs_y_m']:.3g} |")
        lines.append(f"| front at the mouth (s) | {g['mouth_arrival_s']:.2f} | {p['mouth_arrival_s']:.2f} |")
        for a, b in zip(g["impact"], p["impact"]):
            if a["F3d"] or b["F3d"]:
                lines.append(f"| line load {a['distance_m']:g} m past the mouth: 3-D / free field (N/m), ratio | "
                             f"{a['F3d']:.0f} / {a['Ffree']:.0f}, {a['ratio'] or float('nan'):.2f} | "
                             f"{b['F3d']:.0f} / {b['Ffree']:.0f}, {b['ratio'] or float('nan'):.2f} |")
        lines += [f"| wall time (s) | {g['wall_s']:.0f} | {p['wall_s']:.0f} |", ""]
    lines += [
        "What this shows:", "",
        "- Without earth pressure the per-particle length removes most of the front error the global "
        "length leaves (the thin tail keeps a long kernel, the deep part a short one): the 1-D dam breaks' "
        "E falls by three quarters, the 2-D centre line on 30 deg by 60 % (the issue asked for 30 %), the "
        "radial dam break's by half, the radial Coulomb collapse's by 15 %. It costs 3-4 times the run "
        "time in 1-D (fewer, dearer steps) and about 6 times per 2-D step (the Newton iteration and the "
        "lists by the larger support; not yet optimised).",
        "- The USGS run failed at first: after the gate opened the head box, with earth pressure (k up to "
        "the passive 4.43), piled up against its back wall (8.9 m deep, upslope speeds of 20 m/s, smoothing "
        "lengths down to 0.005 m at 0.35 s) and the 1-D phase took 10 times the steps. Without earth "
        "pressure it was stable, and with the grad-h factor set to 1, but that plain form loses the radial "
        "gains (0.0174 frictionless, 0.0192 Coulomb).",
        "- The cause was the form of the earth-pressure force, not the strain rates or the time step (which "
        "already uses `sqrt(k g_n h)`): `-g_n k_i grad h_i` with the pair-symmetrised `grad h_i` gives the "
        "term of `j`'s kernel `i`'s coefficient. Behind the opening gate a compressed particle (k rising "
        "toward 4.43) sits within the long kernels of the thin particles of the front (k = 0.39), whose push "
        "on it is then multiplied elevenfold; it is driven upslope, compresses the next, and the compression "
        "runs upslope at about 8 m/s (t = 0.01-0.06 s). With each kernel's term at its own particle's "
        "pressure tensor (the conservative form, docs/physics.md) the head box drains as with the global "
        "length. Measured on the USGS scene at `release.spacing=0.00625` from a head box settled behind the "
        "gate with per-particle lengths (one thread, machine loaded by other sessions; counts, not times), "
        "the first 0.4 s after the gate opens: 1-D channel phase (752 particles) before: 5073 steps, depth up "
        "to 4.99 m, upslope speeds up to 31.6 m/s, smallest length 0.015 m; after: 300 steps, depth 1.51 m at "
        "0.4 s (never above the settled 1.87 m), no particle moving upslope, k at most 1.03, smallest length "
        "0.057 m; the global length: 288 steps, 1.44 m. Quasi-3-D from the start (`scene.handover=.false.`, "
        "9776 particles): before 854 steps, min u -22.9 m/s; after 266 steps, depth 1.73 m, min u 0; global "
        "296 steps, 1.73 m. The dam breaks and radial cases above have no earth pressure and do not change. "
        "A frictionless run with k frozen per particle at 0.4-1.6 keeps its energy to 4.7e-3 of the internal "
        "energy over 1 s with the new form and gains 6 % with the old one (1-D, 200 particles; the global "
        "length's plain form gains 5.9 %); both are tests."]
    if "usgs" in results and "label" in results["usgs"]:
        g, p = results["usgs"]["global"], results["usgs"]["particle"]
        ratios = [(a["distance_m"], a["ratio"], b["ratio"]) for a, b in zip(g["impact"], p["impact"])
                  if a["distance_m"] <= 8.0]
        lines.append(
            f"- The USGS run with the fix ({results['usgs']['label']}) is stable to rest: {p['steps']} steps against "
            f"{g['steps']}, the front at the mouth at {p['mouth_arrival_s']:.2f} s against {g['mouth_arrival_s']:.2f} s, "
            f"the widest |y| {p['max_abs_y_m']:.2f} m against {g['max_abs_y_m']:.2f} m, the deposit's share beside "
            f"the mouth {p['deposit'].get('share_beside_mouth', float('nan')):.3f} against "
            f"{g['deposit'].get('share_beside_mouth', float('nan')):.3f}; the 3-D / free-field load ratio at "
            + ", ".join(f"{d:g} m {rp:.2f} against {rg:.2f}" for d, rg, rp in ratios)
            + f"; wall time {p['wall_s']:.0f} s against {g['wall_s']:.0f} s (loaded machine). With per-particle "
            "lengths the earth pressure is the conservative form, which the global length does not use, so "
            "the USGS difference is that of both choices; there is no measured outline or load beside the mouth "
            "to say which is nearer.")
    lines += [
        "- So the per-particle length is not yet the 2-D default: it is better on every dam break and radial "
        "case, and now stable on the USGS scene, but the USGS comparison has no reference to call it no "
        "worse, and a 2-D step costs about 12 times the global one on the settled USGS head box (main f97127f; 9,776 "
        "particles: 49.6 against 4.4 ms of CPU, 1.7 times the pairs; the owned-pair lists by the larger "
        "support 45 % of it, the Newton lengths 23 %, the earth-pressure sums 13 %), where issue 15 asks "
        "for 1.5 times.", ""]
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", choices=list(CASES))
    ap.add_argument("--usgs-from", nargs=2, metavar=("GLOBAL_DIR", "PARTICLE_DIR"),
                    help="take the USGS comparison from two finished runs' summary.json instead of running it")
    ap.add_argument("--usgs-label", default="as shipped",
                    help="how those runs differ from the shipped scene (for the table's heading)")
    args = ap.parse_args()
    if args.usgs_from:
        results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        results["usgs"] = {"label": args.usgs_label}
        for mode, folder in zip(MODES, args.usgs_from):
            summary = json.loads((Path(folder) / "summary.json").read_text())
            results["usgs"][mode] = usgs_fields(summary, summary["wall_time_s"])
        RESULTS.write_text(json.dumps(results, indent=1) + "\n")
        return
    engine.set_threads(1)
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    for name, fn in CASES.items():
        if args.only and name not in args.only:
            continue
        results[name] = {}
        for mode in MODES:
            results[name][mode] = fn(mode)
            r = results[name][mode]
            print(f"{name:20s} {mode:8s} E = {' '.join(f'{e:.4f}' for e in r.get('E', []))}  steps {r['steps']}  "
                  f"wall {r['wall_s']:.1f} s", flush=True)
        RESULTS.write_text(json.dumps(results, indent=1) + "\n")
    plot(results)


if __name__ == "__main__":
    main()
