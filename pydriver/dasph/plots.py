"""Plots drawn from a run's output folder (snapshots and summary), so every
figure can be redrawn from the files alone."""
from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib
import matplotlib.patches
from matplotlib.colors import BoundaryNorm
from matplotlib.ticker import MaxNLocator

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analytic import analytic_reference  # noqa: E402
from .config import bed_end, channel_mouth, pore_diffusivity  # noqa: E402
from .output import build_text  # noqa: E402
from .peak_fields import FIELDS, peak_field_grids  # noqa: E402
from .scene import FLUID  # noqa: E402


def png_metadata() -> dict:
    """The PNG text chunk naming the dasph version and commit that drew a figure."""
    return {"Software": build_text()}


def save_figure(fig, path: Path, dpi=130, tight=True) -> Path:
    """Lay out, write and close a figure; returns its path."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi, bbox_inches="tight", pad_inches=0.1,  # nothing cut off, whatever the labels
                metadata=png_metadata())
    plt.close(fig)
    return Path(path)


def time_label(sc) -> str:
    """The time axis of a scene's figures: t = 0 is the release, or the gate's opening."""
    return "time after the gate opens (s)" if sc.boundaries.gate else "time after release (s)"


def load_snapshots(out: Path) -> list[dict]:
    snaps = []
    for f in sorted((Path(out) / "snapshots").glob("*.npz")):
        with np.load(f) as z:
            snaps.append({k: z[k] for k in z.files})
    return snaps


def depth_profiles(sc, out: Path, ref=None) -> Path | None:
    """Depth along s at every snapshot time; with the analytic solution where the scene has one."""
    snaps = load_snapshots(out)
    if not snaps:  # a run that failed before its first snapshot
        return None
    summary = json.loads((Path(out) / "summary.json").read_text())
    errors = {round(e["t"], 9): e["E"] for e in summary.get("error_E", [])}
    fig, ax = plt.subplots(figsize=(9, 4.5))
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(snaps)))
    for snap, c in zip(snaps, colors):
        fluid = snap["kind"] == FLUID
        order = np.argsort(snap["s"][fluid])
        t = float(snap["t"])
        label = f"SPH t = {t:g} s"
        if round(t, 9) in errors:
            label += f" (E = {errors[round(t, 9)]:.4f})"
        ax.plot(snap["s"][fluid][order], snap["h"][fluid][order], ".", ms=2, color=c, label=label)
        if ref is not None:
            a, b = ref.wave_region(max(t, 1e-9))
            s = np.linspace(a - 0.25 * (b - a) - 5, b + 5, 2000)
            ax.plot(s, ref.depth(s, t), "-", lw=1, color=c)
    if ref is not None:
        ax.plot([], [], "k-", lw=1, label=f"analytic ({sc.scene.analytic.capitalize()})")
        a, b = ref.wave_region(float(snaps[-1]["t"]))
        ax.set_xlim(a - 0.3 * (b - a), b + 0.1 * (b - a))
    ax.set_xlabel("s (m, along the bed)")
    ax.set_ylabel("flow depth h (m)")
    ax.set_title(sc.scene.title)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    path = Path(out) / "depth_profiles.png"
    fig.tight_layout()
    fig.savefig(path, dpi=130, metadata=png_metadata())
    plt.close(fig)
    return path




def _outlines(ax, sc):
    """Storage, channel and board (runout region) outlines on a plan view."""
    t, r = sc.topography, sc.release
    w = t.channel_width
    mouth = channel_mouth(t)
    if mouth is not None:
        ax.plot([r.s_min, mouth, mouth], [w / 2, w / 2, t.basin_width / 2], "k-", lw=0.8)
        ax.plot([r.s_min, mouth, mouth], [-w / 2, -w / 2, -t.basin_width / 2], "k-", lw=0.8)
        length = t.basin_length if t.basin_length else (bed_end(t) - mouth)
        ax.plot([mouth, mouth + length, mouth + length, mouth],
                [t.basin_width / 2, t.basin_width / 2, -t.basin_width / 2, -t.basin_width / 2], "k-", lw=0.8)
    ax.add_patch(matplotlib.patches.Rectangle((r.s_min, r.y_min), r.s_max - r.s_min, r.y_max - r.y_min,
                                              fill=False, ls="--", lw=0.6, color="0.4"))


def _plan_limits(sc):
    t, r = sc.topography, sc.release
    s0 = r.s_min - 0.1 * (r.s_max - r.s_min)
    mouth = channel_mouth(t)
    if mouth is not None:
        length = t.basin_length if t.basin_length else (bed_end(t) - mouth)
        return (s0, mouth + 1.05 * length), (-0.55 * t.basin_width, 0.55 * t.basin_width)
    return None, None


def plan_views(sc, out: Path, times=None) -> Path:
    """Plan views at the snapshot times: particles coloured by depth, velocity arrows,
    the flow outline including the smoothing length, storage/channel/board outlines
    (the paper's Figs. 6b and 9b)."""
    from . import engine
    snaps = [s for s in load_snapshots(out) if float(s["t"]) > 0]
    if times is not None:
        snaps = [s for s in snaps if any(abs(float(s["t"]) - t) < 1e-9 for t in times)]
    if len(snaps) > 4:  # three while the flow moves (mean speed above 10 % of its peak) and the last
        fast = [float(np.hypot(z["u"], z["v"] if "v" in z else 0 * z["u"])[z["kind"] == FLUID].mean()) for z in snaps]
        moving = [k for k, f in enumerate(fast) if f > 0.1 * max(fast)][:-1] or [0]
        picks = {moving[round(j * (len(moving) - 1) / 2)] for j in range(3)} | {len(snaps) - 1}
        snaps = [snaps[k] for k in sorted(picks)]
    if not snaps:  # a run that failed (or stopped) before its first snapshot after t = 0
        return None
    (xlim, ylim) = _plan_limits(sc)
    ncol = 2 if len(snaps) > 1 else 1
    nrow = (len(snaps) + ncol - 1) // ncol
    aspect = (ylim[1] - ylim[0]) / (xlim[1] - xlim[0]) if xlim else 0.8  # panels as tall as the plan is
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.6 * ncol, (5.6 * min(max(aspect, 0.25), 1.2) + 1.0) * nrow),
                             squeeze=False)
    hmax = max(float(s["h"][s["kind"] == FLUID].max()) for s in snaps)
    umax = max(float(np.hypot(s["u"], s["v"])[s["kind"] == FLUID].max()) for s in snaps) or 1.0
    span = (ylim[1] - ylim[0]) if ylim else 1.0
    arrow_scale = umax / (0.12 * span)  # the fastest particle's arrow is 12 % of the plot height
    for ax, snap in zip(axes.ravel(), snaps):
        fluid = snap["kind"] == FLUID
        s, y, h = snap["s"][fluid], snap["y"][fluid], snap["h"][fluid]
        u, v = snap["u"][fluid], snap["v"][fluid]
        hs = float(snap["hs"])
        # outline: every point within one smoothing length of a particle
        lo_s, hi_s = (xlim if xlim else (s.min() - 2 * hs, s.max() + 2 * hs))
        lo_y, hi_y = (ylim if ylim else (y.min() - 2 * hs, y.max() + 2 * hs))
        gs = np.linspace(lo_s, hi_s, 300)
        gy = np.linspace(lo_y, hi_y, 240)
        S, Y = np.meshgrid(gs, gy)
        if int(snap["dims"]) == 1:
            # quasi-2-D phase (before a hand-over): the flow fills the release's width, uniform
            # across; a 2-D kernel of the 1-D smoothing length would draw it far wider
            r = sc.release
            cover = ((S >= s.min() - hs) & (S <= s.max() + hs) & (Y >= r.y_min) & (Y <= r.y_max)).astype(float)
        else:
            kern = engine.Kernel("poly6", 2, hs)
            cover = engine.depth_at_points(S.ravel(), Y.ravel(), np.ascontiguousarray(s), np.ascontiguousarray(y),
                                           np.ascontiguousarray(snap["V"][fluid]), kern).reshape(S.shape)
        ax.contourf(S, Y, cover > 0, levels=[0.5, 1.5], colors=["#cfe3f5"], alpha=0.8)
        ax.contour(S, Y, cover > 0, levels=[0.5], colors=["#3b7dbf"], linewidths=0.7, linestyles=":")
        sc_ = ax.scatter(s, y, c=h, s=3, cmap="viridis", vmin=0, vmax=hmax, zorder=3)
        step = max(1, len(s) // 150)
        ax.quiver(s[::step], y[::step], u[::step], v[::step], color="r", width=0.003, zorder=4,
                  angles="xy", scale_units="xy", scale=arrow_scale)
        _outlines(ax, sc)
        if xlim:
            ax.set_xlim(*xlim)
            ax.set_ylim(*ylim)
        ax.set_aspect("equal")
        ax.set_title(f"t = {float(snap['t']):.3g} s" + (" (quasi-2-D phase: uniform across the channel)"
                                                      if int(snap["dims"]) == 1 else ""), fontsize=9)
        ax.set_xlabel("s (m)")
        ax.set_ylabel("y (m)")
    for ax in axes.ravel()[len(snaps):]:
        ax.set_visible(False)
    fig.colorbar(sc_, ax=axes.ravel().tolist(), label="depth h (m)", shrink=0.8)
    fig.suptitle(f"{sc.scene.title}: plan views, t {time_label(sc)[5:-4]}\n(red arrows: velocity, the longest "
                 f"{umax:.2g} m/s; shaded: flow outline including the smoothing length)", fontsize=9)
    return save_figure(fig, Path(out) / "plan_views.png", dpi=130, tight=False)


def sensor_depths(sc, out: Path) -> Path | None:
    """Depth at the scene's sensors against time (the paper's Figs. 7 and 10), with the
    observed peak depths where &observations gives them; the legend names each sensor by
    its position (the CSV's column names lose the decimal point when read back)."""
    f = Path(out) / "sensors.csv"
    if not f.exists():
        return None
    o, ob = sc.output, sc.observations
    data = np.genfromtxt(f, delimiter=",", skip_header=1, ndmin=2)
    if data.shape[1] != 1 + len(o.sensor_s):  # a run that failed before its first record
        data = np.zeros((0, 1 + len(o.sensor_s)))
    ys = o.sensor_y if o.sensor_y is not None else [0.0] * len(o.sensor_s)
    peaks = dict(zip(ob.arrival_s, ob.peak_depth)) if ob.peak_depth else {}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = plt.cm.tab10(np.arange(len(o.sensor_s)) % 10)
    for j, (s, y, c) in enumerate(zip(o.sensor_s, ys, colors)):
        h = data[:, j + 1]
        where = f"s = {s:g} m" + (f", y = {y:g} m" if sc.scene.dims == 2 else "")
        ax.plot(data[:, 0], h, color=c, label=f"{where} (peak {np.nanmax(h):.3g} m)" if len(h) else where)
        if s in peaks and len(data):
            ax.axhline(peaks[s], color=c, ls="--", lw=0.8)
            ax.text(data[-1, 0], peaks[s], f" observed peak {peaks[s]:g} m", color=c, va="bottom", ha="right",
                    fontsize=8)
    ax.set_xlabel(time_label(sc))
    ax.set_ylabel("flow depth, bed-normal (m)")
    ax.set_title(f"{sc.scene.title}: depth at the sensors" + (" (dashed: observed peaks)" if peaks else ""),
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, Path(out) / "sensor_depth.png", dpi=130)


def _monitor(out: Path):
    f = Path(out) / "monitor.csv"
    if not f.exists():
        return None
    return np.genfromtxt(f, delimiter=",", names=True)


def front_history(sc, out: Path) -> Path | None:
    """Front position against time with the observed arrivals (and the differences)."""
    m = _monitor(out)
    if m is None:
        return None
    summary = json.loads((Path(out) / "summary.json").read_text())
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(m["t"], m["front"], "-", label="model front (most downstream particle)")
    ob = sc.observations
    if ob.arrival_s:
        ax.plot(ob.arrival_t, ob.arrival_s, "ks", label="observed arrivals")
    mouth = channel_mouth(sc.topography)
    if ob.mouth_t is not None and mouth is not None:
        ax.plot([ob.mouth_t], [mouth], "k^", label="mouth, paper (test and model)")
    if mouth is not None:
        ax.axhline(mouth, color="0.5", lw=0.8, ls="--")
        ax.text(m["t"][0], mouth, " channel mouth", va="bottom", fontsize=8)
    rows = []
    for g in summary.get("front_arrival", []):
        obs = dict(zip(ob.arrival_s or [], ob.arrival_t or [])).get(g["s"])
        if obs is None and ob.mouth_t is not None and mouth is not None and abs(g["s"] - mouth) < 1e-9:
            obs = ob.mouth_t
        if obs is not None and g["t_arrival"] is not None:
            rows.append(f"{g['s']:g} m: {g['t_arrival']:.2f} s vs {obs:g} s ({g['t_arrival'] - obs:+.2f})")
    if rows:
        ax.text(0.98, 0.04, "arrival, model vs observed:\n" + "\n".join(rows), transform=ax.transAxes,
                ha="right", va="bottom", fontsize=8, bbox=dict(fc="w", ec="0.7"))
    ax.set_xlabel(time_label(sc))
    ax.set_ylabel("front position s (m)")
    ax.set_title(sc.scene.title + ": front position")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return save_figure(fig, Path(out) / "front_position.png", dpi=130)


def contour_levels(top: float, fine: float, most: int = 20) -> tuple[np.ndarray, str]:
    """Contour levels up to depth top: every `fine` metres up to 10 of them, then a
    coarser round interval, so that there are at most about `most` lines; and the
    sentence that states them."""
    if top <= 10 * fine:
        return np.arange(fine, top + 1e-9, fine), f"contours every {fine:g} m"
    cut = 10 * fine
    coarse = next(c for c in (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 1e9)
                  if c > fine and (top - cut) / c <= most - 10)
    levels = np.concatenate([np.arange(fine, cut + 1e-9, fine), np.arange(cut + coarse, top + 1e-9, coarse)])
    return levels, f"contours every {fine:g} m up to {cut:g} m, then every {coarse:g} m"


def deposit_map(sc, out: Path, sim, grid=None) -> tuple[Path, dict] | None:
    """Plan-view deposit depth (the paper's Fig. 13a): contours every contour_interval where
    the deposit is shallow, coarser where it is deep (stated on the figure), the channel,
    its transitions and the barrier lines drawn; returns the path and the deposit summary.
    grid: the (S, Y, H, summary) of diagnostics.simulation_deposit when the caller has it."""
    from . import diagnostics
    import textwrap
    if grid is None and sim is not None:
        grid = diagnostics.simulation_deposit(sim)
    if grid is None:
        return None
    S, Y, H, info = grid
    t = sc.topography
    mouth = channel_mouth(t)
    s0 = float(S.min())
    fig, ax = plt.subplots(figsize=(10, 5.5))
    top = max(float(H.max()), 2 * sc.monitor.contour_interval)
    levels, stated = contour_levels(top, sc.monitor.contour_interval)
    cf = ax.contourf(S, Y, H, levels=np.concatenate([levels, [top * 1.001]]), cmap="YlOrBr")
    ax.contour(S, Y, H, levels=levels, colors="k", linewidths=0.3)
    bar = fig.colorbar(cf, ax=ax, label=f"deposit depth, bed-normal (m)\n{stated}", shrink=0.9, format="%.2f")
    bar.ax.tick_params(labelsize=8)
    w = 0.5 * t.channel_width
    ax.plot([s0, mouth, mouth], [w, w, 0.5 * t.basin_width], "k-", lw=1)
    ax.plot([s0, mouth, mouth], [-w, -w, -0.5 * t.basin_width], "k-", lw=1)
    bed = sim.bed
    for k, (sj, a) in enumerate(zip(bed.joints, bed.half)):
        if a > 0 and s0 < sj + a:
            ax.axvspan(sj - a, sj + a, color="0.85", zorder=0)
    if bed.half.any():
        ax.plot([], [], color="0.85", lw=6, label="curved transition")
    for k, d in enumerate(sc.monitor.barrier_lines or []):
        ax.axvline(mouth + d, color="tab:blue", lw=1.2, ls="--", label="barrier lines" if k == 0 else None)
        ax.text(mouth + d, float(Y.max()), f" {d:g} m", color="tab:blue", fontsize=7, va="top")
    ax.set_xlim(s0, S.max())
    ax.set_ylim(float(Y.min()), float(Y.max()))
    ax.set_aspect("equal")
    ax.set_xlabel(f"s (m, along the bed; mouth at {mouth:.2f} m)")
    ax.set_ylabel("y (m)")
    state = "deposit at rest" if info.get("at_rest", True) else "flow still moving (not at rest)"
    title = (f"{sc.scene.title}: {state} at t = {sim.t:.1f} s; length {info['length']:.1f} m, width "
             f"{info['width']:.1f} m, max depth {info['max_depth']:.2f} m, volume {info['volume']:.3g} m^3, "
             f"{100 * info['share_beside_mouth']:.1f} % of it beside the mouth")
    ax.set_title("\n".join(textwrap.wrap(title, 110)), fontsize=8)
    if bed.half.any() or sc.monitor.barrier_lines:
        ax.legend(fontsize=8, loc="lower right")
    path = save_figure(fig, Path(out) / "deposit_map.png", dpi=130)
    return path, info


def design_figure(sc, out: Path) -> Path | None:
    """The design report per barrier line over time (design_report.csv): line load, the
    depth and speed toward the barrier that make it, the volume that has crossed the line;
    each line's maximum marked, its deposit height and static load in the legend."""
    f = Path(out) / "design_report.csv"
    if not f.exists():
        return None
    d = np.genfromtxt(f, delimiter=",", names=True, ndmin=1)
    summary = json.loads((Path(out) / "summary.json").read_text())
    report = {r["distance_m"]: r for r in summary.get("barrier_design", [])}
    dist = list(dict.fromkeys(np.atleast_1d(d["distance_m"]).tolist()))
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    panels = (("line_load_running_mean_kN_per_m", "line load, running\nmean (kN/m)"), ("depth_m", "depth at the line (m)"),
              ("speed_m_per_s", "speed toward\nthe barrier (m/s)"), ("volume_crossed_m3", "volume past\nthe line (m^3)"))
    colors = plt.cm.viridis(np.linspace(0, 0.85, len(dist)))
    for x, c in zip(dist, colors):
        sel = d["distance_m"] == x
        r = report.get(x, {})
        axes[0].plot(d["t_s"][sel], d["line_load_kN_per_m"][sel], color=c, lw=0.6, alpha=0.5)
        for ax, (col, _) in zip(axes, panels):
            ax.plot(d["t_s"][sel], d[col][sel], color=c, lw=1.2)
        if r.get("t_of_max_s") is not None:
            axes[0].plot([r["t_of_max_s"]], [r["line_load_max_kN_per_m"]], "o", color=c, ms=5)
            label = (f"{x:g} m past the mouth: max {r['line_load_max_kN_per_m']:.3g} kN/m at {r['t_of_max_s']:.1f} s "
                     f"(h {r['depth_at_max_m']:.2f} m, U {r['speed_at_max_m_per_s']:.2f} m/s)")
        else:
            label = f"{x:g} m past the mouth: not reached"
        if r:
            label += (f"; {'deposit' if r['at_rest'] else 'depth at the end'} {r['deposit_height_m']:.2f} m, "
                      f"static {r['static_load_kN_per_m']:.2g} kN/m")
        axes[0].plot([], [], color=c, label=label)
    for ax, (_, ylabel) in zip(axes, panels):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    # zoom on the time the lines carry load (twice as long): a run to rest goes on creeping long after
    q, t = d["line_load_running_mean_kN_per_m"], d["t_s"]
    busy = q > 0.01 * max(float(q.max()), 1e-30)
    t_busy = float(t[busy].max()) if busy.any() else float(t.max())
    note = ""
    if 2.0 * t_busy + 1.0 < float(t.max()):
        axes[-1].set_xlim(0.0, 2.0 * t_busy + 1.0)
        note = (f"\n(every line load is below 1 % of the largest after t = {t_busy:.1f} s; the records go on to "
                f"t = {float(t.max()):.1f} s in design_report.csv; the deposits below are at the end)")
    axes[-1].set_xlabel(time_label(sc) + note, fontsize=9)
    rest = summary.get("came_to_rest")
    axes[0].set_title(f"{sc.scene.title}\nbarrier lines: line load alpha rho h U^2 (alpha = {summary.get('alpha', 1):g}; "
                      f"thin: interval means, thick: running mean, dot: design value) with its depth h and speed U; "
                      f"{'at rest' if rest else 'NOT at rest'} at t = {summary['t_final']:.1f} s", fontsize=8)
    fig.tight_layout()
    fig.legend(*axes[0].get_legend_handles_labels(), loc="upper center", bbox_to_anchor=(0.5, -0.01), fontsize=8,
               frameon=False)  # below the panels, where it hides no curve
    return save_figure(fig, Path(out) / "design_report.png", dpi=120, tight=False)


def flow_diagnostics(sc, out: Path) -> Path | None:
    """Froude number in the monitoring region (front to tail), spreading angle, lateral
    force split and mean k_y with its bounds over time (the paper's Figs. 14, 15a, 17)."""
    m = _monitor(out)
    if m is None:
        return None
    names = m.dtype.names
    panels = [n for n in ("Fr", "spreading_angle", "Fy_pressure", "ky") if n in names]
    if not panels:
        return None
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.6 * len(panels)), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], panels):
        if name == "Fr":
            ax.plot(m["t"], m["Fr"], ".-", ms=3)
            ax.set_ylabel("Fr in the\nmonitoring region")
        elif name == "spreading_angle":
            ax.plot(m["t"], m["spreading_angle"])
            ax.set_ylabel("spreading\nangle (deg)")
        elif name == "Fy_pressure":
            for k in ("Fy_pressure", "Fy_friction", "Fy_turbulence"):
                ax.plot(m["t"], m[k] / 1000.0, label=k[3:])
            ax.set_ylabel("lateral force\nper side (kN)")
            ax.legend(fontsize=8)
        else:
            ax.plot(m["t"], m["ky"], label="mean k_y")
            ax.fill_between(m["t"], m["ky_act"], m["ky_pass"], alpha=0.25, label="mean bounds")
            ax.set_ylabel("k_y past\nthe mouth")
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel(time_label(sc))
    axes[0, 0].set_title(sc.scene.title + ": flow diagnostics")
    return save_figure(fig, Path(out) / "flow_diagnostics.png", dpi=130)


