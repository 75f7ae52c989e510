"""What a scene's numbers built, in words: the bed's segments and transitions, the channel
and its mouth, the release and its particles, the smoothing length.  `dasph check` prints
it and `dasph run` logs it, so that a scene can be checked against the sketch it was
written from (docs/scene_geometry.md) before anything runs."""
from __future__ import annotations

import math
import warnings

import numpy as np

from .config import channel_mouth

# The smoothing length is global (B times the mean plan spacing); above these fractions of
# the channel width (quasi-3-D, inside the channel) or of the flow's length along the bed
# the kernel smears the depth across the channel or over the flow, and the run warns.
SMOOTHING_OF_WIDTH = 0.5
SMOOTHING_OF_LENGTH = 0.25


def smoothing_warning(l: float, flow_length: float, width: float | None) -> str | None:
    """Why the smoothing length l is too large for the flow, or None.  width: the channel
    width where the kernel is 2-D and the flow is inside the channel, else None."""
    if flow_length > 0 and l > SMOOTHING_OF_LENGTH * flow_length:
        return (f"the smoothing length {l:.3g} m is {100 * l / flow_length:.0f} % of the flow's length along the "
                f"bed ({flow_length:.3g} m; warned above {100 * SMOOTHING_OF_LENGTH:.0f} %): depths are averaged "
                "over much of the flow; use more particles (smaller spacing) or a smaller &numerics B")
    if width and l > SMOOTHING_OF_WIDTH * width:
        return (f"the smoothing length {l:.3g} m is {100 * l / width:.0f} % of the channel width ({width:.3g} m; "
                f"warned above {100 * SMOOTHING_OF_WIDTH:.0f} %): depths are averaged across the channel; use a "
                "smaller spacing (spacing_y) or a smaller &numerics B")
    return None


def _where(bed, s) -> str:
    """Which segment or transition holds s."""
    tol = 0.01  # m: a mouth given to the centimetre at the end of an arc is at its end
    for k, (sj, a) in enumerate(zip(bed.joints, bed.half)):
        if a > 0 and sj - a + tol < s < sj + a - tol:
            return f"inside the {bed.transition} between segments {k + 1} and {k + 2} (s = {sj - a:.3g} .. {sj + a:.3g} m)"
    edges = np.concatenate([[bed.s_start], bed.joints, [bed.s_end]])
    k = int(np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(edges) - 2))
    return f"on segment {k + 1} ({math.degrees(bed.slopes[k]):g} deg)"


