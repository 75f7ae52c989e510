"""Throughput and scaling of the full engine step against the NumPy baseline.

For N = 1e3 .. 1e6 particles in 1-D (B = 10) and 2-D (B = 4) on a 10 deg
frictionless plane (uniform box release): seconds per `Simulation.step` with 1
and 2 OpenMP threads, neighbour pairs per second, and the ratio to
`baseline_numpy.step` on the same particles, all measured in this run.  The
three timings of one N are interleaved (engine 1 thread, engine 2 threads,
baseline) and each is the minimum over the repeats.

"Pairs" are the engine's neighbour-list entries: ordered (i, j) with r < l, self
included, counted on the state every timed block starts from; the baseline's count
on the same state is the same by construction.  Pairs per second =
pairs in the step / seconds per step (each pair is visited by the neighbour
search and both kernel sums).

Writes benchmarks/results/throughput.json and docs/img/perf_scaling.png.
Usage: python benchmarks/bench_throughput.py [--quick] [--baseline-max N]
"""
from __future__ import annotations

import argparse
import gc
import time

import numpy as np

from bench_common import (IMG, LoadMonitor, Samples, baseline_module, best_of, cpu_counters, markdown_table,
                          plane_scene, rewind, say, snapshot, steal_fraction, steps_for, timed, write_record)

SIZES = (1_000, 10_000, 100_000, 1_000_000)
B_OF = {1: 10.0, 2: 4.0}


def measure(dims: int, n: int, with_baseline: bool, repeats: int, budget: float = 60.0) -> dict:
    from dasph import engine
    from dasph.solver import Simulation
    bl = baseline_module()

    engine.set_threads(1)
    sc = plane_scene(dims, n, B_OF[dims])
    t0 = time.perf_counter()
    sim = Simulation(sc)
    setup = time.perf_counter() - t0
    warm, _ = best_of(sim.step, 2)
    snap = snapshot(sim)
    # counted on the state every block starts from, as the baseline's below (counted after
    # the last block, the two read 54.7 and 48.4 pairs a particle at 2-D 1e5)
    pairs = sim.nb.ordered_pair_count()
    # few steps a block: the layer spreads and l grows as it runs, the pairs with it (at 2-D
    # 1e5 48.4 -> 54.7 a particle over the 21 steps of a block; the engine's blocks are
    # longer than the baseline's, which the comparison leaves in the baseline's favour)
    k = steps_for(warm, cap=50)
    row = {"dims": dims, "B": B_OF[dims], "N": sim.p.n_fluid, "setup_s": setup, "steps_per_block": k}

    kb = 0
    if with_baseline:
        st, pm = bl.from_simulation(sim)
        row["baseline_pairs"] = float(bl.Pairs(st.x, st.y, st.hs, pm.dims).count_ordered())  # the same state
        tb_warm, _ = best_of(lambda: bl.step(st, pm), 1)  # also pays the first page faults
        kb = min(k, steps_for(tb_warm, block=1.0))
        row["baseline_steps_per_block"] = kb
    t1, t2, tb = Samples(), Samples(), Samples()
    t_start = time.perf_counter()
    for rep in range(3 * repeats):  # extra blocks only while other processes disturb them
        for th, out in ((1, t1), (2, t2)):
            rewind(sim, snap)
            engine.set_threads(th)
            out.add(timed(sim.step, k))
        if with_baseline and not (rep >= repeats and tb.enough(min(repeats, 2))):
            rewind(sim, snap)
            st, pm = bl.from_simulation(sim)
            tb.add(timed(lambda: bl.step(st, pm), kb))
        done = t1.enough(repeats) and t2.enough(repeats) and (not with_baseline or tb.enough(min(repeats, 2)))
        if rep + 1 >= repeats and (done or time.perf_counter() - t_start > budget):
            break
    engine.set_threads(1)
    row.update({
        "pairs": float(pairs), "pairs_per_particle": float(pairs) / sim.p.n_fluid,
        "t1_s": t1.best(), "t2_s": t2.best(), "t1_blocks": t1.record(), "t2_blocks": t2.record(),
        "disturbed": not (t1.clean() and t2.clean() and (not with_baseline or tb.clean())),
    })
    row["pairs_per_s_1t"] = row["pairs"] / row["t1_s"]
    row["pairs_per_s_2t"] = row["pairs"] / row["t2_s"]
    row["us_per_particle_step_1t"] = 1e6 * row["t1_s"] / row["N"]
    row["us_per_particle_step_2t"] = 1e6 * row["t2_s"] / row["N"]
    row["thread_speedup"] = row["t1_s"] / row["t2_s"]
    if with_baseline:
        row.update({"tb_s": tb.best(), "tb_blocks": tb.record()})
        row["pairs_per_s_baseline"] = row["baseline_pairs"] / row["tb_s"]
        row["ratio_1t"] = row["tb_s"] / row["t1_s"]
        row["ratio_2t"] = row["tb_s"] / row["t2_s"]
        row["us_per_particle_step_baseline"] = 1e6 * row["tb_s"] / row["N"]
    del sim
    gc.collect()
    return row


