"""Physical terms: the scene decides which exist, and only those are computed.

Each term is an object with a name and the hooks the solver calls in order every
step (a term implements only the hooks it needs, and lists them in ``hooks``):

  ``begin_step(sim)``      before the neighbour search (ghost volumes of eq. 37);
  ``copies``               ``make_copies(sim)`` adds periodic copies to the sums;
  ``after_depth(sim)``     once the depths are summed (ghost wall depths);
  ``normal_stress(sim)``   adds to sigma_z / (rho h) (curvature);
  ``prepare(sim)``         dt-independent work (finishing the strain-rate sums);
  ``drive(sim, dt)``       adds accelerations to (ax, ay) (pressure, viscosity);
  ``resist(sim, dt)``      acts on the tentative velocity (basal friction);
  ``after_move(sim)``      after the positions move (walls, periodic sides, basin edge);
  ``after_step(sim, dt)``  once a step is accepted, whatever the integrator (pore pressure).

A term may also give the solver's one pair sweep buffers to fill (``gradient_buffers``,
``velocity_buffers``, ``viscous_buffers``), a time-step limit (``dt_limit``), room for
copies (``copy_capacity``), and names the arrays that follow the particles when these
are re-sorted (``per_particle``).

Gravity along the bed and the bed-normal gravity are always present (every
scene has g); everything else is assembled by :func:`assemble_terms` from the
scene, so a frictionless water scene has no earth-pressure or friction term and
allocates nothing for them.
"""
from __future__ import annotations

import math

import numpy as np

from . import engine
from .config import Scene, phi_eff, pore_diffusivity


class Term:
    name = "term"
    hooks = ()
    per_particle = ()  # attributes holding arrays (or tuples of arrays) over the fluid particles
    evolves = ()  # particle arrays besides x, y, u, v that the term changes within a step

    def setup(self, sim):
        """Allocate what the term needs (called again when the particle set changes)."""

    def permute(self, order):
        """Keep the per-particle arrays with their particles when these are re-ordered
        (the monitor reads them between steps)."""
        for name in self.per_particle:
            value = getattr(self, name)
            for a in (value if isinstance(value, tuple) else (value,)):
                a[:] = a[order]


class PressureGradient(Term):
    """Fluid pressure gradient, k = 1: a -= (sigma_z / rho h) grad h.  The gradient is
    summed together with the depth in the solver's one sweep (it asks for
    gradient_buffers)."""
    name = "pressure_gradient"
    hooks = ("drive",)
    per_particle = ("dhdx", "dhdy")

    def setup(self, sim):
        nf = sim.p.n_fluid
        self.dhdx, self.dhdy = np.zeros(nf), np.zeros(nf)

    def gradient_buffers(self):
        return self.dhdx, self.dhdy

    def drive(self, sim, dt):
        self.add_acceleration(sim, sim.ax, sim.ay)

    def add_acceleration(self, sim, ax, ay):
        """Adds the pressure acceleration (m/s^2) of the step's depth gradient to ax, ay: the
        solver's in drive, a diagnostic's between steps (diagnostics.lateral_forces)."""
        engine._core.add_hydrostatic_pressure(sim.gn, self.dhdx, self.dhdy, ax, ay, n=sim.p.n_fluid)


