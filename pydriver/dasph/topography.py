"""Bed profile z(s) made of straight segments joined by kinks, circular arcs or
splines, extruded across y.

The profile is described in bed (arc-length) coordinates: segment k has length
L_k along the bed and inclination theta_k (downslope positive).  A transition
centred on the joint between segments k and k+1 spans an arc length
R |dtheta| (half on each side of the joint):
  * 'arc':    theta varies linearly in s, i.e. a circular arc of radius R;
  * 'spline': theta follows a cubic smoothstep over the same length, so the
              curvature rises and falls continuously (peak 1.5/R);
  * 'kink':   theta jumps at the joint (no curvature term is computed).
Curvature sign: kappa = -d theta/ds, positive where the bed is concave (the
slope flattens downstream).  With that sign sigma_z = rho h (g cos theta +
U_s^2 kappa) grows in a concave transition, as the centripetal acceleration of
a particle following the bed requires (PHYSICS.md writes kappa = d theta/ds; for
theta measured as the downslope inclination the physical sign is the one used
here).  Beyond its ends the first and last segments extend indefinitely.
"""
from __future__ import annotations

import math

import numpy as np

from .config import InputError


class BedProfile:
    """Slope and curvature along s, tabulated for the Fortran core."""

    table_step = 0.01  # m; table spacing for theta(s) and kappa(s)

    def __init__(self, topo, path="<scene>"):
        self.lengths = np.asarray(topo.seg_length, float)
        self.slopes = np.radians(np.asarray(topo.seg_slope, float))
        self.s_start = float(topo.s_start)
        self.s_end = self.s_start + float(self.lengths.sum())
        self.joints = self.s_start + np.cumsum(self.lengths)[:-1]
        self.transition = topo.transition
        self.dtheta = np.diff(self.slopes)
        if topo.transition == "kink":
            self.half = np.zeros_like(self.dtheta)
        else:
            self.half = 0.5 * topo.radius * np.abs(self.dtheta)
        # transitions must fit inside their segments
        for k in range(len(self.dtheta)):
            room_up = self.lengths[k] - (self.half[k - 1] if k > 0 else 0.0)
            room_dn = self.lengths[k + 1] - (self.half[k + 1] if k + 1 < len(self.half) else 0.0)
            if self.half[k] > min(room_up, room_dn) + 1e-12:
                raise InputError(path, "topography", "radius",
                                 f"the transition at joint {k + 1} (s = {self.joints[k]:.3f} m) needs "
                                 f"{2 * self.half[k]:.3f} m of bed but its segments leave only "
                                 f"{2 * min(room_up, room_dn):.3f} m; reduce radius or lengthen the segments")
        self.is_plane = bool(np.all(np.abs(self.dtheta) < 1e-15))
        self.has_curvature = (not self.is_plane) and topo.transition != "kink"
        self._tabulate()

    # -- profile functions (vectorised) -------------------------------------------------
    def _ramps(self, s):
        s = np.atleast_1d(np.asarray(s, float))
        ramp = np.zeros((len(self.dtheta), len(s)))
        dramp = np.zeros_like(ramp)
        for k, (sj, a) in enumerate(zip(self.joints, self.half)):
            if a == 0.0:
                ramp[k] = (s >= sj).astype(float)
                continue
            t = np.clip((s - (sj - a)) / (2 * a), 0.0, 1.0)
            inside = (t > 0) & (t < 1)
            if self.transition == "arc":
                ramp[k] = t
                dramp[k] = np.where(inside, 1.0 / (2 * a), 0.0)
            else:  # spline
                ramp[k] = t * t * (3 - 2 * t)
                dramp[k] = np.where(inside, 6 * t * (1 - t) / (2 * a), 0.0)
        return ramp, dramp

    def theta(self, s):
        """Bed inclination (rad, downslope positive) at s."""
        ramp, _ = self._ramps(s)
        return self.slopes[0] + self.dtheta @ ramp

    def kappa(self, s):
        """Along-slope curvature (1/m), positive where the bed is concave."""
        _, dramp = self._ramps(s)
        return -(self.dtheta @ dramp)

    def elevation(self, s):
        """Horizontal distance X(s) and elevation z(s) of the bed (m), X = z = 0 at s = 0."""
        s = np.atleast_1d(np.asarray(s, float))
        lo = min(float(s.min()), 0.0)
        hi = max(float(s.max()), 0.0)
        grid = np.linspace(lo, hi, max(2, int((hi - lo) / self.table_step) + 2))
        th = self.theta(grid)
        X = np.concatenate([[0], np.cumsum(0.5 * (np.cos(th[1:]) + np.cos(th[:-1])) * np.diff(grid))])
        Z = np.concatenate([[0], -np.cumsum(0.5 * (np.sin(th[1:]) + np.sin(th[:-1])) * np.diff(grid))])
        X0, Z0 = np.interp(0.0, grid, X), np.interp(0.0, grid, Z)
        return np.interp(s, grid, X) - X0, np.interp(s, grid, Z) - Z0

    # -- tables for the core ---------------------------------------------------------------
    def _tabulate(self):
        if self.is_plane:
            self.tab_s0, self.tab_ds = self.s_start, 1.0
            self.theta_tab = np.array([self.slopes[0]])
            self.kappa_tab = np.array([0.0])
            return
        m = int(math.ceil((self.s_end - self.s_start) / self.table_step)) + 1
        grid = self.s_start + self.table_step * np.arange(m)
        self.tab_s0, self.tab_ds = self.s_start, self.table_step
        self.theta_tab = np.ascontiguousarray(self.theta(grid))
        self.kappa_tab = np.ascontiguousarray(self.kappa(grid))

    def zone_edges(self):
        """Segment boundaries along s (friction zones are the segments)."""
        return np.ascontiguousarray(self.joints if len(self.joints) else np.zeros(1))
