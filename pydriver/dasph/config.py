"""Scene files: the namelist schema, parsing with f90nml, and validation.

The schema below is the one place where every group and key is defined, with
its type, units, default and meaning; ``docs/input.md`` is generated from it
(``python -m dasph.config > docs/input.md``) and a test keeps the two in step.
A scene is parsed into one frozen dataclass per group; unknown groups or keys,
wrong types and out-of-range values raise :class:`InputError`, which names the
file, the group and the key.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import f90nml

NONE = object()  # marks a key with no default (absent unless given)
NO_MOUTH = 1.0e30  # &topography channel_end's default: far beyond any bed, so the scene has no channel mouth


class InputError(ValueError):
    """Bad scene input; the message names the file, group and key."""

    def __init__(self, path, group, key, message, line=None):
        self.path, self.group, self.key, self.message, self.line = str(path), group, key, message, line
        where = f"{self.path}"
        if group:
            where += f": &{group}"
            if key:
                where += f" {key}"
        super().__init__(f"{where}: {message}" + (f" (line {line})" if line else ""))


@dataclass(frozen=True)
class Key:
    name: str
    kind: str               # 'float' | 'int' | 'bool' | 'str' | 'floats'
    default: Any
    units: str
    meaning: str
    choices: tuple = ()
    minimum: float | None = None   # inclusive
    maximum: float | None = None   # inclusive
    positive: bool = False         # strictly > 0


def _k(name, kind, default, units, meaning, **kw):
    return Key(name, kind, default, units, meaning, **kw)


SCHEMA: dict[str, list[Key]] = {
    "scene": [
        _k("title", "str", "untitled scene", "-", "free text, copied to every output"),
        _k("dims", "int", 1, "-", "1: quasi-2-D (1-D kernels along s); 2: quasi-3-D (2-D kernels in s, y)",
           choices=(1, 2)),
        _k("handover", "bool", False, "-",
           "dims = 2 only: run the channel phase in 1-D and hand over to 2-D when the front reaches channel_end"),
        _k("t_end", "float", 4.0, "s", "simulated time after release (after the gate opens, where there is a gate)",
           positive=True),
        _k("g", "float", 9.81, "m/s^2", "gravitational acceleration", positive=True),
        _k("rest_speed", "float", 0.0, "m/s",
           "the run ends early, after release, once every fluid particle is slower than this (0: run to t_end)",
           minimum=0.0),
        _k("analytic", "str", "none", "-",
           "analytic reference compared at every snapshot: 'ritter' | 'mangeney' | 'none'",
           choices=("none", "ritter", "mangeney")),
    ],
    "material": [
        _k("rheology", "str", "frictionless", "-", "'frictionless' | 'voellmy' | 'viscous'",
           choices=("frictionless", "voellmy", "viscous")),
        _k("rho", "float", 1000.0, "kg/m^3", "bulk density (100-5000 kg/m^3: water 1000, debris 1800-2300)",
           positive=True, minimum=100.0, maximum=5000.0),
        _k("phi_bed", "floats", NONE, "deg",
           "basal friction angle (voellmy); one value, or one per topography segment", minimum=0.0, maximum=89.0),
        _k("r_u", "float", 0.0, "-", "pore-pressure ratio: tan(phi_eff) = (1 - r_u) tan(phi_bed); with "
           "pore_pressure = 'evolving' the ratio of the whole release when the flow starts (the gate opens)",
           minimum=0.0, maximum=0.999),
        _k("xi", "float", 0.0, "m/s^2", "Voellmy turbulence coefficient (m^2/s^2 under turbulence = 'printed'); "
           "0 = no turbulent term", minimum=0.0),
        _k("turbulence", "str", "hungr", "-",
           "reading of eq. 26's turbulent term: 'hungr': deceleration g |U|^2 / (xi h) (Hungr 1995; DAN3D, RAMMS, "
           "AvaFrame) | 'printed': g_n |U|^2 / xi, eq. 26 as the paper prints it, independent of depth "
           "(voellmy with xi > 0 only)", choices=("hungr", "printed")),
        _k("pore_pressure", "str", "constant", "-",
           "'constant': r_u throughout (the paper) | 'evolving': each particle's basal pore pressure relaxes by "
           "vertical diffusion (eq. 44) toward the hydrostatic value of its own depth (voellmy only)",
           choices=("constant", "evolving")),
        _k("diffusivity", "float", NONE, "m^2/s",
           "evolving: pore-pressure diffusivity D of eq. 44 (or give permeability, fluid_viscosity, "
           "compressibility: D = permeability / (fluid_viscosity compressibility))", minimum=0.0),
        _k("permeability", "float", NONE, "m^2", "evolving, instead of diffusivity: intrinsic permeability k",
           positive=True),
        _k("fluid_viscosity", "float", NONE, "Pa s", "evolving, instead of diffusivity: pore-fluid viscosity",
           positive=True),
        _k("compressibility", "float", NONE, "1/Pa",
           "evolving, instead of diffusivity: drained one-dimensional (bed-normal, laterally confined) "
           "compressibility of the grain skeleton, m_v = -(1/V) dV/d(sigma')", positive=True),
        _k("rho_fluid", "float", NONE, "kg/m^3",
           "evolving: pore-fluid density; the hydrostatic ratio r_u = rho_fluid / rho is the one the pressure "
           "relaxes to (default 1000)", minimum=0.0),
        _k("effective_stress", "bool", False, "-",
           "earth_pressure: bounds for the effective stress, k = r_u + (1 - r_u) k' with k' from phi_int and "
           "phi_bed (.false.: the paper's bounds from phi_eff)"),
        _k("mu", "float", NONE, "Pa s", "dynamic viscosity (viscous)", positive=True),
        _k("earth_pressure", "bool", False, "-",
           ".true.: strain-based k_x, k_y between active/passive bounds (voellmy only); .false.: k = 1"),
        _k("phi_int", "float", NONE, "deg", "internal friction angle (earth_pressure)", positive=True, maximum=89.0),
        _k("stiffness", "float", 200.0, "-", "earth-pressure stiffness C", positive=True),
    ],
    "topography": [
        _k("seg_length", "floats", [1000.0], "m", "length of each straight segment along the bed", positive=True),
        _k("seg_slope", "floats", [0.0], "deg", "inclination of each segment (downslope positive)",
           minimum=-60.0, maximum=60.0),
        _k("s_start", "float", -500.0, "m", "s of the upstream end of the first segment"),
        _k("transition", "str", "arc", "-", "how segments join: 'kink' | 'arc' | 'spline'",
           choices=("kink", "arc", "spline")),
        _k("radius", "float", 10.0, "m",
           "arc radius (arc); for 'spline' the transition has the same length radius*|dtheta|", positive=True),
        _k("channel_end", "float", NO_MOUTH, "m", "s of the channel mouth; walls and periodic sides stop there "
           "(beyond the end of the bed, as by default: no mouth, the channel runs the whole bed)"),
        _k("channel_width", "float", 2.0, "m", "dims = 2: width of the channel (y from -w/2 to w/2)", positive=True),
        _k("basin_width", "float", 20.0, "m", "dims = 2: width of the unconfined runout region past the mouth "
           "(plots and deposit grid; flow that reaches its edge is reported in summary.json, never removed)",
           positive=True),
        _k("basin_length", "float", NONE, "m",
           "length of the runout region past the mouth, for plots and deposit grids (default: to the end of the bed)",
           positive=True),
    ],
    "release": [
        _k("kind", "str", "box", "-", "'box' | 'file'", choices=("box", "file")),
        _k("s_min", "float", -200.0, "m", "box: upstream end of the release along s"),
        _k("s_max", "float", 0.0, "m", "box: downstream end of the release along s"),
        _k("y_min", "float", -1.0, "m", "box, dims = 2: extent across"),
        _k("y_max", "float", 1.0, "m", "box, dims = 2: extent across"),
        _k("depth", "float", 10.0, "m", "box: depth (at s_max where depth_gradient is set)", positive=True),
        _k("depth_gradient", "float", 0.0, "-",
           "box: d(depth)/ds, so depth = depth + depth_gradient (s - s_max) (a sloping free surface)"),
        _k("spacing", "float", NONE, "m", "lattice spacing (give spacing or n_particles)", positive=True),
        _k("spacing_y", "float", NONE, "m",
           "box, dims = 2: cross-slope lattice spacing (default: spacing); also the hand-over's slice spacing "
           "(keep the 2-D kernel at least 2.4 slice spacings long: the run's log reports it)",
           positive=True),
        _k("n_particles", "int", NONE, "-", "box: number of particles (sets spacing); give spacing or this",
           positive=True),
        _k("file", "str", NONE, "-", "file: CSV lattice s,h (dims 1) or s,y,h (dims 2), relative to the scene"),
        _k("u0", "float", 0.0, "m/s", "initial velocity along s"),
    ],
    "boundaries": [
        _k("back_wall", "bool", False, "-", "ghost-particle wall at s_min of the release"),
        _k("gate", "bool", False, "-", "ghost-particle gate at s_max of the release, removed after settling"),
        _k("settle_time", "float", 0.0, "s",
           "longest time the mass settles behind the closed gate before it opens (gate = .true.)", minimum=0.0),
        _k("settle_speed", "float", 0.0, "m/s",
           "the gate opens early once the mass has moved (rms speed above this) and come back to rest "
           "(every fluid particle slower than this, kinetic energy below settle_energy of its peak); "
           "0: wait settle_time", minimum=0.0),
        _k("settle_energy", "float", 0.01, "-",
           "with settle_speed: the kinetic energy must have fallen below this fraction of its peak",
           positive=True, maximum=0.5),
        _k("wall_thickness", "float", 2.0, "l_0", "ghost wall thickness in initial smoothing lengths",
           minimum=1.0),
        _k("periodic_sides", "bool", False, "-", "dims = 2: periodic side boundaries for s < channel_end"),
        _k("periodic_until", "float", NONE, "m",
           "periodic sides hold for s < this (default: channel_end); past the mouth, up to the end of the bed, "
           "the channel's lateral confinement continues (the free-field companion: the channel never ends)"),
    ],
    "numerics": [
        _k("B", "float", 10.0, "-",
           "smoothing-length coefficient (l = B particle spacings); at least 3.28 (1-D) and 1.95 (2-D) with poly6, "
           "3.39 and 1.95 with the Gaussian, so that a particle's own volume makes at most a third of its depth sum", positive=True),
        _k("B_channel", "float", 10.0, "-", "B of the quasi-2-D channel phase of a hand-over run (handover = .true.)",
           positive=True),
        _k("cfl", "float", 0.1, "-", "CFL number: dt = cfl l / max(|U| + sqrt(k g_n h))",
           positive=True, maximum=0.5),
        _k("dt_max", "float", 0.05, "s", "largest time step", positive=True),
        _k("dt_min", "float", 1.0e-8, "s", "smallest time step; below it the run stops with a diagnostic",
           positive=True),
        _k("dt_growth", "float", 1.1, "-", "largest ratio of one step to the previous", minimum=1.0),
        _k("integrator", "str", "leapfrog", "-",
           "time integration: 'leapfrog' kick-drift-kick (second order, time-reversible without friction) | "
           "'central' U' = U + dt a, x += dt (U + U')/2 (eq. 39, the prescribed form; adds energy to undamped "
           "oscillations) | 'symplectic' x += dt U' (first order; see docs/physics.md)",
           choices=("leapfrog", "central", "symplectic")),
        _k("smoothing", "str", NONE, "-",
           "smoothing length: 'global' one l = B mean(V/h) (1-D) or B sqrt(mean(V/h)) (2-D) for the whole flow (the "
           "paper) | 'particle' one per particle, l_i = B V_i/h_i or B sqrt(V_i/h_i) with h_i its own depth sum "
           "(Newton to 1e-10; see docs/physics.md). Default: 'particle' for dims = 2 (the smaller error on every "
           "2-D test case, at several times the cost per step), 'global' for dims = 1 and with integrator = "
           "'central'; resolved.nml records the choice", choices=("global", "particle")),
        _k("kernel", "str", "poly6", "-", "'poly6' (with spiky gradient, viscosity Laplacian) | 'gaussian'",
           choices=("poly6", "gaussian")),
        _k("threads", "int", 0, "-", "OpenMP threads; 0 = OMP_NUM_THREADS if set, else all available cores", minimum=0),
        _k("artificial_viscosity", "float", NONE, "-",
           "alpha of a Monaghan-type artificial viscosity between approaching particles (shock capturing: bores, "
           "a flow running into its own deposit); absent or 0 = none, the paper's method (nothing is computed; "
           "absent keeps resolved.nml as before, so sweep hashes hold); see docs/physics.md", minimum=0.0),
    ],
    "output": [
        _k("times", "floats", NONE, "s", "snapshot times (t = 0 and t_end are always written)", minimum=0.0),
        _k("every", "float", NONE, "s", "snapshot interval, instead of times", positive=True),
        _k("dir", "str", "out/scene", "-", "default output folder (the command line's --out wins)"),
        _k("plots", "bool", True, "-", "draw the scene's plots after the run"),
        _k("sensor_s", "floats", NONE, "m", "depth sensors: along-bed positions"),
        _k("sensor_y", "floats", NONE, "m", "depth sensors: cross-slope positions (dims = 2; default 0)"),
        _k("sensor_every", "float", 0.01, "s", "interval of the sensor record", positive=True),
        _k("checkpoint_every", "float", 0.0, "s",
           "simulated time between checkpoints (checkpoint.npz, for dasph run --resume); 0: none, "
           "except the one written when a run is interrupted", minimum=0.0),
        _k("peak_fields", "bool", NONE, "-",
           "write the peak-field maps (largest depth, speed and line load at each point; peak_*.tif, peak_*.png); "
           "default: for scenes with a quasi-3-D phase (dims = 2) and a channel mouth"),
        _k("peak_spacing", "float", NONE, "m",
           "cell side of the peak-field grids (bed coordinates s, y); default a tenth of the channel width "
           "(0.2 m for the USGS flume). Their cost grows as 1/peak_spacing^2; about half the smoothing length "
           "of the quasi-3-D phase resolves the fields", positive=True),
        _k("peak_min_depth", "float", 0.001, "m",
           "a peak-field cell counts as reached by the flow while its depth exceeds this; speed and line load "
           "count only then, and cells never reached are nodata", positive=True),
        _k("peak_load_levels", "floats", [1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 50000.0], "N/m",
           "line-load levels: contours of the peak line-load map, and the summary's distance past the mouth "
           "beyond which the peak line load stays below each", positive=True),
    ],
    "monitor": [
        _k("every", "float", 0.05, "s", "interval of the monitored diagnostics (monitor.csv)", positive=True),
        _k("froude_s_min", "float", NONE, "m",
           "monitoring region for the Froude number, upstream end (default: channel_end - 5 m)"),
        _k("froude_s_max", "float", NONE, "m", "monitoring region, downstream end (default: channel_end)"),
        _k("spread_cutoff", "float", 2.0, "m", "spreading angles count particles this far past the mouth",
           minimum=0.0),
        _k("barrier_lines", "floats", NONE, "m", "barrier lines across the slope, distance downstream of the mouth",
           minimum=0.0),
        _k("load_window", "float", 0.5, "s",
           "barrier design load: the maximum over time of the line load's running mean over this window",
           positive=True),
        _k("alpha", "float", NONE, "-", "impact coefficient in F/L = alpha rho h U^2 (default: 1 fluids, 1.5 voellmy)",
           positive=True),
        _k("free_field", "bool", False, "-",
           "also run the scene as free field (channelised all the way) and compare the barrier loads"),
        _k("free_field_form", "str", "both", "-",
           "free field: 'confined' (the same quasi-3-D particles, periodic sides to the end of the bed; the "
           "ratio's reference), 'quasi2d' (the 1-D run) or 'both' (quasi-2-D as a cross-check)",
           choices=("confined", "quasi2d", "both")),
        _k("animation", "bool", False, "-", "write a plan-view animation (GIF) of the run"),
        _k("frame_every", "float", 0.25, "s", "interval of the animation frames", positive=True),
        _k("contour_interval", "float", 0.02, "m", "deposit map contour interval", positive=True),
        _k("grid_spacing", "float", 0.1, "m", "spacing of the deposit grid", positive=True),
    ],
    "observations": [
        _k("front_t", "floats", NONE, "s", "times of observed front positions (reported next to the model's)",
           minimum=0.0),
        _k("front", "floats", NONE, "m", "observed front position past the channel mouth at front_t"),
        _k("spread_t", "floats", NONE, "s", "times of observed lateral spreads", minimum=0.0),
        _k("spread", "floats", NONE, "m", "observed lateral spread beyond each channel side at spread_t"),
        _k("arrival_s", "floats", NONE, "m", "gauge positions of observed front arrivals (along s)"),
        _k("arrival_t", "floats", NONE, "s", "observed front arrival times at arrival_s"),
        _k("peak_depth", "floats", NONE, "m", "observed peak flow depths at arrival_s"),
        _k("mouth_t", "float", NONE, "s", "observed arrival of the front at the channel mouth"),
        _k("outline_depth", "float", 0.001, "m", "the flow's outline, from which the model's front and spread are "
           "measured: where the kernel-interpolated depth exceeds it (0: the outermost particle, which moves "
           "with the resolution by up to a smoothing length)", minimum=0.0),
        _k("source", "str", "", "-", "where the observations come from"),
    ],
}


def _group_class(group: str):
    fields_ = []
    for key in SCHEMA[group]:
        default = None if key.default is NONE else key.default
        if isinstance(default, list):
            fields_.append((key.name, Any, field(default_factory=lambda d=default: list(d))))
        else:
            fields_.append((key.name, Any, field(default=default)))
    return dataclasses.make_dataclass(group.capitalize(), fields_, frozen=True)


GROUP_CLASSES = {g: _group_class(g) for g in SCHEMA}


@dataclass(frozen=True)
class Scene:
    """A fully parsed and validated scene: one typed object per namelist group."""
    scene: Any
    material: Any
    topography: Any
    release: Any
    boundaries: Any
    numerics: Any
    output: Any
    monitor: Any
    observations: Any
    path: Path = Path("<memory>")

    def given(self) -> dict:
        """Every key with the value used, as {group: {key: value}} (None omitted)."""
        out = {}
        for g in SCHEMA:
            obj = getattr(self, g)
            out[g] = {k.name: getattr(obj, k.name) for k in SCHEMA[g] if getattr(obj, k.name) is not None}
        return out


def _key_map(group):
    return {k.name.lower(): k for k in SCHEMA[group]}


def _suggest(name, options):
    close = difflib.get_close_matches(name, options, n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _coerce(path, group, key: Key, value):
    def bad(expected):
        raise InputError(path, group, key.name, f"expected {expected}, got {value!r}")

    if key.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            bad("a number")
        value = float(value)
        if not math.isfinite(value):
            bad("a finite number")
        _check_range(path, group, key, value)
        return value
    if key.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                bad("an integer")
        _check_range(path, group, key, value)
        if key.choices and value not in key.choices:
            raise InputError(path, group, key.name, f"must be one of {list(key.choices)}, got {value}")
        return value
    if key.kind == "bool":
        if not isinstance(value, bool):
            bad("a logical (.true. or .false.)")
        return value
    if key.kind == "str":
        if not isinstance(value, str):
            bad("a quoted string")
        if key.choices:
            v = value.strip().lower()
            if v not in key.choices:
                raise InputError(path, group, key.name,
                                 f"must be one of {list(key.choices)}, got '{value}'" + _suggest(v, key.choices))
            return v
        return value
    if key.kind == "floats":
        items = value if isinstance(value, list) else [value]
        if not items or any(v is None for v in items):
            bad("one or more numbers")
        out = []
        for v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad("one or more numbers")
            _check_range(path, group, key, float(v))
            out.append(float(v))
        return out
    raise AssertionError(key.kind)


def _unit_slip(key: Key, value) -> str:
    """What a value outside its range most likely is, for the error message."""
    if key.units == "kg/m^3" and 0 < value < 100:
        return (f"; {value:g} looks like t/m^3 (or g/cm^3): densities are in kg/m^3, "
                f"so give {1000 * value:g}")
    if key.units == "kg/m^3" and value > 5000:
        return (f"; no debris is that dense: if {value:g} is a unit weight in N/m^3, the density is "
                f"{value / 9.81:.4g} kg/m^3")
    if key.units == "deg":
        return "; angles are in degrees"
    return ""


def _check_range(path, group, key: Key, value):
    if key.positive and not value > 0:
        raise InputError(path, group, key.name, f"must be > 0 ({key.units}), got {value}")
    if key.minimum is not None and value < key.minimum:
        raise InputError(path, group, key.name,
                         f"must be >= {key.minimum:g} ({key.units}), got {value:g}" + _unit_slip(key, value))
    if key.maximum is not None and value > key.maximum:
        raise InputError(path, group, key.name,
                         f"must be <= {key.maximum:g} ({key.units}), got {value:g}" + _unit_slip(key, value))


@dataclass
class GroupLayout:
    """Where a group and its keys are in a namelist file (1-based line numbers)."""
    name: str
    line: int
    keys: dict = field(default_factory=dict)   # key (lower case, with any %part or (index)) -> line
    end_line: int | None = None                 # line of the '/' (or '&end') that closes it   # key (lower case, with any %part or (index)) -> line


def _significant_tokens(text: str):
    """f90nml's own tokens of the text (the lexer its parser uses, so strings, comments and
    several assignments on one line are read exactly as the values are), without blanks and
    comments, each with its line number."""
    from f90nml.scanner import scan
    out, line = [], 1
    for tok in scan(iter(text.splitlines(True))):
        if tok and tok[0] not in " \t\f\r\n!#":
            out.append((tok, line))
        line += tok.count("\n")
    return out, line


def namelist_layout(path, text: str) -> list[GroupLayout]:
    """The groups of a namelist file in order, with the line of every key assignment.

    Raises InputError for what f90nml would read silently in another sense: a group not
    closed by '/' before the next group or the end of the file (f90nml ends it at the next
    '&', so a forgotten '/' merges nothing but hides the mistake), a key assigned twice in
    one group (f90nml keeps the last value), and text outside any group (ignored by f90nml:
    keys whose '&group' line was deleted)."""
    toks, last_line = _significant_tokens(text)
    groups: list[GroupLayout] = []
    current = None
    i, n = 0, len(toks)
    while i < n:
        tok, line = toks[i]
        if tok in ("&", "$"):
            name = toks[i + 1][0] if i + 1 < n else ""
            if current is not None and name.lower() == "end":   # the classic '&end' terminator
                current.end_line = line
                current, i = None, i + 2
                continue
            if current is not None:
                raise InputError(path, current.name, None,
                                 f"namelist syntax error: the group opened on line {current.line} is not closed: "
                                 f"line {line} starts &{name} before the '/' that ends &{current.name}")
            if not re.fullmatch(r"[A-Za-z_]\w*", name):
                raise InputError(path, None, None, f"namelist syntax error on line {line}: '&' without a group name")
            current = GroupLayout(name.lower(), line)
            groups.append(current)
            i += 2
            continue
        if current is None:
            raise InputError(path, None, None,
                             f"namelist syntax error on line {line}: '{tok}' outside any group (every key belongs "
                             "between a '&group' line and the '/' that ends it)")
        if tok == "/":
            current.end_line = line
            current, i = None, i + 1
            continue
        if re.fullmatch(r"[A-Za-z_]\w*", tok):
            key, j = tok.lower(), i + 1
            while j + 1 < n and toks[j][0] == "%":        # derived-type parts (a sweep's &fixed)
                key += "%" + toks[j + 1][0].lower()
                j += 2
            if j < n and toks[j][0] == "(":               # an index: x(2) = ...
                k = j
                while k < n and toks[k][0] != ")":
                    k += 1
                key += "".join(t for t, _ in toks[j:k + 1])
                j = k + 1
            if j < n and toks[j][0] == "=":
                if key in current.keys:
                    raise InputError(path, current.name, key,
                                     f"is given twice (lines {current.keys[key]} and {line}); give it once")
                current.keys[key] = line
                i = j + 1
                continue
        i += 1
    if current is not None:
        raise InputError(path, current.name, None,
                         f"namelist syntax error: the group opened on line {current.line} is not closed: the file "
                         f"ends (line {last_line}) before the '/' that ends &{current.name}")
    return groups


def read_namelist(path, what: str = "scene file"):
    """(f90nml namelist, layout) of a scene or sweep file: the one reader of both, which
    checks the structure (namelist_layout) before f90nml reads the values."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(path, None, None, f"cannot read the {what} ({exc.strerror})") from None
    layout = namelist_layout(path, text)
    try:
        nml = f90nml.Parser().reads(text)
    except Exception as exc:  # f90nml raises several types for syntax errors
        raise InputError(path, None, None, f"namelist syntax error: {exc}") from None
    return nml, layout


