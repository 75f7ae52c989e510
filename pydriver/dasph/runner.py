"""Runs a scene end to end: settle behind the gate, release, snapshots, summary, plots."""
from __future__ import annotations

import json
import math
import signal
import time
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from . import engine
from .analytic import DamBreak, analytic_reference, error_norm
from .config import InputError, Scene, bed_end, channel_mouth, peak_fields_wanted, pore_diffusivity, write_namelist
from .diagnostics import pore_pressure_summary, simulation_deposit
from .design import design_report, report_lines
from .monitor import Monitor
from .output import (RUN_FILES, atomic_write_bytes, atomic_write_text, build_info, check_writable, files_in,
                     holds_run, jsonable, record_run_files, snapshot_arrays, write_json, write_npz)
from .peak_fields import PeakFields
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


def dam_break_error(sim: Simulation, ref: DamBreak) -> float:
    return error_norm(lambda x: sim.depth_at(x), ref, sim.t)


class RunResult:
    """What a run leaves for the layers above (figures, exports): its folder, summary and
    recorded scene, the final simulation, the animation frames and the final deposit grid."""

    def __init__(self, out, summary, run: "_Run"):
        self.out, self.summary = out, summary
        self.sc, self.sim = run.sc, run.sim
        self.frames = run.monitor.frames
        self.deposit = run.deposit  # (S, Y, H, summary) of diagnostics.simulation_deposit, or None
        self.loads = run.monitor.loads  # monitor.BarrierLoads: the line-load records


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
        atomic_write_text(path, text)


def extent(sim) -> dict:
    """Front position past the channel mouth and lateral spread beyond the channel sides:
    of the particles (front_s, front_past_mouth, spread) and of the flow's outline, the
    contour of the kernel-interpolated depth at &observations outline_depth (outline_*),
    which the observations are compared with."""
    sc = sim.sc
    p, nf = sim.p, sim.p.n_fluid
    mouth = channel_mouth(sc.topography)
    x = p.x[:nf]
    y = p.y[:nf] if sim.dims == 2 else np.zeros(nf)
    out = {"t": sim.t, "front_s": float(x.max()), "smoothing_length": sim.kernel.hs}
    if mouth is not None:
        out["front_past_mouth"] = out["front_s"] - mouth
    if sim.dims == 2:  # without a mouth nothing spreads past it
        past = x > mouth if mouth is not None else np.zeros(nf, bool)
        half = 0.5 * sc.topography.channel_width
        out["spread"] = float(np.abs(y[past]).max() - half) if past.any() else 0.0
    depth = sc.observations.outline_depth
    if depth > 0:
        out.update(outline_extent(sim, x, y, depth, mouth))
    return out


def outline_extent(sim, x, y, depth: float, mouth) -> dict:
    """Front and lateral spread of the contour h = depth of the fluid's kernel-interpolated
    depth (so it moves with the flow, not with where the last particle sits): searched near
    the outermost particles whose own interpolated depth exceeds it, on a grid of 1/8 of the
    kernel's support, and solved exactly (Brent) along the grid rows that may hold the extreme."""
    sc = sim.sc
    kern = sim.point_kernel()
    support = kern.support * (float(kern.lengths.max()) / kern.hs if kern.lengths is not None else 1.0)
    wet = sim.depth_at(x, y) > depth
    out = {"outline_depth": depth, "outline_front_s": None}
    if mouth is not None:
        out["outline_front_past_mouth"] = None
    if sim.dims == 2:
        out["outline_spread"] = 0.0 if mouth is not None else None
    if not wet.any():
        return out
    front = _contour_edge(lambda a, b: sim.depth_at(a, b), x, y, wet, depth, support, flat=sim.dims == 1)
    out["outline_front_s"] = front
    if mouth is not None:
        out["outline_front_past_mouth"] = front - mouth
    if sim.dims == 2 and mouth is not None:
        past = wet & (x > mouth)
        if past.any():  # each side: the outline's largest distance from the axis past the mouth
            sides = [_contour_edge(lambda a, b, sgn=sgn: sim.depth_at(b, sgn * a), sgn * y, x, past, depth,
                                   support, b_min=mouth) for sgn in (1.0, -1.0) if (sgn * y[past]).max() > 0]
            out["outline_spread"] = max(sides) - 0.5 * sc.topography.channel_width if sides else 0.0
    return out