class EarthPressure(PressureGradient):
    """Strain-driven k_x, k_y between active and passive bounds (PHYSICS.md s. 6),
    pressure in the principal directions of motion."""
    name = "earth_pressure"

    def __init__(self, sc: Scene, bed):
        m = sc.material
        self.stiffness = m.stiffness
        self.cos2_int = math.cos(math.radians(m.phi_int)) ** 2
        phis = np.broadcast_to(np.asarray(m.phi_bed, float), (len(bed.lengths),))
        # mobilised basal friction, capped at phi_int (the bounds need phi_b <= phi_int)
        eff = np.array([min(phi_eff(p, m.r_u), m.phi_int) for p in phis])
        self.tan_b_zone = np.ascontiguousarray(np.tan(np.radians(eff)))
        self.edges = bed.zone_edges()

    def setup(self, sim):
        super().setup(sim)
        nf = sim.p.n_fluid
        self.grad = tuple(np.zeros(nf) for _ in range(4))
        self.tan_b = np.zeros(nf)

    hooks = ("prepare", "drive")
    per_particle = ("dhdx", "dhdy", "grad", "tan_b")
    evolves = ("kx", "ky")

    def velocity_buffers(self):
        """Where the solver's sweep puts the raw velocity-gradient sums (finished in prepare)."""
        return self.grad

    def prepare(self, sim):
        p = sim.p
        nf = p.n_fluid
        engine.velocity_gradient_from_sums(p.h, self.grad, nf)
        engine._core.motion_direction(p.u[:nf], p.v[:nf], p.ex[:nf], p.ey[:nf], n=nf)
        self.bound_friction(sim)

    def bound_friction(self, sim):
        """tan(phi_b) of the bounds at every fluid particle, into self.tan_b."""
        p = sim.p
        engine._core.zone_value(p.x[:p.n_fluid], len(self.tan_b_zone), self.edges, self.tan_b_zone,
                                self.tan_b, n=p.n_fluid)

    def update_k(self, sim, dt):
        """Strain-driven k_x, k_y, clipped to the bounds (PHYSICS.md s. 6)."""
        p = sim.p
        nf = p.n_fluid
        engine._core.earth_pressure_update(dt, self.stiffness, self.cos2_int, self.tan_b, p.ex[:nf], p.ey[:nf],
                                           *self.grad, p.kx[:nf], p.ky[:nf], n=nf)

    def bounds_now(self, sim, out):
        """The bounds (kx_act, kx_pass, ky_act, ky_pass) from self.tan_b and the current k_x, into out."""
        p = sim.p
        engine._core.earth_pressure_bounds(self.cos2_int, self.tan_b, p.kx[:p.n_fluid], *out, n=p.n_fluid)

    def drive(self, sim, dt):
        p = sim.p
        nf = p.n_fluid
        # the mass settling behind the closed gate is at rest, where k = 1 (PHYSICS.md s. 6);
        # k evolves from the release on
        if sim.gate_open:
            self.update_k(sim, dt)
        self.add_acceleration(sim, sim.ax, sim.ay)

    def add_acceleration(self, sim, ax, ay):
        """Adds the pressure acceleration with the current k_x, k_y in the principal directions;
        with per-particle lengths each kernel's term takes its own particle's coefficients
        (adaptive_smoothing::adaptive_pressure_sums: the plain k_i grad h_i is unstable there)."""
        p = sim.p
        nf = p.n_fluid
        if not sim.adaptive:
            engine._core.add_earth_pressure(sim.gn, p.kx[:nf], p.ky[:nf], p.ex[:nf], p.ey[:nf],
                                            self.dhdx, self.dhdy, ax, ay, n=nf)
            return
        cap = len(sim.ext["x"])
        if getattr(self, "pressure", None) is None or len(self.pressure[0]) != cap:
            self.pressure = tuple(np.zeros(cap) for _ in range(3))
        engine._core.earth_pressure_tensor(sim.gn, p.kx[:nf], p.ky[:nf], p.ex[:nf], p.ey[:nf],
                                           *(a[:nf] for a in self.pressure), n=nf)
        for a in self.pressure:
            sim.copy_values(a)
        n_all = sim.n_all
        engine.adaptive_pressure_sums(sim.nb, sim.all_particles("vol"), sim.all_particles("l"),
                                      sim.ext["omega"][:n_all], tuple(a[:n_all] for a in self.pressure),
                                      sim.kernel, ax, ay, nf, p.n)

    def bounds(self, sim):
        """(kx_act, kx_pass, ky_act, ky_pass) at every fluid particle now."""
        out = tuple(np.zeros(sim.p.n_fluid) for _ in range(4))
        self.bound_friction(sim)
        self.bounds_now(sim, out)
        return out


