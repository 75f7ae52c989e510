"""Flow diagnostics of PHYSICS.md s. 9.

Most are pure functions of the fluid particles' arrays and a mask or region, tested
against hand-computed values on small synthetic particle sets; lateral_forces,
deposit_grid and simulation_deposit read a Simulation or scene for the solver's
state (pressure gradient, friction zones, kernel, grid).
"""
from __future__ import annotations

import math

import numpy as np

from .config import channel_mouth
from .engine import _core


def froude(speed, h, cos_t, g=9.81) -> float:
    """Fr = mean(|U|) / sqrt(mean(g h cos(theta))) over the given particles (eq. 45);
    NaN if there are none."""
    speed = np.asarray(speed, float)
    if speed.size == 0:
        return math.nan
    c2 = float(np.mean(g * np.asarray(h) * np.asarray(cos_t)))
    return float(speed.mean() / math.sqrt(c2)) if c2 > 0 else math.nan


def line_loads(s, y, u, vol, kernel, lines, y0, dy, ny, rho, alpha, period=0.0, s_periodic=-math.inf):
    """Kernel-interpolated fields on barrier lines across the slope (eqs. 3, 48-49;
    PHYSICS.md s. 9), at the ny points y0 + j dy (j = 0 .. ny-1) of each line s = lines[k]:
    the depth h = sum V W, the velocity toward the barrier U_n = sum V u W / h (u along s)
    and the local line load q = alpha rho h max(U_n, 0)^2 (N/m; per width in quasi-2-D).
    kernel: an engine.Kernel (family, dims, smoothing length); in 1-D every point of a line
    has the same value.  period > 0: particles with s < s_periodic also act through their
    images at y +- period (periodic channel sides).  Returns h, U_n, q as (nlines, ny) arrays
    (fortran/barrier_impact.f90)."""
    s, y, u, vol = (np.ascontiguousarray(a, dtype=np.float64) for a in (s, y, u, vol))
    lines = np.ascontiguousarray(np.atleast_1d(lines), dtype=np.float64)
    nl, ny = len(lines), int(ny)
    h, un, q = (np.zeros((ny, nl), order="F") for _ in range(3))
    if nl and len(s):
        _core.line_loads(s, y, u, vol, kernel.family, kernel.dims, kernel.hs, lines, float(y0), float(dy),
                         float(period), float(max(s_periodic, -1e300)), float(rho), float(alpha), h, un, q,
                         n=len(s), nlines=nl, ny=ny)
    return h.T, un.T, q.T


def running_mean(t, values, window, t0=0.0) -> np.ndarray:
    """Running mean over `window` (s) of a record of interval means, at each record's end:
    values[i] (along axis 0) is the mean over (t[i-1], t[i]], with t[-1] = t0, and the value
    is 0 before t0 (no flow had arrived).  Exact for a piecewise-constant record: the
    difference of its time integral at t[i] and t[i] - window, over window."""
    t = np.asarray(t, float)
    v = np.asarray(values, float)
    if len(t) == 0:
        return v.copy()
    edges = np.concatenate([[t0], t])
    dt = np.diff(edges).reshape((-1,) + (1,) * (v.ndim - 1))
    Q = np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum(v * dt, axis=0)])
    back = t - window
    # the integral at t - window: linear within the record interval that holds it, 0 before t0
    k = np.clip(np.searchsorted(edges, back, side="right") - 1, 0, len(t) - 1)
    frac = np.clip((back - edges[k]) / np.maximum(edges[k + 1] - edges[k], 1e-300), 0.0, 1.0)
    frac = frac.reshape(dt.shape)
    Q_back = np.where((back <= t0).reshape(dt.shape), 0.0, Q[k] + frac * (Q[k + 1] - Q[k]))
    return (Q[1:] - Q_back) / window


def design_load(t, values, window, t0=0.0) -> tuple[float, float]:
    """(max over time of the running mean over window, its time): the design line load, so
    that one particle passing does not set it (running_mean). (0, nan) for an empty record."""
    m = running_mean(t, values, window, t0)
    if len(m) == 0 or not np.any(m > 0):
        return 0.0, math.nan
    k = int(np.argmax(m))
    return float(m[k]), float(np.asarray(t)[k])