def _contour_edge(depth_at, a, b, wet, depth, support, flat=False, b_min=-np.inf) -> float:
    """Largest coordinate `a` at which depth_at(a, b) still exceeds depth, searched within one
    support of the wet particles with the largest a (b: the other coordinate; flat: b is 0)."""
    a_top = float(a[wet].max())
    near = wet & (a > a_top - support)
    step = support / 8  # the rows only bracket the crossing, which Brent then solves; between rows the
    # contour's tip is missed by at most its sagitta over half a row, (step / 2)^2 / (2 R) ~ support / 500
    ga = np.arange(a_top - support, a_top + support + step, step)
    if flat:
        gb = np.zeros(1)
    else:
        gb = np.arange(max(b[near].min() - support, b_min), b[near].max() + support + step, step)
    A, B = np.meshgrid(ga, gb)
    h = depth_at(A.ravel(), B.ravel()).reshape(A.shape) - depth
    rows = np.flatnonzero((h > 0).any(axis=1))
    if not len(rows):
        return a_top
    last = h.shape[1] - 1 - np.argmax((h[rows] > 0)[:, ::-1], axis=1)  # each row's last wet point
    if last.max() + 1 >= len(ga):  # still wet at the window's edge (cannot happen within one support)
        return float(ga[-1])
    # the crossing on each row, linearly interpolated, then solved exactly on the rows that may hold the largest
    lin = ga[last] + step * h[rows, last] / (h[rows, last] - h[rows, last + 1])
    edge = -np.inf
    for r, k in zip(rows[lin >= lin.max() - step], last[lin >= lin.max() - step]):
        along = lambda s, r=r: float(depth_at(np.array([s]), np.array([gb[r]]))[0]) - depth
        edge = max(edge, brentq(along, ga[k], ga[k + 1], xtol=1e-6 * step))
    return float(edge)


def observation_table(sc: Scene, extents: list[dict]) -> list[dict]:
    """The model's front and spread next to the observed ones, with the differences."""
    ob = sc.observations
    rows = []
    by_t = {round(e["t"], 6): e for e in extents}
    outline = "outline_" if ob.outline_depth > 0 else ""
    for kind, times, values, key in (("front past mouth", ob.front_t, ob.front, outline + "front_past_mouth"),
                                     ("lateral spread", ob.spread_t, ob.spread, outline + "spread")):
        for t, v in zip(times or [], values or []):
            e = by_t.get(round(t, 6))
            model = e.get(key) if e else None
            rows.append({"t": t, "quantity": kind, "observed": v, "model": model,
                         "difference": None if model is None else model - v})
    return rows


class StopRequest:
    """Asks a run to stop cleanly at the end of its current step (set by the signal
    handlers of `dasph run`, or by a test); `signum` says why."""

    def __init__(self):
        self.signum = None

    def __call__(self) -> bool:
        return self.signum is not None

    def request(self, signum=signal.SIGINT):
        self.signum = signum


CHECKPOINT = "checkpoint.npz"
# the 2-D kernel's length in slice spacings at the hand-over from which the slices sample it
# well enough: measured, the confined and quasi-2-D free fields of the USGS scene then agree
# within 3 % at every line, at 1.7 they part by up to 12 % (docs/validation.md)
SLICES_RESOLVED = 2.4
CHECKPOINT_FORMAT = 4  # 3: the hand-over's slices (Simulation.handover_slices); 4: the lengths' flags


def released_volume(sc, sim) -> float:
    """Fluid volume (m^3; m^2 for a quasi-2-D scene): the channel phase of a hand-over run
    holds volume per width, scaled here by the release width so that it compares with the
    quasi-3-D phase's."""
    v = sim.p.fluid_volume()
    if sim.dims == 1 and sc.scene.dims == 2:
        v *= sc.release.y_max - sc.release.y_min
    return v