class EvolvingEarthPressure(EarthPressure):
    """Earth pressure of a scene whose pore pressure evolves: the paper's bounds from
    phi_eff, at each particle's own ratio.  tan(phi_eff) = (1 - r_u) tan(phi_bed) is
    written as the release's value times (1 - r_u) / (1 - r_u0), so that a ratio still at
    the release's value gives the constant-ratio bounds bit for bit; capped at phi_int."""

    def __init__(self, sc: Scene, bed):
        super().__init__(sc, bed)
        m = sc.material
        self.r0 = m.r_u
        phis = np.broadcast_to(np.asarray(m.phi_bed, float), (len(bed.lengths),))
        capped = np.array([phi_eff(p, m.r_u) > m.phi_int for p in phis])
        # zones capped at the release's ratio scale the uncapped value; the cap is tan(phi_int)
        uncapped = (1.0 - m.r_u) * np.tan(np.radians(phis))
        self.base_zone = np.ascontiguousarray(np.where(capped, uncapped, self.tan_b_zone))
        self.cap_zone = np.ascontiguousarray(np.where(capped, self.tan_b_zone, math.tan(math.radians(m.phi_int))))

    def setup(self, sim):
        super().setup(sim)
        self.cap = np.zeros(sim.p.n_fluid)

    per_particle = EarthPressure.per_particle + ("cap",)

    def bound_friction(self, sim):
        p = sim.p
        nf = p.n_fluid
        engine._core.zone_value(p.x[:nf], len(self.base_zone), self.edges, self.base_zone, self.tan_b, n=nf)
        engine._core.zone_value(p.x[:nf], len(self.cap_zone), self.edges, self.cap_zone, self.cap, n=nf)
        np.multiply(self.tan_b, (1.0 - p.r_u[:nf]) / (1.0 - self.r0), out=self.tan_b)
        np.minimum(self.tan_b, self.cap, out=self.tan_b)


class EffectiveStressEarthPressure(EarthPressure):
    """Earth pressure with Mohr-Coulomb bounds for the effective stress (material
    effective_stress): the total k = r_u + (1 - r_u) k', k' between the bounds for phi_int
    and the grains' basal friction phi_bed (capped at phi_int), at each particle's ratio
    (the constant r_u, or the evolving one)."""

    def __init__(self, sc: Scene, bed):
        super().__init__(sc, bed)
        m = sc.material
        phis = np.broadcast_to(np.asarray(m.phi_bed, float), (len(bed.lengths),))
        self.tan_b_zone = np.ascontiguousarray(np.tan(np.radians(np.minimum(phis, m.phi_int))))
        self.evolving = m.pore_pressure == "evolving"
        self.r_const = m.r_u

    def setup(self, sim):
        super().setup(sim)
        if not self.evolving:
            self.r_fixed = np.full(sim.p.n_fluid, self.r_const)

    def ratio(self, sim):
        return sim.p.r_u[:sim.p.n_fluid] if self.evolving else self.r_fixed

    def update_k(self, sim, dt):
        p = sim.p
        nf = p.n_fluid
        engine._core.effective_earth_pressure_update(dt, self.stiffness, self.cos2_int, self.tan_b, self.ratio(sim),
                                                     p.ex[:nf], p.ey[:nf], *self.grad, p.kx[:nf], p.ky[:nf], n=nf)

    def bounds_now(self, sim, out):
        p = sim.p
        engine._core.effective_earth_pressure_bounds(self.cos2_int, self.tan_b, self.ratio(sim), p.kx[:p.n_fluid],
                                                     *out, n=p.n_fluid)