def describe(sim, released_volume: float) -> list[str]:
    """The geometry a Simulation was built with, one fact a line (lengths along the bed)."""
    sc, bed, p = sim.sc, sim.bed, sim.p
    t, r, b = sc.topography, sc.release, sc.boundaries
    lines = [f"bed: {len(bed.lengths)} straight segment{'s' * (len(bed.lengths) > 1)}, s = {bed.s_start:g} .. "
             f"{bed.s_end:g} m along the bed (s = 0: X = z = 0)"]
    edges = np.concatenate([[bed.s_start], bed.joints, [bed.s_end]])
    X, Z = bed.elevation(edges)
    for k in range(len(bed.lengths)):
        lines.append(f"  segment {k + 1}: s = {edges[k]:g} .. {edges[k + 1]:g} m ({bed.lengths[k]:g} m) at "
                     f"{math.degrees(bed.slopes[k]):g} deg; ends at X = {X[k] + 0:.4g} .. {X[k + 1] + 0:.4g} m, "
                     f"z = {Z[k] + 0:.4g} .. {Z[k + 1] + 0:.4g} m")
    for k, (sj, a) in enumerate(zip(bed.joints, bed.half)):
        th0, th1 = math.degrees(bed.slopes[k]), math.degrees(bed.slopes[k + 1])
        if th0 == th1:
            lines.append(f"  joint {k + 1}: at s = {sj:g} m, no change of slope")
        elif a > 0:
            lines.append(f"  {bed.transition} {k + 1}: centred on the joint at s = {sj:g} m, spans s = {sj - a:.4g} .. "
                         f"{sj + a:.4g} m ({2 * a:.3g} m = radius {t.radius:g} m x {abs(th1 - th0):g} deg), "
                         f"{th0:g} -> {th1:g} deg")
        else:
            lines.append(f"  kink {k + 1}: at s = {sj:g} m, {th0:g} -> {th1:g} deg")
    mouth = channel_mouth(t)
    if mouth is not None:
        where = _where(bed, mouth)
        lines.append(f"channel mouth: s = {mouth:g} m, {where}"
                     + (f"; channel {t.channel_width:g} m wide" if sc.scene.dims == 2 else ""))
        if "inside" in where:
            warnings.warn(f"{sc.path}: &topography channel_end: the mouth (s = {mouth:g} m) lies {where}; "
                          "an arc is centred on the joint of its two segments, so a mouth meant at the end of the "
                          "curve belongs at the arc's downstream end", stacklevel=2)
        if sc.scene.dims == 2:
            length = t.basin_length if t.basin_length else bed.s_end - mouth
            lines.append(f"basin: {t.basin_width:g} m wide, {length:g} m long past the mouth (plots and deposit grid)")
    else:
        lines.append("no channel mouth (&topography channel_end beyond the bed)")
    if sc.monitor.barrier_lines:
        d = sc.monitor.barrier_lines
        lines.append(f"barrier lines: {', '.join(f'{x:g}' for x in d)} m past the mouth "
                     f"(s = {', '.join(f'{mouth + x:g}' for x in d)} m)")
    nf = p.n_fluid
    s_lo = float(p.x[:nf].min()) - 0.5 * r.spacing
    s_hi = float(p.x[:nf].max()) + 0.5 * r.spacing
    if r.kind == "box":
        h_back = r.depth + r.depth_gradient * (r.s_min - r.s_max)
        depth = f"bed-normal depth {r.depth:g} m" + (f" at s_max, {h_back:.3g} m at s_min" if r.depth_gradient else "")
        across = f", y = {r.y_min:g} .. {r.y_max:g} m" if sc.scene.dims == 2 else ""
        lines.append(f"release: box s = {r.s_min:g} .. {r.s_max:g} m{across}, {depth}; "
                     f"{_where(bed, 0.5 * (r.s_min + r.s_max))}")
    else:
        lines.append(f"release: file {r.file}, s = {s_lo:.4g} .. {s_hi:.4g} m")
    unit = "m^3" if sc.scene.dims == 2 else "m^2 (per metre of width)"
    lines.append(f"release volume: {released_volume:.4g} {unit}")
    walls = [w for w in ("back_wall", "gate") if getattr(b, w)]
    counts = f"{nf} fluid particles, {p.n_ghost} ghosts" + (f" ({' and '.join(walls)})" if walls else "")
    if sc.scene.handover:
        from .scene import cross_lattice
        ny = len(cross_lattice(sc)[0])
        counts += f"; quasi-2-D channel phase, {nf * ny} particles after the hand-over at the mouth ({ny} across)"
    lines.append(f"particles: {counts}; spacing {r.spacing:g} m")
    which = ("one per particle, l_i = B (V_i/h_i)^(1/D); l0 is their reference"
             if sc.numerics.smoothing == "particle" else "one for the whole flow")
    lines.append(f"smoothing length: l0 = {sim.kernel.hs:.4g} m (B = {sim.B:g} spacings; "
                 f"&numerics smoothing = '{sc.numerics.smoothing}': {which})")
    confined = sc.scene.dims == 2 and sim.dims == 2 and b.periodic_sides
    msg = smoothing_warning(sim.kernel.hs, s_hi - s_lo, t.channel_width if confined else None)
    if msg:
        warnings.warn(f"{sc.path}: &numerics B: at the release {msg}", stacklevel=2)
    return lines