def parse_override(text: str):
    """'group.key=value' from the command line, value in namelist syntax."""
    label = f"--set {text.strip()}"
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise InputError(label, None, None, f"expected group.key=value, got '{text}'")
    lhs, rhs = text.split("=", 1)
    group, key = lhs.strip().split(".", 1)
    try:
        nml = f90nml.reads(f"&{group}\n {key} = {rhs}\n/\n")
    except Exception as exc:
        raise InputError(label, group, key, f"cannot parse value '{rhs}': {exc}") from None
    return group.lower(), key.lower(), nml[group.lower()][key.lower()]


# Groups every scene file must have: with any of them missing the scene would silently be
# another one (no &material: frictionless water).  The others may be left out for their defaults.
REQUIRED_GROUPS = ("scene", "material", "topography", "release")


def load_scene(path, overrides: list[str] | tuple = ()) -> Scene:
    """Parse, type-check and validate a scene file (plus --set overrides).  An error about
    a key names where that key was given: the scene file and its line, or the --set option."""
    path = Path(path)
    nml, layout = read_namelist(path)
    raw: dict[str, dict] = {g: {} for g in SCHEMA}
    lines = {}
    for g in layout:
        if g.name in ("sweep", "vary", "fixed"):
            raise InputError(path, g.name, None, f"(line {g.line}) belongs to a sweep file, not a scene: check it "
                             f"with 'dasph sweep {path} --dry-run'")
        if g.name not in SCHEMA:
            raise InputError(path, g.name, None, "unknown group" + _suggest(g.name, list(SCHEMA)) + f" on line {g.line}")
        if g.name in lines:
            raise InputError(path, g.name, None, f"group given more than once (lines {lines[g.name][None]} and "
                             f"{g.line})")
        lines[g.name] = {None: g.line, **g.keys}
    missing = [g for g in REQUIRED_GROUPS if g not in lines]
    if missing:
        raise InputError(path, missing[0], None,
                         "is missing: every scene file needs " + ", ".join(f"&{g}" for g in REQUIRED_GROUPS)
                         + " (defaults stand in for keys left out, never for a whole group; docs/input.md)")
    for group, content in nml.items():
        for key, value in content.items():
            raw[group][key] = value
    given_by = {}
    for item in overrides:
        group, key, value = parse_override(item)
        if group not in SCHEMA:
            raise InputError(f"--set {item.strip()}", group, None, "unknown group" + _suggest(group, list(SCHEMA)))
        raw[group][key] = value
        given_by[group, key] = f"--set {item.strip()}"
    try:
        return build_scene(raw, path)
    except InputError as exc:
        where = (exc.group, (exc.key or "").lower())
        if where in given_by:
            raise InputError(given_by[where], exc.group, exc.key, exc.message) from None
        line = lines.get(exc.group, {}).get(where[1]) if exc.key else None
        if line is not None and exc.path == str(path):
            raise InputError(path, exc.group, exc.key, exc.message, line) from None
        raise