class Viscosity(Term):
    """Newtonian viscous term (mu/rho) sum_j V_j (U_j - U_i) lap W / h_i."""
    name = "viscosity"
    hooks = ("drive",)
    per_particle = ("lap",)

    def __init__(self, sc: Scene):
        self.nu = sc.material.mu / sc.material.rho

    def setup(self, sim):
        nf = sim.p.n_fluid
        self.lap = (np.zeros(nf), np.zeros(nf))

    def viscous_buffers(self):
        """Where the solver's sweep puts the raw viscous sums (finished in drive)."""
        return self.lap

    def drive(self, sim, dt):
        engine.add_viscous_acceleration(self.nu, sim.p.h, self.lap, sim.ax, sim.ay, sim.p.n_fluid)

    def dt_limit(self, sim):
        return 0.125 * sim.min_length() ** 2 / self.nu


class ArtificialViscosity(Term):
    """Monaghan-type artificial viscosity (&numerics artificial_viscosity = alpha > 0;
    kernel_sums::artificial_viscosity_sums): a viscous pressure Pi_ij = -alpha cbar mu_ij / hbar
    between approaching particles, in the bracket of the symmetric pressure term, so that a
    bore (a flow running into its own deposit) has a dissipative width of a few smoothing
    lengths instead of particles passing through each other.  c = sqrt(k g_n h) with
    k = max(k_x, k_y, 1) as in the time step; ghosts (at rest) have k = 1 and g cos(theta) of
    their place, periodic copies their source's depth and wave speed.  With per-particle
    lengths (smoothing = 'particle') the same term with l_ij = (l_i + l_j)/2 in mu_ij and the
    mean of the pair's two kernel gradients, so that the pair forces stay equal and opposite
    (adaptive_smoothing::adaptive_artificial_viscosity).  Composed only when alpha > 0:
    without it nothing here exists."""
    name = "artificial_viscosity"
    hooks = ("drive",)
    eps = 0.01  # mu_ij = l v.r / (r^2 + eps l^2): keeps mu finite as r -> 0 (Monaghan 1992)

    def __init__(self, sc: Scene, bed):
        from .config import artificial_viscosity
        self.alpha = artificial_viscosity(sc)
        self.g = sc.scene.g
        self.bed = bed

    def setup(self, sim):
        p = sim.p
        nf, n = p.n_fluid, p.n
        # ghosts never move: the bed-normal gravity at their places once per particle set
        self.gn_ghost = np.zeros(n - nf)
        if n > nf:
            b = self.bed
            sin_t, cos_t = np.zeros(n - nf), np.zeros(n - nf)
            engine._core.bed_slope(np.ascontiguousarray(p.x[nf:]), b.tab_s0, b.tab_ds, b.theta_tab, sin_t, cos_t,
                                   n=n - nf)
            self.gn_ghost = self.g * cos_t
        self.h_all, self.c_all = np.zeros(0), np.zeros(0)

    def drive(self, sim, dt):
        p = sim.p
        nf, n, m = p.n_fluid, p.n, sim.n_all
        if len(self.h_all) < m:
            self.h_all, self.c_all = np.zeros(int(1.5 * m) + 16), np.zeros(int(1.5 * m) + 16)
        h, c = self.h_all[:m], self.c_all[:m]
        h[:n] = p.h[:n]
        c[:nf] = sim.wave_speed()
        c[nf:n] = np.sqrt(np.maximum(self.gn_ghost * p.h[nf:n], 0.0))
        sim.copy_values(h)  # periodic copies: their source's depth and wave speed
        sim.copy_values(c)
        u, v, vol = sim.all_particles("u"), sim.all_particles("v"), sim.all_particles("vol")
        if sim.adaptive:  # the pair-symmetric form, each pair once from the cells
            engine.adaptive_artificial_viscosity(sim.nb, u, v, vol, sim.all_particles("l"), h, c, sim.kernel,
                                                 self.alpha, self.eps, sim.ax, sim.ay, nf)
        else:
            engine.artificial_viscosity(sim.nb, u, v, vol, h, c, sim.kernel, self.alpha, self.eps, sim.ax, sim.ay, nf)

    def dt_limit(self, sim):
        """The viscous limit 0.125 l^2 / nu with the artificial viscosity's
        nu = alpha c l / 2 (its continuum limit in 1-D, docs/physics.md; smaller in 2-D):
        0.25 l / (alpha c_max); at cfl = 0.1 it binds only above alpha = 2.5."""
        c = sim.wave_speed()
        c_max = float(c.max()) if len(c) else 0.0
        return math.inf if c_max <= 0.0 else 0.25 * sim.min_length() / (self.alpha * c_max)