class _Run:
    """The time loop of one scene as a sequence of actions between which the whole state
    is known (so a checkpoint taken there continues bit for bit): settle behind the gate,
    open it, step toward the next snapshot time, write the snapshot."""

    def __init__(self, sc: Scene, sim: Simulation, out: Path, log):
        self.sc, self.sim, self.out, self.log = sc, sim, out, log
        self.times = snapshot_times(sc)
        self.ref = analytic_reference(sc)
        self.sensors = Sensors(sc)
        self.monitor = Monitor(sc)
        self.peaks = PeakFields(sc) if peak_fields_wanted(sc) else None
        self.phase = "settle" if not sim.gate_open else "release"
        self.k = 0                       # next snapshot
        self.resting = False             # the last step found the flow at rest
        self.came_to_rest = False
        self.settle_duration = None
        self.settled_by = None           # 'rest' or 'settle_time'
        self.ke_peak = 0.0               # largest kinetic energy while settling
        self.errors, self.extents = [], []
        self.deposit = None              # (S, Y, H, summary) of the final deposit grid
        self.v0 = released_volume(sc, sim)
        self.since_checkpoint = 0.0
        self.wall_before = 0.0           # wall time of the sessions before a resume
        self.resolved = resolved_text(sc)  # what a checkpoint belongs to

    # -- the loop ------------------------------------------------------------------------------
    def tick(self, sim):
        if sim.gate_open:
            self.sensors.record(sim)
            self.monitor.step(sim)
            if self.peaks is not None:
                self.peaks.step(sim, self.monitor.speed)

    def _settled(self):
        """settle_time is over, or the mass has slumped and come back to rest (PHYSICS.md s. 6):
        its rms speed sqrt(2 KE / M) has exceeded settle_speed (it moved), its kinetic energy has
        since fallen below settle_energy of the peak and every particle is slower than
        settle_speed. A mass that has not yet started to move is not settled, at any resolution
        (a speed test alone passed in the first steps of a fine run, before the slump began)."""
        sim, b = self.sim, self.sc.boundaries
        if sim.t >= -1e-12:
            self.settled_by = "settle_time"
            return True
        if b.settle_speed <= 0:
            return False
        ke = sim.kinetic_energy()
        self.ke_peak = max(self.ke_peak, ke)
        mass = self.sc.material.rho * sim.p.fluid_volume()
        moved = 2.0 * self.ke_peak / mass > b.settle_speed ** 2
        if moved and ke <= b.settle_energy * self.ke_peak and sim.max_speed() < b.settle_speed:
            self.settled_by = "rest"
            return True
        return False

    def action(self, bar) -> bool:
        """Do the next piece of work; False when the run is complete."""
        sim = self.sim
        if self.phase == "settle":
            if not self._settled():
                self._step(-sim.t, bar)
                return True
            self.settle_duration = sim.t + self.sc.boundaries.settle_time
            sim.t = 0.0
            sim.open_gate()
            moving = sim.max_speed()
            self.log(f"dasph: gate opened after {self.settle_duration:.3g} s of settling"
                     + (" (the mass came to rest)" if self.settled_by == "rest" else
                        f" (settle_time is over; the fastest particle still moves at {moving:.3g} m/s)"))
            self.phase = "release"
        if self.phase == "release":  # the first records, at t = 0
            self.tick(sim)
            self.phase = "run"
            return True
        if self.phase == "done":
            return False
        t_snap = self.times[self.k]
        if sim.t < t_snap - 1e-12 and not self.resting:
            self._step(t_snap - sim.t, bar)
            rest = self.sc.scene.rest_speed
            self.resting = rest > 0 and self.monitor.at_rest(sim, rest)
            return True
        write_npz(self.out / "snapshots" / f"{self.k:04d}.npz", **snapshot_arrays(sim))
        self.extents.append(extent(sim))
        if self.ref is not None and sim.t > 0:
            self.errors.append({"t": sim.t, "E": dam_break_error(sim, self.ref)})
        self.k += 1
        if sim.t < t_snap - 1e-9:  # stopped at rest
            self.log(f"dasph: the flow came to rest at t = {sim.t:.3f} s")
            self.came_to_rest = True
            self.phase = "done"
        elif self.k == len(self.times):
            self.phase = "done"
        self.resting = False
        return self.phase != "done"

    def _step(self, dt_cap, bar):
        sim = self.sim
        dt = sim.step(dt_cap)
        dims = sim.dims
        sim.check_events()
        if sim.dims != dims:
            slices, dy, rel = sim.handover_slices
            coarse = "" if rel >= SLICES_RESOLVED else (
                f"; below {SLICES_RESOLVED:g} the slices are too few for the kernel: gradients along the flow too "
                "large, across too small while the particles sit on them (docs/validation.md, \"Why the two free "
                "fields part at 10 m\"); a smaller release spacing_y refines them")
            self.log(f"dasph: hand-over to quasi-3-D at t = {sim.t:.3f} s ({sim.p.n_fluid} particles on {slices} "
                     f"slices {dy:.4g} m apart; kernel length {rel:.2f} slice spacings{coarse})")
        self.tick(sim)
        self.since_checkpoint += dt
        bar.update(sim.t, sim.steps, sim.p.n_fluid)

    # -- checkpoints ---------------------------------------------------------------------------
    _RUN_FIELDS = ("phase", "k", "resting", "came_to_rest", "settle_duration", "settled_by", "ke_peak", "errors",
                   "extents", "v0", "since_checkpoint")
    _MONITOR_FIELDS = ("rows", "next_t", "next_frame", "peak_speed", "smoothing_warning")
    _MONITOR_ARRAYS = ("arrivals",)

    def write_checkpoint(self, wall):
        """checkpoint.npz: the simulation's state, this loop's position and every record
        kept so far (monitor, sensors, frames), plus the resolved input it belongs to."""
        state = self.sim.state()
        arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
        meta = {"format": CHECKPOINT_FORMAT, "resolved": self.resolved, "wall_time_s": wall,
                "sim": {k: v for k, v in state.items() if not isinstance(v, np.ndarray)},
                "run": {k: getattr(self, k) for k in self._RUN_FIELDS},
                "monitor": {k: getattr(self.monitor, k) for k in self._MONITOR_FIELDS},
                "sensors_next_t": self.sensors.next_t, "n_frames": len(self.monitor.frames)}
        arrays.update({f"monitor_{k}": getattr(self.monitor, k) for k in self._MONITOR_ARRAYS})
        arrays.update({f"loads_{k}": v for k, v in self.monitor.loads.state().items()})
        arrays["sensor_rows"] = np.array(self.sensors.rows, float).reshape(len(self.sensors.rows),
                                                                           1 + len(self.sensors.s))
        for j, name in enumerate(("s", "y", "h")):
            frames = self.monitor.frames
            arrays[f"frames_{name}"] = np.concatenate([f[j + 1] for f in frames]) if frames else np.zeros(0)
        if self.peaks is not None:
            arrays.update(self.peaks.state())
        arrays["frames_t"] = np.array([f[0] for f in self.monitor.frames], float)
        arrays["frames_n"] = np.array([len(f[1]) for f in self.monitor.frames], np.int64)
        write_npz(self.out / CHECKPOINT, meta=np.array(json.dumps(meta, default=jsonable)), **arrays)
        self.since_checkpoint = 0.0

    @classmethod
    def from_checkpoint(cls, sc: Scene, out: Path, log):
        path = out / CHECKPOINT
        try:
            with np.load(path) as z:
                data = {k: z[k] for k in z.files}
            meta = json.loads(str(data.pop("meta")))
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(path, None, None, f"cannot read the checkpoint ({exc})") from None
        if meta.get("format") != CHECKPOINT_FORMAT:
            raise InputError(path, None, None, f"checkpoint format {meta.get('format')} is not {CHECKPOINT_FORMAT}")
        if meta.get("resolved") != resolved_text(sc):
            raise InputError(path, None, None, "belongs to a different scene than resolved.nml in the same folder")
        try:
            state = dict(meta["sim"])
            state.update({k: v for k, v in data.items() if k.startswith(("p_", "kick_"))})
            sim = Simulation.from_state(sc, state)
            run = cls(sc, sim, out, log)
            for k, v in meta["run"].items():
                setattr(run, k, v)
            for k, v in meta["monitor"].items():
                setattr(run.monitor, k, v)
            for k in cls._MONITOR_ARRAYS:
                setattr(run.monitor, k, data[f"monitor_{k}"])
            if run.peaks is not None:
                run.peaks.restore(data)
            run.monitor.loads.restore({k[6:]: v for k, v in data.items() if k.startswith("loads_")})
            run.sensors.next_t = meta["sensors_next_t"]
            run.sensors.rows = [list(r) for r in data["sensor_rows"]]
            ends = np.cumsum(data["frames_n"])
            run.monitor.frames = [(t, *(data[f"frames_{n}"][e - m:e] for n in ("s", "y", "h")))
                                  for t, m, e in zip(data["frames_t"].tolist(), data["frames_n"], ends)]
            run.wall_before = meta["wall_time_s"]
        except KeyError as exc:  # a checkpoint of this format always has them: the file is damaged
            raise InputError(path, None, None, f"the checkpoint lacks {exc}") from None
        return run


