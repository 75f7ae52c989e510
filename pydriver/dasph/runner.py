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
from .monitor import Monitor
from .output import atomic_write_text, check_writable, snapshot_arrays, write_json, write_npz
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


class Sensors:
    """Depth at fixed points, recorded every sensor_every seconds after release."""

    def __init__(self, sc: Scene):
        o = sc.output
        self.s = np.asarray(o.sensor_s or [], float)
        self.y = np.asarray(o.sensor_y if o.sensor_y is not None else np.zeros(len(self.s)), float)
        self.every = o.sensor_every
        self.next_t = 0.0
        self.rows = []

    def __bool__(self):
        return len(self.s) > 0

    def record(self, sim):
        if not self or sim.t < self.next_t - 1e-12:
            return
        y = self.y if sim.dims == 2 else np.zeros_like(self.y)
        self.rows.append([sim.t, *sim.depth_at(self.s, y)])
        self.next_t += self.every * max(1, int((sim.t - self.next_t) / self.every) + 1)

    def write(self, path: Path):
        head = "t," + ",".join(f"h_s{s:g}_y{y:g}" for s, y in zip(self.s, self.y))
        text = head + "\n" + "\n".join(",".join(f"{v:.9g}" for v in row) for row in self.rows) + "\n"
        from .output import atomic_write_text
        atomic_write_text(path, text)


def extent(sim) -> dict:
    """Front position past the channel mouth and lateral spread beyond the channel
    sides (particle positions; the flow outline adds one smoothing length)."""
    sc = sim.sc
    p, nf = sim.p, sim.p.n_fluid
    mouth = sc.topography.channel_end
    out = {"t": sim.t, "front_s": float(p.x[:nf].max()), "smoothing_length": sim.kernel.hs}
    if mouth < 1e29:
        out["front_past_mouth"] = out["front_s"] - mouth
    if sim.dims == 2:
        past = p.x[:nf] > mouth
        half = 0.5 * sc.topography.channel_width
        out["spread"] = float(np.abs(p.y[:nf][past]).max() - half) if past.any() else 0.0
    return out


def observation_table(sc: Scene, extents: list[dict]) -> list[dict]:
    """The model's front and spread next to the observed ones, with the differences."""
    ob = sc.observations
    rows = []
    by_t = {round(e["t"], 6): e for e in extents}
    for kind, times, values, key in (("front past mouth", ob.front_t, ob.front, "front_past_mouth"),
                                     ("lateral spread", ob.spread_t, ob.spread, "spread")):
        for t, v in zip(times or [], values or []):
            e = by_t.get(round(t, 6))
            model = e.get(key) if e else None
            rows.append({"t": t, "quantity": kind, "observed": v, "model": model,
                         "difference": None if model is None else model - v})
    return rows