class Curvature(Term):
    """Centripetal part U_s^2 kappa of sigma_z on curved beds."""
    name = "curvature"
    hooks = ("normal_stress",)
    per_particle = ("kappa",)

    def __init__(self, bed):
        self.bed = bed

    def setup(self, sim):
        self.kappa = np.zeros(sim.p.n_fluid)

    def normal_stress(self, sim):
        p, b = sim.p, self.bed
        nf = p.n_fluid
        engine._core.bed_curvature(p.x[:nf], b.tab_s0, b.tab_ds, b.kappa_tab,
                                   self.kappa, n=nf)
        engine._core.add_centripetal(p.u[:nf], self.kappa, sim.gn, n=nf)


class BasalFriction(Term):
    """Voellmy basal resistance with static friction; the turbulent part is
    included when xi > 0 (listed then as the extra term 'turbulence'), in the
    reading of eq. 26 that &material turbulence names: 'hungr' g |U|^2/(xi h) or
    'printed' g_n |U|^2/xi (fortran/voellmy.f90; both routines take the same arguments)."""
    name = "basal_friction"
    hooks = ("resist",)
    per_particle = ("tan_phi", "u_trial", "v_trial")

    def __init__(self, sc: Scene, bed):
        m = sc.material
        phis = np.broadcast_to(np.asarray(m.phi_bed, float), (len(bed.lengths),))
        self.tan_zone = np.ascontiguousarray((1.0 - m.r_u) * np.tan(np.radians(phis)))
        self.edges = bed.zone_edges()
        self.inv_xi = 1.0 / m.xi if m.xi > 0 else 0.0
        self.g = sc.scene.g
        self.printed = m.turbulence == "printed"
        self.friction = engine._core.voellmy_friction_printed if self.printed else engine._core.voellmy_friction

    def setup(self, sim):
        nf = sim.p.n_fluid
        self.tan_phi = np.zeros(nf)
        # the tentative velocities the last resist acted on, and its dt (0: none yet), so that
        # accelerations() can replay it
        self.u_trial, self.v_trial = np.zeros(nf), np.zeros(nf)
        self.dt = 0.0

    def friction_coefficient(self, sim) -> np.ndarray:
        """tan(phi_eff) at every fluid particle now (into self.tan_phi)."""
        p = sim.p
        engine._core.zone_value(p.x[:p.n_fluid], len(self.tan_zone), self.edges, self.tan_zone,
                                self.tan_phi, n=p.n_fluid)
        return self.tan_phi

    def resist(self, sim, dt):
        p = sim.p
        nf = p.n_fluid
        self.u_trial[:], self.v_trial[:], self.dt = p.u[:nf], p.v[:nf], dt
        self.friction(dt, self.g, self.inv_xi, sim.gn, p.h[:nf], self.friction_coefficient(sim), p.u[:nf], p.v[:nf],
                      n=nf)

    def accelerations(self, sim):
        """((ax, ay) Coulomb, (ax, ay) turbulent): the accelerations (m/s^2) the last resist
        applied to each fluid particle, from the same routine replayed on the same tentative
        velocities, first without the turbulent part (1/xi = 0) and then with it; zero before
        the first step."""
        nf = sim.p.n_fluid
        if self.dt == 0.0:
            return (np.zeros(nf), np.zeros(nf)), (np.zeros(nf), np.zeros(nf))
        stages = []
        for inv_xi in (0.0, self.inv_xi):
            u, v = self.u_trial.copy(), self.v_trial.copy()
            self.friction(self.dt, self.g, inv_xi, sim.gn, sim.p.h[:nf], self.tan_phi, u, v, n=nf)
            stages.append((u, v))
        (uc, vc), (ut, vt) = stages
        return (((uc - self.u_trial) / self.dt, (vc - self.v_trial) / self.dt),
                ((ut - uc) / self.dt, (vt - vc) / self.dt))