def recorded_scene(sc: Scene, out: Path | None = None) -> Scene:
    """The scene as its output folder records it: a release file is named by the copy
    that run_scene puts into the folder (copied when out is given), so that the folder
    alone repeats or resumes the run."""
    import dataclasses
    r = sc.release
    if r.kind != "file":
        return sc
    name = Path(r.file).name
    if out is not None:
        src = (Path(sc.path).parent / r.file).resolve()
        dst = (Path(out) / name).resolve()
        if src != dst:
            atomic_write_bytes(dst, src.read_bytes())
        return dataclasses.replace(sc, release=dataclasses.replace(r, file=name), path=Path(out) / "resolved.nml")
    return dataclasses.replace(sc, release=dataclasses.replace(r, file=name))


def resolved_text(sc: Scene) -> str:
    """resolved.nml of a run of this scene, exactly as run_scene writes it."""
    from .config import namelist_text
    return namelist_text(recorded_scene(sc))


def prepare_run_folder(out: Path, overwrite: bool = False) -> set[str]:
    """Make the folder a new run writes into; returns the files already in it (none of
    them the run's).  A folder that holds another run is refused, or with overwrite
    emptied of the files that run wrote (its RUN_FILES list), never of any other file."""
    out = Path(out)
    check_writable(out)
    sign = holds_run(out)
    if sign and not overwrite:
        raise InputError(out, None, None, f"holds another run ({sign}); give --overwrite to replace it (only the "
                         "files that run wrote are deleted) or choose another folder with --out")
    if sign:
        try:
            old = json.loads((out / RUN_FILES).read_text())
        except (OSError, ValueError):
            raise InputError(out, None, None, f"holds a run ({sign}) without a readable {RUN_FILES} list of the files "
                             "it wrote (an older dasph, or a run killed before it started); --overwrite deletes "
                             "only listed files: empty the folder yourself or choose another") from None
        written = old.get("written")
        if written is None:  # the run was killed: it wrote everything but what was there before
            written = sorted(files_in(out) - set(old.get("before", [])) - {RUN_FILES})
        for name in [*written, RUN_FILES]:
            f = out / name
            f.unlink(missing_ok=True)
            for parent in f.parents:
                if parent == out or not parent.is_dir() or any(parent.iterdir()):
                    break
                parent.rmdir()
    before = files_in(out)
    write_json(out / RUN_FILES, {**build_info(), "before": sorted(before), "written": None})
    return before


