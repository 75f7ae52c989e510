"""What a run records while it goes: front history, Froude number in the monitoring
region, spreading angle, lateral forces and k_y, line loads at barrier lines
(BarrierLoads), and animation frames.  The formulas are in
:mod:`dasph.diagnostics`; this module only decides when and on which particles."""
from __future__ import annotations

import math

import numpy as np

from . import diagnostics as dg
from .config import channel_mouth
from .geometry import smoothing_warning
from .peak_fields import impact_coefficient
from .terms import EarthPressure, periodic_end

SAMPLES_PER_WIDTH = 20  # line-load sample points across the channel width (0.1 m on the 2 m USGS flume)


class BarrierLoads:
    """Line loads on the barrier lines, integrated over every step and recorded as means
    over each monitor interval (PHYSICS.md s. 9): per line, the local load q(y) at points
    across the slope, and the depth and depth-weighted speed toward the barrier averaged
    over the channel width.  The points are the midpoints of SAMPLES_PER_WIDTH cells across
    the channel, continued at the same spacing across the basin where the flow is free to
    spread (a quasi-2-D run or lines inside a confined channel: the channel width only)."""

    def __init__(self, sc, line_s):
        t = sc.topography
        self.line_s = np.asarray(line_s, float)
        self.rho = sc.material.rho
        self.alpha = impact_coefficient(sc)
        w = t.channel_width
        self.dy = w / SAMPLES_PER_WIDTH
        self.s_periodic = periodic_end(sc) if sc.boundaries.periodic_sides else -math.inf
        self.period = w if sc.boundaries.periodic_sides else 0.0
        confined = sc.scene.dims == 1 or (len(self.line_s) and self.s_periodic > self.line_s.max())
        extra = 0 if confined else int(math.ceil(0.5 * (max(t.basin_width, w) - w) / self.dy - 1e-9))
        self.ny = SAMPLES_PER_WIDTH + 2 * extra
        self.y = -0.5 * w + (np.arange(self.ny) - extra + 0.5) * self.dy
        self.channel = slice(extra, extra + SAMPLES_PER_WIDTH)  # the points across the channel width
        nl = len(self.line_s)
        self.acc_q, self.acc_h, self.acc_hu = np.zeros((nl, self.ny)), np.zeros(nl), np.zeros(nl)
        self.acc_t = 0.0
        self.t_last = None
        self.rec_t, self.rec_q, self.rec_h, self.rec_hu = [], [], [], []

    def step(self, sim):
        """Add this step's fields (held over the step just made) to the interval's integral."""
        if self.t_last is None or not len(self.line_s):
            self.t_last = sim.t
            return
        dt = sim.t - self.t_last
        self.t_last = sim.t
        p, nf = sim.p, sim.p.n_fluid
        if sim.dims == 1:
            h, un, q = dg.line_loads(p.x[:nf], p.y[:nf], p.u[:nf], p.vol[:nf], sim.kernel, self.line_s, 0.0,
                                     self.dy, 1, self.rho, self.alpha)
            h, un, q = (np.repeat(a, self.ny, axis=1) for a in (h, un, q))
        else:
            h, un, q = dg.line_loads(p.x[:nf], p.y[:nf], p.u[:nf], p.vol[:nf], sim.kernel, self.line_s,
                                     self.y[0], self.dy, self.ny, self.rho, self.alpha, self.period,
                                     self.s_periodic)
        c = self.channel
        self.acc_q += dt * q
        self.acc_h += dt * h[:, c].mean(axis=1)
        self.acc_hu += dt * (h[:, c] * un[:, c]).mean(axis=1)
        self.acc_t += dt

    def flush(self, t):
        """Close the interval ending at t: record its means."""
        if not len(self.line_s) or self.acc_t <= 0:
            return
        inv = 1.0 / self.acc_t
        self.rec_t.append(t)
        self.rec_q.append(self.acc_q * inv)
        self.rec_h.append(self.acc_h * inv)
        self.rec_hu.append(self.acc_hu * inv)
        self.acc_q, self.acc_h, self.acc_hu = np.zeros_like(self.acc_q), np.zeros_like(self.acc_h), \
            np.zeros_like(self.acc_hu)
        self.acc_t = 0.0

    # -- checkpoints -------------------------------------------------------------------------
    def state(self) -> dict:
        nl, nr = len(self.line_s), len(self.rec_t)
        return {"acc_q": self.acc_q, "acc_h": self.acc_h, "acc_hu": self.acc_hu,
                "acc_t": np.array([self.acc_t, math.nan if self.t_last is None else self.t_last]),
                "rec_t": np.array(self.rec_t, float), "rec_q": np.array(self.rec_q, float).reshape(nr, nl, self.ny),
                "rec_h": np.array(self.rec_h, float).reshape(nr, nl), "rec_hu": np.array(self.rec_hu, float).reshape(nr, nl)}

    def restore(self, z: dict):
        self.acc_q, self.acc_h, self.acc_hu = z["acc_q"], z["acc_h"], z["acc_hu"]
        self.acc_t = float(z["acc_t"][0])
        self.t_last = None if math.isnan(z["acc_t"][1]) else float(z["acc_t"][1])
        self.rec_t = [float(x) for x in z["rec_t"]]
        self.rec_q, self.rec_h, self.rec_hu = list(z["rec_q"]), list(z["rec_h"]), list(z["rec_hu"])

    # -- results -----------------------------------------------------------------------------
    def series(self) -> dict:
        """Per-line time series (arrays over the records, lines along axis 1): the line load
        averaged over the channel width (q_mean) and its running mean over load_window,
        the peak over y (q_peak, where: y_peak), the width-mean depth and depth-weighted
        speed toward the barrier (mean h U_n / mean h)."""
        nl = len(self.line_s)
        rec_t, rec_q, rec_h, rec_hu = self.rec_t, self.rec_q, self.rec_h, self.rec_hu
        if self.acc_t > 0:  # the interval not yet closed (the run ended inside it)
            inv = 1.0 / self.acc_t
            rec_t, rec_q = rec_t + [self.t_last], rec_q + [self.acc_q * inv]
            rec_h, rec_hu = rec_h + [self.acc_h * inv], rec_hu + [self.acc_hu * inv]
        t = np.array(rec_t, float)
        q = np.array(rec_q, float).reshape(len(t), nl, self.ny)
        h = np.array(rec_h, float).reshape(len(t), nl)
        hu = np.array(rec_hu, float).reshape(len(t), nl)
        q_mean = q[:, :, self.channel].mean(axis=2)
        jpk = np.argmax(q, axis=2) if len(t) else np.zeros((0, nl), int)
        with np.errstate(invalid="ignore", divide="ignore"):
            un = np.where(h > 0, hu / np.where(h > 0, h, 1.0), 0.0)
        return {"t": t, "q_mean": q_mean, "q_peak": q.max(axis=2) if len(t) else q_mean.copy(),
                "y_peak": self.y[jpk], "h_mean": h, "Un_mean": un, "q": q}

    def design(self, window) -> list[dict]:
        """Per line: the design load (max over time of the running mean over window of the
        channel-width mean), its time, the same for the local load at the worst y, and the
        largest single interval mean (for comparison)."""
        ser = self.series()
        t = ser["t"]
        rm_mean = dg.running_mean(t, ser["q_mean"], window)
        rm_local = dg.running_mean(t, ser["q"], window)  # (records, lines, points)
        out = []
        for k in range(len(self.line_s)):
            row = {"F_per_width_max": 0.0, "t_of_max": math.nan, "q_peak_max": 0.0, "y_of_peak": math.nan,
                   "t_of_peak": math.nan, "F_interval_max": float(ser["q_mean"][:, k].max()) if len(t) else 0.0}
            if len(t) and rm_mean[:, k].max() > 0:
                i = int(np.argmax(rm_mean[:, k]))
                i2, j2 = np.unravel_index(int(np.argmax(rm_local[:, k, :])), rm_local[:, k, :].shape)
                row.update(F_per_width_max=float(rm_mean[i, k]), t_of_max=float(t[i]),
                           q_peak_max=float(rm_local[i2, k, j2]), y_of_peak=float(self.y[j2]),
                           t_of_peak=float(t[i2]))
            out.append(row)
        return out