class PorePressureFriction(BasalFriction):
    """Voellmy friction at each particle's own pore-pressure ratio (pore_pressure =
    'evolving'): tan(phi_eff) = (1 - r_u) tan(phi_bed), the same product as the constant
    ratio's, so a ratio that has not changed gives the constant-ratio friction bit for bit."""

    def __init__(self, sc: Scene, bed):
        super().__init__(sc, bed)
        phis = np.broadcast_to(np.asarray(sc.material.phi_bed, float), (len(bed.lengths),))
        self.tan_zone = np.ascontiguousarray(np.tan(np.radians(phis)))

    def friction_coefficient(self, sim) -> np.ndarray:
        p = sim.p
        nf = p.n_fluid
        engine._core.zone_value(p.x[:nf], len(self.tan_zone), self.edges, self.tan_zone, self.tan_phi, n=nf)
        np.multiply(self.tan_phi, 1.0 - p.r_u[:nf], out=self.tan_phi)
        return self.tan_phi


class PorePressure(Term):
    """Basal pore pressure that relaxes by vertical diffusion (eq. 44; fortran/pore_pressure.f90):
    each particle's ratio r_u = p_b / sigma_z decays toward the hydrostatic rho_fluid / rho at
    the slowest mode's rate pi^2 D / (4 h^2) of its own depth, exactly over every accepted
    step.  It evolves from the release on (the gate opening): while the mass settles behind
    a closed gate the release's ratio holds.  The ratio lives on the particles
    (Particles.r_u), so it follows them through re-sorting, the gate's removal, the
    hand-over and checkpoints; periodic copies need none (no pair sum reads it)."""
    name = "pore_pressure"
    hooks = ("after_step",)

    def __init__(self, sc: Scene):
        m = sc.material
        self.diffusivity = pore_diffusivity(m)
        self.r_hydro = m.rho_fluid / m.rho

    def after_step(self, sim, dt):
        if not sim.gate_open:
            return
        p = sim.p
        nf = p.n_fluid
        engine._core.relax_pore_pressure(dt, self.diffusivity, self.r_hydro, p.h[:nf], p.r_u[:nf], n=nf)


