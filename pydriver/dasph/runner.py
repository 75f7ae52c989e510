"""Runs a scene end to end: settle behind the gate, release, snapshots, summary, plots."""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from . import engine
from .analytic import DamBreak, error_norm
from .config import Scene, write_namelist
from .output import check_writable, snapshot_arrays, write_json, write_npz
from .progress import Progress
from .solver import Simulation, StepFailure


def snapshot_times(sc: Scene) -> list[float]:
    o, t_end = sc.output, sc.scene.t_end
    if o.every is not None:
        n = int(math.floor(t_end / o.every + 1e-9))
        times = [k * o.every for k in range(n + 1)]
    else:
        times = list(o.times or [])
    times = sorted(set([0.0] + [t for t in times if 0 <= t <= t_end] + [t_end]))
    return times


def analytic_reference(sc: Scene):
    """The scene's analytic dam break, if it names one."""
    kind = sc.scene.analytic
    if kind == "none":
        return None
    theta = sc.topography.seg_slope[0]
    delta = sc.material.phi_bed[0] if sc.material.phi_bed else 0.0
    from .config import phi_eff
    if kind == "mangeney":
        delta = phi_eff(delta, sc.material.r_u)
    return DamBreak(kind, sc.release.depth, sc.scene.g, theta, delta)


def dam_break_error(sim: Simulation, ref: DamBreak) -> float:
    return error_norm(lambda x: sim.depth_at(x), ref, sim.t)


class RunResult:
    def __init__(self, out, summary):
        self.out, self.summary = out, summary


def run_scene(sc: Scene, out: Path, progress: bool = True, log=print, plots: bool | None = None) -> RunResult:
    """Run a validated scene and write everything into the folder out."""
    out = Path(out)
    check_writable(out)
    (out / "snapshots").mkdir(exist_ok=True)
    write_namelist(sc, out / "resolved.nml")
    engine.set_threads(sc.numerics.threads)

    wall0 = time.perf_counter()
    sim = Simulation(sc)
    log(f"dasph: {sc.scene.title}: {sim.p.n_fluid} particles ({sim.p.n_ghost} ghosts), "
        f"l0 = {sim.kernel.hs:.4g} m, dims = {sim.dims}")
    log(f"dasph: active terms: {', '.join(sim.active)}")
    v0 = sim.p.fluid_volume()
    ref = analytic_reference(sc)
    times = snapshot_times(sc)
    bar = Progress(sim.t, sc.scene.t_end, enabled=progress)
    tick = lambda s: bar.update(s.t, s.steps, s.p.n_fluid)

    status, failure = "finished", None
    errors = []
    try:
        if not sim.gate_open:
            sim.run_until(0.0, tick)
            sim.open_gate()
        for k, t_snap in enumerate(times):
            sim.run_until(t_snap, tick)
            write_npz(out / "snapshots" / f"{k:04d}.npz", **snapshot_arrays(sim))
            if ref is not None and sim.t > 0:
                errors.append({"t": sim.t, "E": dam_break_error(sim, ref)})
    except StepFailure as exc:
        status, failure = "failed", str(exc)
        write_npz(out / "failure.npz", t=np.float64(exc.t),
                  **{k: np.asarray(v) for k, v in exc.bad.items()})
        log(f"dasph: {exc}; offending particles written to {out / 'failure.npz'}")
    bar.close(sim.t, sim.steps, sim.p.n_fluid)
    wall = time.perf_counter() - wall0

    v1 = sim.p.fluid_volume()
    summary = {
        "title": sc.scene.title, "status": status, "failure": failure,
        "dims": sim.dims, "active_terms": sim.active,
        "particles": sim.p.n_fluid, "ghosts": sim.p.n_ghost, "steps": sim.steps,
        "rejected_steps": sim.rejected, "wall_time_s": wall, "t_final": sim.t,
        "initial_volume": v0, "final_volume": v1, "volume_relative_change": (v1 - v0) / v0,
        "smoothing_length_initial": sim.l0, "smoothing_length_final": sim.kernel.hs,
        "snapshot_times": times,
    }
    if ref is not None:
        summary["analytic"] = sc.scene.analytic
        summary["error_E"] = errors
    write_json(out / "summary.json", summary)
    log(f"dasph: {status} in {wall:.2f} s, {sim.steps} steps; volume change {(v1 - v0) / v0:.2e}")
    for e in errors:
        log(f"dasph:   E({e['t']:.3g} s) = {e['E']:.4f}")

    if (sc.output.plots if plots is None else plots):
        from . import plots as plotmod
        for path in plotmod.scene_plots(sc, out, sim):
            log(f"dasph: wrote {path}")
    return RunResult(out, summary)
