"""Where the time of one 2-D step at 1e5 particles goes, and how far the pair
loops are from the machine's limits.

1. Each phase of `Simulation.step` timed on its own, with the arguments the
   solver uses (the binning into cells and strips; the one sweep of the pair sums
   straight from the cells, no neighbour lists; the per-particle updates of the
   kick-drift-kick step; the re-sort by cell done every 25 steps), 1 and 2
   threads, minimum of repeats.  What the phases do not account for is the
   Python between the calls.
2. cProfile of a few steps (the Python side).
3. Machine limits measured here: memory copy bandwidth and dgemm rate (one
   thread), against which the pair loops' arithmetic and traffic are set, plus
   a look at the compiled pair loop (objdump) when the build folder is there.

Writes benchmarks/results/profile.json.
Usage: python benchmarks/bench_profile.py [--n N]
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the dgemm peak of one core

import argparse
import cProfile
import io
import json
import pstats
import re
import subprocess
import time
from pathlib import Path

from bench_common import (QUIET, ROOT, LoadMonitor, best_of, markdown_table, plane_scene, rewind, say, snapshot,
                          write_record)

# Floating-point operations per owned pair (each pair once, added to both ends), counted
# from fortran/kernel_sums.f90 and kernel_eval.inc (sub, mul, add, fma, min, max as 1 each;
# sqrt and division listed apart).
FLOPS = {"pair_sums (depth and gradient)": {"flops": 31, "sqrt": 1, "div": 1}}


def machine_limits() -> dict:
    import numpy as np
    out = {}
    a = np.ones(32 * 2**20)  # 256 MiB
    b = np.empty_like(a)
    t, _ = best_of(lambda: np.copyto(b, a), 5)
    out["copy_GBps"] = 2 * a.nbytes / t / 1e9  # read + write counted, write-allocate not
    t, _ = best_of(lambda: a.sum(), 5)
    out["read_sum_GBps"] = a.nbytes / t / 1e9
    del a, b
    m = 2000
    x, y = np.random.default_rng(0).random((2, m, m))
    t, _ = best_of(lambda: x @ y, 5)
    out["dgemm_GFLOPs_1thread"] = 2 * m**3 / t / 1e9
    return out


def phases(sim, snap, repeats: int) -> dict:
    """Seconds of each phase of one step (minimum over repeats), as Simulation.step calls them
    (kick-drift-kick: binning, the one pair sweep, the bed, the accelerations, two half
    kicks, the drift, two finite checks a step); what they leave of the whole step is the
    Python between the calls."""
    import numpy as np
    from dasph import engine
    p, nb, kern = sim.p, sim.nb, sim.kernel
    nf = p.n_fluid
    x, y = sim.all_particles("x"), sim.all_particles("y")
    rewind(sim, snap)
    dt = sim.stable_dt()
    sim.neighbours_and_depth()
    sim.bed_state()

    def pair_sums():  # as neighbours_and_depth calls it
        grad = sim._gradient_term.gradient_buffers() if sim._gradient_term else (np.empty(nf), np.empty(nf))
        engine.pair_sums(nb, sim.all_particles("u"), sim.all_particles("v"), sim.all_particles("vol"), kern, p.h,
                         *grad, nt=nf, velocity=sim._velocity_buffers, viscous=sim._viscous_buffers)

    def accelerations():  # gravity along the bed and the drive terms (the pressure gradient)
        engine._core.set_gravity(sim.g, sim.sin_t, sim.ax, sim.ay, n=nf)
        for t in sim._hooks["drive"]:
            t.drive(sim, dt)

    # (phase, function, calls a step)
    tests = [
        ("binning (cells and strips)", lambda: nb.bin_for_sums(x, y, p.n, kern.support), 1),
        ("pair sweep (depth and its gradient, each pair once)", pair_sums, 1),
        ("bed state (g cos theta)", sim.bed_state, 1),
        ("time-step limit", sim.stable_dt, 1),
        ("save state for a retry", sim._save, 1),
        ("gravity and pressure accelerations", accelerations, 1),
        ("half kick (x2)", lambda: sim._kick(0.5 * dt), 2),
        ("drift", lambda: engine._core.drift_positions(dt, p.u[:nf], p.v[:nf], p.x[:nf], p.y[:nf], n=nf), 1),
        ("finite checks (x2)", lambda: (sim._finite(), sim._finite(("u", "v"))), 1),
        ("smoothing length", sim.smoothing_length, 1),
    ]
    out = {}
    for name, fn, calls in tests:
        rewind(sim, snap)
        sim.neighbours_and_depth()
        out[name] = calls * best_of(fn, repeats)[0]

    def resort():
        rewind(sim, snap)
        t0 = time.perf_counter()
        sim.sort_by_cell()
        return time.perf_counter() - t0
    out["re-sort by cell (1/25 steps, amortised)"] = min(resort() for _ in range(repeats)) / sim.reorder_every
    rewind(sim, snap)
    out["whole step"] = best_of(lambda: (rewind(sim, snap), sim.step()), repeats)[0]
    t_rewind = best_of(lambda: rewind(sim, snap), repeats)[0]
    out["whole step"] -= t_rewind
    return out


def python_profile(sim, snap, steps=5) -> list[dict]:
    rewind(sim, snap)
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(steps):
        sim.step()
    pr.disable()
    st = pstats.Stats(pr, stream=io.StringIO())
    rows = []
    for (file, line, fn), (cc, nc, tt, ct, _) in st.stats.items():
        rows.append({"function": f"{Path(file).name}:{line}({fn})" if file != "~" else fn,
                     "calls_per_step": nc / steps, "tottime_ms_per_step": 1e3 * tt / steps,
                     "cumtime_ms_per_step": 1e3 * ct / steps})
    rows.sort(key=lambda r: -r["tottime_ms_per_step"])
    total_calls = sum(r["calls_per_step"] for r in rows)
    return rows[:15], total_calls


def baseline_phases(sim, snap, repeats: int = 3) -> dict:
    """Seconds of the baseline's pieces on the same particles."""
    from bench_common import baseline_module
    bl = baseline_module()
    rewind(sim, snap)
    st, pm = bl.from_simulation(sim)
    pr = bl.Pairs(st.x, st.y, st.hs, pm.dims)
    out = {"k-d tree pairs (query_pairs) and separations": best_of(lambda: bl.Pairs(st.x, st.y, st.hs, pm.dims),
                                                                   repeats)[0],
           "depth sum (bincount)": best_of(lambda: bl.depth(pr, st.vol), repeats)[0],
           "depth-gradient sum (bincount)": best_of(lambda: bl.depth_gradient(pr, st.vol), repeats)[0]}
    out["whole step"] = best_of(lambda: bl.step(st, pm), repeats)[0]
    out["unordered pairs"] = len(pr.i)
    return out