def run_scene(sc: Scene, out: Path, progress: bool = True, log=print, resume: bool = False, stop=None,
              resume_dir: Path | None = None, overwrite: bool = False, verbose: bool = True) -> RunResult:
    """Run a validated scene and write its records (snapshots, records, summary) into the
    folder out; the figures are drawn above, from the result (dasph.plots.run_figures).

    A folder that holds another run is refused unless overwrite, which deletes the files
    that run wrote (listed in its run_files.json) and no other.  verbose: also log the
    header (particles, terms), the phases and the files written, not only the outcome.
    resume: continue from out/checkpoint.npz (written every &output checkpoint_every
    simulated seconds and when a run is stopped).  stop: a callable polled between steps
    (e.g. a StopRequest); when it returns true the run writes a checkpoint and returns
    with status 'interrupted'.  resume_dir: the folder the resume message names (default
    out; the free-field companion names its parent's)."""
    out = Path(out)
    resume_dir = out if resume_dir is None else resume_dir
    stop = stop or (lambda: False)
    wall0 = time.perf_counter()
    if resume:
        run = _Run.from_checkpoint(sc, out, log)
        sim = run.sim
        log(f"dasph: resuming {sc.scene.title} at t = {sim.t:.6g} s (step {sim.steps}) from {out / CHECKPOINT}")
    else:
        sim = Simulation(sc)  # geometry errors stop the run before anything is written
        try:
            prepare_run_folder(out, overwrite)
        except OSError as exc:
            raise InputError(sc.path, "output", "dir",
                             f"cannot write the output folder '{out}' ({exc.strerror or exc})") from None
        sc = recorded_scene(sc, out)
        write_namelist(sc, out / "resolved.nml")
        run = _Run(sc, sim, out, log)
    try:
        return _run_and_record(sc, sim, run, out, progress, log, resume, stop, resume_dir, wall0, verbose)
    finally:
        record_run_files(out)


def _run_and_record(sc, sim, run, out, progress, log, resume, stop, resume_dir, wall0, verbose) -> RunResult:
    (out / "snapshots").mkdir(exist_ok=True)
    remove_temporaries(out)
    engine.set_threads(sc.numerics.threads)
    info = log if verbose else (lambda message: None)
    if not resume:
        info(f"dasph: {sc.scene.title}: {sim.p.n_fluid} particles ({sim.p.n_ghost} ghosts), "
             f"l0 = {sim.kernel.hs:.4g} m, dims = {sim.dims}")
    info(f"dasph: active terms: {', '.join(sim.active)}")
    every = sc.output.checkpoint_every
    bar = Progress(sim.t, sc.scene.t_end, enabled=progress)
    plain_log = log

    def log(message):  # messages during the run start on a line of their own, below the bar
        if not isinstance(plain_log, FileLog):  # (a companion's go to its file: the bar stays)
            bar.break_line()
        plain_log(message)
    run.log = log

    def wall():
        return run.wall_before + time.perf_counter() - wall0

    status, failure = "finished", None
    try:
        while run.action(bar):
            if stop():
                status = "interrupted"
                run.write_checkpoint(wall())
                break
            if every > 0 and run.since_checkpoint >= every:
                run.write_checkpoint(wall())
    except StepFailure as exc:
        status, failure = "failed", str(exc)
        write_npz(out / "failure.npz", t=np.float64(exc.t),
                  **{k: np.asarray(v) for k, v in exc.bad.items()})
        log(f"dasph: {exc}; offending particles written to {out / 'failure.npz'}")
    bar.close(sim.t, sim.steps, sim.p.n_fluid)
    summary = _summarise(run, status, failure, wall(), resume_dir)
    if status == "interrupted":
        log(f"dasph: interrupted at t = {sim.t:.6g} s (step {sim.steps}); checkpoint written to "
            f"{out / CHECKPOINT}; completed snapshots are valid. Resume with: dasph run --resume {resume_dir}")
        return RunResult(out, summary, run)

    companions = free_field_scenes(sc) if status == "finished" else {}
    free = {}
    for folder, fsc in companions.items():
        fout = out / folder
        # the companion's messages (its per-line loads among them) go to its own log; this
        # run's log gets one line per companion, and the load table below compares them
        res = run_scene(fsc, fout, progress=progress, log=FileLog(fout / RUN_LOG),
                        resume=(fout / CHECKPOINT).is_file() and resume, stop=stop, resume_dir=resume_dir,
                        verbose=True)
        log(companion_line(folder, fout, res.summary))
        if res.summary["status"] == "interrupted":
            run.write_checkpoint(wall())  # the main run is complete; a resume goes on with the free fields
            summary.update(status="interrupted", resume=f"dasph run --resume {resume_dir}")
            write_json(out / "summary.json", summary)
            return RunResult(out, summary, run)
        free[folder] = res.summary.get("impact_force", [])
    if free:
        ref = free.get("free_field", free.get("free_field_2d"))
        ratio = impact_ratio(summary["impact_force"], ref, free.get("free_field_2d") if "free_field" in free else None)
        summary["impact_force_ratio"] = ratio
        summary["free_field_reference"] = "confined quasi-3-D" if "free_field" in free else "quasi-2-D"
        if "free_field" in free and "free_field_2d" in free:
            summary["free_field_consistency"] = free_field_consistency(free["free_field"], free["free_field_2d"])
        atomic_write_text(out / "impact_force_ratio.csv", ratio_csv_text(ratio))
        write_json(out / "summary.json", summary)
        log(f"dasph: design line loads (max of the {sc.monitor.load_window:g} s running mean of the channel-width "
            f"mean), free field {summary['free_field_reference']}:")
        for r in ratio:
            # kN/m, as the figures and the design report
            extra = ("" if "ratio_2d" not in r else
                     f"; quasi-2-D {r['Ffree_2d'] / 1000:8.4g} kN/m, ratio {_ratio_text(r['ratio_2d'])}")
            log(f"dasph:   barrier {r['distance']:5.1f} m past the mouth: 3-D {r['F3d'] / 1000:8.4g} kN/m, "
                f"free field {r['Ffree'] / 1000:8.4g} kN/m, ratio {_ratio_text(r['ratio'])}{extra}")
    if status == "finished":
        for f in (out / CHECKPOINT, *(out / folder / CHECKPOINT for folder in companions)):
            f.unlink(missing_ok=True)  # the run is complete: nothing to resume
    return RunResult(out, summary, run)


