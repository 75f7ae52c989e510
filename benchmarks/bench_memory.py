"""Peak resident memory per particle at N = 1e6 (engine and NumPy baseline).

Each measurement runs in a fresh subprocess: it imports everything first, takes
the resident set size then as the interpreter baseline, builds the scene's
Simulation (start-up fixed point included) and runs 3 steps, and reports
(ru_maxrss - baseline) / N.  The arrays the engine holds are also added up
(capacity, of which untouched pages of zero-filled buffers are not resident).

Writes benchmarks/results/memory.json.
Usage: python benchmarks/bench_memory.py [--n N] [--no-baseline]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from bench_common import markdown_table, say, write_record

HERE = Path(__file__).resolve().parent


def _owner(a):
    while a.base is not None and hasattr(a.base, "nbytes"):
        a = a.base
    return a


def engine_arrays(sim) -> dict:
    """Bytes of the NumPy buffers the simulation owns, by where they live."""
    import numpy as np
    seen, out = set(), {}

    def visit(where, obj, depth=0):
        if isinstance(obj, np.ndarray):
            o = _owner(obj)
            if id(o) not in seen:
                seen.add(id(o))
                out[where] = out.get(where, 0) + o.nbytes
        elif isinstance(obj, dict) and depth < 2:
            for v in obj.values():
                visit(where, v, depth + 1)
        elif isinstance(obj, (list, tuple)) and depth < 2:
            for v in obj:
                visit(where, v, depth + 1)

    visit("cells (Neighbours: positions in cell order, cells, columns, strips)", vars(sim.nb))
    visit("particle state", vars(sim.p))
    visit("step buffers", {k: v for k, v in vars(sim).items() if k not in ("p", "nb", "terms")})
    for t in sim.terms:
        visit(f"term {t.name}", vars(t))
    return out


def child(kind: str, dims: int, n: int) -> dict:
    import gc
    import resource

    import numpy as np
    import psutil
    import scipy.spatial  # noqa: F401  (imported before the baseline is taken)

    from bench_common import baseline_module, plane_scene
    from dasph import engine
    from dasph.scene import build_particles
    from dasph.solver import Simulation
    engine.set_threads(1)
    sc = plane_scene(dims, n)
    gc.collect()
    proc = psutil.Process()
    rss0 = proc.memory_info().rss
    out = {"kind": kind, "dims": dims, "rss_before_bytes": rss0}
    if kind == "engine":
        sim = Simulation(sc)
        for _ in range(3):
            sim.step()
        out["N"] = sim.p.n_fluid
        out["arrays_bytes"] = engine_arrays(sim)
    else:  # the baseline with its allocator (steady_allocator); the engine's child keeps glibc's default
        bl = baseline_module()
        p = build_particles(sc, dims)
        B = sc.numerics.B
        hs = B * (p.spacing if dims == 1 else float(np.sqrt(p.vol[0] / p.h_initial)))
        st = bl.State(x=p.x.copy(), y=p.y.copy(), u=p.u.copy(), v=p.v.copy(), vol=p.vol.copy(), hs=hs)
        del p
        pm = bl.Params(dims=dims, B=B)
        for _ in range(2):
            bl.step(st, pm)
        out["N"] = len(st.x)
        out["pairs"] = st.pairs
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    out["rss_end_bytes"] = proc.memory_info().rss
    out["peak_increase_bytes"] = out["peak_rss_bytes"] - rss0
    out["bytes_per_particle"] = out["peak_increase_bytes"] / out["N"]
    if kind == "engine":  # counted after the peak was read: the count takes memory of its own
        out["pairs"] = sim.nb.ordered_pair_count()
    return out


def run_child(kind, dims, n) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", kind, str(dims), str(int(n))]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=HERE, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"memory child {kind} {dims}-D failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--child", nargs=3, metavar=("KIND", "DIMS", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kind, dims, n = args.child
        print(json.dumps(child(kind, int(dims), int(n))))
        return
    rows = []
    kinds = ("engine",) if args.no_baseline else ("engine", "baseline")
    for dims in (1, 2):
        for kind in kinds:
            r = run_child(kind, dims, args.n)
            r["MB_peak_increase"] = r["peak_increase_bytes"] / 2**20
            r["pairs_per_particle"] = r["pairs"] / r["N"]
            if "arrays_bytes" in r:
                r["array_bytes_per_particle"] = sum(r["arrays_bytes"].values()) / r["N"]
            rows.append(r)
            say(f"  {kind} {dims}-D N={r['N']:,}: {r['bytes_per_particle']:.0f} B/particle")
    cols = [("kind", "", ""), ("dims", "dims", "d"), ("N", "N", ",d"), ("pairs_per_particle", "pairs/particle", ".1f"),
            ("MB_peak_increase", "peak RSS increase (MiB)", ".0f"), ("bytes_per_particle", "bytes/particle", ".0f"),
            ("array_bytes_per_particle", "arrays held (capacity)", ".0f")]
    say(markdown_table(rows, cols))
    for r in rows:
        if "arrays_bytes" in r:
            by_size = sorted(r["arrays_bytes"].items(), key=lambda kv: -kv[1])
            parts = ", ".join(f"{k} {v / r['N']:.0f}" for k, v in by_size)
            say(f"  engine {r['dims']}-D arrays by owner (B/particle): {parts}")
    write_record("memory", {"rows": rows, "target_bytes_per_particle": 1024,
                            "method": "ru_maxrss of a fresh subprocess minus its RSS after imports"})


if __name__ == "__main__":
    main()
