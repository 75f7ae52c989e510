"""Analytic dam-break references (PHYSICS.md s. 10) and the error norm E."""
from __future__ import annotations

import math

import numpy as np

from .config import Scene, phi_eff


def ritter_depth(x, t, h0, g=9.81):
    """Frictionless dam break (Ritter 1892), dam at x = 0 at t = 0 (m)."""
    x = np.asarray(x, float)
    c0 = math.sqrt(g * h0)
    if t <= 0:
        return np.where(x < 0, h0, 0.0)
    h = (2 * c0 - x / t) ** 2 / (9 * g)
    return np.where(x <= -c0 * t, h0, np.where(x >= 2 * c0 * t, 0.0, h))


def ritter_velocity(x, t, h0, g=9.81):
    x = np.asarray(x, float)
    c0 = math.sqrt(g * h0)
    u = 2.0 / 3.0 * (c0 + x / t)
    return np.where(x <= -c0 * t, 0.0, np.where(x >= 2 * c0 * t, 0.0, u))


def mangeney_params(h0, theta_deg, delta_deg, g=9.81):
    th, de = math.radians(theta_deg), math.radians(delta_deg)
    gn = g * math.cos(th)
    c0 = math.sqrt(gn * h0)
    m0 = gn * (math.tan(th) - math.tan(de))
    return gn, c0, m0


def mangeney_depth(x, t, h0, theta_deg, delta_deg, g=9.81):
    """Frictional dam break on an incline (Mangeney et al. 2000): Ritter in a frame
    accelerating at m0 = g cos(theta) (tan(theta) - tan(delta)) (m)."""
    gn, c0, m0 = mangeney_params(h0, theta_deg, delta_deg, g)
    x = np.asarray(x, float)
    if t <= 0:
        return np.where(x < 0, h0, 0.0)
    xi = x / t
    h = (2 * c0 - xi + 0.5 * m0 * t) ** 2 / (9 * gn)
    return np.where(xi <= 0.5 * m0 * t - c0, h0, np.where(xi >= 0.5 * m0 * t + 2 * c0, 0.0, h))


def mangeney_velocity(x, t, h0, theta_deg, delta_deg, g=9.81):
    gn, c0, m0 = mangeney_params(h0, theta_deg, delta_deg, g)
    xi = np.asarray(x, float) / t
    u = 2.0 / 3.0 * (c0 + xi + m0 * t)
    return np.where(xi <= 0.5 * m0 * t - c0, m0 * t, np.where(xi >= 0.5 * m0 * t + 2 * c0, 0.0, u))


def stoker_state(h0, h1, g=9.81):
    """Wet-bed dam break (Stoker 1957): still water h0 at x < 0 and h1 (0 < h1 < h0) at x > 0.
    Returns (h_m, u_m, S): the depth and velocity between the rarefaction and the bore, and the
    bore's speed.  The rarefaction keeps the Riemann invariant u + 2 sqrt(g h) = 2 c0, so
    u_m = 2 (c0 - c_m); mass and momentum across a bore running into still water h1 give
    S = sqrt(g h_m (h_m + h1) / (2 h1)) and u_m = S (1 - h1 / h_m).  Their difference is
    solved for h_m in (h1, h0) by Brent's method."""
    from scipy.optimize import brentq
    if not 0.0 < h1 < h0:
        raise ValueError(f"Stoker's dam break needs 0 < h1 < h0, got h0 = {h0}, h1 = {h1}")
    c0 = math.sqrt(g * h0)

    def bore_speed(hm):
        return math.sqrt(g * hm * (hm + h1) / (2.0 * h1))

    def mismatch(hm):
        return 2.0 * (c0 - math.sqrt(g * hm)) - bore_speed(hm) * (1.0 - h1 / hm)

    hm = brentq(mismatch, h1, h0, xtol=1e-15, rtol=1e-15)
    return hm, bore_speed(hm) * (1.0 - h1 / hm), bore_speed(hm)


def stoker_depth(x, t, h0, h1, g=9.81):
    """Depth of Stoker's wet-bed dam break at time t (dam at x = 0 at t = 0; m): h0 for
    x <= -c0 t, the rarefaction (2 c0 - x/t)^2 / (9 g) up to x = (u_m - c_m) t, h_m up to the
    bore at x = S t, h1 beyond."""
    x = np.asarray(x, float)
    if t <= 0:
        return np.where(x < 0, h0, h1)
    hm, um, S = stoker_state(h0, h1, g)
    c0, cm = math.sqrt(g * h0), math.sqrt(g * hm)
    xi = x / t
    fan = (2 * c0 - xi) ** 2 / (9 * g)
    return np.where(xi <= -c0, h0, np.where(xi <= um - cm, fan, np.where(xi <= S, hm, h1)))


def stoker_velocity(x, t, h0, h1, g=9.81):
    x = np.asarray(x, float)
    hm, um, S = stoker_state(h0, h1, g)
    c0, cm = math.sqrt(g * h0), math.sqrt(g * hm)
    xi = x / t
    return np.where(xi <= -c0, 0.0, np.where(xi <= um - cm, 2.0 / 3.0 * (c0 + xi), np.where(xi <= S, um, 0.0)))


class DamBreak:
    """One analytic reference: depth(x, t) and the wave region at time t."""

    def __init__(self, kind, h0, g=9.81, theta_deg=0.0, delta_deg=0.0):
        self.kind, self.h0, self.g = kind, h0, g
        self.theta, self.delta = theta_deg, delta_deg
        if kind == "ritter":
            self.c0, self.m0 = math.sqrt(g * h0), 0.0
        else:
            _, self.c0, self.m0 = mangeney_params(h0, theta_deg, delta_deg, g)

    def depth(self, x, t):
        if self.kind == "ritter":
            return ritter_depth(x, t, self.h0, self.g)
        return mangeney_depth(x, t, self.h0, self.theta, self.delta, self.g)

    def velocity(self, x, t):
        if self.kind == "ritter":
            return ritter_velocity(x, t, self.h0, self.g)
        return mangeney_velocity(x, t, self.h0, self.theta, self.delta, self.g)

    def wave_region(self, t):
        """[tail, front] of the wave: x from -c0 t to 2 c0 t, shifted by m0 t^2 / 2."""
        shift = 0.5 * self.m0 * t * t
        return shift - self.c0 * t, shift + 2 * self.c0 * t


def error_norm(depth_fn, ref: DamBreak, t, n=4001):
    """E = int |h - h_exact| dx / (h0 3 c0 t) over the wave region [-c0 t, 2 c0 t].

    depth_fn(x) evaluates the SPH depth (the kernel sum) at points x.  The
    integral runs over the wave region (the part the finite reservoir cannot
    feel yet) by the trapezoidal rule on n points.
    """
    a, b = ref.wave_region(t)
    x = np.linspace(a, b, n)
    err = np.abs(depth_fn(x) - ref.depth(x, t))
    return float(np.trapezoid(err, x) / (ref.h0 * 3 * ref.c0 * t))


def analytic_reference(sc: Scene) -> DamBreak | None:
    """The scene's analytic dam break, if it names one (&scene analytic)."""
    kind = sc.scene.analytic
    if kind == "none":
        return None
    theta = sc.topography.seg_slope[0]
    delta = sc.material.phi_bed[0] if sc.material.phi_bed else 0.0
    if kind == "mangeney":
        delta = phi_eff(delta, sc.material.r_u)
    return DamBreak(kind, sc.release.depth, sc.scene.g, theta, delta)