def build_scene(raw: dict, path=Path("<memory>")) -> Scene:
    """Scene from {group: {key: value}} (keys case-insensitive), validated."""
    groups = {}
    for group in SCHEMA:
        kmap = _key_map(group)
        values = {}
        for key, value in raw.get(group, {}).items():
            k = kmap.get(key.lower())
            if k is None:
                raise InputError(path, group, key, "unknown key" + _suggest(key.lower(), list(kmap)))
            values[k.name] = _coerce(path, group, k, value)
        try:
            groups[group] = GROUP_CLASSES[group](**values)
        except TypeError as exc:  # pragma: no cover - schema and class are built together
            raise InputError(path, group, None, str(exc)) from None
    unknown = set(raw) - set(SCHEMA)
    if unknown:
        g = sorted(unknown)[0]
        raise InputError(path, g, None, "unknown group" + _suggest(g, list(SCHEMA)))
    scene = Scene(path=path, **groups)
    return validate(scene)


def _replace(scene: Scene, group: str, **changes) -> Scene:
    return dataclasses.replace(scene, **{group: dataclasses.replace(getattr(scene, group), **changes)})


# W(0) l^dims of the depth kernels (fortran/kernels.f90): poly6, and the Gaussian with a = l/2
# truncated at 3a and renormalised
_W0 = {("poly6", 1): 35.0 / 32.0, ("poly6", 2): 4.0 / math.pi,
       ("gaussian", 1): 2.0 / (math.sqrt(math.pi) * math.erf(3.0)),
       ("gaussian", 2): 4.0 / (math.pi * (1.0 - math.exp(-9.0)))}