class GhostWalls(Term):
    """Ghost back wall and gate: depth = kernel-weighted mean fluid depth (eq. 36),
    volume V = V_initial h_ghost / h_initial (eq. 37).  The new volumes take effect
    at the start of the next step, so every sum of a step sees the same volumes.

    The ghosts continue the fluid's depth field through the wall (no spurious
    gradient at its face), but a continued depth field exerts no force on a particle
    that gravity drives into the wall; on a slope such particles would seep through.
    So the wall faces are also kinematic: a fluid particle that would cross a face is
    reflected back inside with its velocity component into the wall removed (an
    inelastic wall), which is how "no fluid particle may cross a wall" is guaranteed."""
    name = "walls"
    hooks = ("begin_step", "after_depth", "after_move")

    def __init__(self, sc: Scene, faces: dict):
        self.faces = faces  # wall id -> (s of the face, +1 if fluid lies downslope of it)

    def setup(self, sim):
        self.hbar = np.zeros(sim.p.n)
        self.pending = False
        self.present = [(s, side) for wid, (s, side) in self.faces.items() if np.any(sim.p.wall == wid)]

    def after_move(self, sim):
        p = sim.p
        nf = p.n_fluid
        x, u = p.x[:nf], p.u[:nf]
        for s_face, side in self.present:
            # a particle that crossed a face is reflected back inside (not stacked on the
            # face, where coincident particles would have no mutual pressure) and loses its
            # velocity into the wall
            if side > 0 and x.min() < s_face:      # back wall: fluid lies downslope
                held = x < s_face
                x[held] = 2.0 * s_face - x[held]
                np.maximum(u, 0.0, out=u, where=held)
            elif side < 0 and x.max() > s_face:    # gate: fluid lies upslope
                held = x > s_face
                x[held] = 2.0 * s_face - x[held]
                np.minimum(u, 0.0, out=u, where=held)

    def begin_step(self, sim):
        p = sim.p
        nf = p.n_fluid
        if self.pending:
            np.multiply(p.h[nf:], p.v_initial / p.h_initial, out=p.vol[nf:])
            self.pending = False

    def after_depth(self, sim):
        p = sim.p
        nf, n = p.n_fluid, p.n
        if n == nf:
            return
        engine.fluid_mean_depth(sim.nb, nf, n, nf, p.h, sim.neighbour_kernel(), self.hbar)
        p.h[nf:] = self.hbar[nf:]
        self.pending = True


def periodic_end(sc: Scene) -> float:
    """s up to which the channel sides are periodic: the mouth, or &boundaries periodic_until
    where the confinement continues past it (the confined free field)."""
    b = sc.boundaries
    return sc.topography.channel_end if b.periodic_until is None else b.periodic_until


class PeriodicSides(Term):
    """Periodic channel sides for s < periodic_end (PHYSICS.md s. 8): copies of the
    particles within one support of a side, shifted by the width, join the sums;
    fluid that crosses a side reappears at the other."""
    name = "periodic_sides"
    hooks = ("copies", "after_move")

    def __init__(self, sc: Scene):
        t = sc.topography
        self.s_end = periodic_end(sc)
        self.y_lo, self.y_hi = -0.5 * t.channel_width, 0.5 * t.channel_width
        self.src = np.zeros(1, np.int32)    # copies' sources (+i: shifted by +k w, -i: by -k w) ...
        self.image = np.zeros(1, np.int32)  # ... and their k (>1 where a support is wider than the channel)
        self.wrapped = 0

    def copy_capacity(self, sim):
        # a band one support wide on each side (and further images for a support wider than
        # the channel), with room to spare
        p = sim.p
        return int(4 * p.n * sim.copy_margin() / (self.y_hi - self.y_lo)) + 64

    def make_copies(self, sim) -> int:
        p = sim.p
        margin = sim.copy_margin()
        while True:
            ncopy = engine._core.periodic_sources(p.x, p.y, self.s_end, self.y_lo, self.y_hi, margin,
                                                  self.src, self.image, n=p.n, cap=len(self.src))
            if ncopy <= len(self.src):
                break
            self.src = np.zeros(int(1.5 * ncopy) + 16, np.int32)
            self.image = np.zeros_like(self.src)
        sim.grow_copies(ncopy)
        n = p.n
        ext = sim.ext
        m = n + ncopy
        if ncopy:
            engine._core.fill_periodic_copies(n, self.src[:ncopy], self.image[:ncopy], self.y_hi - self.y_lo,
                                              ext["x"][:m], ext["y"][:m], ext["vol"][:m], ext["u"][:m], ext["v"][:m])
        return ncopy

    def after_move(self, sim):
        p = sim.p
        nf = p.n_fluid
        self.wrapped += engine._core.periodic_wrap(p.x[:nf], sim.backup["x"], p.y[:nf], self.s_end, self.y_lo,
                                                   self.y_hi, n=nf)


