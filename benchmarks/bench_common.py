"""Shared pieces of the performance benchmarks: scenes, timing, records, tables.

Timings on this machine are noisy (2 cores shared with other work), so every
benchmark interleaves the variants it compares and reports the minimum over
repeats: the least disturbed measurement of each, taken in the same run.
"""
from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
IMG = ROOT / "docs" / "img"
SLOPE = 10.0      # deg, the frictionless plane of the throughput scenes
SPACING = 0.1     # m, lattice spacing (the cost does not depend on it)


def plane_scene(dims: int, n: int, B: float | None = None, *, aspect: float = 1.0, material=None,
                topography=None, boundaries=None, release=None, smoothing: str = "global"):
    """Uniform box release of about n particles on a 10 deg frictionless plane.

    2-D boxes are `aspect` times longer (along s) than wide.  The global smoothing length by
    default, in 2-D too: the engine's step against the NumPy baseline of the same step."""
    from dasph.config import build_scene
    B = (10.0 if dims == 1 else 4.0) if B is None else B
    if dims == 1:
        length = n * SPACING
        rel = {"s_min": -length, "s_max": 0.0}
    else:
        width = math.sqrt(n / aspect) * SPACING
        length = aspect * width
        rel = {"s_min": -length, "s_max": 0.0, "y_min": -width / 2, "y_max": width / 2}
    rel.update({"depth": 1.0, "n_particles": int(n)})
    rel.update(release or {})
    reach = 10 * length + 1000.0
    topo = {"seg_length": [2 * reach], "seg_slope": [SLOPE], "s_start": -reach}
    topo.update(topography or {})
    return build_scene({
        "scene": {"dims": dims, "t_end": 1.0},
        "material": material or {"rheology": "frictionless"},
        "topography": topo,
        "release": rel,
        "boundaries": boundaries or {},
        "numerics": {"B": B, "smoothing": smoothing},
    })


def best_of(fn, repeats: int, number: int = 1) -> tuple[float, list[float]]:
    """(min, all) seconds per call of fn over `repeats` blocks of `number` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times), times


def steps_for(seconds_per_step: float, block: float = 0.25, cap: int = 200) -> int:
    """Steps in one timed block, so that a block lasts about `block` seconds."""
    return int(min(cap, max(1, round(block / max(seconds_per_step, 1e-9)))))


def snapshot(sim) -> dict:
    """Copy of a Simulation's evolving state, so that every timed block can start
    from the same particles (the layer spreads and l grows as it runs): the particle
    arrays, the scalars a checkpoint keeps (Simulation._SCALARS: the clock, l and its
    history, which the leapfrog extrapolates from), the terms' counters and the
    leapfrog's accelerations at the current positions."""
    p = sim.p
    snap = {"arrays": {k: getattr(p, k).copy() for k in p.array_names()},
            "scalars": {k: getattr(sim, k) for k in sim._SCALARS},
            "hs": sim.kernel.hs, "n": p.n,
            "terms": [{k: v for k, v in vars(t).items() if isinstance(v, (bool, int, float))}
                      for t in sim.terms],
            "kick_ready": sim._kick_ready,
            "kick": [a.copy() for a in (sim.ax, sim.ay, sim.gn)]}
    return snap


def rewind(sim, snap: dict) -> None:
    """Put a Simulation back to a snapshot (in place: the buffers and views stay)."""
    p = sim.p
    if p.n != snap["n"]:
        raise RuntimeError("the particle set changed since the snapshot")
    for k, a in snap["arrays"].items():
        getattr(p, k)[...] = a
    for k, v in snap["scalars"].items():
        setattr(sim, k, v)
    sim.kernel.hs = snap["hs"]
    for t, d in zip(sim.terms, snap["terms"]):
        for k, v in d.items():
            setattr(t, k, v)
    for a, saved in zip((sim.ax, sim.ay, sim.gn), snap["kick"]):
        a[...] = saved
    sim._kick_ready = snap["kick_ready"]