SELF_SHARE_MAX = 1.0 / 3.0
AV_ALPHA_HIGH = 2.0  # &numerics artificial_viscosity above this draws a warning
PEAK_CELLS_MAX = 2.0e7  # cells of a peak-field grid (three float64 grids of this size take 480 MB)


def min_B(kernel: str, dims: int) -> float:
    """Smallest smoothing-length coefficient at which a particle's own volume makes at most
    a third of its depth sum on a regular lattice: V W(0) / h = W(0) l^dims / B^dims."""
    return (_W0[kernel, dims] / SELF_SHARE_MAX) ** (1.0 / dims)


def default_smoothing(dims: int, integrator: str) -> str:
    """&numerics smoothing when a scene does not say: one length per particle in 2-D, where it
    lowers the error of every test case (docs/accuracy_cost.md, "Smoothing length"); in 1-D the
    paper's global length, since the 1-D scenes are the paper's dam-break reproductions (Ritter,
    Mangeney), where its method is what is tested.  Eq. 39's central update keeps the paper's
    length too: with per-particle lengths it gains energy (CENTRAL_WITH_PARTICLE)."""
    return "particle" if dims == 2 and integrator != "central" else "global"


CENTRAL_WITH_PARTICLE = ("the central update (eq. 39) with per-particle lengths gains energy: Ritter at 4000 "
                         "particles E = 0.020 against 0.0018 with the leapfrog (its steps shrinking as the "
                         "particles gain energy), a frictionless 2-D thin front gains 2.2 % of its energy "
                         "scale in 3 s (the stress suite allows 0.5 %); use integrator = 'leapfrog' "
                         "(docs/accuracy_cost.md)")


