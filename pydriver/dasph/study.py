"""The paper's parametric study, drawn from a sweep folder (`dasph report DIR`).

Works on any sweep of a scene with `&monitor free_field` and barrier lines (for example
`inputs/sweep_paper.nml`): each finished run folder holds its summary.json, monitor.csv
and snapshots, and its free_field/ companion.  Writes into DIR the paper's figures
(Figs. 14-18), `findings.md` (each reported trend of SCENES.md against what this code
finds, with the numbers) and the barrier-design table.  Runs that lack the data are skipped.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

import warnings

MATERIALS = {"viscous": "water", "frictionless": "water", "voellmy": "debris"}


def _load_runs(out: Path, rows) -> list[dict]:
    runs = []
    for r in rows:
        if r.get("status") != "finished" or not r.get("hash"):
            continue
        folder = out / "runs" / r["hash"]
        try:
            summary = json.loads((folder / "summary.json").read_text())
        except (OSError, ValueError):
            continue
        if "impact_force_ratio" not in summary:
            continue
        summary["impact_force_ratio"] = nulls_as_nan(summary["impact_force_ratio"])
        from .config import load_scene
        sc = load_scene(folder / "resolved.nml")
        runs.append({"folder": folder, "summary": summary, "sc": sc,
                     "material": MATERIALS.get(sc.material.rheology, sc.material.rheology),
                     "L": sc.topography.channel_end, "V": round(summary["initial_volume"], 1),
                     "Fr": nulls_as_nan(summary.get("Fr_front")), "deposit": summary.get("deposit")})
    return runs


def nulls_as_nan(o):
    """Records of a summary.json with their nulls (no value: a line never loaded, no Froude
    region reached) as NaN, which the study's tables and figures skip."""
    if isinstance(o, dict):
        return {k: nulls_as_nan(v) for k, v in o.items()}
    if isinstance(o, list):
        return [nulls_as_nan(v) for v in o]
    return math.nan if o is None else o


def _monitor(folder: Path):
    f = folder / "monitor.csv"
    return np.genfromtxt(f, delimiter=",", names=True) if f.exists() else None


def _plt():
    from .plots import plt
    return plt


def save_figure(fig, path, dpi=130, tight=True):
    from .plots import save_figure as save
    return save(fig, path, dpi, tight)


def froude_profiles(out, runs) -> Path:
    """Fr in the monitoring region from the front (first particles in) to the tail (Fig. 14)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=False)
    for ax, mat in zip(axes, ("water", "debris")):
        sel = sorted([r for r in runs if r["material"] == mat], key=lambda r: (r["V"], r["L"]))
        Vs = sorted({r["V"] for r in sel})
        V = min(Vs, key=lambda v: abs(v - 10.0)) if Vs else None
        for r in [r for r in sel if r["V"] == V]:
            m = _monitor(r["folder"])
            if m is None or "Fr" not in m.dtype.names:
                continue
            ok = np.isfinite(m["Fr"]) & (m["n_in_region"] > 0)
            if ok.any():
                t = m["t"][ok]
                ax.plot(t - t[0], m["Fr"][ok], label=f"L = {r['L']:g} m")
        ax.set_title(f"{mat}, V = {V:g} m^3" if V else mat)
        ax.set_xlabel("time since the front entered the monitoring region (s)")
        ax.set_ylabel("Fr (monitoring region)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Froude number near the mouth, front to tail (paper's Fig. 14)", fontsize=9)
    return save_figure(fig, out / "study_froude.png", dpi=130)


def spreading(out, runs) -> Path:
    """Largest spreading angle against Fr_front and against volume (Fig. 15)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for mat, marker in (("water", "o"), ("debris", "s")):
        sel = [r for r in runs if r["material"] == mat]
        if not sel:
            continue
        beta = [r["summary"].get("spreading_angle_max_deg", math.nan) for r in sel]
        a1.scatter([r["Fr"] for r in sel], beta, marker=marker, c=[r["V"] for r in sel], cmap="viridis",
                   label=mat, edgecolors="k", linewidths=0.4)
        a2.scatter([r["V"] for r in sel], beta, marker=marker, c=[r["L"] for r in sel], cmap="plasma",
                   label=mat, edgecolors="k", linewidths=0.4)
    a1.set_xscale("log")
    a1.set_xlabel("Fr_front (colour: volume)")
    a2.set_xlabel("released volume (m^3) (colour: channel length)")
    for a in (a1, a2):
        a.set_ylabel("largest spreading angle (deg)")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("Spreading angle (paper's Fig. 15)", fontsize=9)
    return save_figure(fig, out / "study_spreading.png", dpi=130)


