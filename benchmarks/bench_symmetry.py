"""Pairs evaluated once (scattered to both ends, the engine's scheme) against evaluation
from both sides (its loop before), for the depth and depth-gradient sum at N = 1e5 in
2-D (B = 4), one thread: compiles
benchmarks/pair_symmetry.f90 with the engine's flags, runs it, prints the ratio and
writes benchmarks/results/symmetry.json.  See pair_symmetry.f90 for what is timed.
Usage: python benchmarks/bench_symmetry.py [--n N] [--B B] [--repeats R]
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
from pathlib import Path

from bench_common import say, write_record

HERE = Path(__file__).resolve().parent
FLAGS = ["-O3", "-funroll-loops", "-fno-math-errno", "-march=native"]  # meson.build's, native build


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e5)
    ap.add_argument("--B", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)
    fc = shutil.which("gfortran")
    if fc is None:
        raise SystemExit("bench_symmetry: gfortran not found")
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "pair_symmetry"
        subprocess.run([fc, *FLAGS, str(HERE / "pair_symmetry.f90"), "-o", str(exe)], check=True)
        out = subprocess.run([str(exe), str(int(args.n)), str(args.B), str(args.repeats)], check=True,
                             capture_output=True, text=True).stdout
    r = json.loads(out)
    r["half_over_full"] = r["half_s"] / r["full_s"]
    r["flags"] = FLAGS
    say(f"depth + gradient sum, 2-D, N = {r['N']:,}, B = {r['B']:g}, one thread: "
        f"each pair from both sides {1e3 * r['full_s']:.2f} ms ({r['pairs_full']:,} entries), "
        f"each pair once {1e3 * r['half_s']:.2f} ms ({r['pairs_half']:,}); once / both = {r['half_over_full']:.2f}; "
        f"sums agree to {r['max_rel_difference']:.1e}")
    write_record("symmetry", r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