def _check_B(p, key, B, kernel, dims, used_for):
    b_min = min_B(kernel, dims)
    if B < b_min - 1e-12:
        share = _W0[kernel, dims] / B ** dims
        raise InputError(p, "numerics", key,
                         f"must be >= {b_min:.2f} with {dims}-D {kernel} kernels ({used_for}), got {B:g}: "
                         f"with l = B spacings a particle's own volume would make {100 * share:.0f} % of its "
                         f"depth sum (at most a third keeps the depth and its gradient a sum over neighbours "
                         f"rather than over the particle itself; V W(0)/h = {_W0[kernel, dims]:.3g}/B^{dims})")


def validate(sc: Scene) -> Scene:
    """Cross-key checks; returns the scene with derived values resolved."""
    p = sc.path
    m, t, r, b, nm, o = sc.material, sc.topography, sc.release, sc.boundaries, sc.numerics, sc.output
    dims = sc.scene.dims

    _warn_small_angles(sc)
    if len(t.seg_slope) != len(t.seg_length):
        raise InputError(p, "topography", "seg_slope",
                         f"has {len(t.seg_slope)} values but seg_length has {len(t.seg_length)}")
    if m.rheology == "voellmy":
        if m.phi_bed is None:
            raise InputError(p, "material", "phi_bed", "is required for rheology = 'voellmy'")
        if len(m.phi_bed) not in (1, len(t.seg_length)):
            raise InputError(p, "material", "phi_bed",
                             f"needs 1 value or one per topography segment ({len(t.seg_length)}), "
                             f"got {len(m.phi_bed)}")
    if m.turbulence != "hungr" and not (m.rheology == "voellmy" and m.xi > 0):
        raise InputError(p, "material", "turbulence",
                         f"'{m.turbulence}' reads the turbulent term of rheology = 'voellmy' with xi > 0 "
                         f"(here rheology = '{m.rheology}', xi = {m.xi:g}), which has none")
    if m.rheology == "viscous" and m.mu is None:
        raise InputError(p, "material", "mu", "is required for rheology = 'viscous'")
    sc = _check_pore_pressure(sc)
    m = sc.material
    if m.effective_stress and not m.earth_pressure:
        raise InputError(p, "material", "effective_stress", "needs earth_pressure = .true. (it sets the bounds of k)")
    if m.earth_pressure:
        if m.rheology != "voellmy":
            raise InputError(p, "material", "earth_pressure",
                             "applies to frictional materials only (rheology = 'voellmy'); fluids have k = 1")
        if m.phi_int is None:
            raise InputError(p, "material", "phi_int", "is required when earth_pressure = .true.")
        # with effective_stress the bounds use the grains' own basal friction, otherwise phi_eff
        over = [phi for phi in m.phi_bed if (phi if m.effective_stress else phi_eff(phi, m.r_u)) > m.phi_int]
        if over:
            kind = "basal friction" if m.effective_stress else "effective basal friction"
            warnings.warn(f"{p}: &material phi_bed: {kind} {over} deg exceeds phi_int = "
                          f"{m.phi_int} deg; the earth-pressure bounds use phi_b = phi_int there",
                          stacklevel=2)

    if r.kind == "box":
        if not r.s_max > r.s_min:
            raise InputError(p, "release", "s_max", f"must exceed s_min ({r.s_min}), got {r.s_max}")
        if dims == 2 and not r.y_max > r.y_min:
            raise InputError(p, "release", "y_max", f"must exceed y_min ({r.y_min}), got {r.y_max}")
        if (r.spacing is None) == (r.n_particles is None):
            raise InputError(p, "release", "spacing", "give exactly one of spacing and n_particles")
        if r.n_particles is not None:
            if dims == 1:
                spacing = (r.s_max - r.s_min) / r.n_particles
            else:
                spacing = math.sqrt((r.s_max - r.s_min) * (r.y_max - r.y_min) / r.n_particles)
            sc = _replace(sc, "release", spacing=spacing, n_particles=None)
            r = sc.release
        n_s = (r.s_max - r.s_min) / r.spacing
        if n_s < 1.0:
            raise InputError(p, "release", "spacing", f"is larger than the release ({r.s_max - r.s_min} m)")
        bed_lo, bed_hi = t.s_start, t.s_start + sum(t.seg_length)
        if r.s_min < bed_lo - 1e-9:
            raise InputError(p, "release", "s_min", f"{r.s_min:g} m lies upstream of the bed (it starts at "
                             f"&topography s_start = {bed_lo:g} m); the release must lie on the bed")
        if r.s_max > bed_hi + 1e-9:
            raise InputError(p, "release", "s_max", f"{r.s_max:g} m lies beyond the end of the bed "
                             f"(s = {bed_hi:g} m); the release must lie on the bed")
        h_min = r.depth + r.depth_gradient * (r.s_min - r.s_max)
        if h_min <= 0:
            raise InputError(p, "release", "depth_gradient",
                             f"makes the depth at s_min {h_min:.3g} m (it must stay > 0)")
    else:
        if r.file is None:
            raise InputError(p, "release", "file", "is required for kind = 'file'")
        if r.spacing is None:
            raise InputError(p, "release", "spacing", "is required for kind = 'file' (the lattice spacing)")
        f = (Path(p).parent / r.file)
        if not f.is_file():
            raise InputError(p, "release", "file", f"release file '{f}' does not exist")

    if dims == 1:
        _check_B(p, "B", nm.B, nm.kernel, 1, "dims = 1")
    else:
        _check_B(p, "B", nm.B, nm.kernel, 2, "dims = 2")
        if sc.scene.handover:
            _check_B(p, "B_channel", nm.B_channel, nm.kernel, 1, "the quasi-2-D channel phase of the hand-over")
        elif sc.monitor.free_field:
            _check_B(p, "B", nm.B, nm.kernel, 1, "also used by the quasi-2-D free-field run")
    if nm.smoothing is None:
        sc = _replace(sc, "numerics", smoothing=default_smoothing(dims, nm.integrator))
        nm = sc.numerics
        if dims == 2 and nm.smoothing == "global":  # not the 2-D default: say so (a sweep over integrators)
            warnings.warn(f"{p}: &numerics smoothing: not given; with integrator = 'central' a 2-D scene takes "
                          "the global length, not one per particle (which that update makes gain energy)",
                          stacklevel=2)
    elif nm.smoothing == "particle" and nm.integrator == "central":
        warnings.warn(f"{p}: &numerics smoothing: {CENTRAL_WITH_PARTICLE}", stacklevel=2)
    alpha = artificial_viscosity(sc)
    if alpha > AV_ALPHA_HIGH:
        warnings.warn(f"{p}: &numerics artificial_viscosity: {alpha:g} is above "
                      f"{AV_ALPHA_HIGH:g}; Monaghan's values are 0.5-1, larger ones smear fronts and bores over "
                      "several smoothing lengths", stacklevel=2)
    if nm.cfl > 0.2:
        why = ("the central update then adds energy (measured: a frictionless collapse gains 2-5 % at cfl "
               "0.2-0.5, 0.3 % at 0.1)" if nm.integrator == "central" else
               "PHYSICS.md s. 7 reports that a Coulomb deposit can then re-mobilise")
        warnings.warn(f"{p}: &numerics cfl: {nm.cfl:g} is above 0.2; {why}", stacklevel=2)
    if nm.dt_min >= nm.dt_max:
        raise InputError(p, "numerics", "dt_min", f"must be below dt_max ({nm.dt_max}), got {nm.dt_min}")
    if o.times is not None and o.every is not None:
        raise InputError(p, "output", "every", "give times or every, not both")
    if o.times is not None:
        late = [x for x in o.times if x > sc.scene.t_end]
        if late:
            raise InputError(p, "output", "times", f"{late} lie after t_end = {sc.scene.t_end}")
    if b.gate and b.settle_time <= 0.0:
        raise InputError(p, "boundaries", "settle_time", "must be > 0 with gate = .true.")
    if dims == 1 and (b.periodic_sides or sc.scene.handover):
        key = "periodic_sides" if b.periodic_sides else "handover"
        grp = "boundaries" if b.periodic_sides else "scene"
        raise InputError(p, grp, key, "needs dims = 2")
    if dims == 2 and b.periodic_sides and r.kind == "box":
        half = 0.5 * t.channel_width
        if r.y_min < -half - 1e-12 or r.y_max > half + 1e-12:
            raise InputError(p, "release", "y_max" if r.y_max > half else "y_min",
                             f"the release must lie inside the periodic channel (|y| <= {half} m)")
        if r.s_max > t.channel_end:
            raise InputError(p, "release", "s_max",
                             f"the release must lie inside the channel (s_max <= channel_end = {t.channel_end})")
        walls = [k for k in ("back_wall", "gate") if getattr(b, k)]
        if walls and (abs(r.y_min + half) > 1e-9 or abs(r.y_max - half) > 1e-9):
            raise InputError(p, "release", "y_min" if abs(r.y_min + half) > 1e-9 else "y_max",
                             f"with {' and '.join(walls)} in a periodic channel the storage is the channel's "
                             f"full width: the release must span y = {-half:g} .. {half:g} m (got {r.y_min:g} .. "
                             f"{r.y_max:g}), or the ghost walls leave a gap beside them")
        if t.channel_width < 2.0 * nm.B * r.spacing:
            raise InputError(p, "topography", "channel_width",
                             f"is narrower than two smoothing lengths (2 B spacing = {2 * nm.B * r.spacing:g} m); "
                             "periodic copies need width >= 2 l")
    if sc.scene.handover:
        if not b.periodic_sides:
            raise InputError(p, "scene", "handover", "needs periodic_sides = .true. (the channel of the 1-D phase)")
        if channel_mouth(t) is None:
            raise InputError(p, "topography", "channel_end", "must be set for handover (the hand-over point)")
        if r.kind != "box":
            raise InputError(p, "release", "kind", "must be 'box' for handover (the 1-D phase is extruded "
                             "across the box's y_min .. y_max)")
    if o.peak_spacing is None:
        sc = _replace(sc, "output", peak_spacing=0.1 * t.channel_width)
        o = sc.output
    if o.peak_fields and channel_mouth(t) is None:
        raise InputError(p, "output", "peak_fields", "needs a channel mouth (&topography channel_end): the maps "
                         "cover the channel and the basin past it")
    if peak_fields_wanted(sc):
        *_, ns, ny = peak_grid_extent(sc)
        if ny * ns > PEAK_CELLS_MAX:
            raise InputError(p, "output", "peak_spacing",
                             f"{o.peak_spacing:g} m makes {ny} x {ns} peak-field cells over the bed (at most "
                             f"{PEAK_CELLS_MAX:.0e}); choose a coarser spacing")
    mo = sc.monitor
    if mo.barrier_lines is not None and channel_mouth(t) is None:
        raise InputError(p, "monitor", "barrier_lines", "need a channel mouth (&topography channel_end)")
    if mo.barrier_lines is not None:
        end = t.s_start + sum(t.seg_length)
        far = [d for d in mo.barrier_lines if t.channel_end + d > end]
        if far:
            raise InputError(p, "monitor", "barrier_lines",
                             f"{far} m past the mouth lie beyond the end of the bed "
                             f"(s = {end:g} m, {end - t.channel_end:g} m past the mouth)")
    if mo.load_window < mo.every:
        raise InputError(p, "monitor", "load_window",
                         f"must be at least the monitor interval every = {mo.every:g} s (the line loads are "
                         f"recorded as means over every), got {mo.load_window:g}")
    if b.periodic_until is not None:
        if not b.periodic_sides:
            raise InputError(p, "boundaries", "periodic_until", "needs periodic_sides = .true.")
        if channel_mouth(t) is None or b.periodic_until < t.channel_end:
            raise InputError(p, "boundaries", "periodic_until",
                             f"must be at least channel_end (the sides are periodic inside the channel), got "
                             f"{b.periodic_until:g}" + ("" if channel_mouth(t) is None else
                                                         f" < {t.channel_end:g}"))
    if mo.free_field and (dims != 2 or mo.barrier_lines is None):
        raise InputError(p, "monitor", "free_field", "needs dims = 2 and barrier_lines")
    if o.sensor_y is not None and (o.sensor_s is None or len(o.sensor_y) != len(o.sensor_s)):
        raise InputError(p, "output", "sensor_y", "needs one value per sensor_s")
    bed = (t.s_start, t.s_start + sum(t.seg_length))
    off = [x for x in (o.sensor_s or []) if not bed[0] <= x <= bed[1]]
    if off:
        raise InputError(p, "output", "sensor_s", f"{off} lie off the bed (s = {bed[0]:g} .. {bed[1]:g} m)")
    if dims == 2 and o.sensor_y is not None:
        half_basin = 0.5 * max(t.basin_width, t.channel_width)
        off = [y for y in o.sensor_y if abs(y) > half_basin]
        if off:
            raise InputError(p, "output", "sensor_y",
                             f"{off} lie outside the basin (|y| <= basin_width/2 = {half_basin:g} m)")
    for key in ("froude_s_min", "froude_s_max"):
        x = getattr(mo, key)
        if x is not None and not bed[0] <= x <= bed[1]:
            raise InputError(p, "monitor", key, f"{x:g} m lies off the bed (s = {bed[0]:g} .. {bed[1]:g} m)")
    if channel_mouth(t) is None and (mo.froude_s_min is None) != (mo.froude_s_max is None):
        # without a channel mouth there is no default for the missing end
        missing = "froude_s_max" if mo.froude_s_max is None else "froude_s_min"
        raise InputError(p, "monitor", missing, "is required with the other end of the monitoring region when "
                         "the scene has no channel mouth (&topography channel_end)")
    if mo.froude_s_min is not None and mo.froude_s_max is not None and mo.froude_s_min >= mo.froude_s_max:
        raise InputError(p, "monitor", "froude_s_max",
                         f"must exceed froude_s_min ({mo.froude_s_min:g} m), got {mo.froude_s_max:g}")
    ob = sc.observations
    for tk, vk in (("front_t", "front"), ("spread_t", "spread"), ("arrival_s", "arrival_t"),
                   ("arrival_s", "peak_depth")):
        a, v = getattr(ob, tk), getattr(ob, vk)
        optional = vk == "peak_depth" and v is None  # gauges may record arrivals without depths
        if not optional and ((a is None) != (v is None) or (a is not None and len(a) != len(v))):
            raise InputError(p, "observations", vk, f"needs one value per {tk}")
    return sc


