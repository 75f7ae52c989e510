"""The time loop: composes the Fortran core and the scene's terms.

One evaluation of the accelerations at positions x (PHYSICS.md ss. 3-7):
  1. the terms' `begin_step` and `copies` hooks (ghost volumes, periodic copies), then
     cell lists at the current positions (support l);
  2. one sweep over the pairs, straight from the cells (engine.pair_sums): depths
     h = sum V W (fluid), the depth gradient, and the velocity-gradient and viscous sums
     the terms ask for; then the terms' `after_depth` hooks (ghost wall depths);
  3. bed slope at each particle (skipped on a single plane), sigma_z/(rho h) = g cos
     theta plus the terms' `normal_stress` hooks (curvature);
  4. `prepare` hooks (finish the sweep's sums: strain rates), gravity along the bed and
     the `drive` hooks: the acceleration a.
One step (integrator = 'leapfrog', the default): dt = min(cfl l / max(|U| + sqrt(k g_n h)),
term limits, growth * dt_prev, dt_max), stopping with StepFailure below dt_min; a kick
U += dt/2 a then the `resist` hooks over dt/2; the drift x += dt U and the `after_move`
hooks (walls, periodic sides, basin edge); the evaluation at the new positions (with l
extrapolated over the step); the closing kick.  That evaluation opens the next step.
With 'central' (eq. 39) or 'symplectic' the evaluation comes first, then U' = U + dt a,
`resist` over dt, x += dt (U + U')/2 or x += dt U'.  A step that produces a non-finite
value is undone and retried with half the step; below dt_min the run stops
(StepFailure) with the offending particles saved.  Once the step is accepted, the
`after_step` hooks (state that relaxes over the step taken, whatever the integrator: the
basal pore pressure).  After the step l = B mean(V/h) (1-D)
or B sqrt(mean(V/h)) (2-D); every 25 steps the fluid particles are re-sorted by cell
(memory locality), their per-particle results with them.
"""
from __future__ import annotations

import math
import time

import numpy as np

from . import engine
from .config import InputError, Scene
from .scene import Particles, WALL_GATE, build_particles, cross_lattice, extrude, start_dims
from .terms import Term, active_names, assemble_terms
from .topography import BedProfile


class StepFailure(RuntimeError):
    """The step could not be made finite above dt_min."""

    def __init__(self, message, t, bad):
        super().__init__(message)
        self.t, self.bad = t, bad


