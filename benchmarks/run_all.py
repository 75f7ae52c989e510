"""Runs every performance benchmark and checks the targets (`make bench`).

Each benchmark runs in its own interpreter (thread settings and memory do not
leak between them), after waiting up to --wait seconds for the machine to be
quiet; the load seen by each is recorded.  Then the results are read back from
benchmarks/results/*.json, the ratios printed and the targets judged:

  T1  engine >= 30x the NumPy baseline at N = 1e5 in 2-D on one thread
  T2  >= 1.7x from 1 to 2 threads (2-D, N = 1e5 and 1e6)
  T3  cost per particle-step within a factor 1.5 from N = 1e4 to 1e6
  T4  peak resident memory < 1 KB per particle at N = 1e6
  T5  one smoothing length per particle costs <= 1.5x the global one per 2-D step

and the whole runs (the USGS scene at four times the paper's count, the parametric study)
are reported from the last `make bench-usgs` (results/usgs.json, with its date): they take
tens of minutes, so `make bench` does not rerun them.

Writes benchmarks/results/summary.json.  Takes about 10 minutes when the machine
is quiet (15 at most, waiting included).
Usage: python benchmarks/run_all.py [--quick] [--wait SECONDS] [--only NAME ...]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from bench_common import RESULTS, markdown_table, say, wait_for_quiet, write_record

HERE = Path(__file__).resolve().parent
BENCHES = {
    "throughput": ["bench_throughput.py"],
    "memory": ["bench_memory.py"],
    "terms": ["bench_terms.py"],
    "runs": ["bench_runs.py"],
    "profile": ["bench_profile.py"],
    "symmetry": ["bench_symmetry.py"],
    "threads": ["bench_threads.py"],
    "cpu_ratio": ["bench_cpu_ratio.py"],
    "smoothing_cost": ["bench_smoothing_cost.py"],
}
QUICK = {"throughput": ["--quick"], "memory": ["--n", "1e5"], "terms": ["--n", "20000", "--repeats", "2"],
         "runs": ["--repeats", "1", "ritter", "mangeney"], "profile": ["--n", "20000", "--repeats", "3"],
         "symmetry": ["--n", "20000", "--repeats", "3"], "threads": ["--quick", "--budget", "2"],
         "cpu_ratio": ["--n", "20000", "--repeats", "2"], "smoothing_cost": ["--n", "10000"]}


def load(name):
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def pick(rows, dims, n):
    """The row of a throughput table nearest to N = n in dimension dims."""
    cands = [r for r in rows if r["dims"] == dims]
    return min(cands, key=lambda r: abs(r["N"] - n)) if cands else None


def judge() -> dict:
    out = {"targets": []}
    tp, mem = load("throughput"), load("memory")

    def target(name, value, goal, ok, detail):
        out["targets"].append({"target": name, "measured": value, "goal": goal, "met": bool(ok), "detail": detail})

    if tp:
        rows = tp["rows"]
        r = pick(rows, 2, 100_000)
        if r and "ratio_1t" in r:
            target("T1 engine vs NumPy baseline, 2-D, N = 1e5, 1 thread", r["ratio_1t"], ">= 30x",
                   r["ratio_1t"] >= 30,
                   f"N = {r['N']:,}: engine {r['t1_s']:.4g} s, baseline {r['tb_s']:.4g} s per step")
        for n in (100_000, 1_000_000):
            r = pick(rows, 2, n)
            if r and abs(r["N"] - n) < 0.1 * n:
                target(f"T2 speed-up 1 -> 2 threads, 2-D, N = {n:.0e}", r["thread_speedup"], ">= 1.7x",
                       r["thread_speedup"] >= 1.7, f"{r['t1_s']:.4g} s -> {r['t2_s']:.4g} s per step")
        for dims, d in tp.get("scaling", {}).items():
            if d["N"][-1] >= 500_000:
                target(f"T3 cost per particle-step spread, {dims}-D, N = 1e4 .. 1e6, 1 thread",
                       d["cost_spread_1t"], "<= 1.5x", d["cost_spread_1t"] <= 1.5,
                       f"fitted exponent t ~ N^{d['exponent_1t']:.3f}")
        out["ratios"] = [{k: r.get(k) for k in ("dims", "N", "ratio_1t", "ratio_2t", "thread_speedup")}
                         for r in rows]
    for r in (load("smoothing_cost") or {}).get("rows", []):
        target(f"T5 per-particle smoothing length against the global one, 2-D, N = {r['n']:,}, 1 thread",
               r["ratio"], "<= 1.5x", r["ratio"] <= 1.5,
               f"{r['global_ms']:.3g} -> {r['particle_ms']:.3g} ms per step")
    usgs = load("usgs")
    if usgs:
        out["whole_runs"] = {"date": usgs.get("runs_date", usgs.get("date")), "scale": usgs.get("scale"),
                             "runs": [{k: r.get(k) for k in ("threads", "particles_final", "steps", "wall_s",
                                                             "particle_steps_per_s", "other_cores")}
                                      for r in usgs.get("runs", [])],
                             "study": usgs.get("study", []), "study_date": usgs.get("study_date", usgs.get("date"))}
    if mem:
        for r in mem["rows"]:
            if r["kind"] == "engine" and r["N"] >= 500_000:
                target(f"T4 peak memory per particle, {r['dims']}-D, N = {r['N']:,}", r["bytes_per_particle"],
                       "< 1024 B", r["bytes_per_particle"] < 1024,
                       f"peak RSS increase {r['peak_increase_bytes'] / 2**20:.0f} MiB")
    return out


def report() -> str:
    """Every table of the stored results, in Markdown (for docs/performance.md)."""
    parts = []
    tp, mem, terms, runs, prof, summ = (load(n) for n in ("throughput", "memory", "terms", "runs", "profile",
                                                           "summary"))
    m = (tp or {}).get("machine", {})
    if m:
        parts.append("machine: " + ", ".join(f"{k} {v}" for k, v in m.items()))
    if tp:
        rows = [dict(r, flag="disturbed" if r.get("disturbed") else "") for r in tp["rows"]]
        parts.append(markdown_table(rows, [
            ("dims", "dims", "d"), ("B", "B", ".0f"), ("N", "N", ",d"), ("pairs_per_particle", "pairs/particle", ".1f"),
            ("t1_s", "s/step, 1 thread", ".4g"), ("t2_s", "s/step, 2 threads", ".4g"),
            ("thread_speedup", "1 -> 2 threads", ".2f"), ("pairs_per_s_1t", "pairs/s, 1 thread", ".3g"),
            ("pairs_per_s_2t", "pairs/s, 2 threads", ".3g"), ("tb_s", "baseline s/step", ".4g"),
            ("pairs_per_s_baseline", "baseline pairs/s", ".3g"), ("ratio_1t", "engine/baseline, 1 thread", ".1f"),
            ("ratio_2t", "engine/baseline, 2 threads", ".1f"), ("setup_s", "set-up s", ".3g"), ("flag", "", "")]))
        srows = []
        for r in tp["rows"]:
            srows.append({"dims": r["dims"], "N": r["N"], "a": r["us_per_particle_step_1t"],
                          "b": r["us_per_particle_step_2t"], "c": r.get("us_per_particle_step_baseline"),
                          "d": 1e9 * r["t1_s"] / r["pairs"]})
        parts.append(markdown_table(srows, [("dims", "dims", "d"), ("N", "N", ",d"),
                                            ("a", "us/particle-step, 1 thread", ".3f"),
                                            ("b", "us/particle-step, 2 threads", ".3f"),
                                            ("c", "us/particle-step, baseline", ".3f"),
                                            ("d", "ns/pair, 1 thread", ".2f")]))
        parts.append("\n".join(f"{d}-D, N = {v['N'][0]:,} .. {v['N'][-1]:,}: "
                               f"exponent {v['exponent_1t']:.3f} (1 thread), "
                               f"{v['exponent_2t']:.3f} (2 threads), {v.get('exponent_baseline', float('nan')):.3f} "
                               f"(baseline); cost per particle-step max/min {v['cost_spread_1t']:.2f} (1 thread), "
                               f"{v['cost_spread_2t']:.2f} (2 threads)" for d, v in tp["scaling"].items()))
        parts.append(f"baseline skipped: {tp.get('baseline_skipped') or 'none'}; "
                     f"hypervisor steal {100 * (tp.get('cpu_steal_fraction') or 0):.1f} %")
    if mem:
        parts.append(markdown_table(mem["rows"], [
            ("kind", "", ""), ("dims", "dims", "d"), ("N", "N", ",d"), ("pairs_per_particle", "pairs/particle", ".1f"),
            ("MB_peak_increase", "peak RSS increase (MiB)", ".0f"), ("bytes_per_particle", "bytes/particle", ".0f"),
            ("array_bytes_per_particle", "arrays held (capacity)", ".0f")]))
        for r in mem["rows"]:
            if "arrays_bytes" in r:
                parts.append(f"engine {r['dims']}-D arrays (B/particle): " + ", ".join(
                    f"{k} {v / r['N']:.0f}" for k, v in sorted(r["arrays_bytes"].items(), key=lambda kv: -kv[1])))
    if terms:
        rows = [dict(r, a=1e3 * r["t1_s"], b=1e3 * r["t2_s"], flag="disturbed" if r.get("disturbed") else "")
                for r in terms["rows"]]  # "hooks": the breakdown bench_terms.py wrote
        parts.append(markdown_table(rows, [
            ("variant", "effect", ""), ("ghosts", "ghosts", ",d"), ("copies", "copies", ",d"), ("pairs", "pairs", ",d"),
            ("a", "ms/step, 1 thread", ".1f"), ("extra_1t_pct", "vs reference", "+.1f"),
            ("b", "ms/step, 2 threads", ".1f"), ("extra_2t_pct", "vs reference (2 thr)", "+.1f"),
            ("hooks", "ms/step in the term's hooks, the neighbour search, the bed state; rest of the step "
                                 "(1 thread)", ""), ("flag", "", "")]))
        parts.append("\n".join(f"- {r['variant']}: {r['terms']}" for r in terms["rows"]))
    if runs:
        rows = [dict(r, flag="disturbed" if r.get("disturbed") else "") for r in runs["rows"]]
        parts.append(markdown_table(rows, [
            ("scene", "scene", ""), ("dims", "dims", "d"), ("particles", "fluid", ",d"), ("ghosts", "ghosts", ",d"),
            ("steps", "steps", ",d"), ("wall_1t_s", "wall s, 1 thread", ".2f"),
            ("wall_2t_s", "wall s, 2 threads", ".2f"),
            ("thread_speedup", "1 -> 2 threads", ".2f"), ("ms_per_step_1t", "ms/step, 1 thread", ".3f"),
            ("us_per_particle_step_1t", "us/particle-step, 1 thread", ".2f"), ("flag", "", "")]))
    if prof:
        parts.append(markdown_table(prof["rows"], [("phase", "phase", ""), ("ms_1t", "ms, 1 thread", ".2f"),
                                                   ("share_1t", "% of step", ".1f"), ("ms_2t", "ms, 2 threads", ".2f"),
                                                   ("speedup", "1 -> 2 threads", ".2f")]))
        parts.append(json.dumps({k: prof[k] for k in ("machine_limits", "pair_loops", "neighbour_search",
                                                      "compiled_loop", "contention", "disturbed", "baseline_phases_s")
                                if k in prof}, indent=1))
        parts.append(markdown_table(prof["cprofile_top"][:8], [("function", "function", ""),
                                                               ("calls_per_step", "calls/step", ".0f"),
                                                               ("tottime_ms_per_step", "own ms/step", ".2f")]))
        sm = prof["small_scene"]
        parts.append(f"{sm['scene']}: {sm['fluid']} fluid, {sm['ghosts']} ghosts, {sm['copies']} copies, "
                     f"{sm['pairs']:,} pairs, {sm['ms_per_step_profiled']:.3f} ms/step profiled, "
                     f"{sm['python_calls_per_step']:.0f} calls/step, {sm['ms_in_engine_wrappers']:.3f} ms in engine.py")
        parts.append(markdown_table(sm["top"][:10], [("function", "function", ""),
                                                     ("calls_per_step", "calls/step", ".0f"),
                                                     ("tottime_ms_per_step", "own ms/step", ".3f")]))
    sym = load("symmetry")
    if sym:
        parts.append(f"depth + gradient sum, 2-D, N = {sym['N']:,}, B = {sym['B']:g}, one thread: each pair from both "
                     f"sides {1e3 * sym['full_s']:.2f} ms, each pair once {1e3 * sym['half_s']:.2f} ms "
                     f"(once / both = {sym['half_over_full']:.2f})")
    if summ:
        parts.append(markdown_table([dict(t, met="met" if t["met"] else "missed") for t in summ["targets"]],
                                    [("target", "target", ""), ("goal", "goal", ""), ("measured", "measured", ".3g"),
                                     ("met", "", ""), ("detail", "detail", "")]))
        parts.append(f"total {summ['total_s']:.0f} s; " + ", ".join(
            f"{k} {v['seconds']:.0f} s (others {v['quiet_before'].get('other_cores', float('nan')):.2f} cores before)"
            for k, v in summ["benchmarks"].items()))
    return "\n\n".join(parts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes only (a smoke test, a minute or two)")
    ap.add_argument("--wait", type=float, default=45.0, help="longest wait for a quiet machine before each benchmark")
    ap.add_argument("--only", nargs="*", choices=list(BENCHES), help="run only these")
    ap.add_argument("--report", action="store_true", help="only print every table of the stored results")
    args = ap.parse_args(argv)
    if args.report:
        say(report())
        return 0
    t_all = time.perf_counter()
    log = {}
    for name in args.only or BENCHES:
        # no more waiting once 10 minutes are gone, so that the whole run stays under 15
        wait = args.wait if time.perf_counter() - t_all < 600 else 0.0
        quiet = wait_for_quiet(max_wait=wait) if wait > 0 else {}
        say(f"== {name} (other processes used {quiet.get('other_cores', float('nan')):.2f} cores just before)")
        cmd = [sys.executable, str(HERE / BENCHES[name][0])] + (QUICK[name] if args.quick else [])
        t0 = time.perf_counter()
        res = subprocess.run(cmd, cwd=HERE, check=False)
        log[name] = {"seconds": time.perf_counter() - t0, "returncode": res.returncode, "quiet_before": quiet}
        if res.returncode != 0:
            say(f"   {name} failed with exit status {res.returncode}")
    verdict = judge()
    say("\n== ratios to the NumPy baseline (same run) and 1 -> 2 thread speed-ups")
    if "ratios" in verdict:
        say(markdown_table(verdict["ratios"], [("dims", "dims", "d"), ("N", "N", ",d"),
                                               ("ratio_1t", "x baseline (1 thr)", ".1f"),
                                               ("ratio_2t", "x baseline (2 thr)", ".1f"),
                                               ("thread_speedup", "1->2 threads", ".2f")]))
    say("\n== targets")
    say(markdown_table([dict(t, met="met" if t["met"] else "MISSED") for t in verdict["targets"]],
                       [("target", "target", ""), ("measured", "measured", ".3g"), ("goal", "goal", ""),
                        ("met", "", ""), ("detail", "detail", "")]))
    whole = verdict.get("whole_runs")
    if whole:
        say(f"\n== whole runs (the last `make bench-usgs`, not rerun here: USGS x{whole['scale']:g} of "
            f"{whole['date']}, study of {whole['study_date']})")
        for r in whole["runs"]:
            say(f"USGS, {r['threads']} thread(s): {r['wall_s']:.0f} s, {r['particles_final']:,} particles, "
                f"{r['particle_steps_per_s']:.3g} particle-steps/s (other processes "
                f"{'not measured' if r.get('other_cores') is None else format(r['other_cores'], '.2f') + ' cores'})")
        for st in whole["study"]:
            say(f"parametric study, jobs {st['jobs']}: {st['wall_s']:.0f} s ({st['runs']} runs)")
    total = time.perf_counter() - t_all
    say(f"\nall benchmarks: {total:.0f} s")
    write_record("summary", {"quick": args.quick, "benchmarks": log, "total_s": total, **verdict})
    return 0 if all(v["returncode"] == 0 for v in log.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