def bed_end(topography) -> float:
    """s of the downstream end of the bed (m)."""
    return topography.s_start + sum(topography.seg_length)


def channel_mouth(topography) -> float | None:
    """s of the channel mouth, or None when the scene has none: &topography channel_end
    beyond the end of the bed (its default NO_MOUTH) leaves the whole bed a channel.  The
    solver's periodic sides and basin edge take channel_end as it is (no particle lies
    beyond it then); everything that reports on or draws the mouth asks here."""
    end = topography.channel_end
    return None if end > bed_end(topography) else end


def peak_fields_wanted(sc) -> bool:
    """Whether a run of this scene computes the peak-field maps: as &output peak_fields says,
    by default for a scene with a quasi-3-D phase and a channel mouth."""
    if sc.output.peak_fields is not None:
        return bool(sc.output.peak_fields)
    return sc.scene.dims == 2 and channel_mouth(sc.topography) is not None


def peak_grid_extent(sc):
    """(s0, y0, ds, dy, ns, ny) of the peak-field grid (dasph.peak_fields): cells of side
    peak_spacing from the upstream end of the bed to the end of the runout region (the
    mouth plus basin_length, or the end of the bed), across the basin width (or the
    channel's, if wider); (s0, y0) is its lower-left corner."""
    t = sc.topography
    ds = sc.output.peak_spacing
    mouth = channel_mouth(t)
    s_hi = bed_end(t)
    if t.basin_length and mouth is not None:
        s_hi = min(s_hi, mouth + t.basin_length)
    ns = max(1, int(math.ceil((s_hi - t.s_start) / ds - 1e-9)))
    width = max(t.basin_width, t.channel_width)
    ny = max(1, int(round(width / ds)))
    return t.s_start, -0.5 * width, ds, width / ny, ns, ny


