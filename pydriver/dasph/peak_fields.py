"""Peak-field maps: the largest depth, speed and line load reached at each point of the
channel and the basin during a run, the maps a designer reads to site a barrier.

Grid.  Square cells of side `&output peak_spacing` (a tenth of the channel width) in bed coordinates: `s` along the bed
(cell centres from the upstream end of the bed to the end of the runout region, the mouth
plus `&topography basin_length`, or the end of the bed) and `y` across it (the basin
width, or the channel width where that is larger).  Cells have bed only inside the
channel walls upstream of the mouth and across the basin past it; the others, and every
cell the flow never reached, are nodata.

Fields, sampled at the cell centres from the fluid particles alone (ghost walls never
count as flow; in a periodic channel the particles' periodic copies join the sums, as in
the solver's): the kernel sums h = sum_j V_j W and q = sum_j V_j U_j W give the depth h,
the velocity U = q / h and the line load alpha rho h |U|^2 = alpha rho |q|^2 / h on a
barrier facing the flow (alpha as for the barrier impact force, `&monitor alpha`).  A
cell counts as reached while h exceeds `&output peak_min_depth`; speed and line load
count only then.  Each field keeps its own running maximum.  In a quasi-2-D phase
(1-D kernels, the flow channelised) the values along s are the same across the channel
width and fill the channel's cells; after a hand-over the quasi-3-D phase continues the
same grids.

When.  The fields are evaluated again once a particle near a cell has moved a quarter of
the smaller of the cell side and the smoothing length since the cell was last evaluated
(SAMPLE_FRACTION), so that between evaluations no particle within the support of a cell
has moved further than that.  In a quasi-2-D phase (one row of cells, cheap to evaluate
whole) every cell is evaluated once the fastest particle has moved that far; in quasi-3-D,
after each step, the cells within one support plus that distance of every particle that
has (and, so that evaluations come together rather than at every step, of every particle
that has moved half of it), summed over all particles; resting parts of the flow cost
nothing.  The interpolated fields vary on the scale of the smoothing length and the grid
resolves the cell side, so a crest passing a cell is seen at least four times per length
of that scale; for the narrowest crest the kernel can carry (one particle's W, which falls
as 1 - 3 r^2 / l^2 near its centre) an evaluation at most 1/8 of the length off the crest
misses at most 3/64 (5 %) of it.  Measured on the USGS scene (752 / 7520 particles, 0.2 m
cells) against evaluating every cell after every step: depth within 0.7 %, line load
within 0.6 %, speed within 3 % (12 % in one cell at the flow's edge) wherever they exceed
10 % of their maximum; the sampling took 14 % of the run's wall time (docs/output.md).

For exporters (NetCDF): :func:`peak_field_grids` returns the grids of a run's output
folder with their coordinates and units, read back from the GeoTIFF files (the running
object's PeakFields.grids() gives the same dict).  Which scenes compute them:
config.peak_fields_wanted; the grid's extent: config.peak_grid_extent; the maps:
plots.peak_field_maps.

Files (docs/output.md): `peak_depth.tif`, `peak_speed.tif`, `peak_line_load.tif`, one
single-band float32 GeoTIFF per field (each field has its own units, which GIS software
reads per file; a multi-band file would mix m, m/s and N/m in one raster), nodata where
the flow never came, the affine transform of the (s, y) grid, no map projection (bed
coordinates, not map coordinates), and the PNG maps `peak_depth.png`, `peak_speed.png`,
`peak_line_load.png`.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .config import channel_mouth, peak_grid_extent
from .output import atomic_write_bytes
from .terms import periodic_end

SAMPLE_FRACTION = 0.25   # largest move of the fastest particle between samples, in min(cell side, l)
NODATA = -9999.0
FIELDS = ("peak_depth", "peak_speed", "peak_line_load")
UNITS = {"peak_depth": "m", "peak_speed": "m/s", "peak_line_load": "N/m"}
DESCRIPTIONS = {
    "peak_depth": "maximum over the run of the bed-normal flow depth h (kernel sum)",
    "peak_speed": "maximum over the run of the depth-averaged speed |U| = |q|/h (kernel sums)",
    "peak_line_load": "maximum over the run of the line load alpha rho h |U|^2 on a barrier facing the flow",
}
COORDINATES = ("bed coordinates, not map coordinates: x is s, the distance along the bed (m, downslope "
               "positive, s = 0 at the gate), y is the distance across the bed (m, y = 0 on the channel axis)")


def impact_coefficient(sc) -> float:
    """alpha of F/L = alpha rho h U^2: &monitor alpha, by default 1 for fluids, 1.5 for debris."""
    mo = sc.monitor
    return mo.alpha if mo.alpha is not None else (1.5 if sc.material.rheology == "voellmy" else 1.0)


class PeakGrid:
    """The cells of the peak-field maps: centres s (ns), y (ny, ascending), and bed (ny, ns),
    true where the cell has bed (inside the channel upstream of the mouth, the basin past it)."""

    def __init__(self, sc):
        t = sc.topography
        mouth = channel_mouth(t)
        self.mouth = math.inf if mouth is None else mouth  # no mouth: the channel never ends
        self.half_channel = 0.5 * t.channel_width
        self.s0, self.y0, self.ds, self.dy, self.ns, self.ny = peak_grid_extent(sc)  # lower-left corner
        self.s = self.s0 + (np.arange(self.ns) + 0.5) * self.ds
        self.y = self.y0 + (np.arange(self.ny) + 0.5) * self.dy
        self.channel_rows = np.abs(self.y) < self.half_channel
        if not self.channel_rows.any():  # a channel narrower than a cell: its central row
            self.channel_rows[np.argmin(np.abs(self.y))] = True
        in_channel = self.s[None, :] < self.mouth
        self.bed = ~in_channel | self.channel_rows[:, None]

    def describe(self) -> dict:
        return {"s0": self.s0, "ds": self.ds, "ns": self.ns, "y0": self.y0, "dy": self.dy, "ny": self.ny,
                "cell_centres": "s = s0 + (i + 1/2) ds, y = y0 + (j + 1/2) dy"}

    def index_range(self, lo, hi, origin, step, n):
        return max(0, int(math.floor((lo - origin) / step))), min(n, int(math.ceil((hi - origin) / step)))


class PeakFields:
    """Running maxima of depth, speed and line load on a PeakGrid, sampled from a simulation."""

    _ARRAYS = ("h_max", "speed_max", "load_max", "line_max", "ref_x", "ref_y")
    _SCALARS = ("dims", "samples", "seconds", "moved", "last_t", "last_speed")
    PAD = 3  # blocks of padding around the block grid (particles beyond the grid's edges)

    def __init__(self, sc):
        self.sc = sc
        self.grid = PeakGrid(sc)
        self.alpha = impact_coefficient(sc)
        self.rho = sc.material.rho
        self.min_depth = sc.output.peak_min_depth
        shape = (self.grid.ny, self.grid.ns)
        self.h_max, self.speed_max, self.load_max = (np.zeros(shape) for _ in range(3))
        self.line_max = np.zeros((3, self.grid.ns))  # the same three along s in quasi-2-D phases
        self._bed = self.grid.bed.astype(np.int32)
        self._line_bed = np.ones((1, self.grid.ns), np.int32)
        # where each fluid particle (by identity) was when the cells around it were last
        # evaluated (NaN: never); dims: of the particle set they belong to (0: none yet)
        self.ref_x = self.ref_y = np.zeros(0)
        self.dims = 0
        # quasi-2-D: how far the fastest particle has moved since the last evaluation, and
        # the time and largest speed of the last step seen (NaN: none yet)
        self.moved, self.last_t, self.last_speed = math.inf, math.nan, 0.0
        self.samples = 0           # evaluations (each of the cells around the particles that moved)
        self.seconds = 0.0         # wall time spent sampling (the cost reported in the summary)
        self.sample_fraction = SAMPLE_FRACTION
        t = sc.topography
        self.periodic = sc.boundaries.periodic_sides
        self.periodic_end = periodic_end(sc)  # the mouth, or further for a confined free field
        self.y_lo, self.y_hi = -0.5 * t.channel_width, 0.5 * t.channel_width

    # -- sampling --------------------------------------------------------------------------------
    def threshold(self, kernel) -> float:
        """How far a particle moves before the cells around it are evaluated again (m)."""
        return self.sample_fraction * min(self.grid.ds, kernel.hs)

    def step(self, sim, speed: float | None = None) -> bool:
        """After a step (speed: the largest particle speed now, if known): evaluate the
        cells that a particle near them has moved the threshold since they were last
        evaluated; True if any were.  Quasi-2-D (a row of cells, cheap to evaluate whole):
        every cell, once the fastest particle has moved the threshold.  Quasi-3-D: the cells
        around each particle that has, and with them, so that evaluations come together
        rather than at every step, around those that have moved half of it."""
        t0 = time.perf_counter()
        p, nf = sim.p, sim.p.n_fluid
        new_set = sim.dims != self.dims
        self.dims = sim.dims
        thr = self.threshold(sim.kernel)
        if sim.dims == 1:
            if speed is None:
                speed = float(np.abs(p.u[:nf]).max(initial=0.0))
            if new_set or math.isnan(self.last_t):
                self.moved = math.inf
            else:
                self.moved += (sim.t - self.last_t) * max(speed, self.last_speed)
            self.last_t, self.last_speed = sim.t, speed
            due = self.moved >= thr
            if due:
                self.sample(sim)
                self.moved = 0.0
            self.seconds += time.perf_counter() - t0
            return due
        ident = p.ident[:nf]
        if new_set or len(self.ref_x) <= int(ident.max(initial=-1)):
            self.ref_x = np.full(int(ident.max(initial=-1)) + 1, np.nan)  # a new particle set
            self.ref_y = self.ref_x.copy()
        x, y = p.x[:nf], p.y[:nf]
        d2 = (x - self.ref_x[ident]) ** 2 + (y - self.ref_y[ident]) ** 2
        due = not (d2 < thr * thr).all()  # NaN: never evaluated
        if due:
            active = ~(d2 < 0.25 * thr * thr)
            self.sample(sim, active)
            self.ref_x[ident[active]] = x[active]
            self.ref_y[ident[active]] = y[active]
        self.seconds += time.perf_counter() - t0
        return due

    def sample(self, sim, active=None) -> None:
        """Fold the current state into the running maxima: every cell near the flow, or
        with active (a mask over the fluid particles) the cells near those."""
        p, nf = sim.p, sim.p.n_fluid
        x, y, vol, u, v = (a[:nf] for a in (p.x, p.y, p.vol, p.u, p.v))
        # the solver's kernel for sums over the fluid (with per-particle lengths each one's own)
        kernel = sim.point_kernel() if hasattr(sim, "point_kernel") else sim.kernel
        act = np.ones(nf, bool) if active is None else active
        if sim.dims == 2 and self.periodic:
            lengths = kernel.lengths if kernel.lengths is not None else np.zeros(nf)
            x, y, vol, u, v, act, lengths = self._with_periodic_copies(x, y, vol, u, v, act, lengths,
                                                                       _support(kernel))
            if kernel.lengths is not None:
                kernel = type(kernel)(kernel.name, kernel.dims, kernel.hs, lengths)
        self.update(sim.dims, kernel, x, y, vol, u, v, None if active is None else act,
                    reach=_support(kernel) + self.threshold(kernel))
        self.samples += 1

    def _with_periodic_copies(self, x, y, vol, u, v, act, lengths, margin):
        """The particles and their copies across the periodic channel sides (where they are
        periodic, within one support of a side), as the solver's sums see them; a copy is
        active with its particle and has its length."""
        inside = x < self.periodic_end
        lo = inside & (y < self.y_lo + margin)
        hi = inside & (y > self.y_hi - margin)
        w = self.y_hi - self.y_lo
        cat = np.concatenate
        return (cat([x, x[lo], x[hi]]), cat([y, y[lo] + w, y[hi] - w]),
                *(cat([a, a[lo], a[hi]]) for a in (vol, u, v, act, lengths)))

    def update(self, dims, kernel, x, y, vol, u, v, active=None, reach=None) -> None:
        """Running maxima with the fields of these fluid particles (and copies), kernel of
        dimension dims.  active=None (always in quasi-2-D): every cell within one support of a
        particle; else (a mask over the particles) the cells within reach of an active one, found
        through blocks of cells at least reach wide: the blocks of the active particles
        and their neighbours, summed over the particles in those and the next blocks."""
        g = self.grid
        if len(x) == 0:
            return
        from . import engine
        sup = _support(kernel)
        whole = np.ones((1, 1), np.int32)  # one block covering the grid: every cell
        c = self.alpha * self.rho
        i0, i1 = g.index_range(float(x.min()) - sup, float(x.max()) + sup, g.s0, g.ds, g.ns)
        if dims == 1:  # channelised: one row at y = 0, across the channel width in maxima()
            line = [a.reshape(1, -1) for a in self.line_max]
            engine.fold_peak_fields(x, np.zeros_like(x), vol, u, v, kernel, (g.s0, -0.5 * g.dy), (g.ds, g.dy),
                                    (i0, i1, 0, 1), self._line_bed, whole, g.ns, 0, self.min_depth, c, line)
            return
        maxima = (self.h_max, self.speed_max, self.load_max)
        if active is None:
            j0, j1 = g.index_range(float(y.min()) - sup, float(y.max()) + sup, g.y0, g.dy, g.ny)
            engine.fold_peak_fields(x, y, vol, u, v, kernel, (g.s0, g.y0), (g.ds, g.dy), (i0, i1, j0, j1),
                                    self._bed, whole, max(g.ns, g.ny), 0, self.min_depth, c, maxima)
            return
        nb = max(1, int(math.ceil(reach / min(g.ds, g.dy))))
        pad = self.PAD
        nbi, nbj = -(-g.ns // nb) + 2 * pad, -(-g.ny // nb) + 2 * pad
        bi = np.clip(np.floor((x - g.s0) / (nb * g.ds)).astype(np.int64) + pad, 0, nbi - 1)
        bj = np.clip(np.floor((y - g.y0) / (nb * g.dy)).astype(np.int64) + pad, 0, nbj - 1)
        marked = np.zeros((nbj, nbi), bool)
        marked[bj[active], bi[active]] = True
        evaluated = _dilate(marked)
        near = _dilate(evaluated)[bj, bi]
        ej, ei = np.nonzero(evaluated)
        box = (max(0, (ei.min() - pad) * nb), min(g.ns, (ei.max() - pad + 1) * nb),
               max(0, (ej.min() - pad) * nb), min(g.ny, (ej.max() - pad + 1) * nb))
        if kernel.lengths is not None:  # per-particle lengths: those of the particles summed
            kernel = type(kernel)(kernel.name, kernel.dims, kernel.hs, kernel.lengths[near])
        engine.fold_peak_fields(x[near], y[near], vol[near], u[near], v[near], kernel, (g.s0, g.y0), (g.ds, g.dy),
                                box, self._bed, evaluated.astype(np.int32), nb, pad, self.min_depth, c, maxima)

    # -- results ---------------------------------------------------------------------------------
    def maxima(self):
        """(depth, speed, line load) maxima on the grid, (ny, ns): those of the quasi-3-D
        phases, and in the channel's rows those of the quasi-2-D phases where larger."""
        out = []
        rows = self.grid.channel_rows
        for k, a in enumerate((self.h_max, self.speed_max, self.load_max)):
            a = a.copy()
            a[rows] = np.maximum(a[rows], self.line_max[k])
            out.append(a)
        return out

    def reached(self) -> np.ndarray:
        return self.maxima()[0] > self.min_depth

    def grids(self) -> dict:
        """The three grids (ny, ns; NaN where the flow never came) with their coordinates:
        the same dict as peak_field_grids(out) reads back from the files."""
        r = self.reached()
        out = {"s": self.grid.s.copy(), "y": self.grid.y.copy(), "units": dict(UNITS)}
        for name, a in zip(FIELDS, self.maxima()):
            out[name] = np.where(r, a, np.nan)
        return out

    def state(self) -> dict:
        """Everything a checkpoint needs to continue the maxima bit for bit."""
        out = {f"peak_{k}": getattr(self, k).copy() for k in self._ARRAYS}
        out.update({f"peak_{k}": np.float64(getattr(self, k)) for k in self._SCALARS})
        return out

    def restore(self, data: dict) -> None:
        for k in self._ARRAYS:
            setattr(self, k, np.array(data[f"peak_{k}"], float))
        for k in self._SCALARS:
            setattr(self, k, float(data[f"peak_{k}"]))
        self.dims, self.samples = int(self.dims), int(self.samples)

    def write(self, out: Path) -> list[Path]:
        """The three GeoTIFF files in out."""
        g = self.grid
        tags = {"coordinates": COORDINATES, "grid": str(g.describe()), "alpha": f"{self.alpha:g}",
                "rho_kg_per_m3": f"{self.rho:g}", "min_depth_m": f"{self.min_depth:g}",
                "samples": str(self.samples),
                "sample_rule": f"after release, then whenever the fastest particle has moved "
                               f"{self.sample_fraction:g} min(cell side, smoothing length)",
                "scene": self.sc.scene.title}
        paths = []
        reached = self.reached()
        for name, a in zip(FIELDS, self.maxima()):
            path = Path(out) / f"{name}.tif"
            write_geotiff(path, np.where(reached, a, np.nan), g, name, tags)
            paths.append(path)
        return paths

    def summary(self, levels) -> dict:
        """Headline numbers: the largest value of each field and where, and for each line-load
        level the distance past the mouth beyond which the peak line load stays below it."""
        g = self.grid
        r = self.reached()
        out = {"grid": g.describe(), "samples": self.samples, "sampling_wall_time_s": self.seconds,
               "alpha": self.alpha,
               "min_depth_m": self.min_depth, "files": [f"{n}.tif" for n in FIELDS]}
        if not r.any():
            return out
        past = g.s >= g.mouth
        depth, speed, load = self.maxima()
        for name, a, unit in (("depth", depth, "m"), ("speed", speed, "m_per_s"), ("line_load", load, "N_per_m")):
            for key, where in (("", r), ("_past_mouth", r & past[None, :])):
                if where.any():
                    j, i = np.unravel_index(np.argmax(np.where(where, a, -np.inf)), a.shape)
                    out[f"max_{name}{key}_{unit}"] = {"value": float(a[j, i]), "s": float(g.s[i]),
                                                      "y": float(g.y[j])}
        if past.any():
            profile = np.where(r, load, 0.0).max(axis=0)[past]
            out["line_load_below"] = [{"level_N_per_m": float(L), "distance_past_mouth_m":
                                       distance_below(g.s[past] - g.mouth, profile, L)} for L in levels]
            reach = np.flatnonzero(r[:, past].any(axis=0))
            out["reach_past_mouth_m"] = float(g.s[past][reach[-1]] - g.mouth + 0.5 * g.ds) if len(reach) else 0.0
        return out