def _settle(sim, tick):
    """Run behind the closed gate until settle_time or until every particle is slower
    than settle_speed; then open the gate and restart the clock at t = 0."""
    b = sim.sc.boundaries
    speed = b.settle_speed

    def settled(s):
        nf = s.p.n_fluid
        return speed > 0 and s.steps >= 10 and float(np.sqrt(s.p.u[:nf] ** 2 + s.p.v[:nf] ** 2).max()) < speed

    sim.run_until(0.0, tick, stop_when=settled)
    settle_duration = sim.t + b.settle_time
    sim.t = 0.0
    sim.open_gate()
    return settle_duration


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
    if sim.dims == 1 and sc.scene.dims == 2:  # a hand-over run: volume per width until then
        v0 *= sc.release.y_max - sc.release.y_min
    ref = analytic_reference(sc)
    times = snapshot_times(sc)
    bar = Progress(sim.t, sc.scene.t_end, enabled=progress)
    sensors = Sensors(sc)
    monitor = Monitor(sc)

    def tick(s):
        bar.update(s.t, s.steps, s.p.n_fluid)
        if s.gate_open:
            sensors.record(s)
            monitor.step(s)

    rest = sc.scene.rest_speed
    stop = (lambda s: monitor.at_rest(s, rest)) if rest > 0 else None

    status, failure = "finished", None
    errors, extents = [], []
    settle_duration = None
    try:
        if not sim.gate_open:
            settle_duration = _settle(sim, tick)
            log(f"dasph: gate opened after {settle_duration:.3g} s of settling")
        sensors.record(sim)
        monitor.step(sim)
        for k, t_snap in enumerate(times):
            sim.run_until(t_snap, tick, stop_when=stop)
            write_npz(out / "snapshots" / f"{k:04d}.npz", **snapshot_arrays(sim))
            extents.append(extent(sim))
            if ref is not None and sim.t > 0:
                errors.append({"t": sim.t, "E": dam_break_error(sim, ref)})
            if sim.t < t_snap - 1e-9:  # stopped at rest
                log(f"dasph: the flow came to rest at t = {sim.t:.3f} s")
                break
    except StepFailure as exc:
        status, failure = "failed", str(exc)
        write_npz(out / "failure.npz", t=np.float64(exc.t),
                  **{k: np.asarray(v) for k, v in exc.bad.items()})
        log(f"dasph: {exc}; offending particles written to {out / 'failure.npz'}")
    bar.close(sim.t, sim.steps, sim.p.n_fluid)
    wall = time.perf_counter() - wall0
    if sensors:
        sensors.write(out / "sensors.csv")
    if monitor.rows:
        atomic_write_text(out / "monitor.csv", monitor.csv_text())

    v1 = sim.p.fluid_volume()
    summary = {
        "title": sc.scene.title, "status": status, "failure": failure,
        "dims": sc.scene.dims, "active_terms": sim.active,
        "particles": sim.p.n_fluid, "ghosts": sim.p.n_ghost, "steps": sim.steps,
        "rejected_steps": sim.rejected, "wall_time_s": wall, "t_final": sim.t,
        "initial_volume": v0, "final_volume": v1, "volume_relative_change": (v1 - v0) / v0,
        "smoothing_length_initial": sim.l0, "smoothing_length_final": sim.kernel.hs,
        "snapshot_times": times, "extent": extents,
    }
    if settle_duration is not None:
        summary["settle_duration_s"] = settle_duration
    if sim.handover_time is not None:
        summary["handover_time_s"] = sim.handover_time
    held = [t.held for t in sim.terms if hasattr(t, "held")]
    if held:
        summary["particles_held_at_basin_edge"] = held[0]
    if ref is not None:
        summary["analytic"] = sc.scene.analytic
        summary["error_E"] = errors
    summary["came_to_rest"] = bool(rest > 0 and sim.t < sc.scene.t_end - 1e-9 and status == "finished")
    summary.update(monitor.froude_summary())
    gauges = [{"s": float(g), "t_arrival": None if np.isnan(a) else float(a)}
              for g, a in zip(monitor.gauges, monitor.arrivals)]
    if gauges:
        summary["front_arrival"] = gauges
        if sc.topography.channel_end < 1e29:
            summary["mouth_arrival_s"] = gauges[-1]["t_arrival"]
    if len(monitor.lines):
        summary["impact_force"] = monitor.impact_table()
        summary["alpha"] = monitor.alpha
    angles = [r["spreading_angle"] for r in monitor.rows if "spreading_angle" in r]
    if angles:
        summary["spreading_angle_max_deg"] = max(angles)
    if sc.topography.channel_end < 1e29:
        summary["runout_s"] = extents[-1]["front_s"] if extents else None
    table = observation_table(sc, extents)
    if table:
        summary["observations"] = table
        summary["observations_source"] = sc.observations.source
    write_json(out / "summary.json", summary)
    log(f"dasph: {status} in {wall:.2f} s, {sim.steps} steps; volume change {(v1 - v0) / v0:.2e}")
    for e in errors:
        log(f"dasph:   E({e['t']:.3g} s) = {e['E']:.4f}")
    if table:
        log("dasph:   t (s)  quantity            observed (m)  model (m)  difference (m)")
        for r in table:
            m = "-" if r["model"] is None else f"{r['model']:.3f}"
            d = "-" if r["difference"] is None else f"{r['difference']:+.3f}"
            log(f"dasph:   {r['t']:5.2f}  {r['quantity']:18s}  {r['observed']:12.3f}  {m:>9s}  {d:>14s}")

    if sc.monitor.free_field and status == "finished":
        free = run_scene(free_field_scene(sc), out / "free_field", progress=progress, log=log, plots=False)
        ratio = impact_ratio(summary["impact_force"], free.summary.get("impact_force", []))
        summary["impact_force_ratio"] = ratio
        atomic_write_text(out / "impact_force.csv", "distance_m,F_per_width_3d_N_per_m,F_per_width_free_field_N_per_m,"
                          "ratio\n" + "".join(f"{r['distance']:g},{r['F3d']:.6g},{r['Ffree']:.6g},{r['ratio']:.6g}\n"
                                               for r in ratio))
        write_json(out / "summary.json", summary)
        for r in ratio:
            log(f"dasph:   barrier {r['distance']:5.1f} m past the mouth: F/L 3-D {r['F3d']:10.4g} N/m, "
                f"free field {r['Ffree']:10.4g} N/m, ratio {r['ratio']:.3f}")
    if monitor.frames:
        from . import plots as plotmod
        path = plotmod.animation(sc, out, monitor.frames)
        if path:
            log(f"dasph: wrote {path}")

    if (sc.output.plots if plots is None else plots):
        from . import plots as plotmod
        for path in plotmod.scene_plots(sc, out, sim):
            log(f"dasph: wrote {path}")
    return RunResult(out, summary)


def free_field_scene(sc: Scene) -> Scene:
    """The same scene channelised all the way: quasi-2-D, no hand-over, no spreading."""
    import dataclasses
    B1 = sc.numerics.B_channel if sc.scene.handover else sc.numerics.B
    return dataclasses.replace(
        sc,
        scene=dataclasses.replace(sc.scene, dims=1, handover=False, title=sc.scene.title + " (free field)"),
        boundaries=dataclasses.replace(sc.boundaries, periodic_sides=False),
        numerics=dataclasses.replace(sc.numerics, B=B1),
        monitor=dataclasses.replace(sc.monitor, free_field=False, animation=False),
        output=dataclasses.replace(sc.output, sensor_y=None))


def impact_ratio(three_d: list[dict], free: list[dict]) -> list[dict]:
    """Maximum impact force per width with spreading over the free-field value, per barrier line."""
    out = []
    for a, b in zip(three_d, free):
        f3, ff = a["F_per_width_max"], b["F_per_width_max"]
        out.append({"distance": a["distance"], "F3d": f3, "Ffree": ff,
                    "ratio": f3 / ff if ff > 0 else float("nan")})
    return out