ANGLE_SLIP_DEG = 2.0  # every angle of a scene below this (and some not 0): probably radians


def _warn_small_angles(sc: Scene) -> None:
    """Angles are in degrees; a scene whose every non-zero angle is below 2 deg (friction
    angles, slopes) was most likely written in radians (0.5236 rad = 30 deg)."""
    angles = {}
    for g, keys in SCHEMA.items():
        for k in keys:
            v = getattr(getattr(sc, g), k.name)
            if k.units == "deg" and v is not None:
                for x in (v if isinstance(v, list) else [v]):
                    angles.setdefault(f"&{g} {k.name}", []).append(x)
    nonzero = [abs(x) for vs in angles.values() for x in vs if x != 0]
    if nonzero and max(nonzero) < ANGLE_SLIP_DEG:
        given = "; ".join(f"{name} = {', '.join(f'{x:g}' for x in vs)}" for name, vs in angles.items())
        radians = ", ".join(f"{x:g} rad = {math.degrees(x):.3g} deg" for x in dict.fromkeys(nonzero))
        warnings.warn(f"{sc.path}: every angle of the scene is below {ANGLE_SLIP_DEG:g} deg ({given}): angles are "
                      f"in degrees; if these are radians, {radians}", stacklevel=3)


_DERIVED_D = ("permeability", "fluid_viscosity", "compressibility")


