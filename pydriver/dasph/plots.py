"""Plots drawn from a run's output folder (snapshots and summary), so every
figure can be redrawn from the files alone."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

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


def scene_plots(sc, out: Path, sim=None) -> list[Path]:
    from .runner import analytic_reference
    if sc.scene.dims == 1:
        return [depth_profiles(sc, out, analytic_reference(sc))]
    return []