def pore_pressure(sc, out: Path) -> Path | None:
    """Evolving pore pressure: the basal ratio r_u of every particle at the last snapshot
    (plan view in quasi-3-D, against s in quasi-2-D) and its volume-weighted mean and range
    over time (monitor.csv)."""
    snaps = load_snapshots(out)
    if not snaps or "r_u" not in snaps[-1]:
        return None
    last = snaps[-1]
    fluid = last["kind"] == FLUID
    r = last["r_u"][fluid]
    m = sc.material
    r_h = m.rho_fluid / m.rho
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.6, 1]})
    lo, hi = min(float(r.min()), r_h, m.r_u), max(float(r.max()), r_h, m.r_u)
    if int(last["dims"]) == 2:
        pts = a1.scatter(last["s"][fluid], last["y"][fluid], c=r, s=3, cmap="coolwarm", vmin=lo, vmax=hi)
        _outlines(a1, sc)
        mouth = channel_mouth(sc.topography)
        sf, yf = last["s"][fluid], last["y"][fluid]
        if mouth is not None and sf.max() > mouth:
            # the deposit: from 15 m upstream of the mouth to the front, as wide as the flow
            a1.set_xlim(max(float(sf.min()), mouth - 15.0) - 1.0, float(sf.max()) + 1.0)
            half = float(np.abs(yf).max()) + 1.0
            a1.set_ylim(-half, half)
        a1.set_aspect("equal")
        a1.set_ylabel("y (m)")
        fig.colorbar(pts, ax=a1, label="basal pore-pressure ratio r_u")
    else:
        order = np.argsort(last["s"][fluid])
        a1.plot(last["s"][fluid][order], r[order], ".", ms=2)
        a1.set_ylabel("basal pore-pressure ratio r_u")
        a1.grid(alpha=0.3)
    a1.set_xlabel("s (m, along the bed)")
    a1.set_title(f"r_u at t = {float(last['t']):.1f} s (release {m.r_u:g}, hydrostatic {r_h:.3g})", fontsize=9)
    mon = _monitor(out)
    if mon is not None and "r_u_mean" in mon.dtype.names:
        a2.plot(mon["t"], mon["r_u_mean"], label="volume-weighted mean")
        a2.fill_between(mon["t"], mon["r_u_min"], mon["r_u_max"], alpha=0.25, label="range")
        a2.axhline(r_h, color="0.4", ls="--", lw=0.8, label="hydrostatic rho_fluid/rho")
        a2.set_xlabel(time_label(sc))
        a2.set_ylabel("r_u")
        a2.legend(fontsize=8)
        a2.grid(alpha=0.3)
    fig.suptitle(f"{sc.scene.title}: basal pore-pressure ratio (eq. 44, D = {pore_diffusivity(m):.3g} m^2/s)",
                 fontsize=9)
    return save_figure(fig, Path(out) / "pore_pressure.png", dpi=130)


