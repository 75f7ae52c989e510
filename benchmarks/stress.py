"""Numerical stress cases: thin fronts, a pile at rest over a long time, slopes from 0 to
60 deg, an abrupt slope change, very high Froude numbers, many crossings of periodic
seams, the gate-opening shock, large volumes with many particles, extreme material
values and a requested time step far too large.

Each case runs a Simulation and measures what must hold for any input: no non-finite
value, the fluid volume (relative change), the kinetic energy, and the total energy

    E = sum 0.5 rho V |U|^2 + sum rho V g z_b(s) + sum 0.5 rho g cos(theta) V h - W_n

(kinetic, potential of the bed under each particle, internal = potential of the column
above the bed; Simulation.energy).  W_n accounts for the one energy source of the
depth-averaged equations as PHYSICS.md writes them: the pressure -g_n grad h has no
potential where g_n varies along s, so a particle carried to a steeper or gentler bed
changes its internal energy by 0.5 rho V h dg_n without work; W_n sums those changes
step by step (zero on a plane).  Without friction E is conserved by the equations; the
discretisation adds a small drift (the depth and gradient kernels are not a derivative
pair, and the explicit velocity update adds energy at a rate ~ (omega dt)^2), measured
here against the scale KE_max + E_internal(0), the energy that changes form.  Where the
slope varies, gravity and g_n are sampled at a particle's position at the start of a
step, so a particle that crosses a change of slope during a step gets the wrong slope's
work for part of it; that is bounded by the slope budget sum rho V g |d sin(theta)| |ds|
over the steps that crossed one, which the check adds to the tolerance (it vanishes on a
plane and is first order in the step where the slope jumps).

The USGS head box (usgs_head_box_settling): a Voellmy mass on a slope steeper than its
mobilised friction, leaning on a closed gate, slumps toward it at a few tenths of a m/s and
comes to rest.  With eq. 39's central update (U* = U + dt a(x), x += dt (U + U*)/2, which
multiplies the energy of an oscillation of frequency omega by 1 + (omega dt)^2 / 2 per step,
a gain rate 0.5 omega (omega dt) that at fixed cfl grows as 1/l with resolution) a wave about
1.5 smoothing lengths long grows instead (7.4 m/s after 1 s at cfl 0.1 and 752 particles;
0.58 m/s at cfl 0.05, 0.39 m/s and decaying at cfl 0.025): Coulomb friction on a moving
mass is a constant force and does not damp it.  The default leapfrog and the first-order
symplectic update settle it; the central variant is kept in the full set as a known
instability (reported, not counted).

Energy drift by integrator: every frictionless case also runs under each of the three
integrators (`integrator_cases`); `make stress` prints the drift of each, the test suite
checks each against the same tolerance.

`tests/test_stress.py` runs every case coarse (scale 'quick', well under a minute);
`python benchmarks/stress.py` (`make stress`) runs finer and longer versions ('full')
and prints the measurements; `--json FILE` stores them.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dasph import engine
from dasph.config import build_scene
from dasph.solver import Simulation

ENERGY_TOLERANCE = 0.005     # E may grow by at most 0.5 % of KE_max + E_internal(0) (plus the slope budget)
VOLUME_TOLERANCE = 1e-12     # relative
REST_TOLERANCE = 1e-9        # m: largest displacement of a pile that must stay at rest


@dataclass
class Case:
    name: str
    scene: dict
    t_end: float
    frictionless: bool = True     # the energy check applies (friction and viscosity only remove energy)
    at_rest: bool = False         # nothing may move
    setup: callable = None        # sim -> None, after construction
    gate_at: float | None = None  # the gate opens at this time (the clock restarts at 0 there)
    files: dict = field(default_factory=dict)  # release files to write: name -> text
    known_unstable: str = ""      # a measured instability this case exposes (reported, not hidden)


def _plane(slope, length=4000.0):
    return {"seg_length": [length], "seg_slope": [slope], "s_start": -length / 2}


def _pile_csv(dims, spacing):
    """A pile whose free surface slopes at 0.3 (1-D) or 0.25 (2-D), gentler than its friction."""
    if dims == 1:
        s = np.arange(-10.0, 10.0, spacing) + spacing / 2
        h = np.clip(np.minimum(s + 10.0, 10.0 - s) * 0.3, 0, 1.5)
        return "s,h\n" + "\n".join(f"{a:.9f},{b:.9f}" for a, b in zip(s, h)) + "\n"
    g = np.arange(-2.0, 2.0, spacing) + spacing / 2
    S, Y = np.meshgrid(g, g, indexing="ij")
    h = np.clip(0.25 * (2.0 - np.maximum(np.abs(S), np.abs(Y))), 0, 0.3)
    keep = h > 0
    return "s,y,h\n" + "\n".join(f"{a:.9f},{b:.9f},{c:.9f}" for a, b, c in zip(S[keep], Y[keep], h[keep])) + "\n"


def _drift_sideways(speed):
    def setup(sim):
        sim.p.v[: sim.p.n_fluid] = speed
    return setup


def cases(scale: str = "quick") -> list[Case]:
    """The stress cases; 'full' is finer (more particles) and longer."""
    full = scale == "full"
    f = 2 if full else 1              # resolution factor
    T = 4.0 if full else 1.0          # duration factor
    threads = 0 if full else 1        # the quick cases are too small to gain from threads
    out = []

    def one_d(name, slope=0.0, depth=1.0, length=20.0, spacing=0.1, t=2.0, rheology="frictionless",
              material=None, numerics=None, topography=None, release=None, boundaries=None, **kw):
        rel = {"s_min": -length, "s_max": 0.0, "depth": depth, "spacing": spacing / f, **(release or {})}
        sc = {"scene": {"dims": 1, "t_end": t * T}, "material": {"rheology": rheology, **(material or {})},
              "topography": topography or _plane(slope), "release": rel,
              "boundaries": boundaries or {}, "numerics": {"B": 10.0, **(numerics or {})}}
        add(Case(name, sc, t * T, **kw))

    def add(case):
        case.scene.setdefault("numerics", {})["threads"] = threads
        out.append(case)


    # thin fronts: a dam break whose front thins to the lone-particle depth floor
    one_d("thin_front_1d", depth=1.0, length=20.0, spacing=0.1, t=8.0, boundaries={"back_wall": True})
    add(Case("thin_front_2d", {
        "scene": {"dims": 2, "t_end": 3.0 * T}, "material": {"rheology": "frictionless"},
        "topography": _plane(0.0, 400.0),
        "release": {"s_min": -1.0, "s_max": 1.0, "y_min": -1.0, "y_max": 1.0, "depth": 0.5, "spacing": 0.1 / f},
        "numerics": {"B": 4.0}}, 3.0 * T))
    # a pile gentler than its friction angle stays exactly at rest, for a long time
    for dims, sp, t, mat in ((1, 0.1, 30.0, {"phi_bed": [30.0]}),
                             (2, 0.1, 5.0, {"phi_bed": [35.0], "earth_pressure": True, "phi_int": 38.0})):
        add(Case(f"pile_at_rest_{dims}d", {
            "scene": {"dims": dims, "t_end": t * T}, "material": {"rheology": "voellmy", **mat},
            "topography": _plane(10.0 if dims == 1 else 8.0, 400.0),
            "release": {"kind": "file", "file": "pile.csv", "spacing": sp / f},
            "numerics": {"B": 10.0 if dims == 1 else 4.0}}, t * T, frictionless=False, at_rest=True,
            files={"pile.csv": _pile_csv(dims, sp / f)}))
    # slopes from 0 to 60 deg: a frictionless block released on the incline
    for slope in (0.0, 15.0, 30.0, 45.0, 60.0):
        one_d(f"slope_{slope:g}deg", slope=slope, depth=2.0, length=40.0, spacing=0.2, t=3.0)
    # an abrupt slope change: 40 deg to flat at a kink, frictionless and frictional
    kink = {"seg_length": [200.0, 400.0], "seg_slope": [40.0, 0.0], "s_start": -200.0, "transition": "kink"}
    one_d("kink_40_to_0_frictionless", topography=kink, depth=1.0, length=10.0, spacing=0.1, t=5.0,
          release={"s_min": -30.0, "s_max": -20.0})
    one_d("kink_40_to_0_voellmy", topography=kink, depth=1.0, length=10.0, spacing=0.1, t=8.0,
          rheology="voellmy", material={"phi_bed": [20.0], "xi": 500.0}, frictionless=False,
          release={"s_min": -30.0, "s_max": -20.0})
    # very high Froude numbers: a thin sheet at 40 m/s (Fr = 57)
    one_d("froude_57", depth=0.05, length=20.0, spacing=0.05, t=1.0, release={"u0": 40.0})
    one_d("froude_57_voellmy", depth=0.05, length=20.0, spacing=0.05, t=3.0, rheology="voellmy",
          material={"phi_bed": [25.0], "xi": 200.0}, release={"u0": 40.0}, frictionless=False)
    # particles crossing periodic seams many times: a dam break drifting sideways at 2 m/s in a
    # 0.5 m channel (8 crossings per second)
    add(Case("periodic_seams", {
        "scene": {"dims": 2, "t_end": 2.5 * T}, "material": {"rheology": "frictionless"},
        "topography": {**_plane(0.0, 400.0), "channel_width": 0.5},
        "release": {"s_min": -2.0, "s_max": 2.0, "y_min": -0.25, "y_max": 0.25, "depth": 0.3,
                    "spacing": 0.04 / f},
        "boundaries": {"periodic_sides": True}, "numerics": {"B": 4.0}}, 2.5 * T,
        setup=_drift_sideways(2.0)))
    # the gate-opening shock: water settles behind a closed gate on 20 deg, then the gate goes
    sand = {"phi_bed": [22.6], "xi": 12.0, "earth_pressure": True, "phi_int": 32.0, "rho": 1650.0}
    for rheology, mat, slope in (("frictionless", {}, 20.0), ("voellmy", sand, 34.0)):
        add(Case(f"gate_opening_{rheology}", {
            "scene": {"dims": 2, "t_end": 1.0 * T}, "material": {"rheology": rheology, **mat},
            "topography": {**_plane(slope, 40.0), "channel_end": 10.0, "channel_width": 0.4},
            "release": {"s_min": -0.6, "s_max": 0.0, "y_min": -0.2, "y_max": 0.2, "depth": 0.3,
                        "spacing": 0.02 / f},
            "boundaries": {"back_wall": True, "gate": True, "settle_time": 0.3, "periodic_sides": True},
            "numerics": {"B": 4.0}}, 1.0 * T, gate_at=0.3, frictionless=rheology == "frictionless"))
    # the USGS head box (10.5 m^3, phi_eff = 18 deg on 31 deg, r_u = 0.6) leaning on its closed gate,
    # quasi-2-D at the scene's spacing: the initial surface (17 deg) is gentler than the
    # equilibrium one, so the mass slumps toward the gate (physically at a few tenths of a m/s)
    out_usgs = Case("usgs_head_box_settling", {
        "scene": {"dims": 1, "t_end": 0.01}, "material": {"rheology": "voellmy", "rho": 2000.0,
                                                         "phi_bed": [39.0], "r_u": 0.6, "xi": 500.0},
        "topography": {"seg_length": [100.0], "seg_slope": [31.0], "s_start": -4.7},
        "release": {"s_min": -4.7, "s_max": 0.0, "depth": 1.63, "depth_gradient": 0.217,
                    "spacing": 0.00625 / f},
        "boundaries": {"back_wall": True, "gate": True, "settle_time": 1.0},
        "numerics": {"B": 10.0}}, 0.01, frictionless=False, gate_at=1.0)
    add(out_usgs)
    # the same with the first-order symplectic update (settles too) and, in the full set,
    # with eq. 39's central update (the known instability)
    variants = [("symplectic", "")]
    if full:
        variants.append(("central", "a kernel-scale wave (about 1.5 l long) grows while the mass compacts against "
                                    "the gate: up to 7.4 m/s at cfl 0.1 (0.39 m/s at cfl 0.025), the central "
                                    "update's energy gain left undamped by Coulomb friction"))
    for integrator, unstable in variants:
        add(Case(f"usgs_head_box_settling_{integrator}", {
            **out_usgs.scene, "numerics": {"B": 10.0, "integrator": integrator}}, out_usgs.t_end,
            frictionless=False, gate_at=1.0, known_unstable=unstable))
    # large volumes with many particles: 2-D, 100 m x 50 m x 20 m (1e5 m^3)
    n_side = 70 * f
    add(Case("large_volume_2d", {
        "scene": {"dims": 2, "t_end": 1.0 * T}, "material": {"rheology": "frictionless"},
        "topography": _plane(10.0, 4000.0),
        "release": {"s_min": -100.0, "s_max": 0.0, "y_min": -25.0, "y_max": 25.0, "depth": 20.0,
                    "n_particles": 2 * n_side * n_side},
        "numerics": {"B": 4.0}}, 1.0 * T))
    one_d("large_volume_1d", depth=50.0, length=2000.0, spacing=1.0, t=4.0, boundaries={"back_wall": True})
    # extreme material values (dissipative, so energy may only fall)
    one_d("xi_tiny", slope=45.0, depth=1.0, length=10.0, spacing=0.05, t=2.0, rheology="voellmy",
          material={"phi_bed": [10.0], "xi": 1e-3}, frictionless=False)
    one_d("xi_huge", slope=45.0, depth=1.0, length=10.0, spacing=0.05, t=2.0, rheology="voellmy",
          material={"phi_bed": [10.0], "xi": 1e12}, frictionless=False)
    one_d("r_u_near_1", slope=30.0, depth=1.0, length=10.0, spacing=0.05, t=2.0, rheology="voellmy",
          material={"phi_bed": [40.0], "r_u": 0.999, "xi": 500.0}, frictionless=False)
    one_d("friction_89deg", slope=60.0, depth=1.0, length=10.0, spacing=0.05, t=2.0, rheology="voellmy",
          material={"phi_bed": [89.0]}, frictionless=False, at_rest=True)
    one_d("viscous_mu_huge", slope=30.0, depth=1.0, length=10.0, spacing=0.1, t=1.0, rheology="viscous",
          material={"mu": 1e4}, frictionless=False)
    # a requested time step far too large: dt_max = 1e6 s and no growth limit to speak of
    one_d("dt_max_huge", depth=10.0, length=200.0, spacing=0.5, t=4.0, boundaries={"back_wall": True},
          numerics={"dt_max": 1e6, "dt_growth": 1e6})
    return out


INTEGRATORS = ("leapfrog", "central", "symplectic")


def integrator_cases(scale: str = "quick", integrators=INTEGRATORS) -> list[Case]:
    """Every frictionless case under each integrator (named CASE[integrator])."""
    out = []
    for case in cases(scale):
        if not case.frictionless:
            continue
        for name in integrators:
            scene = {**case.scene, "numerics": {**case.scene.get("numerics", {}), "integrator": name}}
            out.append(dataclasses.replace(case, name=f"{case.name}[{name}]", scene=scene))
    return out


def _slope(sim):
    """cos and sin of the bed inclination at every fluid particle."""
    b, p = sim.bed, sim.p
    nf = p.n_fluid
    sin_t, cos_t = np.zeros(nf), np.zeros(nf)
    engine._core.bed_slope(p.x[:nf], b.tab_s0, b.tab_ds, b.theta_tab, sin_t, cos_t, n=nf)
    return cos_t, sin_t


def run_case(case: Case, workdir: Path, samples: int = 40) -> dict:
    """Run one case; returns its measurements."""
    for name, text in case.files.items():
        (workdir / name).write_text(text)
    sc = build_scene(case.scene, workdir / f"{case.name}.nml")
    engine.set_threads(sc.numerics.threads)
    wall0 = time.perf_counter()
    sim = Simulation(sc)
    if case.setup:
        case.setup(sim)
    rho, g = sc.material.rho, sc.scene.g
    nf0 = sim.p.n_fluid
    order = np.argsort(sim.p.ident[:nf0])
    x0, y0 = sim.p.x[:nf0][order].copy(), sim.p.y[:nf0][order].copy()
    v0 = sim.p.fluid_volume()
    plane = sim.bed.is_plane
    track = {"W_n": 0.0, "budget": 0.0, "nonfinite": 0, "h_below_floor": 0, "h_min": math.inf,
             "floor_ratio": math.inf}
    by_id = np.zeros((3, int(sim.p.ident.max()) + 1))  # cos theta, sin theta, s at the last step
    by_id[:, sim.p.ident[:nf0]] = (*_slope(sim), sim.p.x[:nf0])
    w0 = np.zeros(1)
    engine._core.kernel_values(np.zeros(1), sim.kernel.family, sim.dims, 1.0, w0, np.zeros(1), np.zeros(1))

    def on_step(s):
        p, nf = s.p, s.p.n_fluid
        for a in (p.x, p.y, p.u, p.v, p.h[:nf]):
            track["nonfinite"] += int(engine._core.count_nonfinite(np.ascontiguousarray(a[:nf]), n=nf))
        # depth floor: a particle's own volume, h >= V W(0, l) with the l of that depth sum
        # (every kernel term is >= 0): each particle's own with per-particle lengths
        length = p.l[:nf] if s.adaptive else s.depth_length
        floor = p.vol[:nf] * w0[0] / length ** s.dims
        track["h_below_floor"] += int(np.sum(p.h[:nf] < floor * (1 - 1e-12)))
        track["h_min"] = min(track["h_min"], float(p.h[:nf].min()))
        track["floor_ratio"] = min(track["floor_ratio"], float(np.min(p.h[:nf] / floor)))
        if not plane:
            ids = p.ident[:nf]
            c, sn = _slope(s)
            V = p.vol[:nf]
            track["W_n"] += 0.5 * rho * g * float(np.sum(V * p.h[:nf] * (c - by_id[0, ids])))
            track["budget"] += rho * g * float(np.sum(V * np.abs(sn - by_id[1, ids]) * np.abs(p.x[:nf] - by_id[2, ids])))
            by_id[:, ids] = (c, sn, p.x[:nf])

    history = []

    def sample():
        e = sim.energy()
        history.append((sim.t, e["kinetic"], e["potential"], e["internal"], track["W_n"]))

    sample()
    stops = [case.t_end * k / samples for k in range(1, samples + 1)]
    if case.gate_at is not None:
        sim.run_until(0.0, on_step)
        sim.t = 0.0
        sim.open_gate()
        stops = [case.gate_at * 0] + stops
    for t_stop in stops:
        sim.run_until(t_stop, on_step)
        sample()
        if track["nonfinite"]:
            break
    wall = time.perf_counter() - wall0
    H = np.array(history)
    ke, E = H[:, 1], H[:, 1] + H[:, 2] + H[:, 3] - H[:, 4]
    scale = float(ke.max() + H[0, 3])
    nf = sim.p.n_fluid
    order = np.argsort(sim.p.ident[:nf])
    moved = float(np.max(np.hypot(sim.p.x[:nf][order] - x0, sim.p.y[:nf][order] - y0))) if nf == nf0 else math.nan
    wrapped = next((t.wrapped for t in sim.terms if t.name == "periodic_sides"), None)
    return {"case": case.name, "particles": nf, "steps": sim.steps, "rejected": sim.rejected, "wall_s": wall,
            "t": sim.t, "nonfinite": track["nonfinite"],
            "volume_relative_change": (sim.p.fluid_volume() - v0) / v0,
            "energy_growth": float((E.max() - E[0]) / scale) if scale > 0 else 0.0,
            "energy_final": float((E[-1] - E[0]) / scale) if scale > 0 else 0.0,
            "ke_max_J": float(ke.max()), "energy_scale_J": scale, "source_W_n_J": float(H[-1, 4]),
            "slope_budget": track["budget"] / scale if scale > 0 else 0.0,
            "max_displacement_m": moved, "h_min_m": track["h_min"], "h_below_floor": track["h_below_floor"],
            "h_over_floor_min": track["floor_ratio"],
            "seam_crossings_per_particle": None if wrapped is None else wrapped / nf,
            "u_max_m_s": float(np.abs(sim.p.u[:nf]).max()),
            "frictionless": case.frictionless, "at_rest": case.at_rest, "known_unstable": case.known_unstable}


def verdict(case: Case, m: dict) -> list[str]:
    """What failed for this case (empty: it passed)."""
    bad = []
    if m["nonfinite"]:
        bad.append(f"{m['nonfinite']} non-finite values")
    if abs(m["volume_relative_change"]) > VOLUME_TOLERANCE:
        bad.append(f"volume changed by {m['volume_relative_change']:.2e}")
    if m["h_below_floor"]:
        bad.append(f"{m['h_below_floor']} depths below the lone-particle floor")
    # friction and viscosity only remove energy: the same bound holds, and it bounds the kinetic energy
    if m["energy_growth"] > ENERGY_TOLERANCE + m["slope_budget"]:
        bad.append(f"energy grew by {100 * m['energy_growth']:.2f} % of the scale "
                   f"(allowed {100 * (ENERGY_TOLERANCE + m['slope_budget']):.2f} %)")
    if case.at_rest and not m["max_displacement_m"] < REST_TOLERANCE:
        bad.append(f"a particle at rest moved {m['max_displacement_m']:.3g} m")
    return bad


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", choices=("quick", "full"), default="full")
    ap.add_argument("--only", nargs="*", help="case names")
    ap.add_argument("--json", help="write the measurements to this file")
    args = ap.parse_args()
    rows, failed = [], 0
    print(f"{'case':28s} {'N':>7s} {'steps':>6s} {'rej':>4s} {'dV/V':>9s} {'dE/scale':>9s} {'E end':>9s} "
          f"{'budget':>8s} {'moved (m)':>9s} {'wall (s)':>8s}  verdict")
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases(args.scale):
            if args.only and case.name not in args.only:
                continue
            m = run_case(case, Path(tmp))
            bad = verdict(case, m)
            if case.known_unstable:  # reported, and not counted until it is fixed
                bad = [f"KNOWN INSTABILITY: {'; '.join(bad)}"] if bad else ["known instability no longer seen"]
            else:
                failed += bool(bad)
            rows.append({**m, "failures": bad})
            print(f"{case.name:28s} {m['particles']:7d} {m['steps']:6d} {m['rejected']:4d} "
                  f"{m['volume_relative_change']:9.1e} {m['energy_growth']:9.2e} {m['energy_final']:9.2e} "
                  f"{m['slope_budget']:8.1e} "
                  f"{m['max_displacement_m']:9.2e} {m['wall_s']:8.2f}  {'; '.join(bad) or 'ok'}", flush=True)
        # the frictionless cases under the other integrators (the default's rows are above)
        drift = {r["case"]: {"leapfrog": r["energy_growth"]} for r in rows if r["frictionless"]}
        for case in integrator_cases(args.scale, INTEGRATORS[1:]):
            base, name = case.name[:-1].split("[")
            if base not in drift:
                continue
            m = run_case(case, Path(tmp))
            bad = verdict(case, m)
            failed += bool(bad)
            drift[base][name] = m["energy_growth"]
            rows.append({**m, "failures": bad})
    print("\nlargest energy gain of the frictionless cases, fraction of the energy that changes form:")
    print(f"{'case':28s} " + " ".join(f"{n:>11s}" for n in INTEGRATORS))
    for base, d in drift.items():
        print(f"{base:28s} " + " ".join(f"{d.get(n, math.nan):11.2e}" for n in INTEGRATORS))
    if args.json:
        Path(args.json).write_text(json.dumps({"scale": args.scale, "rows": rows, "energy_drift": drift},
                                              indent=2) + "\n")
    known = sum(1 for r in rows if r["known_unstable"])
    print(f"{len(rows) - known - failed} of {len(rows) - known} cases passed; {known} known instability reported")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