def contention(sim, snap, seconds_per_case: float = 2.0) -> dict:
    """Step time with 1 and 2 threads while one busy process of ours holds a core
    (what a shared machine does to the OpenMP barriers)."""
    import sys
    from dasph import engine
    out = {}
    hog = subprocess.Popen([sys.executable, "-c", "import time\nt = time.time() + 60\nwhile time.time() < t: pass"])
    try:
        time.sleep(0.3)
        for th in (1, 2):
            engine.set_threads(th)
            times = []
            t_end = time.perf_counter() + seconds_per_case
            while time.perf_counter() < t_end or len(times) < 3:
                rewind(sim, snap)
                t0 = time.perf_counter()
                sim.step()
                times.append(time.perf_counter() - t0)
            out[f"t{th}_s"] = min(times)
            out[f"t{th}_median_s"] = sorted(times)[len(times) // 2]
    finally:
        hog.kill()
        hog.wait()
        engine.set_threads(1)
    return out


def scene_profile(name: str, steps: int = 300) -> dict:
    """cProfile of a small shipped scene (many terms, few particles), one thread."""
    from dasph import engine
    from dasph.config import load_scene
    from dasph.solver import Simulation
    engine.set_threads(1)
    sim = Simulation(load_scene(ROOT / "inputs" / f"{name}.nml"))
    for _ in range(10):
        sim.step()
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    for _ in range(steps):
        sim.step()
    pr.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(pr, stream=io.StringIO())
    rows = []
    for (file, line, fn), (cc, nc, tt, ct, _) in st.stats.items():
        rows.append({"function": f"{Path(file).name}:{line}({fn})" if file != "~" else fn,
                     "calls_per_step": nc / steps, "tottime_ms_per_step": 1e3 * tt / steps,
                     "cumtime_ms_per_step": 1e3 * ct / steps})
    rows.sort(key=lambda r: -r["tottime_ms_per_step"])
    # the core's calls run inside the engine.py wrappers and the solver/terms functions that
    # call _core directly; everything in other files is pure Python or NumPy
    own_core_files = sum(r["tottime_ms_per_step"] for r in rows if r["function"].startswith(("engine.py",)))
    return {"scene": name, "fluid": sim.p.n_fluid, "ghosts": sim.p.n_ghost, "copies": sim.n_all - sim.p.n,
            "pairs": sim.nb.ordered_pair_count(), "ms_per_step_profiled": 1e3 * wall / steps,
            "python_calls_per_step": sum(r["calls_per_step"] for r in rows),
            "ms_in_engine_wrappers": own_core_files, "top": rows[:12]}


def loop_inspection() -> dict:
    """Calls and vector registers in the compiled pair loops (objdump of the build's object)."""
    objs = list((ROOT / "build").glob("*/_core*.so.p/fortran_kernel_sums.f90.o"))
    if not objs:
        return {"available": False}
    try:
        asm = subprocess.run(["objdump", "-dr", "--no-show-raw-insn", str(objs[0])], capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return {"available": False}
    out = {"available": True, "object": str(objs[0].relative_to(ROOT))}
    # the pair loop of kernel_sums::pair_sums: the outlined parallel region of its depth sweep
    bodies = re.findall(r"<cell_sweep_depth\.\d+\._omp_fn\.\d+>:(.*?)(?:\n\n|\Z)", asm, re.S)
    body = max(bodies, key=lambda b: len(re.findall(r"sqrt", b)), default="")
    out["pair_loop_found"] = bool(body)
    out["pair_loop_calls"] = len(re.findall(r"R_X86_64_PLT32", body))
    out["pair_loop_scalar_sqrt"] = len(re.findall(r"\bv?sqrtsd\b", body))
    out["pair_loop_packed_sqrt"] = len(re.findall(r"\bvsqrtpd\b|\bsqrtpd\b", body))
    out["kernel_sums_ymm_zmm_instructions"] = len(re.findall(r"%[yz]mm\d", asm))
    cc = ROOT / "build"
    for f in cc.glob("*/compile_commands.json"):
        try:
            for entry in json.loads(f.read_text()):
                if entry.get("file", "").endswith("kernel_sums.f90"):
                    flags = [w for w in entry["command"].split() if w.startswith(("-O", "-f", "-m"))]
                    out["compile_flags"] = " ".join(flags)
        except (OSError, ValueError):
            pass
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    from dasph import engine
    from dasph.solver import Simulation

    limits = machine_limits()
    engine.set_threads(1)
    sim = Simulation(plane_scene(2, args.n, 4.0))
    sim.step()
    sim.step()
    snap = snapshot(sim)
    ph, disturbed = {}, {}
    with LoadMonitor() as load:
        for th in (1, 2):
            engine.set_threads(th)
            for _ in range(3):  # a pass disturbed by other processes is done again
                with LoadMonitor() as m:
                    r = phases(sim, snap, args.repeats)
                old = ph.get(th)
                ph[th] = r if old is None else {k: min(v, old[k]) if isinstance(v, float) else v
                                               for k, v in r.items()}
                disturbed[th] = m.result.get("other_cores", 0.0) >= QUIET
                if not disturbed[th]:
                    break
    engine.set_threads(1)
    rewind(sim, snap)
    sim.neighbours_and_depth()
    nb = sim.nb
    pairs = nb.ordered_pair_count()  # ordered, self included (the throughput tables' unit)
    owned = (pairs - sim.p.n) // 2   # each pair once, as the sweep evaluates them
    prof, calls = python_profile(sim, snap)
    base = baseline_phases(sim, snap)
    again = machine_limits()  # the host's other guests vary; keep the better of two measurements
    limits = {k: max(v, again[k]) for k, v in limits.items()}
    hog = contention(sim, snap)
    small = scene_profile("lab_sand")

    names = [k for k in ph[1] if k != "whole step"]
    accounted = {th: sum(ph[th][k] for k in names) for th in (1, 2)}
    rows = []
    for k in names:
        rows.append({"phase": k, "ms_1t": 1e3 * ph[1][k], "ms_2t": 1e3 * ph[2][k],
                     "share_1t": 100 * ph[1][k] / ph[1]["whole step"],
                     "speedup": ph[1][k] / ph[2][k] if ph[2][k] > 0 else None})
    for th in (1, 2):
        ph[th]["Python glue (whole step minus phases)"] = ph[th]["whole step"] - accounted[th]
    for k in ("Python glue (whole step minus phases)", "whole step"):
        rows.append({"phase": k, "ms_1t": 1e3 * ph[1][k], "ms_2t": 1e3 * ph[2][k],
                     "share_1t": 100 * ph[1][k] / ph[1]["whole step"], "speedup": ph[1][k] / ph[2][k]})
    cols = [("phase", "phase", ""), ("ms_1t", "ms (1 thr)", ".2f"), ("share_1t", "% of step", ".1f"),
            ("ms_2t", "ms (2 thr)", ".2f"), ("speedup", "1->2 thr", ".2f")]
    say(markdown_table(rows, cols))

    # pair-loop efficiency against the measured machine limits (one thread)
    loops = {}
    for key, phase in (("pair_sums (depth and gradient)", "pair sweep (depth and its gradient, each pair once)"),):
        t = ph[1][phase]
        f = FLOPS[key]
        ns = 1e9 * t / owned
        gflops = f["flops"] * owned / t / 1e9
        loops[key] = {"ns_per_owned_pair": ns, "ns_per_ordered_pair": 1e9 * t / pairs, "GFLOPs": gflops,
                      "flops_per_owned_pair": f,
                      "share_of_dgemm": gflops / limits["dgemm_GFLOPs_1thread"]}
    asm = loop_inspection()
    say(f"pairs {owned:,} owned ({pairs:,} ordered, {pairs / sim.p.n_fluid:.1f} per particle)")
    for key, d in loops.items():
        say(f"{key}: {d['ns_per_owned_pair']:.2f} ns per owned pair, {d['GFLOPs']:.2f} GFLOP/s = {100 * d['share_of_dgemm']:.1f} % of "
            f"dgemm ({limits['dgemm_GFLOPs_1thread']:.1f})")
    say(f"compiled pair loop: {asm}")
    say("Python side (cProfile, per step):")
    say(markdown_table(prof[:10], [("function", "function", ""), ("calls_per_step", "calls", ".0f"),
                                   ("tottime_ms_per_step", "own ms", ".2f"), ("cumtime_ms_per_step", "cum ms", ".2f")]))
    say("baseline on the same particles (ms): " + ", ".join(
        f"{k} {1e3 * v:.1f}" for k, v in base.items() if k != "unordered pairs"))
    say(f"with one core held by a busy process: {1e3 * hog['t1_s']:.1f} ms per step on 1 thread, "
        f"{1e3 * hog['t2_s']:.1f} ms on 2 threads (min; medians {1e3 * hog['t1_median_s']:.1f}, "
        f"{1e3 * hog['t2_median_s']:.1f})")
    say(f"lab_sand ({small['fluid']} fluid, {small['ghosts']} ghosts, {small['copies']} copies, {small['pairs']:,} "
        f"pairs): {small['ms_per_step_profiled']:.2f} ms per step under cProfile, "
        f"{small['python_calls_per_step']:.0f} Python calls per step, "
        f"{small['ms_in_engine_wrappers']:.2f} ms in the engine.py wrappers of the pair loops")
    say(markdown_table(small["top"][:10], [("function", "function", ""), ("calls_per_step", "calls", ".0f"),
                                           ("tottime_ms_per_step", "own ms", ".3f"),
                                           ("cumtime_ms_per_step", "cum ms", ".3f")]))
    write_record("profile", {"N": sim.p.n_fluid, "dims": 2, "B": 4.0, "phases_s": ph, "rows": rows,
                             "machine_limits": limits, "pair_loops": loops,
                             "compiled_loop": asm, "cprofile_top": prof, "python_calls_per_step": calls,
                             "load": load.result, "disturbed": disturbed,
                             "contention": hog, "small_scene": small, "baseline_phases_s": base})


if __name__ == "__main__":
    main()