def impact_force_ratio(sc, out: Path) -> Path | None:
    """Design line loads with spreading and in the free field(s) against distance from the
    mouth, and their ratio (Fig. 18), from impact_force_ratio.csv."""
    f = Path(out) / "impact_force_ratio.csv"
    if not f.exists():
        return None
    d = np.atleast_1d(np.genfromtxt(f, delimiter=",", names=True))
    has2d = "ratio_2d" in d.dtype.names
    confined = "confined" in _free_field_reference(out)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    a1.plot(d["distance_m"], d["F_per_width_3d_N_per_m"] / 1000, "o-", label="with spreading (quasi-3-D)")
    a1.plot(d["distance_m"], d["F_per_width_free_field_N_per_m"] / 1000, "s-",
            label="free field, confined quasi-3-D" if confined else "free field, quasi-2-D")
    if has2d:
        a1.plot(d["distance_m"], d["F_per_width_free_field_2d_N_per_m"] / 1000, "^--", label="free field, quasi-2-D")
    a1.set_xlabel("barrier distance downstream of the mouth (m)")
    a1.set_ylabel(f"design line load, channel-width mean (kN/m)\n(max of the {sc.monitor.load_window:g} s running mean)",
                  fontsize=8)
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    dist = d["distance_m"]
    ok = np.isfinite(d["ratio"])  # lines that neither run loaded have no ratio
    a2.plot(dist[ok], d["ratio"][ok], "o-", label="over the confined free field" if confined else "over the free field")
    if has2d:
        ok2 = np.isfinite(d["ratio_2d"])
        a2.plot(dist[ok2], d["ratio_2d"][ok2], "^--", label="over the quasi-2-D free field")
    if ok.any():
        a2.legend(fontsize=8)
    a2.axhline(0.5, color="0.5", ls="--", lw=0.8)
    for x in dist[~ok]:  # neither run loads this line: there is no ratio to draw
        a2.axvline(x, color="0.8", lw=0.8)
        a2.text(x, 0.02, " no load in\n either run", rotation=90, fontsize=7, color="0.4", va="bottom")
    a2.set_xlim(dist.min() - 1, dist.max() + 1)
    a2.set_xlabel("barrier distance downstream of the mouth (m)")
    a2.set_ylabel("design load 3-D / free field")
    finite = d["ratio"][np.isfinite(d["ratio"])]
    a2.set_ylim(0, max(1.05, float(finite.max()) * 1.05 if finite.size else 1.05))
    a2.grid(alpha=0.3)
    fig.suptitle(sc.scene.title + ": barrier line load q = alpha rho h U_n^2", fontsize=9)
    return save_figure(fig, Path(out) / "impact_force_ratio.png", dpi=130)