def cpu_counters() -> list[int]:
    """Aggregate /proc/stat counters (user nice system idle iowait irq softirq steal)."""
    try:
        return [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    except (OSError, ValueError):
        return []


def steal_fraction(before: list[int], after: list[int]) -> float | None:
    """Share of CPU time the hypervisor gave to others between two cpu_counters()."""
    if len(before) < 8 or len(after) < 8:
        return None
    d = [b - a for a, b in zip(before, after)]
    total = sum(d)
    return d[7] / total if total > 0 else None


class LoadMonitor:
    """CPU used by other processes while a benchmark runs (in cores, averaged):
    busy time of the whole machine minus this process's own CPU time."""

    def __enter__(self):
        self.c0, self.t0, self.w0 = cpu_counters(), os.times(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.result = self.read()
        return False

    def read(self) -> dict:
        c1, t1, w1 = cpu_counters(), os.times(), time.perf_counter()
        wall = w1 - self.w0
        out = {"wall_s": wall, "steal_fraction": steal_fraction(self.c0, c1)}
        if len(c1) >= 8 and len(self.c0) >= 8 and wall > 0:
            tick = os.sysconf("SC_CLK_TCK")
            d = [b - a for a, b in zip(self.c0, c1)]
            busy = (d[0] + d[1] + d[2] + d[5] + d[6]) / tick
            own = sum(t1[k] - self.t0[k] for k in range(4))
            out["own_cores"] = own / wall
            out["other_cores"] = max(0.0, (busy - own) / wall)
        return out


def wait_for_quiet(threshold: float | None = None, window: float = 2.0, max_wait: float = 120.0) -> dict:
    """Wait (at most max_wait s) until other processes use less than `threshold`
    (default QUIET) cores over a `window`; returns the last measurement."""
    threshold = QUIET if threshold is None else threshold
    t_end = time.perf_counter() + max_wait
    while True:
        with LoadMonitor() as m:
            time.sleep(window)
        if m.result.get("other_cores", 0.0) < threshold or time.perf_counter() > t_end:
            return m.result


QUIET = 0.1  # cores used by other processes above which a timed block counts as disturbed


def timed(fn, number: int = 1) -> tuple[float, float]:
    """(seconds per call of fn over `number` calls, cores other processes used meanwhile)."""
    with LoadMonitor() as m:
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        t = (time.perf_counter() - t0) / number
    return t, m.result.get("other_cores", 0.0)


class Samples:
    """Timed blocks of one variant; the estimate is the minimum over the blocks
    that other processes left undisturbed (over all blocks if none was)."""

    def __init__(self):
        self.t, self.other = [], []

    def add(self, sample: tuple[float, float]) -> None:
        self.t.append(sample[0])
        self.other.append(sample[1])

    def clean(self) -> list[float]:
        return [t for t, o in zip(self.t, self.other) if o < QUIET]

    def enough(self, want: int) -> bool:
        return len(self.clean()) >= want

    def best(self) -> float:
        return min(self.clean() or self.t)

    def record(self) -> dict:
        return {"all": self.t, "other_cores": self.other, "clean_blocks": len(self.clean())}


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    import numpy
    import scipy
    info = {
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "cores_available": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "load_average": os.getloadavg(),
    }
    try:
        mem = Path("/proc/meminfo").read_text().splitlines()[0].split()
        info["memory_GiB"] = round(int(mem[1]) / 2**20, 1)
    except (OSError, IndexError, ValueError):
        pass
    try:
        info["gfortran"] = subprocess.run(["gfortran", "--version"], capture_output=True, text=True,
                                          check=False).stdout.splitlines()[0]
    except (OSError, IndexError):
        pass
    try:
        info["git_commit"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                            capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        pass
    return info


def write_record(name: str, record: dict) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    record = {"benchmark": name, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine(), **record}
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(record, indent=1, default=_plain) + "\n")
    return path


def _plain(o):
    import numpy as np
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def markdown_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """rows as a Markdown table; columns are (key, header, format) with format a
    str.format spec ('' for str()), missing values shown as '-'."""
    head = "| " + " | ".join(h for _, h, _ in columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    lines = [head, rule]
    for r in rows:
        cells = []
        for key, _, fmt in columns:
            v = r.get(key)
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                cells.append("-")
            else:
                cells.append(format(v, fmt) if fmt else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def say(*args):
    print(*args, flush=True)


def steady_allocator() -> None:
    """glibc's allocator: arrays of any size from the heap (M_MMAP_THRESHOLD 1 GiB), freed
    memory kept (M_TRIM_THRESHOLD), so that the NumPy baseline's temporaries of each step reuse
    pages instead of mapping and faulting in fresh ones. Left to glibc's adaptive threshold the
    baseline's time depended on the process's history: 333-359 ms a 2-D step at 1e5 in a fresh
    process, 237-254 ms with the heap (and 250 ms in make bench's full run, after the 1e6
    blocks had raised the threshold). The engine keeps its work arrays, so this gives the
    baseline its best conditions."""
    import ctypes
    try:
        libc = ctypes.CDLL(None)
        libc.mallopt(-3, ctypes.c_int(1 << 30))      # M_MMAP_THRESHOLD
        libc.mallopt(-1, ctypes.c_int(2 ** 31 - 1))  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):  # not glibc: its own allocator's behaviour
        pass


def baseline_module():
    """benchmarks/baseline_numpy.py, importable from any working directory (the allocator
    set for it first: steady_allocator)."""
    steady_allocator()
    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
    import baseline_numpy
    return baseline_numpy