RUN_LOG = "run.log"  # a free-field companion's log, in its folder
COMPANION_NAMES = {"free_field": "confined quasi-3-D free field", "free_field_2d": "quasi-2-D free field"}


class FileLog:
    """A log that appends each message as a line of a file (opened for each message, so a
    resumed run goes on with the same file and a killed one leaves every line written)."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def __call__(self, message: str) -> None:
        with open(self.path, "a") as fh:
            fh.write(message + "\n")


def companion_line(folder: str, fout: Path, summary: dict) -> str:
    """The one line a free-field companion leaves in its main run's log."""
    what = [f"{summary['status']} in {summary['wall_time_s']:.1f} s, {summary['steps']} steps, "
            f"{summary['particles']} particles"]
    if summary.get("came_to_rest"):
        what.append(f"at rest at t = {summary['t_final']:.1f} s")
    if summary.get("warnings"):
        what.append(f"{len(summary['warnings'])} warning(s)")
    if summary.get("failure"):
        what.append(summary["failure"])
    resume = (f"; stopped at t = {summary['t_final']:.6g} s. Resume with: {summary['resume']}"
              if summary.get("resume") else "")
    return (f"dasph: {COMPANION_NAMES.get(folder, folder)} ({fout}): {', '.join(what)}; "
            f"its log: {fout / RUN_LOG}{resume}")


def _ratio_text(q) -> str:
    """A load ratio for the log, or why there is none (neither run loads the line)."""
    return "- (no load in either run)" if q is None or not math.isfinite(q) else f"{q:.3f}"


def remove_temporaries(out: Path) -> None:
    """Delete the temporary files (.NAME.XXXX.tmp, and the animation's .animation.tmp.gif)
    of writes a killed run never finished; nothing reads them, and the files under final
    names are complete."""
    for folder in (out, out / "snapshots"):
        for pattern in (".*.tmp", ".*.tmp.gif"):
            for f in folder.glob(pattern):
                f.unlink(missing_ok=True)


def _length_flags(summary: dict, sim, log) -> None:
    """The per-particle lengths that met the cap or did not converge (adaptive_smoothing's
    length_status -1, -2): the most fluid particles of one evaluation over the run, and a
    warning for either (the depth of such a particle is not the consistent one)."""
    capped, unconverged = sim.lengths_capped_max, sim.lengths_unconverged_max
    summary["smoothing_lengths_capped_max"] = capped
    summary["smoothing_lengths_unconverged_max"] = unconverged
    if capped:
        note = (f"up to {capped} particles' smoothing lengths met the cap of {sim.L_CAP:g} times the reference "
                f"length (particles so isolated that their depth sum would need a longer one: their depth is "
                f"below the consistent one, docs/physics.md)")
        summary.setdefault("warnings", []).append(note)
        log(f"dasph: warning: {note}")
    if unconverged:
        note = (f"up to {unconverged} particles' smoothing lengths did not converge within "
                f"{engine.LENGTH_ITERATIONS} Newton iterations (each keeps its last iterate, consistent with "
                f"its depth only approximately; docs/physics.md)")
        summary.setdefault("warnings", []).append(note)
        log(f"dasph: warning: {note}")