def final_deposit(r):
    """(S, Y, H, summary) of a run's final deposit (kernel sum of its last snapshot)."""
    from .diagnostics import deposit_grid
    snaps = sorted((r["folder"] / "snapshots").glob("*.npz"))
    with np.load(snaps[-1]) as z:
        fluid = z["kind"] == 0
        if int(z["dims"]) != 2:
            return None
        return deposit_grid(r["sc"], z["s"][fluid], z["y"][fluid], z["V"][fluid], float(z["hs"]), float(z["t"]),
                            z["l"][fluid] if "l" in z.files else None)


def deposit_figure(out, runs) -> Path | None:
    """Debris deposits for every channel length and volume, 0.02 m contours (Fig. 16)."""
    plt = _plt()
    sel = [r for r in runs if r["material"] == "debris"]
    if not sel:
        return None
    Ls = sorted({r["L"] for r in sel})
    Vs = sorted({r["V"] for r in sel})
    fig, axes = plt.subplots(len(Ls), len(Vs), figsize=(3.2 * len(Vs), 2.4 * len(Ls)), squeeze=False)
    for r in sel:
        ax = axes[Ls.index(r["L"]), Vs.index(r["V"])]
        dep = final_deposit(r)
        if dep is None:
            ax.text(0.5, 0.5, f"L = {r['L']:g} m, V = {r['V']:g} m^3:\nstopped in the channel", ha="center",
                    va="center", transform=ax.transAxes, fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        S, Y, H, _ = dep
        c = r["sc"].monitor.contour_interval
        levels = np.arange(c, max(H.max(), 2 * c) + 1e-9, c)
        ax.contourf(S - r["L"], Y, H, levels=levels, cmap="YlOrBr", extend="max")
        ax.contour(S - r["L"], Y, H, levels=levels, colors="k", linewidths=0.2)
        w = 0.5 * r["sc"].topography.channel_width
        ax.plot([-10, 0, 0], [w, w, 10], "k-", lw=0.6)
        ax.plot([-10, 0, 0], [-w, -w, -10], "k-", lw=0.6)
        ax.set_xlim(-10, 25)
        ax.set_ylim(-10, 10)
        ax.set_aspect("equal")
        ax.set_title(f"L = {r['L']:g} m, V = {r['V']:g} m^3", fontsize=8)
        ax.tick_params(labelsize=6)
    fig.suptitle("Debris deposits, distance from the mouth (m); contours every 0.02 m (paper's Fig. 16)",
                 fontsize=9)
    return save_figure(fig, out / "study_deposits.png", dpi=110)


def lateral_forces(out, runs) -> Path | None:
    """Lateral force split and mean k_y for 10 and 30 m^3 of debris on the longest channel (Fig. 17)."""
    plt = _plt()
    sel = [r for r in runs if r["material"] == "debris"]
    if not sel:
        return None
    L = max(r["L"] for r in sel)
    picks = [min((r for r in sel if r["L"] == L), key=lambda r: abs(r["V"] - v)) for v in (10.0, 30.0)]
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex="col")
    for col, r in enumerate(dict.fromkeys(id(p) for p in picks)):
        run = next(p for p in picks if id(p) == r)
        m = _monitor(run["folder"])
        if m is None or "Fy_pressure" not in m.dtype.names:
            continue
        for k in ("Fy_pressure", "Fy_friction", "Fy_turbulence"):
            axes[0, col].plot(m["t"], m[k] / 1000, label=k[3:])
        axes[0, col].set_title(f"debris, L = {L:g} m, V = {run['V']:g} m^3", fontsize=9)
        axes[0, col].set_ylabel("lateral force per side (kN)")
        axes[0, col].legend(fontsize=8)
        if "ky" in m.dtype.names:
            axes[1, col].plot(m["t"], m["ky"], label="mean k_y")
            axes[1, col].fill_between(m["t"], m["ky_act"], m["ky_pass"], alpha=0.25, label="bounds")
            axes[1, col].legend(fontsize=8)
        axes[1, col].set_ylabel("k_y past the mouth")
        axes[1, col].set_xlabel("time after the gate opens (s)")
        for a in axes[:, col]:
            a.grid(alpha=0.3)
    fig.suptitle("Lateral forces and earth pressure beyond the mouth (paper's Fig. 17)", fontsize=9)
    return save_figure(fig, out / "study_lateral.png", dpi=130)


