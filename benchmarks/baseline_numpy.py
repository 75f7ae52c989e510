"""Plain NumPy/SciPy reference for one dasph time step (no compiled core).

This is the step a user without the Fortran core would write: neighbour pairs
from ``scipy.spatial.cKDTree.query_pairs`` (each unordered pair once), kernel
sums as vectorised expressions scattered with ``np.bincount`` in both
directions, then the frictionless fluid update of PHYSICS.md ss. 3-4, 7
(k = 1, no walls, one plane of inclination theta):

  h_i     = V_i W(0) + sum_j V_j W(r_ij)                      poly6
  grad h  = sum_j V_j dW/dr (x_i - x_j) / r_ij                spiky
  a       = g sin(theta) e_s - g cos(theta) grad h
  dt      = min(cfl l / max(|U| + sqrt(g cos(theta) h)), growth dt_prev, dt_max)
  U'      = U + dt a,   x += dt (U + U') / 2
  l'      = B mean(V/h) (1-D) or B sqrt(mean(V/h)) (2-D)

The kernel constants are those of ``fortran/kernels.f90`` (poly6, spiky, and the
viscosity Laplacian 12/l^3 (1-D), 40/(pi l^4) (2-D)).  It serves two purposes:
an independent check of the engine (tests/test_baseline.py) and the yardstick of
the throughput benchmark.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def constants(dims: int, hs: float) -> tuple[float, float, float]:
    """(poly6, spiky dW/dr, viscosity Laplacian) prefactors for smoothing length hs."""
    if dims == 1:
        return 35.0 / (32.0 * hs), -6.0 / hs**2, 12.0 / hs**3
    return 4.0 / (math.pi * hs**2), -30.0 / (math.pi * hs**3), 40.0 / (math.pi * hs**4)


def coords(x, y, dims):
    return x[:, None] if dims == 1 else np.column_stack((x, y))


class Pairs:
    """Unordered neighbour pairs i < j with r_ij <= hs, and their separations.

    Pairs exactly at r = hs are kept here (query_pairs uses <=) where the engine
    drops them; every kernel is zero there, so the sums agree."""

    def __init__(self, x, y, hs, dims):
        tree = cKDTree(coords(x, y, dims))
        ij = tree.query_pairs(hs, output_type="ndarray")
        self.i, self.j = ij[:, 0], ij[:, 1]
        self.dx = x[self.i] - x[self.j]
        self.dy = np.zeros_like(self.dx) if dims == 1 else y[self.i] - y[self.j]
        self.r = np.sqrt(self.dx**2 + self.dy**2)
        self.n, self.hs, self.dims = len(x), hs, dims

    def count_ordered(self) -> int:
        """Pairs as the engine lists them: both directions plus self."""
        return 2 * len(self.i) + self.n

    def scatter(self, w_i, w_j):
        """out_i = sum over pairs of w_i (at i) + w_j (at j)."""
        return (np.bincount(self.i, w_i, minlength=self.n)
                + np.bincount(self.j, w_j, minlength=self.n))


def depth(pr: Pairs, vol) -> np.ndarray:
    cw, _, _ = constants(pr.dims, pr.hs)
    q2 = (pr.r / pr.hs) ** 2
    w = cw * (1.0 - q2) ** 3
    return cw * vol + pr.scatter(vol[pr.j] * w, vol[pr.i] * w)


def depth_gradient(pr: Pairs, vol) -> tuple[np.ndarray, np.ndarray]:
    _, cg, _ = constants(pr.dims, pr.hs)
    # (dW/dr)/r, zero for coincident particles where the direction is undefined
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(pr.r > 0, cg * (1.0 - pr.r / pr.hs) ** 2 / pr.r, 0.0)
    fx, fy = f * pr.dx, f * pr.dy
    # grad_i W_ij = f (x_i - x_j) and grad_j W_ji = -f (x_i - x_j)
    gx = pr.scatter(vol[pr.j] * fx, -vol[pr.i] * fx)
    gy = pr.scatter(vol[pr.j] * fy, -vol[pr.i] * fy)
    return gx, gy


def viscous_acceleration(pr: Pairs, vol, h, u, v, nu) -> tuple[np.ndarray, np.ndarray]:
    """(nu/h_i) sum_j V_j (U_j - U_i) lap W_ij, the viscous term of PHYSICS.md s. 5."""
    _, _, cl = constants(pr.dims, pr.hs)
    lap = cl * (1.0 - pr.r / pr.hs)
    du, dv = u[pr.j] - u[pr.i], v[pr.j] - v[pr.i]
    su = pr.scatter(vol[pr.j] * du * lap, -vol[pr.i] * du * lap)
    sv = pr.scatter(vol[pr.j] * dv * lap, -vol[pr.i] * dv * lap)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(h > 0, nu * su / h, 0.0), np.where(h > 0, nu * sv / h, 0.0)


def smoothing_length(vol, h, B, dims) -> float:
    a = float(np.mean(vol / h))
    return B * (a if dims == 1 else math.sqrt(a))


@dataclass
class State:
    """Fluid particles on one plane (positions along s and across y, in m)."""
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    vol: np.ndarray
    hs: float
    dt_prev: float | None = None
    t: float = 0.0
    h: np.ndarray | None = None
    ax: np.ndarray | None = None
    ay: np.ndarray | None = None
    pairs: int = 0


@dataclass(frozen=True)
class Params:
    dims: int
    B: float
    slope_deg: float = 10.0
    g: float = 9.81
    cfl: float = 0.1
    dt_max: float = 0.05
    dt_growth: float = 1.1


def initialise(st: State, pm: Params, tol=1e-12, max_iter=200) -> None:
    """Fixed point of depth and smoothing length, as the engine does at start-up."""
    for _ in range(max_iter):
        old = st.hs
        st.h = depth(Pairs(st.x, st.y, st.hs, pm.dims), st.vol)
        st.hs = smoothing_length(st.vol, st.h, pm.B, pm.dims)
        if abs(st.hs - old) <= tol * old:
            break
    st.h = depth(Pairs(st.x, st.y, st.hs, pm.dims), st.vol)


def step(st: State, pm: Params, dt_cap: float = math.inf) -> float:
    """Advance the state by one time step in place; returns dt."""
    theta = math.radians(pm.slope_deg)
    gs, gn = pm.g * math.sin(theta), pm.g * math.cos(theta)
    pr = Pairs(st.x, st.y, st.hs, pm.dims)
    st.pairs = pr.count_ordered()
    st.h = depth(pr, st.vol)
    c = float(np.max(np.sqrt(st.u**2 + st.v**2) + np.sqrt(np.maximum(gn * st.h, 0.0))))
    dt = pm.dt_max if c <= 0 else min(pm.cfl * st.hs / c, pm.dt_max)
    if st.dt_prev is not None:
        dt = min(dt, pm.dt_growth * st.dt_prev)
    dt_stable = dt
    dt = min(dt, dt_cap)
    gx, gy = depth_gradient(pr, st.vol)
    st.ax, st.ay = gs - gn * gx, -gn * gy
    u_new, v_new = st.u + dt * st.ax, st.v + dt * st.ay
    st.x = st.x + 0.5 * dt * (st.u + u_new)
    st.y = st.y + 0.5 * dt * (st.v + v_new)
    st.u, st.v = u_new, v_new
    st.dt_prev = dt_stable if dt == dt_cap and dt_cap < dt_stable else dt
    st.t += dt
    st.hs = smoothing_length(st.vol, st.h, pm.B, pm.dims)
    return dt


def from_simulation(sim) -> tuple[State, Params]:
    """Baseline state and parameters copied from an initialised dasph Simulation
    (frictionless, single plane, no ghosts or copies)."""
    p, nf = sim.p, sim.p.n_fluid
    if p.n != nf:
        raise ValueError("the baseline has no ghost walls")
    st = State(x=p.x[:nf].copy(), y=p.y[:nf].copy(), u=p.u[:nf].copy(), v=p.v[:nf].copy(),
               vol=p.vol[:nf].copy(), hs=sim.kernel.hs, dt_prev=sim.dt_prev, t=sim.t,
               h=p.h[:nf].copy())
    nm = sim.sc.numerics
    pm = Params(dims=sim.dims, B=sim.B, slope_deg=sim.sc.topography.seg_slope[0], g=sim.g,
                cfl=nm.cfl, dt_max=nm.dt_max, dt_growth=nm.dt_growth)
    return st, pm


if __name__ == "__main__":  # a quick demonstration on a random 2-D set
    rng = np.random.default_rng(0)
    n = 20000
    x, y = rng.uniform(0, 50, n), rng.uniform(0, 50, n)
    st = State(x=x, y=y, u=np.zeros(n), v=np.zeros(n), vol=np.full(n, 0.125), hs=1.4)
    pm = Params(dims=2, B=4.0)
    initialise(st, pm)
    import time
    t0 = time.perf_counter()
    dt = step(st, pm)
    print(f"{n} particles, l = {st.hs:.4f} m, dt = {dt:.3e} s, {st.pairs} ordered pairs, "
          f"{time.perf_counter() - t0:.3f} s per step")