def distance_below(d, profile, level):
    """The smallest distance d_k from which on profile (the peak over y at each distance d,
    ascending) stays below level: a barrier line across the basin anywhere beyond it sees
    less; 0 if it is below everywhere, None if it is at or above the level at the last distance."""
    above = np.flatnonzero(np.asarray(profile) >= level)
    if len(above) == 0:
        return 0.0
    k = above[-1] + 1
    return float(d[k]) if k < len(d) else None


def write_geotiff(path: Path, a: np.ndarray, g: PeakGrid, name: str, tags: dict) -> Path:
    """One single-band float32 GeoTIFF of a (ny, ns) grid (y ascending; NaN: nodata) on the
    (s, y) grid: rows from the largest y down, as rasters are stored, no map projection."""
    from affine import Affine
    from rasterio.io import MemoryFile
    data = np.where(np.isfinite(a), a, NODATA).astype(np.float32)[::-1]
    transform = Affine(g.ds, 0.0, g.s0, 0.0, -g.dy, g.y0 + g.ny * g.dy)  # (s, y) of a cell's upper-left corner
    profile = {"driver": "GTiff", "height": g.ny, "width": g.ns, "count": 1, "dtype": "float32",
               "nodata": NODATA, "transform": transform, "compress": "deflate"}
    with MemoryFile() as mem:
        with mem.open(**profile) as dst:
            dst.write(data, 1)
            dst.set_band_description(1, f"{name}: {DESCRIPTIONS[name]} ({UNITS[name]})")
            dst.set_band_unit(1, UNITS[name])
            dst.update_tags(**tags, field=name, units=UNITS[name])
            dst.update_tags(1, units=UNITS[name])
        data_bytes = mem.read()
    atomic_write_bytes(path, data_bytes)
    return path