class BasinEdge(Term):
    """Upstream edge of the basin beside the channel mouth.

    Outside the channel walls upstream of the mouth there is no bed (the facility's
    runout pad starts at the mouth).  Material that spreads back there is held on
    the mouth line s = channel_end: its position is clamped to the line and an
    upstream velocity component is removed (an inelastic edge).  Reported: how many
    particles were held at least once (held_particles, their identities) and how many
    hold events there were (held: a particle caught on one step; one particle resting
    against the line is caught on many steps).  Material
    "spreads back there" when it was past the mouth at the step's start; channel
    material that crosses a side wall is wrapped by the periodic sides instead.
    """
    name = "basin_edge"
    hooks = ("after_move",)

    def __init__(self, sc: Scene):
        t = sc.topography
        self.s_end = t.channel_end
        self.half = 0.5 * t.channel_width
        self.held = 0
        self.held_particles = []   # identities of the particles held at least once

    def after_move(self, sim):
        p = sim.p
        nf = p.n_fluid
        # the positions at the step's start tell material coming back from the basin (held
        # here) from channel material crossing a side wall (wrapped by the periodic sides)
        caught = engine._core.hold_at_basin_edge(p.x[:nf], sim.backup["x"], p.y[:nf], p.u[:nf], self.s_end,
                                                 self.half, n=nf)
        if caught:
            self.held += caught
            on_line = (p.x[:nf] == self.s_end) & (sim.backup["x"] >= self.s_end) & (np.abs(p.y[:nf]) > self.half)
            self.held_particles = sorted(set(self.held_particles) | set(p.ident[:nf][on_line].tolist()))


def assemble_terms(sc: Scene, bed, dims: int) -> list[Term]:
    """The terms this scene calls for in a phase of dimension dims, in the order the
    solver applies them."""
    m, b = sc.material, sc.boundaries
    terms: list[Term] = []
    if b.back_wall or b.gate:
        from .scene import wall_faces
        terms.append(GhostWalls(sc, wall_faces(sc)))
    if dims == 2 and b.periodic_sides:
        terms.append(PeriodicSides(sc))
        if periodic_end(sc) <= sc.topography.channel_end:  # confined past the mouth: no basin beside it
            terms.append(BasinEdge(sc))
    if bed.has_curvature:
        terms.append(Curvature(bed))
    evolving = m.pore_pressure == "evolving"
    if not m.earth_pressure:
        terms.append(PressureGradient())
    elif m.effective_stress:
        terms.append(EffectiveStressEarthPressure(sc, bed))
    else:
        terms.append(EvolvingEarthPressure(sc, bed) if evolving else EarthPressure(sc, bed))
    if m.rheology == "viscous":
        terms.append(Viscosity(sc))
    if (sc.numerics.artificial_viscosity or 0.0) > 0.0:  # absent or 0: the paper's method, nothing computed
        terms.append(ArtificialViscosity(sc, bed))
    if m.rheology == "voellmy":
        terms.append(PorePressureFriction(sc, bed) if evolving else BasalFriction(sc, bed))
    if evolving:
        terms.append(PorePressure(sc))
    return terms


def active_names(sc: Scene, bed, terms) -> list[str]:
    """Names of the active physical terms, for the log and the output metadata."""
    names = ["gravity"]
    if not bed.is_plane:
        names.append("variable_slope")
    for t in terms:
        if isinstance(t, EarthPressure):
            names += ["pressure_gradient", "earth_pressure"]
            if isinstance(t, EffectiveStressEarthPressure):
                names.append("effective_stress_bounds")
        elif isinstance(t, GhostWalls):
            if sc.boundaries.back_wall:
                names.append("back_wall")
            if sc.boundaries.gate:
                names.append("gate")
        else:
            names.append(t.name)
        if isinstance(t, BasalFriction) and t.inv_xi > 0:
            names.append("turbulence")
    return names