def energy_regrowth(t, kinetic, max_speed, rest_fraction=0.1, factor=3.0, floor=1e-4) -> dict | None:
    """A surge of a mass that had nearly stopped: after the kinetic energy has fallen below
    rest_fraction of its peak, the largest later rise over the lowest value before it.  With
    no new release nothing supplies energy to a stopping deposit on a gentle slope, so a rise by
    more than `factor` is a numerical surge (a bore through a stopped deposit without shock
    capturing lets particles interpenetrate; docs/validation.md, "Late surges").  A rise that
    stays below floor of the peak (a deposit's last flicker, millijoules against megajoules)
    is not counted.  Returns
    {t_low, kinetic_low, t_high, kinetic_high, growth, max_speed} when the rise exceeds factor,
    else None."""
    t, ke, vmax = (np.asarray(a, float) for a in (t, kinetic, max_speed))
    if len(ke) < 3 or not np.isfinite(ke).all() or ke.max() <= 0.0:
        return None
    ip = int(np.argmax(ke))
    low = np.nonzero((np.arange(len(ke)) > ip) & (ke < rest_fraction * ke[ip]))[0]
    if not len(low):
        return None
    tail = ke[low[0]:]
    running_low = np.minimum.accumulate(tail)
    growth = np.where(tail >= floor * ke[ip], tail / np.maximum(running_low, 1e-300), 0.0)
    j = int(np.argmax(growth))
    if growth[j] <= factor:
        return None
    i_low = low[0] + int(np.argmin(tail[:j + 1]))
    i_high = low[0] + j
    return {"t_low": float(t[i_low]), "kinetic_low": float(ke[i_low]), "t_high": float(t[i_high]),
            "kinetic_high": float(ke[i_high]), "growth": float(growth[j]), "max_speed": float(vmax[i_high])}


def spreading_angle(s, y, mouth, half_width, cutoff) -> float:
    """Largest lateral angle (deg) of the particles more than `cutoff` downstream of the
    mouth, measured from the edge of the channel mouth on each side: atan((|y| - w/2)/(s - mouth)).
    0 if no particle is beyond the cut-off or none has left the channel's width."""
    s, y = np.asarray(s, float), np.asarray(y, float)
    past = s > mouth + cutoff
    if not past.any():
        return 0.0
    lateral = np.abs(y[past]) - half_width
    return float(max(0.0, np.degrees(np.arctan2(lateral, s[past] - mouth)).max()))


def lateral_force_split(y, fy_pressure, fy_friction, fy_turbulence) -> dict:
    """Lateral force split per side of the mouth (eq. 46): the sums of each force's
    y-component over the particles on each side, averaged over both sides with the sign
    of the y < 0 side flipped, so that a positive value pushes outward."""
    y = np.asarray(y, float)
    left, right = y > 0, y < 0
    out = {}
    for name, f in (("pressure", fy_pressure), ("friction", fy_friction), ("turbulence", fy_turbulence)):
        f = np.asarray(f, float)
        out[name] = float(0.5 * (f[left].sum() - f[right].sum()))
    return out


def lateral_forces(sim, mask) -> dict:
    """y-forces (N) of pressure gradient, basal friction and turbulence on the fluid
    particles in mask in the last step, split per side (eq. 46).  The accelerations come
    from the terms' own code (the pressure term's add_acceleration, the friction term's
    replay of its last resist), so that they are the ones the solver applied."""
    from .terms import BasalFriction, PressureGradient
    p, nf = sim.p, sim.p.n_fluid
    mass = sim.sc.material.rho * p.vol[:nf]
    ax, ay = np.zeros(nf), np.zeros(nf)
    next(t for t in sim.terms if isinstance(t, PressureGradient)).add_acceleration(sim, ax, ay)
    fric = next((t for t in sim.terms if isinstance(t, BasalFriction)), None)
    if fric is not None:
        (_, ay_fric), (_, ay_turb) = fric.accelerations(sim)
    else:
        ay_fric = ay_turb = np.zeros(nf)
    return lateral_force_split(p.y[:nf][mask], (mass * ay)[mask], (mass * ay_fric)[mask], (mass * ay_turb)[mask])