class Simulation:
    """A scene's particles, terms and time loop (quasi-2-D: dims = 1)."""

    def __init__(self, sc: Scene, particles: Particles | None = None, *, initialise: bool = True):
        self.sc = sc
        self.dims = start_dims(sc)
        self.g = sc.scene.g
        self.bed = BedProfile(sc.topography, sc.path)
        self.p = particles if particles is not None else build_particles(sc, self.dims)
        if particles is None:
            self._check_release()
        self.terms: list[Term] = assemble_terms(sc, self.bed, self.dims)
        self.active = active_names(sc, self.bed, self.terms)
        if sc.scene.handover:
            self.active.append("handover")
        self.handover_pending = sc.scene.handover
        self.handover_time = None
        self.handover_slices = None  # (slices, their spacing dy, the 2-D kernel's length over dy)
        nm = sc.numerics
        self.B = nm.B_channel if self.handover_pending else nm.B
        self.cfl = nm.cfl
        self.integrator = nm.integrator
        self.adaptive = nm.smoothing == "particle"
        self.dt_min, self.dt_max, self.dt_growth = nm.dt_min, nm.dt_max, nm.dt_growth
        self.kernel = engine.Kernel(nm.kernel, self.dims, self.B * self.p.spacing)
        self.nb = engine.Neighbours()
        self.t = -sc.boundaries.settle_time if sc.boundaries.gate else 0.0
        self.steps = 0
        self.rejected = 0
        # per-particle lengths: the most fluid particles of one evaluation whose length met the
        # cap (L_CAP) or whose Newton iteration did not converge (length_status -1, -2)
        self.lengths_capped_max = self.lengths_unconverged_max = 0
        self.dt_prev = None
        self.gate_open = not sc.boundaries.gate
        self._hooks = {}
        self._allocate()
        if initialise:
            self.initialise_depth()

    # -- set-up -------------------------------------------------------------------------------
    def _check_release(self):
        """The release must fit its storage: on the bed and, in a periodic channel, inside the
        channel's walls and upstream of its mouth (a box is checked by config.validate; this
        catches release files, whose extent is known only once they are read)."""
        sc, p = self.sc, self.p
        if sc.release.kind != "file":
            return
        t, nf = sc.topography, p.n_fluid
        half_ds = 0.5 * sc.release.spacing
        s_lo, s_hi = float(p.x[:nf].min()) - half_ds, float(p.x[:nf].max()) + half_ds
        if s_lo < self.bed.s_start - 1e-9 or s_hi > self.bed.s_end + 1e-9:
            raise InputError(sc.path, "release", "file",
                             f"the release spans s = {s_lo:g} .. {s_hi:g} m, off the bed "
                             f"(s = {self.bed.s_start:g} .. {self.bed.s_end:g} m)")
        if self.dims == 2 and sc.boundaries.periodic_sides:
            half = 0.5 * t.channel_width
            y_out = float(np.abs(p.y[:nf]).max()) + half_ds
            if y_out > half + 1e-9:
                raise InputError(sc.path, "release", "file",
                                 f"the release reaches |y| = {y_out:g} m, beyond the periodic channel's walls "
                                 f"(|y| <= {half:g} m)")
            if s_hi > t.channel_end + 1e-9:
                raise InputError(sc.path, "release", "file",
                                 f"the release reaches s = {s_hi:g} m, past the channel mouth "
                                 f"(channel_end = {t.channel_end:g} m); periodic sides hold only inside the channel")

    def _allocate(self):
        """Work buffers sized by the particle set (reallocated when it changes).

        Positions, volumes and velocities live in buffers with room for periodic
        copies after the particles' own entries; the particle arrays are views of
        their first n entries, so the sums see [fluid | ghosts | copies] without a copy.
        """
        p = self.p
        nf, n = p.n_fluid, p.n
        if self.adaptive:
            self._initial_lengths()
        self._extend(n + self._copy_capacity())
        self.n_all = n
        self.ax, self.ay, self.gn = np.zeros(nf), np.zeros(nf), np.zeros(nf)
        self.sin_t, self.cos_t = np.zeros(nf), np.zeros(nf)
        # what a rejected step restores: the motion, what the terms evolve in a step, and the
        # per-particle lengths (the retry's Newton iterations start from the step's own)
        evolved = [k for t in self.terms for k in t.evolves] + (["l"] if self.adaptive else [])
        self.backup = {k: np.zeros(nf) for k in dict.fromkeys(["x", "y", "u", "v", *evolved])}
        self._ghost_volumes = np.zeros(n - nf)
        self.u_old, self.v_old = np.zeros(nf), np.zeros(nf)
        for t in self.terms:
            t.setup(self)
        self._hooks = {h: [t for t in self.terms if h in t.hooks]
                       for h in ("begin_step", "copies", "after_depth", "normal_stress", "prepare", "drive", "resist",
                                 "after_move", "after_step")}
        self._slope_done = False
        self._gradient_term = next((t for t in self.terms if hasattr(t, "gradient_buffers")), None)
        self._velocity_buffers = next((t.velocity_buffers() for t in self.terms if hasattr(t, "velocity_buffers")),
                                      None)
        self._viscous_buffers = next((t.viscous_buffers() for t in self.terms if hasattr(t, "viscous_buffers")), None)
        self.bed_state()  # so that diagnostics read before the next step see this particle set's bed
        self._dt_limits = [t for t in self.terms if hasattr(t, "dt_limit")]
        self._kick_ready = False  # leapfrog: accelerations at the current positions not yet evaluated
        self.l_history = None     # leapfrog: (measured l, step) before the last, for extrapolating l

    L_CAP = 5.0  # a particle's smoothing length is at most L_CAP times the reference (global) length

    def _initial_lengths(self):
        """Per-particle lengths: a new set starts from the reference length (the Newton
        iteration of the first depth sum makes them consistent); ghosts keep
        B (V_initial / h_initial)^(1/D), eq. 37's plan area, since their V/h is that ratio."""
        p, nf = self.p, self.p.n_fluid
        if p.l is None or len(p.l) != p.n:
            p.l = np.full(p.n, self.kernel.hs)
        p.l[nf:] = self.B * (p.v_initial / p.h_initial) ** (1.0 / self.dims)
        self.omega = np.ones(p.n)
        self.length_status = np.zeros(nf, np.int32)

    def _copy_capacity(self) -> int:
        return max((t.copy_capacity(self) for t in self.terms if hasattr(t, "copy_capacity")), default=0)

    def grow_copies(self, needed: int):
        """Enlarge the buffers so that `needed` periodic copies fit."""
        n = self.p.n
        if n + needed > len(self.ext["x"]):
            self._extend(n + int(1.5 * needed) + 16)

    def _extend(self, cap: int):
        """Buffers of cap entries for positions, volumes and velocities; the particle
        arrays become views of their first n entries (the copies follow them)."""
        p, n = self.p, self.p.n
        self.ext = {}
        for name in ("x", "y", "vol", "u", "v") + (("l",) if self.adaptive else ()):
            buf = np.zeros(cap)
            buf[:n] = getattr(p, name)
            setattr(p, name, buf[:n])
            self.ext[name] = buf
        if self.adaptive:  # the grad-h factor of every particle and copy (1 for ghosts)
            buf = np.ones(cap)
            buf[:n] = self.omega[:n]
            self.omega = buf[:n]
            self.ext["omega"] = buf

    def make_copies(self) -> None:
        """The terms' periodic copies after the particles' own entries (n_all in all)."""
        self.n_all = self.p.n
        for t in self._hooks["copies"]:
            self.n_all = self.p.n + t.make_copies(self)
        if self.adaptive:
            self.copy_lengths()

    def copy_lengths(self) -> None:
        """Periodic copies carry their source's smoothing length and grad-h factor."""
        for name in ("l", "omega"):
            self.copy_values(self.ext[name])

    def copy_values(self, buf: np.ndarray) -> None:
        """buf[n:n_all], the periodic copies' entries, from their sources' entries."""
        n = self.p.n
        for t in self._hooks["copies"]:
            src = np.abs(t.src[: self.n_all - n]) - 1
            buf[n: self.n_all] = buf[src]

    def max_support(self) -> float:
        """The largest kernel support of the fluid (m)."""
        if not self.adaptive:
            return self.kernel.support
        return self.kernel.support_factor * float(self.p.l[: self.p.n_fluid].max())

    # periodic copies reach this much beyond the largest support, so that the lengths' Newton
    # step (which starts from the last step's lengths and moves them far less) stays inside
    COPY_HEADROOM = 1.03

    def copy_margin(self) -> float:
        """How far from a periodic side particles are copied (m): the largest support, with
        headroom for per-particle lengths (checked after their iteration, _adaptive_sums),
        rounded up to a power of 1.1 there: copies beyond every support have no pairs, and a
        margin that changes only when the supports grow past a step of it keeps the copies
        the same set from step to step (it served the neighbour lists' reuse, now gone; kept
        because dropping it moves the periodic per-particle runs at round-off, for no measured
        gain)."""
        if not self.adaptive:
            return self.max_support()
        m = self.max_support() * self.COPY_HEADROOM
        margin = 1.1 ** math.ceil(math.log(m) / math.log(1.1))
        return margin if margin >= m else 1.1 * margin

    def min_length(self) -> float:
        """The smallest smoothing length of the fluid (m)."""
        return float(self.p.l[: self.p.n_fluid].min()) if self.adaptive else self.kernel.hs

    def neighbour_kernel(self) -> engine.Kernel:
        """The kernel of the step's neighbour set (particles, ghosts and copies, as binned in
        self.nb): with per-particle lengths each one's own."""
        if not self.adaptive:
            return self.kernel
        return engine.Kernel(self.kernel.name, self.dims, self.kernel.hs, self.all_particles("l"))

    def point_kernel(self) -> engine.Kernel:
        """The kernel for sums at points over the fluid particles (p.x[:n_fluid], ...):
        with per-particle lengths each particle's own."""
        if not self.adaptive:
            return self.kernel
        return engine.Kernel(self.kernel.name, self.dims, self.kernel.hs, self.p.l[: self.p.n_fluid])

    def all_particles(self, name: str) -> np.ndarray:
        """Particles and their periodic copies (the neighbours of the sums)."""
        return self.ext[name][: self.n_all]

    def replace_particles(self, p: Particles):
        """Swap in a new particle set (gate removal, hand-over) and resize buffers."""
        self.p = p
        self.nb.forget()
        self._allocate()

    def initialise_depth(self, tol=1e-12, max_iter=200):
        """Fixed point of depth and smoothing length at start-up."""
        for _ in range(max_iter):
            hs_old = self.kernel.hs
            self.neighbours_and_depth()
            self.kernel.hs = self.smoothing_length()
            if abs(self.kernel.hs - hs_old) <= tol * hs_old:
                break
        self.neighbours_and_depth()
        self.sort_by_cell()  # the pairs-once sums scatter: neighbours close in memory from the first step
        self.neighbours_and_depth()
        self.l0 = self.l_measured = self.kernel.hs

    # -- step pieces ---------------------------------------------------------------------------
    def neighbours_and_depth(self, begin: bool = True):
        """The step's neighbours and pair sums; begin = False keeps the ghost volumes as
        they are (a rejected step evaluating its start again)."""
        p = self.p
        for t in self._hooks["begin_step"] if begin else ():
            t.begin_step(self)
        self.make_copies()
        if self.adaptive:
            self._adaptive_sums()
            for t in self._hooks["after_depth"]:
                t.after_depth(self)
            return
        self.nb.bin_for_sums(self.all_particles("x"), self.all_particles("y"), p.n, self.kernel.support)
        self.depth_length = self.kernel.hs  # the l of the depths p.h
        # every pair sum of the step in one sweep: the depth, its gradient, and the velocity
        # and viscous sums of the terms that ask for them
        nf = p.n_fluid
        grad = self._gradient_term.gradient_buffers() if self._gradient_term else (np.empty(nf), np.empty(nf))
        engine.pair_sums(self.nb, self.all_particles("u"), self.all_particles("v"), self.all_particles("vol"),
                         self.kernel, p.h, *grad, nt=nf, velocity=self._velocity_buffers,
                         viscous=self._viscous_buffers)
        for t in self._hooks["after_depth"]:
            t.after_depth(self)

    def _adaptive_sums(self):
        """Per-particle lengths and the step's pair sums with them (adaptive_smoothing):
        the cells from the reference length, each fluid particle's l and depth by Newton
        from its last l, the copies' l from their sources, each cell's reach from the
        supports, then the depth gradient (grad-h corrected) and the velocity and viscous
        sums, straight from the cells."""
        p, nf = self.p, self.p.n_fluid
        margin = self.copy_margin()  # the periodic copies' reach (make_copies)
        while True:
            x, y, vol = self.all_particles("x"), self.all_particles("y"), self.all_particles("vol")
            l = self.all_particles("l")
            self.nb.bin_for_sums(x, y, nf, self.kernel.support, strips=False)
            engine.particle_lengths(self.nb, vol, self.kernel, self.B, l, p.h, self.omega, self.length_status, nf,
                                    self.L_CAP * self.kernel.hs)
            st = self.length_status[:nf]
            self.lengths_capped_max = max(self.lengths_capped_max, int(np.count_nonzero(st == -1)))
            self.lengths_unconverged_max = max(self.lengths_unconverged_max, int(np.count_nonzero(st == -2)))
            if not self._hooks["copies"] or self.max_support() <= margin:
                break
            # a support grew past the copies: copy again with the new lengths, and iterate again
            # (more neighbours only shorten the lengths, so once is enough)
            self.make_copies()
            margin = self.copy_margin()
        self.copy_lengths()
        self.nb.adaptive_reach(self.kernel.support_factor * l)
        self.depth_length = self.kernel.hs
        grad = self._gradient_term.gradient_buffers() if self._gradient_term else (np.empty(nf), np.empty(nf))
        engine.adaptive_pair_sums(self.nb, self.all_particles("u"), self.all_particles("v"), vol, l,
                                  self.ext["omega"][: self.n_all], self.kernel, *grad, nt=nf,
                                  velocity=self._velocity_buffers, viscous=self._viscous_buffers)

    def smoothing_length(self) -> float:
        p = self.p
        a = engine._core.mean_plan_spacing(p.vol[: p.n_fluid], p.h[: p.n_fluid], n=p.n_fluid)
        return self.B * (a if self.dims == 1 else math.sqrt(a))

    def bed_state(self):
        p, b = self.p, self.bed
        nf = p.n_fluid
        if not (b.is_plane and self._slope_done):
            engine._core.bed_slope(p.x[:nf], b.tab_s0, b.tab_ds, b.theta_tab,
                                   self.sin_t, self.cos_t, n=nf)
            self._slope_done = True
        engine._core.bed_normal_gravity(self.g, self.cos_t, self.gn, n=nf)
        for t in self._hooks["normal_stress"]:
            t.normal_stress(self)

    def stable_dt(self) -> float:
        p = self.p
        nf = p.n_fluid
        if self.adaptive:  # each particle's own length over its own signal speed
            crossing = engine._core.min_crossing_time(p.l[:nf], p.u[:nf], p.v[:nf], p.kx[:nf], p.ky[:nf],
                                                      self.gn, p.h[:nf], n=nf)
            dt = min(self.cfl * crossing, self.dt_max)
        else:
            c = engine._core.max_signal_speed(p.u[:nf], p.v[:nf], p.kx[:nf], p.ky[:nf], self.gn,
                                              p.h[:nf], n=nf)
            dt = self.dt_max if c <= 0 else min(self.cfl * self.kernel.hs / c, self.dt_max)
        for t in self._dt_limits:
            dt = min(dt, t.dt_limit(self))
        if self.dt_prev is not None:
            dt = min(dt, self.dt_growth * self.dt_prev)
        return dt

    def _save(self):
        p, nf = self.p, self.p.n_fluid
        for k, buf in self.backup.items():
            buf[:] = getattr(p, k)[:nf]
        self._ghost_volumes[:] = p.vol[nf:]

    def _restore(self):
        p, nf = self.p, self.p.n_fluid
        for k, buf in self.backup.items():
            getattr(p, k)[:nf] = buf
        if self.integrator == "leapfrog":  # the accelerations of the step's start again
            p.vol[nf:] = self._ghost_volumes
            self.kernel.hs = self.l_measured
            self._accelerations(0.0, begin=False)

    def _finite(self, names=("x", "y", "u", "v")) -> bool:
        p, nf = self.p, self.p.n_fluid
        return all(engine._core.count_nonfinite(getattr(p, k)[:nf], n=nf) == 0 for k in names)

    def _accelerations(self, dt_k, begin=True):
        """Everything the kicks need at the current positions: depths and sums, bed state,
        then a = gravity along the bed + the drive terms; dt_k is the step over which the
        earth-pressure coefficients evolve (0 for a fresh evaluation of the same state)."""
        p, nf = self.p, self.p.n_fluid
        self.neighbours_and_depth(begin)
        self.bed_state()
        for t in self._hooks["prepare"]:
            t.prepare(self)
        engine._core.set_gravity(self.g, self.sin_t, self.ax, self.ay, n=nf)
        for t in self._hooks["drive"]:
            t.drive(self, dt_k)
        self._kick_ready = True

    def _kick(self, dt):
        """U += dt a, then the basal resistance over dt (it can stop a particle, never
        reverse it)."""
        p, nf = self.p, self.p.n_fluid
        engine._core.predict_velocity(dt, self.ax, self.ay, p.u[:nf], p.v[:nf], n=nf)
        for t in self._hooks["resist"]:
            t.resist(self, dt)

    def _predicted_length(self, dt) -> float:
        """The smoothing length at the end of a step of dt, extrapolated linearly from the
        last two measured (B mean(V/h) of the depths at the two last positions).  Using the
        last measured value alone lags l by one step, an error of first order in dt; the
        extrapolation makes it second order, as the leapfrog is."""
        l_now = self.l_measured
        if self.l_history is None:
            return l_now
        l_before, dt_before = self.l_history
        return l_now + (l_now - l_before) * dt / dt_before

    def _after_move(self):
        for t in self._hooks["after_move"]:
            t.after_move(self)

    def _advance(self, dt) -> bool:
        """One step of dt from the saved state; False if it made a position or velocity
        non-finite (the step is then retried)."""
        p, nf = self.p, self.p.n_fluid
        if self.integrator == "leapfrog":
            # kick-drift-kick: the accelerations at the new positions close this step and
            # open the next (one evaluation per step)
            self._kick(0.5 * dt)
            engine._core.drift_positions(dt, p.u[:nf], p.v[:nf], p.x[:nf], p.y[:nf], n=nf)
            self._after_move()
            if not self._finite():  # no evaluation at non-finite positions
                return False
            self.kernel.hs = self._predicted_length(dt)
            self._accelerations(dt)
            self._kick(0.5 * dt)
            return self._finite(("u", "v"))  # the positions have not moved since
        engine._core.set_gravity(self.g, self.sin_t, self.ax, self.ay, n=nf)
        for t in self._hooks["drive"]:
            t.drive(self, dt)
        if self.integrator == "symplectic":
            self._kick(dt)
            engine._core.drift_positions(dt, p.u[:nf], p.v[:nf], p.x[:nf], p.y[:nf], n=nf)
        else:
            self.u_old[:] = p.u[:nf]
            self.v_old[:] = p.v[:nf]
            self._kick(dt)
            engine._core.advance_positions(dt, self.u_old, self.v_old, p.u[:nf], p.v[:nf],
                                           p.x[:nf], p.y[:nf], n=nf)
        self._after_move()
        return self._finite()

    def step(self, dt_cap: float = math.inf) -> float:
        """One time step, at most dt_cap long; returns the step taken."""
        leapfrog = self.integrator == "leapfrog"
        if not leapfrog:
            self.neighbours_and_depth()
            self.bed_state()
        elif not self._kick_ready:
            self._accelerations(0.0)
        dt_stable = self.stable_dt()
        if dt_stable < self.dt_min:
            bad = self._fast_particles()
            raise StepFailure(f"the stable time step {dt_stable:.3g} s fell below dt_min = {self.dt_min:g} s at "
                              f"t = {self.t:.6g} s ({len(bad['index'])} particles faster than cfl l / dt_min = "
                              f"{self.cfl * self.kernel.hs / self.dt_min:.3g} m/s)", self.t, bad)
        dt = min(dt_stable, dt_cap)
        if not leapfrog:
            for t in self._hooks["prepare"]:
                t.prepare(self)
        self._save()
        while True:
            if self._advance(dt):
                break
            self._restore()
            self.rejected += 1
            dt *= 0.5
            dt_stable = dt
            if dt < self.dt_min:
                bad = self._nonfinite_particles(dt * 2)
                raise StepFailure(f"a step halved to {dt:.3g} s, below dt_min = {self.dt_min:g} s, still made "
                                  f"{len(bad['index'])} particles non-finite at t = {self.t:.6g} s", self.t, bad)
        for t in self._hooks["after_step"]:
            t.after_step(self, dt)
        # growth is limited relative to the stable step, not to a step shortened for output
        self.dt_prev = dt_stable if dt == dt_cap and dt_cap < dt_stable else dt
        self.t += dt
        self.steps += 1
        self.kernel.hs = self.smoothing_length()
        if leapfrog:
            self.l_history = (self.l_measured, dt)
            self.l_measured = self.kernel.hs
        if self.steps % self.reorder_every == 0:
            self.sort_by_cell()
        return dt

    reorder_every = 25  # steps between re-sorting the fluid particles by cell

    def sort_by_cell(self):
        """Re-sort the fluid particles in cell order, so that neighbours are close in
        memory (the order of the sums changes, deterministically)."""
        nf = self.p.n_fluid
        cells = self.nb.cell_of[:nf]
        if np.all(cells[1:] >= cells[:-1]):
            return
        order = np.argsort(cells, kind="stable")
        self.p.reorder_fluid(order)
        self.nb.permute_targets(order)
        # the step's per-particle results go with their particles: the monitor reads them
        # before the next step recomputes them, and the leapfrog's first kick uses them
        # (the backup and u_old, v_old are written afresh within each step: not needed)
        for a in (self.sin_t, self.cos_t, self.gn, self.ax, self.ay):
            a[:] = a[order]
        for t in self.terms:
            t.permute(order)

    def _nonfinite_particles(self, dt):
        """State (before the step) of the particles a failed step made non-finite."""
        p, nf = self.p, self.p.n_fluid
        self._advance(dt)
        bad = ~(np.isfinite(p.x[:nf]) & np.isfinite(p.u[:nf]) & np.isfinite(p.v[:nf]) & np.isfinite(p.y[:nf]))
        self._restore()
        return self._particle_state(np.flatnonzero(bad), dt)

    def _fast_particles(self):
        """Particles whose signal speed |U| + sqrt(k g_n h) alone needs a step below dt_min
        (all of them if a term's own limit is the cause)."""
        p, nf = self.p, self.p.n_fluid
        with np.errstate(invalid="ignore"):
            c = np.hypot(p.u[:nf], p.v[:nf]) + self.wave_speed()
        idx = np.flatnonzero(~(self.cfl * self.kernel.hs / c >= self.dt_min))
        return self._particle_state(idx if len(idx) else np.arange(nf), self.dt_min)

    def wave_speed(self) -> np.ndarray:
        """sqrt(k g_n h) of the fluid particles with k = max(k_x, k_y, 1) (m/s): the signal
        speed of the step limit and of the artificial viscosity."""
        p, nf = self.p, self.p.n_fluid
        c = np.empty(nf)
        engine._core.wave_speed(p.kx[:nf], p.ky[:nf], self.gn, p.h[:nf], c, n=nf)
        return c

    def _particle_state(self, idx, dt):
        p = self.p
        return {"index": idx, "ident": p.ident[idx].copy(), "s": p.x[idx].copy(), "y": p.y[idx].copy(),
                "u": p.u[idx].copy(), "v": p.v[idx].copy(), "h": p.h[idx].copy(), "V": p.vol[idx].copy(),
                "dt": dt}

    # -- checkpoints -------------------------------------------------------------------------------
    # term state that outlives a step (everything else a term holds is recomputed every step)
    _TERM_STATE = {"walls": ("pending",), "periodic_sides": ("wrapped",), "basin_edge": ("held", "held_particles")}
    _SCALARS = ("t", "steps", "rejected", "dt_prev", "dims", "B", "gate_open", "handover_pending",
                "handover_time", "handover_slices", "l0", "l_measured", "l_history", "depth_length",
                "lengths_capped_max", "lengths_unconverged_max")

    def state(self) -> dict:
        """Everything needed to continue this run bit for bit, between two steps: the
        particle arrays, the clock and step history, the smoothing length, the phase
        (dims, gate, hand-over) and the terms' counters.  Arrays are copies."""
        p = self.p
        out = {f"p_{name}": np.array(getattr(p, name)) for name in p.array_names()}
        out.update(p_n_fluid=p.n_fluid, p_spacing=p.spacing, p_v_initial=p.v_initial, p_h_initial=p.h_initial,
                   hs=self.kernel.hs, active=list(self.active))
        out.update({k: getattr(self, k) for k in self._SCALARS})
        out["terms"] = {t.name: {a: getattr(t, a) for a in self._TERM_STATE.get(t.name, ())} for t in self.terms}
        # leapfrog: the accelerations at the current positions open the next step
        out["kick_ready"] = self._kick_ready
        if self._kick_ready:
            out.update(kick_ax=self.ax.copy(), kick_ay=self.ay.copy(), kick_gn=self.gn.copy())
        return out

    @classmethod
    def from_state(cls, sc: Scene, state: dict) -> "Simulation":
        """The simulation `state()` described, for the same scene."""
        from .scene import STATE_ARRAYS, scene_arrays
        arrays = {name: np.array(state[f"p_{name}"]) for name in STATE_ARRAYS + scene_arrays(sc)}
        p = Particles(n_fluid=int(state["p_n_fluid"]), spacing=float(state["p_spacing"]),
                      v_initial=float(state["p_v_initial"]), h_initial=float(state["p_h_initial"]), **arrays)
        sim = cls(sc, p, initialise=False)
        if state["dims"] != sim.dims:  # past the hand-over: the 2-D phase's terms and set-up
            # (its dimension and B first: the set-up gives the ghosts B (V/h)^(1/D) of the phase)
            sim.dims, sim.B = int(state["dims"]), float(state["B"])
            sim.terms = assemble_terms(sc, sim.bed, sim.dims)
            sim.replace_particles(p)
        for k in cls._SCALARS:
            setattr(sim, k, state[k])
        sim.kernel = engine.Kernel(sc.numerics.kernel, sim.dims, float(state["hs"]))
        sim.active = list(state["active"])
        for t in sim.terms:
            for a, v in state["terms"].get(t.name, {}).items():
                setattr(t, a, v)
        if state.get("kick_ready"):
            sim.ax[:], sim.ay[:], sim.gn[:] = state["kick_ax"], state["kick_ay"], state["kick_gn"]
            sim._kick_ready = True
        return sim

    # -- events ------------------------------------------------------------------------------------
    def open_gate(self):
        """Remove the gate's ghosts (dam break)."""
        p = self.p
        self.replace_particles(p.select(p.wall != WALL_GATE))
        self.gate_open = True
        self.dt_prev = None

    def hand_over(self):
        """Quasi-2-D to quasi-3-D (PHYSICS.md s. 8): extrude every particle across the
        channel, switch to 2-D kernels and the periodic sides."""
        y_lat, dy = cross_lattice(self.sc)
        p3 = extrude(self.p, y_lat, dy)
        p3.l = None  # the 2-D lengths start afresh from the 2-D reference length
        self.dims = 2
        self.B = self.sc.numerics.B
        self.kernel = engine.Kernel(self.sc.numerics.kernel, 2, self.B * self.p.spacing)
        self.terms = assemble_terms(self.sc, self.bed, 2)
        names = active_names(self.sc, self.bed, self.terms) + ["handover"]
        self.active = list(dict.fromkeys(self.active + names))
        self.replace_particles(p3)
        self.initialise_depth()
        self.dt_prev = None
        self.handover_pending = False
        self.handover_time = self.t
        # the 2-D kernel's length in slice spacings: below SLICES_RESOLVED the slices are too
        # few for it (docs/validation.md, "Why the two free fields part at 10 m")
        self.handover_slices = (len(y_lat), dy, self.kernel.hs / dy)

    def front(self) -> float:
        """Most downstream fluid position along s (m)."""
        return float(self.p.x[: self.p.n_fluid].max())

    def check_events(self):
        """Events decided by the state: the hand-over when the front reaches the channel end."""
        if self.handover_pending and self.gate_open and self.front() >= self.sc.topography.channel_end:
            self.hand_over()

    # -- diagnostics -------------------------------------------------------------------------------
    def max_speed(self) -> float:
        """Largest fluid speed |U| (m/s)."""
        p, nf = self.p, self.p.n_fluid
        return float(engine._core.max_speed(p.u[:nf], p.v[:nf], n=nf))

    def kinetic_energy(self) -> float:
        p, nf = self.p, self.p.n_fluid
        rho = self.sc.material.rho
        return float(0.5 * rho * np.sum(p.vol[:nf] * (p.u[:nf] ** 2 + p.v[:nf] ** 2)))

    def energy(self) -> dict:
        """Energy of the fluid at the current positions (J; J/m in a quasi-2-D phase):
        kinetic 0.5 rho V |U|^2, potential rho V g z_b(s) of the bed under each particle
        (z_b = 0 at s = 0) and internal 0.5 rho g cos(theta) V h, the potential of the
        column above the bed (h from a fresh depth sum; the particles and the step's
        results are not touched, the periodic copies are rebuilt).  On a plane the frictionless equations conserve their sum; where the
        slope varies the pressure -g_n grad h has no potential and the sum changes by
        0.5 rho V h dg_n along each path (docs/physics.md)."""
        p, nf = self.p, self.p.n_fluid
        rho, g = self.sc.material.rho, self.g
        self.make_copies()
        nb = engine.Neighbours()
        h = np.zeros(nf)
        if self.adaptive:  # each particle's own length, consistent with this depth sum
            nb.bin_for_sums(self.all_particles("x"), self.all_particles("y"), nf, self.kernel.support, strips=False)
            l = self.all_particles("l").copy()
            engine.particle_lengths(nb, self.all_particles("vol"), self.kernel, self.B, l, h, np.ones(nf),
                                    np.zeros(nf, np.int32), nf, self.L_CAP * self.kernel.hs)
        else:
            nb.build(self.all_particles("x"), self.all_particles("y"), nf, self.kernel.support)
            engine.depth_sum(nb, self.all_particles("vol"), self.kernel, h, nt=nf)
        sin_t, cos_t = np.zeros(nf), np.zeros(nf)
        b = self.bed
        engine._core.bed_slope(p.x[:nf], b.tab_s0, b.tab_ds, b.theta_tab, sin_t, cos_t, n=nf)
        V = p.vol[:nf]
        return {"kinetic": self.kinetic_energy(),
                "potential": float(rho * g * np.sum(V * self._bed_elevation(p.x[:nf]))),
                "internal": float(0.5 * rho * g * np.sum(cos_t * V * h))}

    def _bed_elevation(self, s) -> np.ndarray:
        """z_b(s) = -int_0^s sin(theta) ds for the slope the core uses (its table, theta
        linear between nodes, clamped beyond the ends), integrated in closed form:
        over a length L on which theta grows by d from a, the drop is
        L sin(a + d/2) sinc(d/2)."""
        b = self.bed
        s = np.asarray(s, float)
        th = b.theta_tab
        if len(th) == 1:
            return -math.sin(th[0]) * s

        def drop(a, d, length):
            return length * np.sin(a + 0.5 * d) * np.sinc(0.5 * d / math.pi)

        if not hasattr(self, "_z_nodes"):
            z = np.concatenate([[0.0], -np.cumsum(drop(th[:-1], np.diff(th), b.tab_ds))])
            z0 = self._z_at(0.0, z, drop)
            self._z_nodes = z - z0
        return self._z_at(s, self._z_nodes, drop)

    def _z_at(self, s, z_nodes, drop):
        b = self.bed
        th = b.theta_tab
        t = (np.asarray(s, float) - b.tab_s0) / b.tab_ds
        k = np.clip(np.floor(t).astype(int), 0, len(th) - 2)
        frac = np.clip(t - k, 0.0, 1.0)
        d = th[k + 1] - th[k]
        z = z_nodes[k] - drop(th[k], d * frac, frac * b.tab_ds)
        lo, hi = t < 0, t > len(th) - 1
        z = np.where(lo, z_nodes[0] - math.sin(th[0]) * t * b.tab_ds, z)
        return np.where(hi, z_nodes[-1] - math.sin(th[-1]) * (t - len(th) + 1) * b.tab_ds, z)

    def depth_at(self, s, y=None) -> np.ndarray:
        """Kernel-sum depth of the fluid at points (s, y) (m)."""
        p, nf = self.p, self.p.n_fluid
        s = np.asarray(s, float)
        y = np.zeros_like(s) if y is None else np.asarray(y, float)
        x = np.ascontiguousarray(p.x[:nf])
        yy = np.ascontiguousarray(p.y[:nf])
        return engine.depth_at_points(s.ravel(), y.ravel(), x, yy,
                                      np.ascontiguousarray(p.vol[:nf]), self.point_kernel()).reshape(s.shape)

    def run_until(self, t_stop: float, on_step=None, stop_when=None) -> None:
        """Step to t_stop (exactly), or until stop_when(sim) is true."""
        while self.t < t_stop - 1e-12:
            self.step(t_stop - self.t)
            self.check_events()
            if on_step is not None:
                on_step(self)
            if stop_when is not None and stop_when(self):
                return