def peak_field_grids(out) -> dict | None:
    """The peak-field grids of a run's output folder, read from its GeoTIFF files: {'s': cell
    centres along the bed (ns), 'y': cell centres across (ny, ascending), 'units': {field:
    unit}, 'peak_depth', 'peak_speed', 'peak_line_load': (ny, ns) arrays, NaN where the flow
    never came}; None if the run wrote none."""
    import rasterio
    out = Path(out)
    if not (out / f"{FIELDS[0]}.tif").is_file():
        return None
    grids = {"units": {}}
    for name in FIELDS:
        with rasterio.open(out / f"{name}.tif") as src:
            a = src.read(1, masked=True).astype(np.float64).filled(np.nan)[::-1]
            t = src.transform
            grids["units"][name] = src.units[0] or src.tags(1).get("units")
            ns, ny = src.width, src.height
        grids[name] = a
    grids["s"] = t.c + (np.arange(ns) + 0.5) * t.a
    grids["y"] = t.f + t.e * ny + (np.arange(ny) + 0.5) * (-t.e)
    return grids


def _support(kernel) -> float:
    """The largest support radius of a kernel (with per-particle lengths, of the longest)."""
    if kernel.lengths is None or not len(kernel.lengths):
        return kernel.support
    return kernel.support_factor * max(kernel.hs, float(np.max(kernel.lengths)))


def _dilate(m: np.ndarray) -> np.ndarray:
    """A boolean grid grown by one entry in every direction (diagonals included)."""
    out = m.copy()
    out[1:] |= m[:-1]
    out[:-1] |= m[1:]
    grown = out.copy()
    grown[:, 1:] |= out[:, :-1]
    grown[:, :-1] |= out[:, 1:]
    return grown