def pore_pressure_summary(s, y, vol, r_u, mouth, half_width) -> dict:
    """Volume-weighted mean basal pore-pressure ratio of the whole flow, of the material
    still in the channel (s < mouth), on the pad in front of it (past the mouth within the
    channel's width) and beside the mouth (past the mouth, outside the channel's width,
    less than one channel width downstream: the deposit summary's "beside"), with the
    extremes.  NaN for a region with no particle; quasi-2-D flows have only the first
    three (y = 0)."""
    s, y, vol, r_u = (np.asarray(a, float) for a in (s, y, vol, r_u))

    def mean(mask):
        w = vol[mask].sum()
        return float(np.sum(vol[mask] * r_u[mask]) / w) if w > 0 else math.nan

    past = s > mouth
    inside = np.abs(y) <= half_width
    return {"r_u_mean": mean(np.ones(len(s), bool)), "r_u_min": float(r_u.min()), "r_u_max": float(r_u.max()),
            "r_u_channel": mean(~past), "r_u_pad_in_front": mean(past & inside),
            "r_u_beside_mouth": mean(past & ~inside & (s < mouth + 2.0 * half_width))}


def mean_lateral_earth_pressure(ky, ky_act, ky_pass) -> dict:
    """Mean k_y with the means of its instantaneous bounds (eq. 47)."""
    if len(ky) == 0:
        return {"ky": math.nan, "ky_act": math.nan, "ky_pass": math.nan}
    return {"ky": float(np.mean(ky)), "ky_act": float(np.mean(ky_act)), "ky_pass": float(np.mean(ky_pass))}


def deposit_summary(S, Y, H, mouth, half_width, threshold=0.02, cell_area=None) -> dict:
    """Length, width and maximum depth of the deposit on a plan grid (depth H at nodes
    S, Y), where it is deeper than threshold, and the share of its volume beside the
    mouth: outside the channel's width and less than one channel width downstream of
    the mouth line."""
    H = np.asarray(H, float)
    dep = H > threshold
    if cell_area is None:
        cell_area = (S[0, 1] - S[0, 0]) * (Y[1, 0] - Y[0, 0])
    total = float(H.sum() * cell_area)
    beside = (np.abs(Y) > half_width) & (S < mouth + 2 * half_width)
    if not dep.any():
        return {"length": 0.0, "width": 0.0, "max_depth": float(H.max()), "volume": total,
                "share_beside_mouth": 0.0}
    return {"length": float(S[dep].max() - S[dep].min()), "width": float(Y[dep].max() - Y[dep].min()),
            "s_min": float(S[dep].min()), "s_max": float(S[dep].max()),
            "max_depth": float(H.max()), "s_of_max_depth": float(S.flat[np.argmax(H)]),
            "volume": total, "share_beside_mouth": float(H[beside].sum() * cell_area / total) if total else 0.0}


def deposit_grid(sc, s, y, vol, hs, t=None, lengths=None):
    """(S, Y, H, summary) of the flow's depth on the scene's deposit grid (&monitor
    grid_spacing), from fluid positions, volumes and the smoothing length (with per-particle
    lengths, each particle's kernel); None without a channel mouth.  The grid covers every
    particle's kernel (at least the basin's width), and its nodes sit half a spacing off
    y = 0, so that channel walls at a whole number of spacings fall between nodes.  Where the
    channel has walls (periodic sides, for s < periodic_end) the depth behind them is zero and
    the volume a kernel would put there stays in front of them (walled_depth): the grid's
    volume is the flow's, and summary['volume'] against the released volume tells whether
    the grid lost any."""
    from . import engine
    from .terms import periodic_end
    top = sc.topography
    mouth = channel_mouth(top)
    if mouth is None:
        return None
    gs = sc.monitor.grid_spacing
    kernel = engine.Kernel(sc.numerics.kernel, 2, hs, None if lengths is None else np.ascontiguousarray(lengths))
    reach = (kernel.support if lengths is None else kernel.support_factor * float(np.max(lengths))) + gs
    s0, s1 = float(np.min(s)) - reach, float(np.max(s)) + reach
    half = max(0.5 * top.basin_width, float(np.max(np.abs(y))) + reach)
    ny = math.ceil(half / gs)
    S, Y = np.meshgrid(np.arange(s0, s1 + gs, gs), (np.arange(-ny, ny) + 0.5) * gs)
    if sc.boundaries.periodic_sides:
        H = walled_depth(S, Y, s, y, vol, kernel, periodic_end(sc), top.channel_width)
    else:
        H = engine.depth_at_points(S.ravel(), Y.ravel(), np.ascontiguousarray(s), np.ascontiguousarray(y),
                                   np.ascontiguousarray(vol), kernel).reshape(S.shape)
    info = deposit_summary(S, Y, H, mouth, 0.5 * top.channel_width, sc.monitor.contour_interval)
    info["grid_spacing"] = gs
    if t is not None:
        info["t"] = t
    return S, Y, H, info