def impact_ratios(out, runs) -> Path:
    """3-D over free-field maximum impact force per width against distance (Fig. 18)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, mat in zip(axes, ("water", "debris")):
        sel = sorted([r for r in runs if r["material"] == mat], key=lambda r: r["Fr"])
        if not sel:
            continue
        frs = np.log10(np.array([max(r["Fr"], 1e-3) if r["Fr"] == r["Fr"] else np.nan for r in sel]))
        lo, hi = (np.nanmin(frs), np.nanmax(frs)) if np.isfinite(frs).any() else (0.0, 1.0)
        norm = plt.Normalize(lo, hi if hi > lo else lo + 1)
        for r, f in zip(sel, frs):
            rat = r["summary"]["impact_force_ratio"]
            d = [x["distance"] for x in rat]
            q = [x["ratio"] for x in rat]
            ax.plot(d, q, "-", color=plt.cm.viridis(norm(f)) if np.isfinite(f) else "0.6", lw=1,
                    label=f"L {r['L']:g}, V {r['V']:g}, Fr {r['Fr']:.1f}" if len(sel) <= 6 else None)
        ax.axhline(0.5, color="0.4", ls="--", lw=0.8)
        ax.set_title(f"{mat} (colour: log10 Fr_front)")
        ax.set_xlabel("barrier distance downstream of the mouth (m)")
        ax.grid(alpha=0.3)
        if len(sel) <= 6:
            ax.legend(fontsize=7)
    axes[0].set_ylabel("F/L with spreading / F/L free field")
    fig.suptitle("Impact force reduction by spreading (paper's Fig. 18)", fontsize=9)
    return save_figure(fig, out / "study_impact.png", dpi=130)


def members(runs) -> list[list[dict]]:
    """The runs grouped by material, volume and channel length: more than one run in a group
    are members of an ensemble (the sweep varies the particle spacing too), whose spread is the
    spread of the model's answer at that point of the study."""
    groups: dict = {}
    for r in runs:
        groups.setdefault((r["material"], r["V"], r["L"]), []).append(r)
    return [groups[k] for k in sorted(groups, key=lambda k: (k[0], k[1], np.nanmean([r["Fr"] for r in groups[k]])))]


def _ratios(group) -> np.ndarray:
    """(members, distances) impact-force ratios of a group, NaN where neither run loads a line."""
    return np.array([[x["ratio"] for x in r["summary"]["impact_force_ratio"]] for r in group], float)


def design_table(runs) -> tuple[list[str], list[list]]:
    """Reduction factor (with spreading / free field) on the free-field design load at each
    barrier distance, per material, volume and Fr_front, and the distance beyond which the
    reduction exceeds 50 % (the ratio stays below 0.5 from there on).  A point of the study
    run as an ensemble shows the members' mean with their range."""
    dists = [x["distance"] for x in runs[0]["summary"]["impact_force_ratio"]] if runs else []
    head = ["material", "V (m^3)", "L (m)", "Fr_front", "members"] + [f"{d:g} m" for d in dists] + ["50 % beyond (m)"]
    body = []
    for group in members(runs):
        q = _ratios(group)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a line that no member loads
            rat, lo, hi = np.nanmean(q, axis=0), np.nanmin(q, axis=0), np.nanmax(q, axis=0)
        beyond = None
        for k in range(len(rat)):
            tail = [x for x in rat[k:] if not math.isnan(x)]
            if tail and all(x < 0.5 for x in tail):
                beyond = dists[k]
                break
        cells = ["-" if math.isnan(m) else (f"{m:.2f}" if len(group) == 1 else f"{m:.2f} ({a:.2f}-{b:.2f})")
                 for m, a, b in zip(rat, lo, hi)]
        r = group[0]
        body.append([r["material"], f"{r['V']:g}", f"{r['L']:g}", f"{np.nanmean([g['Fr'] for g in group]):.2f}",
                     f"{len(group)}"] + cells + ["none" if beyond is None else f"{beyond:g}"])
    return head, body