def _check_pore_pressure(sc: Scene) -> Scene:
    """The evolving pore pressure's keys: one diffusivity (given, or from permeability,
    fluid viscosity and compressibility), basal friction to act on, a hydrostatic ratio
    below one; none of its keys with a constant ratio."""
    p, m = sc.path, sc.material
    own = ("diffusivity", "rho_fluid") + _DERIVED_D
    if m.pore_pressure == "constant":
        given = [k for k in own if getattr(m, k) is not None]
        if given:
            raise InputError(p, "material", given[0], "applies to pore_pressure = 'evolving' only "
                             "(the scene keeps the ratio constant)")
        return sc
    if m.rheology != "voellmy":
        raise InputError(p, "material", "pore_pressure",
                         f"'evolving' needs basal friction for the pore pressure to act on (rheology = 'voellmy'); "
                         f"rheology = '{m.rheology}' has none")
    parts = [k for k in _DERIVED_D if getattr(m, k) is not None]
    if m.diffusivity is not None and parts:
        raise InputError(p, "material", parts[0], "give diffusivity or permeability, fluid_viscosity and "
                         "compressibility, not both")
    if m.diffusivity is None:
        if not parts:
            raise InputError(p, "material", "diffusivity", "is required with pore_pressure = 'evolving' (or "
                             "permeability, fluid_viscosity and compressibility)")
        missing = [k for k in _DERIVED_D if getattr(m, k) is None]
        if missing:
            raise InputError(p, "material", missing[0], f"is required with {', '.join(parts)} (the diffusivity "
                             "is permeability / (fluid_viscosity compressibility))")
    if m.rho_fluid is None:
        sc = _replace(sc, "material", rho_fluid=1000.0)
        m = sc.material
    if not m.rho_fluid < m.rho:
        raise InputError(p, "material", "rho_fluid", f"must be below rho ({m.rho:g} kg/m^3), got {m.rho_fluid:g}: "
                         "the hydrostatic ratio rho_fluid / rho must be below 1")
    return sc


def pore_diffusivity(material) -> float:
    """D of eq. 44 (m^2/s): the given diffusivity, or k / (mu_f m_v) (docs/physics.md)."""
    m = material
    if m.diffusivity is not None:
        return m.diffusivity
    return m.permeability / (m.fluid_viscosity * m.compressibility)


def artificial_viscosity(sc: Scene) -> float:
    """alpha of &numerics artificial_viscosity (0 when absent: no artificial viscosity)."""
    alpha = sc.numerics.artificial_viscosity
    return 0.0 if alpha is None else float(alpha)


def phi_eff(phi_bed: float, r_u: float) -> float:
    """Mobilised basal friction angle (deg): tan(phi_eff) = (1 - r_u) tan(phi_bed)."""
    return math.degrees(math.atan((1.0 - r_u) * math.tan(math.radians(phi_bed))))


def namelist_text(scene: Scene) -> str:
    """The fully resolved scene as namelist text (every key with the value used)."""
    nml = f90nml.Namelist()
    for g, values in scene.given().items():
        nml[g] = f90nml.Namelist(values)
    return str(nml) + "\n"


def write_namelist(scene: Scene, path) -> None:
    """Write the fully resolved scene (every key with the value used), below a comment
    line naming the dasph version and commit that wrote it (namelist_body drops it)."""
    from .output import atomic_write_text, build_text
    atomic_write_text(Path(path), f"{STAMP}{build_text()}\n" + namelist_text(scene))


STAMP = "! written by "  # the first line of a resolved.nml


def namelist_body(text: str) -> str:
    """A resolved.nml's text without its leading comment lines (the version stamp): the
    scene alone, as namelist_text gives it, whichever dasph wrote the file."""
    lines = text.splitlines(keepends=True)
    while lines and lines[0].lstrip().startswith("!"):
        lines.pop(0)
    return "".join(lines)


def schema_markdown() -> str:
    """docs/input.md: every group and key with units, default and meaning."""
    lines = ["# dasph scene files: every key", "",
             "Generated from `pydriver/dasph/config.py` (`python -m dasph.config > docs/input.md`); "
             "a test checks that it is current. Lengths in m, times in s, angles in degrees.", "",
             "What the numbers mean on the ground (s along the bed, bed-normal depths, arcs centred on "
             "the joint of their segments, the storage as the release box, a level surface behind a gate), "
             "with a sketch: [scene_geometry.md](scene_geometry.md). `dasph check SCENE.nml` prints the "
             "geometry a scene builds.", "",
             "Groups " + ", ".join(f"`&{g}`" for g in REQUIRED_GROUPS) + " are required in every scene file; the "
             "others may be left out. Keys may be omitted where a default is shown; `(none)` means absent unless "
             "given, and required only where the check says so. An unknown group or key, a key given twice, a "
             "group not closed by `/` and a value outside its range (density 100-5000 kg/m^3, angles in "
             "degrees) are errors.", ""]
    for g, keys in SCHEMA.items():
        lines += [f"## &{g}", "", "| key | type | units | default | meaning |", "|---|---|---|---|---|"]
        for k in keys:
            d = "(none)" if k.default is NONE else repr(k.default)
            lines.append(f"| `{k.name}` | {k.kind} | {k.units} | {d} | {k.meaning} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(schema_markdown())
