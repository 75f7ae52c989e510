"""Output folder: resolved input, snapshots, summary.  Every file is written to a
temporary name in the same folder and renamed into place, so a crash never
leaves a truncated file behind."""
from __future__ import annotations

import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np


def build_info() -> dict:
    """The dasph version and the git commit the running code was built from (with
    '-modified' when its checkout has uncommitted changes; None outside a git checkout),
    recorded in every output folder (summary.json, run_files.json, sweep.json, figures)."""
    global _BUILD
    if _BUILD is None:
        import subprocess
        from . import __version__
        here = Path(__file__).resolve().parent
        commit = None
        try:
            commit = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                                    timeout=10).stdout.strip() or None
            if commit:
                dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                                       capture_output=True, text=True, timeout=10).stdout.strip()
                commit += "-modified" if dirty else ""
        except (OSError, subprocess.SubprocessError):
            commit = None
        _BUILD = {"dasph_version": __version__, "git_commit": commit}
    return dict(_BUILD)


def build_text() -> str:
    """The build in words, as the records name it: 'dasph 0.1.0 (git commit <sha>)'."""
    b = build_info()
    return f"dasph {b['dasph_version']} (git commit {b['git_commit'] or 'unknown'})"


_BUILD = None
_UMASK = os.umask(0)
os.umask(_UMASK)


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the usual permissions
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    _atomic_write_bytes(Path(path), data)


def atomic_write_text(path: Path, text: str) -> None:
    _atomic_write_bytes(Path(path), text.encode())


def write_json(path: Path, obj) -> None:
    """Strict JSON: a value that is not a finite number (NaN: nothing to measure) is null."""
    atomic_write_text(Path(path), json.dumps(strict_json(obj), indent=2, allow_nan=False) + "\n")


def strict_json(o):
    """o with NumPy types, arrays and paths converted and every non-finite float as None."""
    if isinstance(o, dict):
        return {k: strict_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [strict_json(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, (np.integer, np.bool_, np.ndarray, Path)):
        return strict_json(jsonable(o))
    return o


def jsonable(o):
    """JSON for the NumPy scalars and arrays and the paths of records (json's default=)."""
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def write_npz(path: Path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    _atomic_write_bytes(Path(path), buf.getvalue())


def snapshot_arrays(sim) -> dict:
    """Arrays of one snapshot (docs/output.md): every particle, fluid and ghost."""
    p = sim.p
    arrays = {"t": np.float64(sim.t), "s": p.x.copy(), "h": p.h.copy(), "u": p.u.copy(),
              "V": p.vol.copy(), "kx": p.kx.copy(), "kind": p.kind,
              "hs": np.float64(sim.kernel.hs), "dims": np.int8(sim.dims)}
    if sim.sc.scene.dims == 2:
        arrays.update(y=p.y.copy(), v=p.v.copy(), ky=p.ky.copy())
    if p.r_u is not None:  # pore_pressure = 'evolving'
        arrays["r_u"] = p.r_u.copy()
    if p.l is not None:  # smoothing = 'particle': each particle's length (hs is the reference)
        arrays["l"] = p.l.copy()
    return arrays


RUN_FILES = "run_files.json"  # which files of a folder a run wrote (and which were there before it)


def files_in(out: Path) -> set[str]:
    return {f.relative_to(out).as_posix() for f in out.rglob("*") if f.is_file()}


def holds_run(out: Path) -> str | None:
    """What in the folder shows that a run wrote it, or None."""
    for name in (RUN_FILES, "resolved.nml", "summary.json"):
        if (out / name).is_file():
            return name
    if any((out / "snapshots").glob("*.npz")):
        return "snapshots/"
    return None


def record_run_files(out: Path) -> None:
    """List in RUN_FILES the files the run wrote: all but those there before it (called
    again after whatever adds files to the run's folder, such as its figures)."""
    out = Path(out)
    try:
        before = json.loads((out / RUN_FILES).read_text())["before"]
    except (OSError, ValueError, KeyError):
        before = []  # a folder of an older dasph resumed: every file is the run's
    written = sorted(files_in(out) - set(before) - {RUN_FILES})
    write_json(out / RUN_FILES, {**build_info(), "before": sorted(before), "written": written})


def check_writable(out: Path) -> None:
    """Raise OSError early if the output folder cannot be created or written."""
    out.mkdir(parents=True, exist_ok=True)
    probe = out / ".dasph-write-test"
    probe.write_text("ok")
    probe.unlink()


def read_line_loads(folder) -> dict:
    """The per-line time series of a run's barrier line loads (its impact_force.csv), by
    distance past the mouth: {distance: {column: array over time}} with the columns t,
    q_mean_N_per_m, q_running_mean_N_per_m, q_peak_N_per_m, y_of_peak_m, h_mean_m,
    Un_mean_m_per_s (docs/output.md)."""
    d = np.genfromtxt(Path(folder) / "impact_force.csv", delimiter=",", names=True)
    d = np.atleast_1d(d)
    out = {}
    for dist in np.unique(d["distance_m"]):
        rows = d[d["distance_m"] == dist]
        out[float(dist)] = {k: np.asarray(rows[k], float) for k in d.dtype.names if k != "distance_m"}
    return out