def _summarise(run: _Run, status, failure, wall, resume_dir) -> dict:
    """summary.json (and the records so far: sensors.csv, monitor.csv); returns the summary."""
    sc, sim, out, log = run.sc, run.sim, run.out, run.log
    sensors, monitor, errors, extents = run.sensors, run.monitor, run.errors, run.extents
    if sensors:
        sensors.write(out / "sensors.csv")
    if monitor.rows:
        atomic_write_text(out / "monitor.csv", monitor.csv_text())
    if len(monitor.lines):  # before the design report, which reads it
        atomic_write_text(out / "impact_force.csv", monitor.impact_csv_text())
    v0, v1 = run.v0, released_volume(sc, sim)
    summary = {
        "title": sc.scene.title, **build_info(), "status": status, "failure": failure,
        "dims": sc.scene.dims, "active_terms": sim.active,
        "particles": sim.p.n_fluid, "ghosts": sim.p.n_ghost, "steps": sim.steps,
        "rejected_steps": sim.rejected, "wall_time_s": wall, "t_final": sim.t,
        "initial_volume": v0, "final_volume": v1, "volume_relative_change": (v1 - v0) / v0,
        "smoothing_length_initial": sim.l0, "smoothing_length_final": sim.kernel.hs,
        "snapshot_times": [e["t"] for e in extents], "extent": extents,  # as written (a run at rest stops early)
    }
    if status == "interrupted":
        summary["resume"] = f"dasph run --resume {resume_dir}"
    if run.settle_duration is not None:
        summary["settle_duration_s"] = run.settle_duration
        summary["settled_by"] = run.settled_by
    if sim.handover_time is not None:
        summary["handover_time_s"] = sim.handover_time
        summary["handover_slices"], summary["handover_slice_spacing_m"], summary["handover_length_over_slice"] = \
            sim.handover_slices
    edge = next((t for t in sim.terms if t.name == "basin_edge"), None)
    if edge is not None:  # the mouth line beside the channel, where the basin's bed begins
        summary["particles_held_on_mouth_line"] = len(edge.held_particles)
        summary["mouth_line_hold_events"] = edge.held
    if run.ref is not None:
        summary["analytic"] = sc.scene.analytic
        summary["error_E"] = errors
    summary["came_to_rest"] = bool(run.came_to_rest and status == "finished")
    summary.update(monitor.froude_summary())
    summary.update(monitor.basin_summary())
    surge = monitor.energy_regrowth()
    if surge is not None:
        summary["energy_regrowth"] = surge
        note = (f"the kinetic energy grew {surge['growth']:.0f}-fold after the flow had nearly stopped (from "
                f"{surge['kinetic_low']:.3g} J at t = {surge['t_low']:.3g} s to {surge['kinetic_high']:.3g} J at "
                f"{surge['t_high']:.3g} s, fastest particle {surge['max_speed']:.3g} m/s): a numerical surge, so loads "
                f"and positions after {surge['t_low']:.3g} s may not be physical (docs/validation.md, \"Late surges\")")
        summary.setdefault("warnings", []).append(note)
        log(f"dasph: warning: {note}")
    if monitor.smoothing_warning:
        summary.setdefault("warnings", []).append(monitor.smoothing_warning)
        log(f"dasph: warning: {monitor.smoothing_warning}")
    if sc.numerics.smoothing == "particle":
        _length_flags(summary, sim, log)
    if summary.get("reached_basin_edge"):
        log(f"dasph: warning: the flow reached the edge of the basin (|y| = {summary['max_abs_y_m']:.3g} m >= "
            f"basin_width/2 = {0.5 * sc.topography.basin_width:g} m); widen &topography basin_width")
    gauges = [{"s": float(g), "t_arrival": None if np.isnan(a) else float(a)}
              for g, a in zip(monitor.gauges, monitor.arrivals)]
    if gauges:
        summary["front_arrival"] = gauges
        if channel_mouth(sc.topography) is not None:
            summary["mouth_arrival_s"] = gauges[-1]["t_arrival"]
    if len(monitor.lines):
        summary["impact_force"] = monitor.impact_table()
        summary["alpha"] = monitor.alpha
    angles = [r["spreading_angle"] for r in monitor.rows if "spreading_angle" in r]
    if angles:
        summary["spreading_angle_max_deg"] = max(angles)
    if channel_mouth(sc.topography) is not None:
        summary["runout_s"] = extents[-1]["front_s"] if extents else None
    if sim.p.r_u is not None:
        p, nf, m = sim.p, sim.p.n_fluid, sc.material
        mouth = channel_mouth(sc.topography)
        summary["pore_pressure"] = {
            "diffusivity_m2_s": pore_diffusivity(m), "r_u_initial": m.r_u, "r_u_hydrostatic": m.rho_fluid / m.rho,
            "t": sim.t, **pore_pressure_summary(p.x[:nf], p.y[:nf], p.vol[:nf], p.r_u[:nf],
                                                math.inf if mouth is None else mouth, 0.5 * sc.topography.channel_width)}
    grid = run.deposit = simulation_deposit(sim)  # the deposit map draws this grid too
    if grid is not None:
        dep = summary["deposit"] = grid[3]
        dep["at_rest"] = summary["came_to_rest"]
        dep["volume_of_release"] = dep["volume"] / v0
        if not dep["at_rest"] and status == "finished":
            why = (f"before every particle was slower than &scene rest_speed = {sc.scene.rest_speed:g} m/s"
                   if sc.scene.rest_speed > 0 else "(&scene rest_speed = 0: the run does not look for rest)")
            note = (f"the run ended at t = {sim.t:.3g} s {why}; the fastest particle moves at "
                    f"{sim.max_speed():.3g} m/s, so the deposit grid shows a flow, not its deposit")
            summary.setdefault("warnings", []).append(note)
            log(f"dasph: warning: {note}")
    if run.peaks is not None and status != "interrupted":
        run.peaks.write(out)
        summary["peak_fields"] = run.peaks.summary(sc.output.peak_load_levels)
    design = design_report(sim, out, summary["came_to_rest"]) if len(monitor.lines) else None
    if design and status != "interrupted":
        summary["barrier_design"] = design
    table = observation_table(sc, extents)
    if table:
        summary["observations"] = table
        summary["observations_source"] = sc.observations.source
    write_json(out / "summary.json", summary)
    which = "one per particle" if sc.numerics.smoothing == "particle" else "global"
    log(f"dasph: {status} in {wall:.2f} s, {sim.steps} steps, smoothing length {which}; "
        f"volume change {(v1 - v0) / v0:.2e}")
    for line in report_lines(summary.get("barrier_design", [])):
        log(f"dasph:   {line}")
    if "peak_fields" in summary:
        for row in summary["peak_fields"].get("line_load_below", []):
            d = row["distance_past_mouth_m"]
            where = "nowhere in the basin" if d is None else f"from {d:.1f} m past the mouth on"
            log(f"dasph:   peak line load below {row['level_N_per_m'] / 1000:g} kN/m {where}")
    for e in errors:
        log(f"dasph:   E({e['t']:.3g} s) = {e['E']:.4f}")
    if table:
        log("dasph:   t (s)  quantity            observed (m)  model (m)  difference (m)")
        for r in table:
            m = "-" if r["model"] is None else f"{r['model']:.3f}"
            d = "-" if r["difference"] is None else f"{r['difference']:+.3f}"
            log(f"dasph:   {r['t']:5.2f}  {r['quantity']:18s}  {r['observed']:12.3f}  {m:>9s}  {d:>14s}")
    return summary