def fit_exponent(ns, ts) -> float:
    """Slope of log t against log N (least squares)."""
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def scaling(rows: list[dict]) -> dict:
    """Cost per particle-step from 1e4 to 1e6 and the fitted exponent, per dimension."""
    out = {}
    for dims in (1, 2):
        sel = [r for r in rows if r["dims"] == dims and r["N"] >= 5_000]
        if len(sel) < 2:
            continue
        ns = [r["N"] for r in sel]
        d = {"N": ns}
        for key, tag in (("t1_s", "1t"), ("t2_s", "2t"), ("tb_s", "baseline")):
            if all(key in r for r in sel):
                per = [r[key] / r["N"] for r in sel]
                d[f"exponent_{tag}"] = fit_exponent(ns, [r[key] for r in sel])
                d[f"cost_spread_{tag}"] = max(per) / min(per)
        out[str(dims)] = d
    return out


def plot(rows: list[dict], sc: dict, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    styles = {("t1_s", 1): ("C0", "-", "o"), ("t2_s", 1): ("C0", "--", "s"), ("tb_s", 1): ("C0", ":", "^"),
              ("t1_s", 2): ("C3", "-", "o"), ("t2_s", 2): ("C3", "--", "s"), ("tb_s", 2): ("C3", ":", "^")}
    names = {"t1_s": "engine, 1 thread", "t2_s": "engine, 2 threads", "tb_s": "NumPy baseline"}
    tags = {"t1_s": "1t", "t2_s": "2t", "tb_s": "baseline"}
    for dims in (1, 2):
        for key in ("t1_s", "t2_s", "tb_s"):
            sel = [r for r in rows if r["dims"] == dims and key in r]
            if not sel:
                continue
            ns = np.array([r["N"] for r in sel])
            ts = np.array([r[key] for r in sel])
            color, ls, mk = styles[(key, dims)]
            ex = sc.get(str(dims), {}).get(f"exponent_{tags[key]}")
            label = f"{dims}-D {names[key]}" + (f" (t ~ N^{ex:.2f})" if ex is not None else "")
            axes[0].loglog(ns, ts, color=color, ls=ls, marker=mk, label=label)
            axes[1].semilogx(ns, 1e6 * ts / ns, color=color, ls=ls, marker=mk)
    axes[0].set_xlabel("particles N")
    axes[0].set_ylabel("seconds per step")
    axes[0].set_title("time per step (exponent fitted over N = 1e4 .. 1e6)")
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("particles N")
    axes[1].set_ylabel("microseconds per particle-step")
    axes[1].set_yscale("log")
    axes[1].set_title("cost per particle-step")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


COLUMNS = [("dims", "dims", "d"), ("N", "N", ",d"), ("pairs_per_particle", "pairs/particle", ".1f"),
           ("t1_s", "s/step 1 thr", ".4g"), ("t2_s", "s/step 2 thr", ".4g"),
           ("thread_speedup", "1->2 thr", ".2f"), ("pairs_per_s_1t", "pairs/s 1 thr", ".3g"),
           ("tb_s", "baseline s/step", ".4g"), ("ratio_1t", "x baseline (1 thr)", ".1f"),
           ("ratio_2t", "x baseline (2 thr)", ".1f"), ("setup_s", "set-up s", ".3g")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N up to 1e5 only")
    ap.add_argument("--baseline-max", type=float, default=1e6, help="largest N for the baseline")
    args = ap.parse_args(argv)
    sizes = [n for n in SIZES if not (args.quick and n > 100_000)]
    rows = []
    c0 = cpu_counters()
    for dims in (1, 2):
        for n in sizes:
            repeats = 5  # the minimum over more blocks: the second core of this shared host is often busy
            with LoadMonitor() as load:
                row = measure(dims, n, n <= args.baseline_max, repeats, budget=75.0 if n > 100_000 else 20.0)
            row["other_cores"] = load.result.get("other_cores")
            rows.append(row)
            say(f"  {dims}-D N={row['N']:>8d}: {row['t1_s']:.4g} s (1 thr), {row['t2_s']:.4g} s (2 thr)"
                + (f", baseline {row['tb_s']:.4g} s" if "tb_s" in row else ", baseline skipped")
                + (" (DISTURBED: no block free of other processes)" if row["disturbed"] else ""))
    steal = steal_fraction(c0, cpu_counters())
    sc = scaling(rows)
    plot(rows, sc, IMG / "perf_scaling.png")
    say(markdown_table(rows, COLUMNS))
    for dims, d in sc.items():
        say(f"{dims}-D scaling N = {d['N'][0]:,} .. {d['N'][-1]:,}: exponent {d['exponent_1t']:.3f} (1 thr), "
            f"{d['exponent_2t']:.3f} (2 thr); cost per particle-step spread x{d['cost_spread_1t']:.2f} (1 thr)")
    skipped = [f"{r['dims']}-D N={r['N']}" for r in rows if "tb_s" not in r]
    write_record("throughput", {"rows": rows, "scaling": sc, "baseline_skipped": skipped,
                                "timing": "minimum over interleaved blocks that other processes left undisturbed "
                                          "(< 0.1 cores), each block from the same state",
                                "cpu_steal_fraction": steal})
    if steal is not None:
        say(f"CPU time taken by the hypervisor for other guests during the run: {100 * steal:.1f} %")


if __name__ == "__main__":
    main()
