"""Plots drawn from a run's output folder (snapshots and summary), so every
figure can be redrawn from the files alone."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import matplotlib.patches

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .scene import FLUID  # noqa: E402


def load_snapshots(out: Path) -> list[dict]:
    snaps = []
    for f in sorted((Path(out) / "snapshots").glob("*.npz")):
        with np.load(f) as z:
            snaps.append({k: z[k] for k in z.files})
    return snaps


def depth_profiles(sc, out: Path, ref=None) -> Path:
    """Depth along s at every snapshot time; with the analytic solution where the scene has one."""
    snaps = load_snapshots(out)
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
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path




def _outlines(ax, sc):
    """Storage, channel and board (runout region) outlines on a plan view."""
    t, r = sc.topography, sc.release
    w = t.channel_width
    mouth = t.channel_end
    if mouth < 1e29:
        ax.plot([r.s_min, mouth, mouth], [w / 2, w / 2, t.basin_width / 2], "k-", lw=0.8)
        ax.plot([r.s_min, mouth, mouth], [-w / 2, -w / 2, -t.basin_width / 2], "k-", lw=0.8)
        length = t.basin_length if t.basin_length else (t.s_start + sum(t.seg_length) - mouth)
        ax.plot([mouth, mouth + length, mouth + length, mouth],
                [t.basin_width / 2, t.basin_width / 2, -t.basin_width / 2, -t.basin_width / 2], "k-", lw=0.8)
    ax.add_patch(matplotlib.patches.Rectangle((r.s_min, r.y_min), r.s_max - r.s_min, r.y_max - r.y_min,
                                              fill=False, ls="--", lw=0.6, color="0.4"))


def _plan_limits(sc):
    t, r = sc.topography, sc.release
    s0 = r.s_min - 0.1 * (r.s_max - r.s_min)
    if t.channel_end < 1e29:
        length = t.basin_length if t.basin_length else (t.s_start + sum(t.seg_length) - t.channel_end)
        return (s0, t.channel_end + 1.05 * length), (-0.55 * t.basin_width, 0.55 * t.basin_width)
    return None, None


def plan_views(sc, out: Path, times=None) -> Path:
    """Plan views at the snapshot times: particles coloured by depth, velocity arrows,
    the flow outline including the smoothing length, storage/channel/board outlines
    (the paper's Figs. 6b and 9b)."""
    from . import engine
    snaps = [s for s in load_snapshots(out) if float(s["t"]) > 0]
    if times is not None:
        snaps = [s for s in snaps if any(abs(float(s["t"]) - t) < 1e-9 for t in times)]
    snaps = snaps[:4] if len(snaps) > 4 else snaps
    (xlim, ylim) = _plan_limits(sc)
    ncol = 2 if len(snaps) > 1 else 1
    nrow = (len(snaps) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.6 * ncol, 4.6 * nrow), squeeze=False)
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
        ax.set_title(f"t = {float(snap['t']):g} s")
        ax.set_xlabel("s (m)")
        ax.set_ylabel("y (m)")
    for ax in axes.ravel()[len(snaps):]:
        ax.set_visible(False)
    fig.colorbar(sc_, ax=axes.ravel().tolist(), label="depth h (m)", shrink=0.8)
    fig.suptitle(f"{sc.scene.title}: plan view after the gate opens (red arrows: velocity, the longest "
                 f"{umax:.2g} m/s; shaded: flow outline including the smoothing length)", fontsize=9)
    path = Path(out) / "plan_views.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def sensor_depths(sc, out: Path) -> Path | None:
    """Depth at the scene's sensors against time (the paper's Figs. 7 and 10)."""
    f = Path(out) / "sensors.csv"
    if not f.exists():
        return None
    data = np.genfromtxt(f, delimiter=",", names=True)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for name in data.dtype.names[1:]:
        ax.plot(data["t"], data[name], label=name.replace("h_s", "s = ").replace("_y", " m, y = ") + " m")
    ax.set_xlabel("time after the gate opens (s)")
    ax.set_ylabel("flow depth (m)")
    ax.set_title(f"{sc.scene.title}: depth at the sensor")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(out) / "sensor_depth.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def scene_plots(sc, out: Path, sim=None) -> list[Path]:
    """The plots a scene calls for."""
    from .runner import analytic_reference
    paths = []
    if sc.scene.dims == 1:
        paths.append(depth_profiles(sc, out, analytic_reference(sc)))
    else:
        paths.append(plan_views(sc, out))
    s = sensor_depths(sc, out)
    if s:
        paths.append(s)
    return paths