def _free_field_reference(out: Path) -> str:
    f = Path(out) / "summary.json"
    if f.exists():
        import json
        return json.loads(f.read_text()).get("free_field_reference", "")
    return ""


def animation(sc, out: Path, frames) -> Path | None:
    """Plan-view animation (GIF, Pillow writer) from gate opening to the end, coloured by depth."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    if not frames:
        return None
    t = sc.topography
    fig, ax = plt.subplots(figsize=(9, 4))
    mouth = channel_mouth(t)
    # colour scale: the depths past the mouth (the basin's flow), not the storage's depth
    past = [f[3][f[1] > mouth] for f in frames] if mouth is not None else []
    past = np.concatenate(past) if past else np.zeros(0)
    every = np.concatenate([f[3] for f in frames])
    hmax = float(np.percentile(past if past.size else every, 99)) or float(every.max())
    smin = min(float(f[1].min()) for f in frames)
    smax = max(float(f[1].max()) for f in frames)
    sc0 = ax.scatter([], [], c=[], s=2, cmap="viridis", vmin=0, vmax=hmax)
    if mouth is not None:
        w = 0.5 * t.channel_width
        ax.plot([smin, mouth, mouth], [w, w, 0.5 * t.basin_width], "k-", lw=0.8)
        ax.plot([smin, mouth, mouth], [-w, -w, -0.5 * t.basin_width], "k-", lw=0.8)
    ax.set_xlim(smin - 1, smax + 1)
    ax.set_ylim(-0.5 * t.basin_width, 0.5 * t.basin_width)
    ax.set_xlabel("s (m)")
    ax.set_ylabel("y (m)")
    fig.colorbar(sc0, ax=ax, extend="max", label="depth (m)" + (", scaled to the flow past the mouth"
                                                                 if past.size else ""))
    title = ax.set_title("")

    def draw(k):
        tt, s, y, h = frames[k]
        sc0.set_offsets(np.column_stack([s, y]))
        sc0.set_array(h)
        title.set_text(f"{sc.scene.title}: t = {tt:.2f} s")
        return sc0, title

    anim = FuncAnimation(fig, draw, frames=len(frames), blit=False)
    path = Path(out) / "animation.gif"
    tmp = Path(out) / ".animation.tmp.gif"  # the writer takes the format from the suffix
    try:
        anim.save(tmp, writer=PillowWriter(fps=8))
        tmp.replace(path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path


def run_figures(result, log=print) -> list[Path]:
    """The figures of a finished (or failed) run, from its dasph.runner.RunResult: the
    animation where frames were recorded, then the scene's plots; none for an interrupted
    run (the resumed run draws them)."""
    if result.summary["status"] == "interrupted":
        return []
    paths = []
    if result.frames:
        path = animation(result.sc, result.out, result.frames)
        if path:
            paths.append(path)
    paths += scene_plots(result.sc, result.out, result.sim, deposit=result.deposit)
    for path in paths:
        log(f"dasph: wrote {path}")
    return paths


def scene_plots(sc, out: Path, sim=None, deposit=None) -> list[Path]:
    """The plots a scene calls for (deposit: the final deposit grid, if already summed)."""
    paths = []
    first = depth_profiles(sc, out, analytic_reference(sc)) if sc.scene.dims == 1 else plan_views(sc, out)
    if first:
        paths.append(first)
    for fn in (sensor_depths, front_history, flow_diagnostics, impact_force_ratio, pore_pressure, design_figure):
        p = fn(sc, out)
        if p:
            paths.append(p)
    dep = deposit_map(sc, out, sim, deposit)
    if dep:
        paths.append(dep[0])
    paths += peak_field_maps(sc, out)
    return paths


# -- peak-field maps (dasph.peak_fields) ---------------------------------------------------------
_MAP_STYLE = {"peak_depth": ("peak flow depth", "m", 1.0, "Blues"),
              "peak_speed": ("peak speed |U|", "m/s", 1.0, "YlGnBu"),
              "peak_line_load": ("peak line load alpha rho h |U|^2", "kN/m", 1e-3, "YlOrRd")}


def _contour_levels(top, given=None):
    """Contour levels below the top: the given ones continued in 1-2-5 steps above the
    last, or about eight round steps."""
    if given is not None and len(given):
        lv = sorted(given)
        while lv[-1] < top:
            m = lv[-1] / 10 ** math.floor(math.log10(lv[-1]) + 1e-12)
            lv.append(lv[-1] * (2.5 if abs(m - 2) < 1e-9 else 2.0))
        lv = np.array([x for x in lv if x < top])
        return lv if len(lv) else np.array([0.5 * top])
    lv = MaxNLocator(nbins=8, steps=[1, 2, 2.5, 5, 10]).tick_values(0.0, top)
    return lv[(lv > 0) & (lv < top)]


def peak_field_maps(sc, out) -> list[Path]:
    """peak_depth.png, peak_speed.png, peak_line_load.png from the GeoTIFF files: the whole
    bed as a strip (y stretched) above the basin and the end of the channel drawn to scale,
    each with its own colour scale (the channel's peaks would wash out the basin's) in bands
    at the labelled contour levels (for the line load &output peak_load_levels), colour bars
    with units, the channel walls, the mouth, the basin outline and the barrier lines."""
    grids = peak_field_grids(out)
    if grids is None or not np.isfinite(grids["peak_depth"]).any():
        return []
    t = sc.topography
    mouth, half, half_b = channel_mouth(t), 0.5 * t.channel_width, 0.5 * t.basin_width
    s, y = grids["s"], grids["y"]
    reached = np.isfinite(grids["peak_depth"])
    cols = np.flatnonzero(reached.any(axis=0))
    ds = s[1] - s[0] if len(s) > 1 else sc.output.peak_spacing
    # the basin frame: from 5 m above the mouth to 2 m past the furthest reach, to scale
    z_lo = max(s[0], mouth - 5.0)
    z_hi = min(s[-1] + 0.5 * ds, max(s[cols[-1]] + 2.0, mouth + 5.0))
    frame = (s >= z_lo) & (s <= z_hi)
    rows = np.flatnonzero(reached[:, frame].any(axis=1))
    y_ext = max(min(half_b, max(abs(y[rows[0]]), abs(y[rows[-1]])) + 1.0) if len(rows) else half_b, 2 * half)
    lines = list(sc.monitor.barrier_lines or [])
    paths = []
    for name in FIELDS:
        label, unit, scale, cmap = _MAP_STYLE[name]
        a = grids[name] * scale
        masked = np.ma.masked_invalid(a)  # no contour along the edge of the bed or of the reach
        fig = plt.figure(figsize=(11, 8.6))
        gs = fig.add_gridspec(2, 2, height_ratios=[1, 3.2], width_ratios=[40, 1], hspace=0.42, wspace=0.04)
        panels = ((fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1]), np.ones_like(frame)),
                  (fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1]), frame))
        for ax, cax, part in panels:
            top = float(np.nanmax(np.where(part[None, :], a, np.nan)))
            ax.set_facecolor("0.9")
            if not top > 0:
                cax.set_visible(False)
                continue
            given = np.asarray(sc.output.peak_load_levels, float) * 1e-3 if name == "peak_line_load" else None
            levels = _contour_levels(top, given)
            bounds = np.concatenate([[0.0], levels, [top]])
            norm = BoundaryNorm(bounds, plt.get_cmap(cmap).N)
            mesh = ax.contourf(s[part], y, masked[:, part], levels=bounds, cmap=cmap, norm=norm)
            cl = ax.contour(s[part], y, masked[:, part], levels=levels, colors="k", linewidths=0.6)
            if part is frame:
                _label_contour_tips(ax, cl, (s[part][0], s[part][-1]), unit)
            _peak_outline(ax, t, s[0], s[-1])
            for d in lines:
                ax.plot([mouth + d] * 2, [-half_b, half_b], color="tab:blue", ls="--", lw=0.8)
            cb = fig.colorbar(mesh, cax=cax, ticks=bounds)
            cb.ax.set_yticklabels([f"{b:.3g}" for b in bounds], fontsize=7)
            cb.set_label(f"{unit}", fontsize=9)
            ax.set_xlabel(f"s (m, along the bed; mouth at {mouth:g} m)")
            ax.set_ylabel("y (m, across)")
        strip, basin = panels[0][0], panels[1][0]
        strip.set_xlim(s[0], s[-1] + 0.5 * ds)
        strip.set_ylim(-1.5 * half, 1.5 * half)
        strip.set_title(f"whole bed, y stretched (the frame below is outlined in blue); peak "
                        f"{np.nanmax(a):.3g} {unit}", fontsize=9)
        strip.add_patch(_rect(z_lo, -min(y_ext, 1.5 * half), z_hi - z_lo, 2 * min(y_ext, 1.5 * half)))
        basin.set_xlim(z_lo, z_hi)
        basin.set_ylim(-y_ext, y_ext)
        basin.set_aspect("equal", adjustable="box")
        basin.set_title(f"end of the channel and the basin, to scale; peak past the mouth "
                        f"{np.nanmax(np.where(s[None, :] >= mouth, a, np.nan)):.3g} {unit}; "
                        f"contours labelled in {unit}", fontsize=9)
        for d in lines:
            if z_lo <= mouth + d <= z_hi:
                basin.text(mouth + d, -y_ext, f"{d:g} m", color="tab:blue", fontsize=7, ha="center",
                           va="bottom", bbox=dict(fc="w", ec="none", alpha=0.7, pad=0.5))
        if lines:
            basin.plot([], [], color="tab:blue", ls="--", lw=0.8, label="barrier lines (distance past the mouth)")
            basin.legend(fontsize=8, loc="upper right")
        fig.suptitle(f"{sc.scene.title}\n{label} ({unit}), maximum over the run; grey: never reached "
                     f"(depth <= {sc.output.peak_min_depth:g} m); bed coordinates s, y", fontsize=10)
        fig.subplots_adjust(left=0.07, right=0.93, top=0.90, bottom=0.07)
        paths.append(save_figure(fig, Path(out) / f"{name}.png", dpi=130, tight=False))
    return paths


def _label_contour_tips(ax, cs, s_range, unit):
    """One label per contour level, at the downstream tip of its longest line (where a
    designer reads how far the level reaches), so that labels do not crowd where the
    contours bunch up."""
    for level, path in zip(cs.levels, cs.get_paths()):
        if not len(path.vertices):
            continue
        codes = path.codes if path.codes is not None else np.full(len(path.vertices), 2)
        starts = np.flatnonzero(codes == 1) if (codes == 1).any() else np.array([0])
        pieces = np.split(path.vertices, starts[1:])
        longest = max(pieces, key=lambda v: np.hypot(*np.diff(v, axis=0).T).sum() if len(v) > 1 else 0.0)
        tip = longest[np.argmax(longest[:, 0])]
        if s_range[0] <= tip[0] <= s_range[1]:
            ax.annotate(f"{level:g} {unit}", tip, xytext=(3, 0), textcoords="offset points", fontsize=7,
                        va="center", ha="left", bbox=dict(fc="w", ec="none", alpha=0.8, pad=0.5))


def _peak_outline(ax, t, s_lo, s_hi):
    """Channel walls up to the mouth, the mouth line and the basin outline."""
    mouth, half, half_b = t.channel_end, 0.5 * t.channel_width, 0.5 * t.basin_width
    for sign in (1, -1):
        ax.plot([s_lo, mouth, mouth], [sign * half, sign * half, sign * half_b], "k-", lw=1.0)
        ax.plot([mouth, s_hi], [sign * half_b, sign * half_b], "k-", lw=0.8)
    ax.plot([s_hi, s_hi], [-half_b, half_b], "k-", lw=0.8)


def _rect(s, y, w, h):
    return matplotlib.patches.Rectangle((s, y), w, h, fill=False, ec="tab:blue", lw=1.0)
