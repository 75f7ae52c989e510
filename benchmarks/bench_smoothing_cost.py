"""What one smoothing length per particle costs per step against the global length
(issue 15's target: at most 1.5x), and where the per-particle step spends it.

The 2-D frictionless plane of bench_throughput (bench_common.plane_scene, B = 4) at each N,
one thread, under `smoothing = 'global'` and `'particle'`: the mean step over SUSTAINED
consecutive steps (the ratio is of these means), the best block beside it, and for the
per-particle step the time of its compiled phases (each particle's length by Newton on its
own depth sum, the cells' reach, the pair sums), from timers around the driver's calls
(their mean per step over the sustained steps).

Writes benchmarks/results/smoothing_cost.json.
Usage: python benchmarks/bench_smoothing_cost.py [--n 10000 100000]
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import time

from bench_common import best_of, markdown_table, plane_scene, say, steps_for, write_record

PHASES = {"particle_lengths": "lengths (Newton on each depth sum)", "adaptive_reach": "the cells' reach",
          "adaptive_pair_sums": "pair sums"}
ON_NEIGHBOURS = ("adaptive_reach",)  # methods of engine.Neighbours, the rest functions of engine
SUSTAINED = 40  # consecutive steps of the mean


def _scene(n: int, smoothing: str):
    from dasph.config import validate
    sc = plane_scene(2, n)
    return validate(dataclasses.replace(sc, numerics=dataclasses.replace(sc.numerics, smoothing=smoothing,
                                                                         threads=1)))


def measure(n: int, repeats: int = 3) -> dict:
    from dasph import engine
    from dasph.solver import Simulation
    engine.set_threads(1)
    row = {"n": n}
    spent = {k: 0.0 for k in PHASES}
    for smoothing in ("global", "particle"):
        sim = Simulation(_scene(n, smoothing))
        for _ in range(3):  # past the start-up
            sim.step()
        t0 = time.perf_counter()
        sim.step()
        number = steps_for(time.perf_counter() - t0)
        if smoothing == "particle":  # time the phases of the timed blocks
            originals = {k: getattr(engine.Neighbours if k in ON_NEIGHBOURS else engine, k) for k in PHASES}
            for k, fn in originals.items():
                @functools.wraps(fn)
                def timed(*a, _fn=fn, _k=k, **kw):
                    t = time.perf_counter()
                    out = _fn(*a, **kw)
                    spent[_k] += time.perf_counter() - t
                    return out
                setattr(engine.Neighbours if k in ON_NEIGHBOURS else engine, k, timed)
        try:
            t0 = time.perf_counter()
            for _ in range(SUSTAINED):
                sim.step()
            mean = (time.perf_counter() - t0) / SUSTAINED
            if smoothing == "particle":
                row.update({f"{k}_ms": 1e3 * v / SUSTAINED for k, v in spent.items()})
            best, _ = best_of(sim.step, repeats, number)
        finally:
            if smoothing == "particle":
                for k, fn in originals.items():
                    setattr(engine.Neighbours if k in ON_NEIGHBOURS else engine, k, fn)
        row[f"{smoothing}_ms"] = 1e3 * mean
        row[f"{smoothing}_best_ms"] = 1e3 * best
    row["ratio"] = row["particle_ms"] / row["global_ms"]
    row["ratio_best"] = row["particle_best_ms"] / row["global_best_ms"]
    row["steps_sustained"] = SUSTAINED
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="*", default=[10_000, 100_000])
    a = ap.parse_args(argv)
    rows = []
    for n in a.n:
        rows.append(measure(n))
        say(f"2-D N = {n}: global {rows[-1]['global_ms']:.2f} ms, particle {rows[-1]['particle_ms']:.2f} ms "
            f"({rows[-1]['ratio']:.1f}x)")
    cols = [("n", "N", ","), ("global_ms", f"global ms/step ({SUSTAINED} steps)", ".2f"),
            ("particle_ms", "per particle ms/step", ".2f"), ("ratio", "ratio (target <= 1.5)", ".1f"),
            ("global_best_ms", "best block: global", ".2f"), ("particle_best_ms", "per particle", ".2f"),
            ("ratio_best", "ratio", ".1f")] + [(f"{k}_ms", f"{v} ms", ".1f") for k, v in PHASES.items()]
    say(markdown_table(rows, cols))
    write_record("smoothing_cost", {"rows": rows})


if __name__ == "__main__":
    main()
