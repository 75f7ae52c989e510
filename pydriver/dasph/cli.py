"""Command line: ``dasph run SCENE.nml [--out DIR] [--set group.key=value ...]``
and ``dasph check SCENE.nml``.  Input errors exit with status 2 and a message
naming the file, group and key, never a traceback."""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from . import sweep
from .config import InputError, load_scene


def _parser():
    ap = argparse.ArgumentParser(prog="dasph", description="Depth-averaged SPH for debris flows and floods.")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scene")
    run.add_argument("scene", help="scene file (namelist, .nml)")
    run.add_argument("--out", help="output folder (default: &output dir)")
    run.add_argument("--set", action="append", default=[], metavar="GROUP.KEY=VALUE",
                     help="override one key (namelist syntax for the value); repeatable")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--no-plots", action="store_true", help="skip the plots")
    chk = sub.add_parser("check", help="validate a scene without running it")
    chk.add_argument("scene")
    chk.add_argument("--set", action="append", default=[], metavar="GROUP.KEY=VALUE")
    sweep.add_commands(sub)  # sweep, report: they set args.handler
    return ap


def _warn(message, category, filename, lineno, file=None, line=None):
    print(f"dasph: warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    warnings.showwarning = _warn
    try:
        if getattr(args, "handler", None) is not None:
            return args.handler(args)
        sc = load_scene(args.scene, args.set)
        if args.command == "check":
            from .solver import Simulation
            sim = Simulation(sc)  # builds particles, walls and topography: catches geometry errors too
            print(f"{args.scene}: ok ({sim.p.n_fluid} particles, {sim.p.n_ghost} ghosts; "
                  f"active terms: {', '.join(sim.active)})")
            return 0
        out = Path(args.out if args.out else sc.output.dir)
        try:
            from .output import check_writable
            check_writable(out)
        except OSError as exc:
            raise InputError(args.scene, "output", "dir",
                             f"cannot write the output folder '{out}' ({exc.strerror or exc})") from None
        from .runner import run_scene
        res = run_scene(sc, out, progress=not args.quiet and sys.stderr.isatty(),
                        plots=False if args.no_plots else None)
        return 0 if res.summary["status"] == "finished" else 1
    except InputError as exc:
        print(f"dasph: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