def walled_depth(S, Y, s, y, vol, kernel, s_wall, width):
    """Kernel-sum depth on the grid nodes (S, Y) of a flow in a channel |y| <= width/2 whose
    side walls stand for s < s_wall (periodic sides in the solver), with no bed behind them:
    zero there, and in front of them no volume lost.  A particle in the channel also acts
    through its images at y -+ width (further ones for a support above the width), as in
    the solver's sums (terms.PeriodicSides): an image puts in front of one wall exactly the
    part of the kernel behind the other.  A particle outside the channel whose kernel
    reaches behind a wall (beside the mouth) keeps its volume on the grid: its volume is
    divided by the share of its kernel's grid sum in front of the walls."""
    from . import engine
    s, y, vol = (np.asarray(a, float) for a in (s, y, vol))
    sp, yp = S.ravel(), Y.ravel()
    half = 0.5 * width
    behind = (sp < s_wall) & (np.abs(yp) > half)
    lengths = None if kernel.lengths is None else np.asarray(kernel.lengths, float)
    r = np.broadcast_to(kernel.support_factor * (kernel.hs if lengths is None else lengths), s.shape)
    inside = (s < s_wall) & (np.abs(y) <= half)
    weight = np.ones(len(s))
    ds, dy = float(S[0, 1] - S[0, 0]), float(Y[1, 0] - Y[0, 0])
    for j in np.flatnonzero(~inside & (s - r < s_wall) & (np.abs(y) + r > half)):  # few: beside the mouth
        near = (np.abs(sp - s[j]) <= r[j] + ds) & (np.abs(yp - y[j]) <= r[j] + dy)
        w = engine.depth_at_points(sp[near], yp[near], s[j:j + 1], y[j:j + 1], np.ones(1),
                                   _kernel_of(kernel, lengths, [j]))
        front = w[~behind[near]].sum()
        if front > 0:
            weight[j] = w.sum() / front
    H = engine.depth_at_points(sp, yp, s, y, vol * weight, kernel)
    # image m (y - m width) returns the part of the kernel in the m-th width beyond the upper
    # wall; image -m the part beyond the lower one
    index, shift = [], []
    m = 1
    while True:
        up = np.flatnonzero(inside & (y + r > half + (m - 1) * width))
        down = np.flatnonzero(inside & (y - r < -half - (m - 1) * width))
        if not len(up) and not len(down):
            break
        index += [up, down]
        shift += [np.full(len(up), -m * width), np.full(len(down), m * width)]
        m += 1
    if index:
        k, dyk = np.concatenate(index), np.concatenate(shift)
        channel = (sp < s_wall) & ~behind
        H[channel] += engine.depth_at_points(sp[channel], yp[channel], s[k], y[k] + dyk, vol[k],
                                             _kernel_of(kernel, lengths, k))
    H[behind] = 0.0
    return H.reshape(S.shape)


def _kernel_of(kernel, lengths, index):
    """kernel for the particles index of a set (the same kernel with one length for all)."""
    from . import engine
    if lengths is None:
        return kernel
    return engine.Kernel(kernel.name, kernel.dims, kernel.hs, np.ascontiguousarray(lengths[index]))


def simulation_deposit(sim):
    """deposit_grid of a running quasi-3-D simulation (None in a quasi-2-D phase)."""
    if sim.dims != 2:
        return None
    p, nf = sim.p, sim.p.n_fluid
    return deposit_grid(sim.sc, p.x[:nf], p.y[:nf], p.vol[:nf], sim.kernel.hs, sim.t,
                        p.l[:nf] if sim.adaptive else None)