def _corr(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return math.nan
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def _num(v, fmt: str, why: str) -> str:
    """A number for findings.md, or why there is none."""
    return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else why


def _corr_text(c, n) -> str:
    """A correlation for findings.md, or why there is none."""
    if math.isnan(c):
        return f"not computable ({n} runs: it needs three with values and a spread in both)"
    return f"{c:+.2f}"


def findings(runs) -> list[str]:
    """Each trend the paper reports (SCENES.md), with what this code finds."""
    W = [r for r in runs if r["material"] == "water"]
    D = [r for r in runs if r["material"] == "debris"]
    out = []
    # (1) Froude numbers
    pairs = [(w["Fr"] / d["Fr"]) for w in W for d in D if w["L"] == d["L"] and w["V"] == d["V"] and d["Fr"] > 0]
    if pairs:
        out.append(f"1. **Fr of water vs debris at the same L** (paper: 2-6 times): water/debris Fr_front ratio "
                   f"{min(pairs):.1f}-{max(pairs):.1f} (median {np.median(pairs):.1f}) over {len(pairs)} pairs.")
    if D:
        byL = {L: float(np.nanmean([d["Fr"] for d in D if d["L"] == L])) for L in sorted({d["L"] for d in D})}
        stopped = {L: sum(1 for d in D if d["L"] == L and not d["Fr"] == d["Fr"]) for L in byL}
        txt = ", ".join(f"L = {L:g} m: {_num(v, '.2f', 'no run reached the monitoring region')}" + (f" ({stopped[L]} of {sum(d['L'] == L for d in D)} runs never "
                                                     "reached the monitoring region)" if stopped[L] else "")
                        for L, v in byL.items())
        Ls = sorted(byL)
        sat = ""
        if len(Ls) >= 3 and all(math.isfinite(byL[L]) for L in Ls):
            g1 = byL[Ls[-2]] - byL[Ls[0]]
            g2 = byL[Ls[-1]] - byL[Ls[-2]]
            sat = (f" Growth from {Ls[0]:g} to {Ls[-2]:g} m: {g1:+.2f}; from {Ls[-2]:g} to {Ls[-1]:g} m: {g2:+.2f} "
                   f"({'saturates or falls' if g2 <= 0.25 * abs(g1) else 'keeps growing'}).")
        out.append(f"   **Debris Fr_front against L** (paper: grows, saturates between 20 and 80 m; on the longest "
                   f"channel the flow nearly stops before the mouth): mean over volumes {txt}.{sat}")
    # (2) spreading angles
    if W:
        c = _corr([w["Fr"] for w in W], [w["summary"].get("spreading_angle_max_deg") for w in W])
        out.append(f"2. **Water's spreading angle against Fr_front** (paper: falls as Fr rises): correlation "
                   f"{_corr_text(c, len(W))}" + ("" if math.isnan(c) else
                                                 f" ({'agrees' if c < -0.3 else 'does not clearly agree'})") + ".")
    if D:
        cv = _corr([d["V"] for d in D], [d["summary"].get("spreading_angle_max_deg") for d in D])
        cf = _corr([d["Fr"] for d in D], [d["summary"].get("spreading_angle_max_deg") for d in D])
        verdict = "" if math.isnan(cv) or math.isnan(cf) else (
            f" ({'agrees' if cv > 0.3 and abs(cf) < abs(cv) else 'does not clearly agree'})")
        out.append(f"   **Debris spreading angle** (paper: grows with volume, correlates poorly with Fr): correlation "
                   f"with V {_corr_text(cv, len(D))}, with Fr_front {_corr_text(cf, len(D))}{verdict}.")
    # (3) deposits
    if D:
        run_past = {r["V"]: [] for r in D}
        for d in D:
            run_past[d["V"]].append(nulls_as_nan(d["summary"].get("runout_s")) - d["L"])
        txt = ", ".join(f"{V:g} m^3: " + (f"{np.nanmean(v):.1f} m" if np.isfinite(v).any() else "no runout recorded")
                        for V, v in sorted(run_past.items()))
        beside = [d["deposit"]["share_beside_mouth"] for d in D if d.get("deposit")]
        peak = [d["deposit"]["s_of_max_depth"] - d["L"] for d in D if d.get("deposit")]
        extra = ""
        if beside:
            extra = (f" Share of the deposit beside the mouth: {100 * min(beside):.0f}-{100 * max(beside):.0f} %; "
                     f"deepest point {np.median(peak):+.1f} m from the mouth (median).")
        out.append(f"3. **Debris piles up in front of the mouth; larger volumes do not run much further** "
                   f"(runout past the mouth, mean over L): {txt}.{extra}")
    # (4) impact forces
    def ratio_at(r, d):
        for x in r["summary"]["impact_force_ratio"]:
            if abs(x["distance"] - d) < 1e-9:
                return x["ratio"]
        return math.nan
    no_ratio = "no ratio (no line at 20 m, or neither run loads it)"
    if W:
        lo = min(W, key=lambda r: r["Fr"])
        hi = max(W, key=lambda r: r["Fr"])
        out.append(f"4. **Water, F/L 3-D over free field at 20 m** (paper: about 0.3 for the lowest Fr, about 0.5 for "
                   f"Fr_front = 27.9): {_num(ratio_at(lo, 20.0), '.2f', no_ratio)} at the lowest Fr_front "
                   f"({_num(lo['Fr'], '.1f', 'none')}, L = {lo['L']:g} m, V = {lo['V']:g} m^3), "
                   f"{_num(ratio_at(hi, 20.0), '.2f', no_ratio)} at the highest ({_num(hi['Fr'], '.1f', 'none')}).")
    for V, dmax, band in ((10.0, 5.0, "0.5-0.9 within 5 m"), (20.0, 10.0, "0.25-0.5 at 10 m")):
        sel = [d for d in D if abs(d["V"] - V) < 0.5]
        if not sel:
            continue
        if V == 10.0:
            vals = [ratio_at(d, x) for d in sel for x in (0.0, 2.0, 4.0)]
        else:
            vals = [ratio_at(d, 10.0) for d in sel]
        vals = [v for v in vals if not math.isnan(v)]
        if vals:
            out.append(f"   **{V:g} m^3 of debris** (paper: {band}): {min(vals):.2f}-{max(vals):.2f} over the channel "
                       "lengths (lines that neither run reaches are left out).")
    return out


def paper_study_figures(out, columns, rows) -> list[Path]:
    """The figures, findings.md and the barrier-design table of a sweep of the paper's
    layout: materials varied (material.rheology) and the barrier comparison in every run."""
    out = Path(out)
    if "material.rheology" not in columns:
        return []
    runs = _load_runs(out, rows)
    if not runs:
        return []
    written = [froude_profiles(out, runs), spreading(out, runs)]
    for fn in (deposit_figure, lateral_forces):
        p = fn(out, runs)
        if p:
            written.append(p)
    written.append(impact_ratios(out, runs))
    head, body = design_table(runs)
    from .output import atomic_write_text
    table = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in body]
    reference = runs[0]["summary"].get("free_field_reference", "quasi-2-D")
    atomic_write_text(out / "design_table.md", "# Barrier design: reduction factor on the free-field force\n\n"
                      "Design line load with spreading (quasi-3-D) over that of the free field "
                      f"({reference}), at each barrier distance downstream of the mouth; the design load is the "
                      "maximum over time of the running mean of the kernel-interpolated line load (docs/physics.md, "
                      "\"Barrier line loads\"). '-' where neither run reaches the line; where a point of the study "
                      "has several members (an ensemble of particle spacings), the mean and the members' range. "
                      "Last column: the distance beyond which the reduction exceeds 50 %.\n\n"
                      + "\n".join(table) + "\n")
    atomic_write_text(out / "design_table.csv", ",".join(head) + "\n" + "\n".join(",".join(r) for r in body) + "\n")
    atomic_write_text(out / "findings.md", "# Findings of the parametric study\n\n"
                      f"{len(runs)} runs ({sum(r['material'] == 'water' for r in runs)} water, "
                      f"{sum(r['material'] == 'debris' for r in runs)} debris).\n\n" + "\n".join(findings(runs)) + "\n")
    return written + [out / "design_table.md", out / "design_table.csv", out / "findings.md"]