def free_field_scenes(sc: Scene) -> dict[str, Scene]:
    """The free-field companions of a scene with &monitor free_field, by output folder:
    free_field/ the same quasi-3-D particles and numerics with the periodic sides continued
    past the mouth to the end of the bed (the channel never ends: the ratio to it measures
    spreading and nothing else), free_field_2d/ the quasi-2-D run channelised all the way."""
    import dataclasses
    mo = sc.monitor
    if not mo.free_field:
        return {}
    quiet = dataclasses.replace(mo, free_field=False, animation=False)
    out = {}
    if mo.free_field_form in ("confined", "both"):
        out["free_field"] = dataclasses.replace(
            sc, scene=dataclasses.replace(sc.scene, title=sc.scene.title + " (free field)"),
            boundaries=dataclasses.replace(sc.boundaries, periodic_sides=True, periodic_until=bed_end(sc.topography)),
            monitor=quiet, output=dataclasses.replace(sc.output, peak_fields=False))  # the maps are the main run's
    if mo.free_field_form in ("quasi2d", "both"):
        B1 = sc.numerics.B_channel if sc.scene.handover else sc.numerics.B
        out["free_field_2d"] = dataclasses.replace(
            sc,
            scene=dataclasses.replace(sc.scene, dims=1, handover=False, title=sc.scene.title + " (free field, quasi-2-D)"),
            boundaries=dataclasses.replace(sc.boundaries, periodic_sides=False, periodic_until=None),
            numerics=dataclasses.replace(sc.numerics, B=B1),
            monitor=quiet, output=dataclasses.replace(sc.output, sensor_y=None))
    return out


def impact_ratio(three_d: list[dict], free: list[dict], free_2d: list[dict] | None = None) -> list[dict]:
    """Design line load with spreading over the free field's, per barrier line (and over
    the quasi-2-D free field's, where that ran as a cross-check)."""
    out = []
    for k, a in enumerate(three_d):
        f3, ff = a["F_per_width_max"], free[k]["F_per_width_max"]
        row = {"distance": a["distance"], "F3d": f3, "Ffree": ff, "ratio": f3 / ff if ff > 0 else float("nan"),
               "q3d_peak": a["q_peak_max"], "qfree_peak": free[k]["q_peak_max"]}
        if free_2d is not None:
            f2 = free_2d[k]["F_per_width_max"]
            row.update(Ffree_2d=f2, ratio_2d=f3 / f2 if f2 > 0 else float("nan"))
        out.append(row)
    return out


def free_field_consistency(confined: list[dict], quasi2d: list[dict]) -> list[dict]:
    """Confined quasi-3-D against quasi-2-D free field, per line: both design loads, the
    relative difference (confined - quasi-2-D) / quasi-2-D, and whether the line carries
    more than 10 % of the larger free field's peak (where the two must agree)."""
    peak = max([r["F_per_width_max"] for r in confined + quasi2d] + [0.0])
    out = []
    for a, b in zip(confined, quasi2d):
        fa, fb = a["F_per_width_max"], b["F_per_width_max"]
        out.append({"distance": a["distance"], "F_confined": fa, "F_quasi2d": fb,
                    "relative_difference": (fa - fb) / fb if fb > 0 else float("nan"),
                    "loaded": bool(max(fa, fb) > 0.1 * peak)})
    return out


def ratio_csv_text(ratio: list[dict]) -> str:
    """impact_force_ratio.csv: per barrier line the design loads and their ratio."""
    has2d = bool(ratio) and "ratio_2d" in ratio[0]
    head = "distance_m,F_per_width_3d_N_per_m,F_per_width_free_field_N_per_m,ratio,q_peak_3d_N_per_m," \
           "q_peak_free_field_N_per_m" + (",F_per_width_free_field_2d_N_per_m,ratio_2d" if has2d else "")
    rows = [head]
    for r in ratio:
        line = f"{r['distance']:g},{r['F3d']:.6g},{r['Ffree']:.6g},{r['ratio']:.6g},{r['q3d_peak']:.6g}," \
               f"{r['qfree_peak']:.6g}"
        if has2d:
            line += f",{r['Ffree_2d']:.6g},{r['ratio_2d']:.6g}"
        rows.append(line)
    return "\n".join(rows) + "\n"