class Monitor:
    def __init__(self, sc):
        self.sc = sc
        mo, t = sc.monitor, sc.topography
        self.every = mo.every
        self.mouth = channel_mouth(t)  # None: no mouth
        self.half = 0.5 * t.channel_width
        self.basin_width = t.basin_width
        has_mouth = self.mouth is not None
        self.fr_lo = mo.froude_s_min if mo.froude_s_min is not None else (self.mouth - 5.0 if has_mouth else None)
        self.fr_hi = mo.froude_s_max if mo.froude_s_max is not None else (self.mouth if has_mouth else None)
        self.lines = np.asarray(mo.barrier_lines or [], float)
        self.line_s = self.mouth + self.lines if has_mouth else self.lines  # barrier lines along s (need a mouth)
        self.loads = BarrierLoads(sc, self.line_s)
        self.alpha = self.loads.alpha
        self.load_window = mo.load_window
        self.gauges = np.asarray(sc.observations.arrival_s or [], float)
        if has_mouth:
            self.gauges = np.append(self.gauges, self.mouth)
        self.arrivals = np.full(len(self.gauges), math.nan)
        self.rows = []
        self.frames = []
        self.frame_every = mo.frame_every if mo.animation else None
        self.next_t = 0.0
        self.next_frame = 0.0
        self.peak_speed = 0.0
        self.speed = 0.0
        self.smoothing_warning = None   # the first time the smoothing length grew too large for the flow
        # volumes of a quasi-2-D phase are per width: the release's width makes them volumes
        self.width_of_1d = (sc.release.y_max - sc.release.y_min) if sc.scene.dims == 2 else 1.0

    # every step: cheap things whose maximum or first time matters
    def step(self, sim):
        p, nf = sim.p, sim.p.n_fluid
        s = p.x[:nf]
        front = float(s.max())
        new = np.isnan(self.arrivals) & (front >= self.gauges)
        self.arrivals[new] = sim.t
        self.loads.step(sim)
        self.speed = sim.max_speed()  # the largest speed after this step (at_rest reads it too)
        self.peak_speed = max(self.peak_speed, self.speed)
        if sim.t >= self.next_t - 1e-12:
            self.loads.flush(sim.t)
            self.record(sim)
            self.next_t += self.every * max(1, int((sim.t - self.next_t) / self.every) + 1)
        if self.frame_every and sim.t >= self.next_frame - 1e-12:
            self.frames.append((sim.t, s.copy(), p.y[:nf].copy(), p.h[:nf].copy()))
            self.next_frame += self.frame_every

    def record(self, sim):
        p, nf = sim.p, sim.p.n_fluid
        s, y = p.x[:nf], p.y[:nf]
        speed = np.hypot(p.u[:nf], p.v[:nf])
        row = {"t": sim.t, "dims": sim.dims, "front": float(s.max()),
               "kinetic_energy": sim.kinetic_energy(), "max_speed": float(speed.max())}
        if self.fr_lo is not None:
            inside = (s >= self.fr_lo) & (s <= self.fr_hi)
            row["Fr"] = dg.froude(speed[inside], p.h[:nf][inside], sim.cos_t[inside], sim.g)
            row["n_in_region"] = int(inside.sum())
        row["smoothing_length"] = sim.kernel.hs
        if self.smoothing_warning is None:
            in_channel = (sim.dims == 2 and self.sc.boundaries.periodic_sides
                          and (self.mouth is None or row["front"] <= self.mouth))
            why = smoothing_warning(sim.kernel.hs, row["front"] - float(s.min()),
                                    2 * self.half if in_channel else None)
            if why:
                self.smoothing_warning = f"at t = {sim.t:.3g} s {why}"
        if p.r_u is not None:  # evolving pore pressure: its volume-weighted mean and range
            r, V = p.r_u[:nf], p.vol[:nf]
            row.update(r_u_mean=float(np.sum(V * r) / V.sum()), r_u_min=float(r.min()), r_u_max=float(r.max()))
        if len(self.lines):
            vol = p.vol[:nf] * (self.width_of_1d if sim.dims == 1 else 1.0)
            for d, ls in zip(self.lines, self.line_s):
                row[f"volume_past_{d:g}m_m3"] = float(vol[s > ls].sum())
        if sim.dims == 2:
            row["max_abs_y"] = float(np.abs(y).max())
        if sim.dims == 2 and self.mouth is not None:
            row["spreading_angle"] = dg.spreading_angle(s, y, self.mouth, self.half, self.sc.monitor.spread_cutoff)
            past = s > self.mouth
            if past.any():
                forces = dg.lateral_forces(sim, past)
                row.update({f"Fy_{k}": v for k, v in forces.items()})
                ep = next((t for t in sim.terms if isinstance(t, EarthPressure)), None)
                if ep is not None:
                    _, _, ky_a, ky_p = ep.bounds(sim)
                    row.update(dg.mean_lateral_earth_pressure(p.ky[:nf][past], ky_a[past], ky_p[past]))
        self.rows.append(row)

    def at_rest(self, sim, rest_speed) -> bool:
        """Every particle slower than rest_speed after the last step (step() must have seen
        it), once the flow has been moving (its peak speed reached 10 rest_speed)."""
        if rest_speed <= 0 or self.peak_speed < 10 * rest_speed:
            return False
        return self.speed < rest_speed

    # -- results ---------------------------------------------------------------------------------
    def froude_summary(self) -> dict:
        rows = [r for r in self.rows if r.get("n_in_region", 0) > 0 and not math.isnan(r.get("Fr", math.nan))]
        if not rows:
            return {}
        fr = np.array([r["Fr"] for r in rows])
        return {"Fr_front": float(fr[0]), "Fr_mean": float(fr.mean()), "Fr_max": float(fr.max()),
                "Fr_region_entry_s": rows[0]["t"]}

    def energy_regrowth(self) -> dict | None:
        """dg.energy_regrowth over the recorded rows (a numerical surge of a stopping mass)."""
        rows = [r for r in self.rows if "kinetic_energy" in r]
        return dg.energy_regrowth([r["t"] for r in rows], [r["kinetic_energy"] for r in rows],
                                  [r["max_speed"] for r in rows])

    def basin_summary(self) -> dict:
        """How far the flow spread across the slope, and whether it reached the edge of the
        unconfined basin (|y| >= basin_width / 2): reported, the particles are kept."""
        ys = [r["max_abs_y"] for r in self.rows if "max_abs_y" in r]
        if not ys:
            return {}
        return {"max_abs_y_m": max(ys), "reached_basin_edge": bool(max(ys) >= 0.5 * self.basin_width)}

    def csv_text(self) -> str:
        keys = []
        for r in self.rows:
            keys += [k for k in r if k not in keys]
        lines = [",".join(keys)]
        for r in self.rows:
            lines.append(",".join("" if r.get(k) is None else f"{r.get(k, math.nan):.9g}" for k in keys))
        return "\n".join(lines) + "\n"

    def impact_table(self) -> list[dict]:
        """Per barrier line: its distance past the mouth and BarrierLoads.design."""
        return [{"distance": float(d), **row} for d, row in zip(self.lines, self.loads.design(self.load_window))]

    def impact_csv_text(self) -> str:
        """impact_force.csv: the per-line time series of BarrierLoads.series, one row per
        record and line."""
        ser = self.loads.series()
        rm = dg.running_mean(ser["t"], ser["q_mean"], self.load_window)
        lines = ["t,distance_m,q_mean_N_per_m,q_running_mean_N_per_m,q_peak_N_per_m,y_of_peak_m,h_mean_m,"
                 "Un_mean_m_per_s"]
        for i, t in enumerate(ser["t"]):
            for k, d in enumerate(self.lines):
                lines.append(f"{t:.6g},{d:g},{ser['q_mean'][i, k]:.6g},{rm[i, k]:.6g},{ser['q_peak'][i, k]:.6g},"
                             f"{ser['y_peak'][i, k]:.4g},{ser['h_mean'][i, k]:.6g},{ser['Un_mean'][i, k]:.6g}")
        return "\n".join(lines) + "\n"
