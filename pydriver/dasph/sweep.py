"""Parametric sweeps: many runs of one base scene with some keys varied.

``dasph sweep SWEEP.nml --out DIR`` expands a sweep file (docs/sweep.md) into runs,
validates every run as a scene before any starts, and runs each into
``DIR/runs/<hash>/``, where the hash is taken from the run's fully resolved input.
Runs go to local processes (one per run) or to a Dask cluster.  ``DIR/results.csv``
is always rebuilt from the run folders, so an interrupted sweep is resumed by
running it again: finished runs are skipped.  ``dasph report DIR`` prints the table.
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import multiprocessing.connection
import os
import shutil
import socket
import sys
import threading
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path


from .config import SCHEMA, InputError, _suggest, load_scene, namelist_body, read_namelist
from .output import atomic_write_text, build_info, check_writable, write_json
from .runner import resolved_text  # the text a run's resolved.nml holds: its hash names the run
from .study import paper_study_figures
from .sweep_figures import headline_columns, varied_figure, varied_table

MODES = ("grid", "zip")
SWEEP_KEYS = ("base", "name", "mode", "jobs", "threads_per_run")
VARY_KEYS = ("key", "values")
GROUPS = ("sweep", "vary", "fixed")
HASH_CHARS = 12
STATUS_COLUMNS = ("status", "wall_s", "error")
# Summary entries that echo the input (already in resolved.nml) rather than results.
NOT_RESULTS = {"snapshot_times", "status", "failure"}

# 'group.key' (lower case) -> (canonical 'group.Key', schema Key)
SCENE_KEYS = {f"{g}.{k.name.lower()}": (f"{g}.{k.name}", k) for g, keys in SCHEMA.items() for k in keys}


@dataclass(frozen=True)
class Varied:
    name: str            # canonical 'group.key'
    kind: str            # schema kind of the key
    values: tuple
    number: int          # which &vary group (1-based), for messages


@dataclass(frozen=True)
class Run:
    index: int           # 1-based, in expansion order
    values: tuple        # one per varied key, as written in the sweep file
    overrides: tuple     # --set strings: threads, &fixed, then &vary
    text: str            # the resolved namelist, as run_scene writes it below its version line
    hash: str


@dataclass(frozen=True)
class Sweep:
    path: Path
    name: str
    base: Path
    mode: str
    jobs: int | None
    threads_per_run: int
    varied: tuple
    fixed: tuple         # --set strings
    runs: tuple

    @property
    def keys(self) -> list[str]:
        return [v.name for v in self.varied]

    def describe(self, run: Run) -> str:
        return _describe(self.varied, run.values)

    def manifest(self) -> dict:
        return {"name": self.name, **build_info(), "sweep_file": str(self.path.resolve()),
                "base": str(self.base.resolve()),
                "mode": self.mode, "threads_per_run": self.threads_per_run, "keys": self.keys,
                "fixed": list(self.fixed),
                "runs": [{"run": r.index, "hash": r.hash, "values": list(r.values),
                          "overrides": list(r.overrides)} for r in self.runs]}


# ---------------------------------------------------------------------------
# the sweep file


def run_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_CHARS]


def _nml_text(value, kind: str) -> str:
    """A value as namelist text for an override; a string given for a non-string key
    is namelist text already (how a list such as '30.0, 32.0' is varied)."""
    if isinstance(value, list):
        return ", ".join(_nml_text(v, kind) for v in value)
    if isinstance(value, bool):
        return ".true." if value else ".false."
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'" if kind == "str" else value
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _read(path: Path):
    """The sweep file's namelist, read by the scene files' reader (config.read_namelist):
    unterminated groups, keys given twice and text outside groups are errors naming the line."""
    return read_namelist(path, "sweep file")[0]


def _scene_key(path, group, key, raw, where=""):
    if not isinstance(raw, str) or "." not in raw:
        raise InputError(path, group, key, f"expected a quoted 'group.key', got {raw!r}{where}")
    found = SCENE_KEYS.get(raw.strip().lower())
    if found is None:
        raise InputError(path, group, key,
                         f"'{raw}' is not a scene key{_suggest(raw.strip().lower(), SCENE_KEYS)}{where}")
    return found


def _int_at_least_1(path, key, value):
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(path, "sweep", key, f"expected an integer >= 1, got {value!r}")
    return value


def _parse_sweep_group(path, content):
    for key in content:
        if key not in SWEEP_KEYS:
            raise InputError(path, "sweep", key, "unknown key" + _suggest(key, SWEEP_KEYS))
    if "base" not in content:
        raise InputError(path, "sweep", "base", "is required (the scene file, relative to the sweep file)")
    base = content["base"]
    if not isinstance(base, str) or not base.strip():
        raise InputError(path, "sweep", "base", f"expected a quoted file name, got {base!r}")
    base = path.parent / base.strip()
    if not base.is_file():
        raise InputError(path, "sweep", "base", f"scene file '{base}' does not exist")
    name = content.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise InputError(path, "sweep", "name", f"expected a quoted name, got {name!r}")
    mode = content.get("mode", "grid")
    if not isinstance(mode, str) or mode.strip().lower() not in MODES:
        raise InputError(path, "sweep", "mode",
                         f"must be one of {list(MODES)}, got {mode!r}" + _suggest(str(mode).lower(), MODES))
    jobs = content.get("jobs")
    if jobs is not None:
        jobs = _int_at_least_1(path, "jobs", jobs)
    threads = _int_at_least_1(path, "threads_per_run", content.get("threads_per_run", 1))
    return base, name.strip(), mode.strip().lower(), jobs, threads


def _parse_vary(path, groups) -> list[Varied]:
    """One Varied per key.  A &vary group may link several keys (key = 'a', 'b'): its
    values then come in rows, one value per key for each entry, and the keys change
    together (a material given by rheology, density and earth pressure, say)."""
    varied = []
    for number, content in enumerate(groups, 1):
        where = f" (&vary group {number} of {len(groups)})" if len(groups) > 1 else ""
        for key in content:
            if key not in VARY_KEYS:
                raise InputError(path, "vary", key, "unknown key" + _suggest(key, VARY_KEYS) + where)
        for key in VARY_KEYS:
            if key not in content:
                raise InputError(path, "vary", key, "is required" + where)
        keys = content["key"] if isinstance(content["key"], list) else [content["key"]]
        values = content["values"]
        values = values if isinstance(values, list) else [values]
        if not values or any(v is None for v in values):
            raise InputError(path, "vary", "values", f"has an empty entry: {values!r}{where}")
        if len(values) % len(keys):
            raise InputError(path, "vary", "values",
                             f"has {len(values)} values for {len(keys)} linked keys; give one value per key "
                             f"in each row{where}")
        for j, raw in enumerate(keys):
            name, spec = _scene_key(path, "vary", "key", raw, where)
            if any(v.name == name for v in varied):
                raise InputError(path, "vary", "key", f"'{name}' is varied in two &vary groups{where}")
            varied.append(Varied(name, spec.kind, tuple(values[j::len(keys)]), number))
    return varied


def _axes(varied):
    """The sweep's axes: one per &vary group, each a list of value tuples (one per key)."""
    groups = {}
    for v in varied:
        groups.setdefault(v.number, []).append(v)
    return [list(zip(*(v.values for v in members))) for members in groups.values()]


def _parse_fixed(path, content, varied) -> list[str]:
    names = {v.name for v in varied}
    overrides = []
    for group, keys in content.items():
        if not isinstance(keys, dict):
            raise InputError(path, "fixed", group, "expected group%key = value, e.g. release%n_particles = 200")
        for key, value in keys.items():
            label = f"{group}%{key}"
            found = SCENE_KEYS.get(f"{group}.{key}")
            if found is None:
                raise InputError(path, "fixed", label,
                                 "is not a scene key" + _suggest(f"{group}.{key}", SCENE_KEYS))
            if isinstance(value, dict):
                raise InputError(path, "fixed", label, "expected a value, got a nested group")
            name, spec = found
            if name in names:
                raise InputError(path, "fixed", label, f"'{name}' is also varied in &vary; give it in one place")
            overrides.append(f"{name}={_nml_text(value, spec.kind)}")
    return overrides


def _blame(exc: InputError, path, varied, fixed_labels, run_values, index, total):
    """Name the sweep entry that made a run invalid: the varied value or &fixed key
    when the scene error is about that key, otherwise the run as a whole."""
    detail = str(exc)
    if detail.startswith(f"{exc.path}: "):
        detail = detail[len(exc.path) + 2:]
    target = f"{exc.group}.{exc.key}".lower() if exc.group and exc.key else None
    for v, value in zip(varied, run_values):
        if v.name.lower() == target:
            return InputError(path, "vary", "values",
                              f"{v.name} = {value!r} (run {index} of {total}): {detail}")
    if target in fixed_labels:
        return InputError(path, "fixed", fixed_labels[target], detail)
    return InputError(path, "vary", "values",
                      f"run {index} of {total} ({_describe(varied, run_values)}) is not a valid scene: {exc}")


def load_sweep(path) -> Sweep:
    """Parse and validate a sweep file and build (validate) the scene of every run."""
    path = Path(path)
    nml = _read(path)
    by_group: dict[str, list] = {g: [] for g in GROUPS}
    for group, content in nml.items():
        if group not in GROUPS:
            raise InputError(path, group, None, "unknown group" + _suggest(group, GROUPS))
        by_group[group].append(content)
    for group in ("sweep", "fixed"):
        if len(by_group[group]) > 1:
            raise InputError(path, group, None, "group given more than once")
    if not by_group["sweep"]:
        raise InputError(path, "sweep", None, "is required (with base = 'scene.nml')")
    if not by_group["vary"]:
        raise InputError(path, "vary", None, "at least one &vary group is required (key = 'group.key', values = ...)")
    base, name, mode, jobs, threads = _parse_sweep_group(path, by_group["sweep"][0])
    varied = _parse_vary(path, by_group["vary"])
    fixed_nml = by_group["fixed"][0] if by_group["fixed"] else {}
    fixed = _parse_fixed(path, fixed_nml, varied)
    fixed_labels = {f"{g}.{k}": f"{g}%{k}" for g, keys in fixed_nml.items() for k in keys}

    if mode == "zip":
        first = varied[0]
        for v in varied[1:]:
            if len(v.values) != len(first.values):
                raise InputError(path, "vary", "values",
                                 f"{v.name} has {len(v.values)} values but {first.name} has {len(first.values)}; "
                                 "mode = 'zip' needs the same number in every &vary group")
        combos = list(zip(*(v.values for v in varied)))
    else:
        combos = [sum(rows, ()) for rows in itertools.product(*_axes(varied))]

    runs, seen = [], {}
    for i, combo in enumerate(combos, 1):
        overrides = [f"numerics.threads={threads}", *fixed,
                     *(f"{v.name}={_nml_text(value, v.kind)}" for v, value in zip(varied, combo))]
        try:
            scene = load_scene(base, overrides)
        except InputError as exc:
            raise _blame(exc, path, varied, fixed_labels, combo, i, len(combos)) from None
        text = resolved_text(scene)
        h = run_hash(text)
        if h in seen:
            raise InputError(path, "vary", "values",
                             f"runs {seen[h]} and {i} are the same scene ({_describe(varied, combos[seen[h] - 1])}; "
                             f"{_describe(varied, combo)})")
        seen[h] = i
        runs.append(Run(i, tuple(combo), tuple(overrides), text, h))
    return Sweep(path, name, base, mode, jobs, threads, tuple(varied), tuple(fixed), tuple(runs))


def _describe(varied, values) -> str:
    return ", ".join(f"{v.name} = {x!r}" for v, x in zip(varied, values))


# ---------------------------------------------------------------------------
# running

_RUN_LOCK = threading.Lock()  # one run at a time per process (Dask workers may have several threads)


def run_folder(out, run_hash_: str) -> Path:
    return Path(out) / "runs" / run_hash_


def is_finished(run: Run, out) -> bool:
    """A run is done if its summary says finished and its resolved input is this run's."""
    folder = run_folder(out, run.hash)
    try:
        summary = json.loads((folder / "summary.json").read_text())
        return (summary.get("status") == "finished"
                and namelist_body((folder / "resolved.nml").read_text()) == run.text)
    except (OSError, ValueError):
        return False


def execute(task: dict) -> dict:
    """Run one sweep run into its (emptied) folder; record the outcome in run.json.
    Never raises: an exception becomes status 'error' with its message."""
    from .runner import run_scene

    t0 = time.perf_counter()
    folder = Path(task["folder"])
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    status, error = "error", None
    with open(folder / "run.log", "w") as fh:
        def log(message):
            fh.write(f"{message}\n")
            fh.flush()
        try:
            with _RUN_LOCK, warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                scene = load_scene(task["base"], task["overrides"])
                if run_hash(resolved_text(scene)) != task["hash"]:
                    raise RuntimeError("the base scene changed after the sweep was planned; run the sweep again")
                result = run_scene(scene, folder, progress=False, log=log)
            for w in caught:
                log(f"warning: {w.message}")
            status, error = result.summary["status"], result.summary.get("failure")
        except Exception as exc:  # recorded, so that one bad run does not stop the sweep
            error = f"{type(exc).__name__}: {exc}"
            log(traceback.format_exc())
    record = {"hash": task["hash"], "status": status, "error": error, "wall_s": time.perf_counter() - t0,
              "host": socket.gethostname(), "pid": os.getpid()}
    write_json(folder / "run.json", record)
    return record


def _record_lost(task: dict, error: str) -> dict:
    """run.json for a run whose process or worker died before it could write one."""
    record = {"hash": task["hash"], "status": "error", "error": error, "wall_s": None,
              "host": None, "pid": None}
    write_json(Path(task["folder"]) / "run.json", record)
    return record


def _read_record(task: dict):
    return _load_json(Path(task["folder"]) / "run.json")


class _Progress:
    """Runs done / total, failures and elapsed time on stderr: one line per finished
    run, and on a terminal a status line kept up to date below them."""

    def __init__(self, name, total, skipped, enabled=True, stream=None):
        self.name, self.total, self.skipped = name, total, skipped
        self.done, self.failed = skipped, 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()

    def status(self) -> str:
        return (f"dasph sweep {self.name}: {self.done}/{self.total} runs done, {self.failed} failed, "
                f"{self.skipped} skipped, {time.perf_counter() - self.t0:.1f} s")

    def run_done(self, desc: str, record: dict):
        self.done += 1
        self.failed += record["status"] != "finished"
        if not self.enabled:
            return
        wall = record.get("wall_s")
        line = f"  {record['hash']} {record['status']}" + (f" in {wall:.2f} s" if wall is not None else "")
        line += f" ({desc})" + (f": {record['error']}" if record.get("error") else "")
        if self.tty:
            self.stream.write(f"\r\033[K{line}\n{self.status()}")
        else:  # a log file: one line per run, with the counts
            self.stream.write(f"{self.status()} |{line}\n")
        self.stream.flush()

    def tick(self):
        if self.tty:
            self.stream.write(f"\r\033[K{self.status()}")
            self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")
        elif self.enabled and self.done == self.skipped:
            self.stream.write(self.status() + "\n")
        self.stream.flush()


def _context():
    # A forkserver forks each run from a clean process with dasph already imported
    # (fast, and no OpenMP threads inherited from the parent).
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["dasph.runner", "dasph.sweep"])
        return ctx
    return multiprocessing.get_context("spawn")


def _run_local(tasks, jobs, progress, describe):
    """One process per run, at most jobs at a time: a run that crashes its process
    (segfault, out of memory) is recorded and the others carry on."""
    ctx = _context()
    queue = list(reversed(tasks))
    running = {}
    try:
        while queue or running:
            while queue and len(running) < jobs:
                task = queue.pop()
                proc = ctx.Process(target=execute, args=(task,), name=f"dasph-run-{task['hash']}")
                proc.start()
                running[proc.sentinel] = (proc, task)
            for sentinel in multiprocessing.connection.wait(list(running), timeout=1.0):
                proc, task = running.pop(sentinel)
                proc.join()
                record = _read_record(task) or _record_lost(
                    task, f"the run process died (exit code {proc.exitcode})")
                progress.run_done(describe(task), record)
            progress.tick()
    finally:
        for proc, _ in running.values():  # interrupted: these runs stay unfinished
            proc.terminate()
        for proc, _ in running.values():
            proc.join()


def _dask_client(scheduler, dask_local, jobs):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError("--scheduler" if scheduler else "--dask", None, None,
                         "needs dask.distributed: pip install 'dask[distributed]'") from None
    if dask_local:
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout="20s"), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError("--scheduler", None, None, f"cannot connect to '{scheduler}': {exc}") from None


def _run_dask(tasks, client, progress, describe):
    from dask.distributed import as_completed

    futures = {client.submit(execute, task, key=f"dasph-run-{task['hash']}-{time.time_ns()}", pure=False): task
               for task in tasks}
    try:
        for future in as_completed(futures):
            task = futures[future]
            try:
                record = future.result()
            except Exception as exc:  # e.g. KilledWorker: the worker died running it
                record = _record_lost(task, f"dask: {type(exc).__name__}: {exc}")
            progress.run_done(describe(task), record)
    except BaseException:
        client.cancel(list(futures))
        raise


def default_jobs(threads_per_run: int) -> int:
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, cpus // threads_per_run)


def run_sweep(sweep: Sweep, out, jobs: int | None = None, scheduler: str | None = None,
              dask_local: bool = False, progress: bool = True, stream=None):
    """Run every unfinished run of the sweep into out/runs/ and write out/results.csv.
    Returns (columns, rows) of the results table."""
    out = Path(out).resolve()  # workers may have another working directory
    check_writable(out)
    with _folder_lock(out):
        return _run_sweep(sweep, out, jobs, scheduler, dask_local, progress, stream)


@contextlib.contextmanager
def _folder_lock(out: Path):
    """Refuse a second sweep in the same folder: it would empty the first one's runs."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(out / ".sweep.lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError("--out", None, None, f"another dasph sweep is running in '{out}'") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _run_sweep(sweep, out, jobs, scheduler, dask_local, progress, stream):
    write_json(out / "sweep.json", sweep.manifest())
    todo = [r for r in sweep.runs if not is_finished(r, out)]
    tasks = [{"run": r.index, "hash": r.hash, "base": str(sweep.base.resolve()), "overrides": list(r.overrides),
              "folder": str(run_folder(out, r.hash))} for r in todo]
    by_index = {r.index: r for r in sweep.runs}

    def describe(task):
        return sweep.describe(by_index[task["run"]])

    jobs = jobs or sweep.jobs or default_jobs(sweep.threads_per_run)
    bar = _Progress(sweep.name, len(sweep.runs), len(sweep.runs) - len(todo), progress, stream)
    try:
        if tasks and (scheduler or dask_local):
            client, cluster = _dask_client(scheduler, dask_local, jobs)
            try:
                _run_dask(tasks, client, bar, describe)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
        elif tasks:
            _run_local(tasks, jobs, bar, describe)
    finally:
        bar.close()
        table = write_results(out)
    return table


# ---------------------------------------------------------------------------
# results

def flatten_summary(summary: dict) -> dict:
    """The scalars of a summary.json as {column: value}.  Nested objects give dotted
    names; a list of records that carry a time 't' is a time series (error_E, extent)
    and gives its last record, name[-1].field; any other list (one record or number
    per barrier line, gauge, ...) gives every element, name[i] or name[i].field.
    Strings and nulls are not scalars."""
    flat = {}

    def walk(name, value):
        if isinstance(value, (bool, int, float)):
            flat[name] = value
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(f"{name}.{k}" if name else str(k), v)
        elif isinstance(value, list) and value:
            if all(isinstance(v, dict) and "t" in v for v in value):
                walk(f"{name}[-1]", value[-1])
            else:
                for i, v in enumerate(value):
                    walk(f"{name}[{i}]", v)

    walk("", {k: v for k, v in summary.items() if k not in NOT_RESULTS})
    return flat


def _load_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_row(folder: Path) -> dict:
    """Status, wall time, error and summary scalars of one run folder, as it is on disk."""
    record = _load_json(folder / "run.json")
    summary = _load_json(folder / "summary.json")
    if record is not None:
        status = record.get("status")
    elif summary is not None:
        status = summary.get("status")
    else:
        status = "interrupted" if folder.exists() else "pending"
    row = {"status": status, "wall_s": record.get("wall_s") if record else None,
           "error": (record or {}).get("error") or (summary or {}).get("failure")}
    if summary is not None:
        row.update(flatten_summary(summary))
    return row


def results_table(out):
    """(columns, rows) of a sweep folder, from sweep.json and the run folders.
    Columns: run, hash, the varied keys, status, wall_s, error, then the summary
    scalars in alphabetical order (stable whichever runs have finished)."""
    out = Path(out)
    manifest = _load_json(out / "sweep.json")
    if manifest is None:
        raise InputError(out, None, None, "not a sweep folder (no readable sweep.json); run dasph sweep first")
    keys = manifest["keys"]
    rows = []
    for run in manifest["runs"]:
        row = {"run": run["run"], "hash": run["hash"], **dict(zip(keys, run["values"]))}
        scalars = run_row(run_folder(out, run["hash"]))
        row.update({k: v for k, v in scalars.items() if k not in row})
        rows.append(row)
    lead = ["run", "hash", *keys, *STATUS_COLUMNS]
    rest = sorted({c for row in rows for c in row} - set(lead), key=lambda c: (c.lower(), c))
    return lead + rest, rows


def write_results(out):
    """Rebuild out/results.csv from the run folders; returns (columns, rows)."""
    columns, rows = results_table(out)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if row.get(c) is None else row[c] for c in columns])
    atomic_write_text(Path(out) / "results.csv", buf.getvalue())
    return columns, rows


def _cell(value, width_limit=None) -> str:
    if value is None or value == "":
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    text = str(value)
    if width_limit and len(text) > width_limit:
        text = text[:width_limit - 3] + "..."
    return text


def text_table(columns, rows) -> str:
    cells = [[_cell(row.get(c), 50) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    numeric = [all(isinstance(row.get(c), (int, float)) or row.get(c) is None for row in rows) for c in columns]

    def line(items):
        return "  ".join(s.rjust(w) if num else s.ljust(w) for s, w, num in zip(items, widths, numeric)).rstrip()

    return "\n".join([line(columns), line(["-" * w for w in widths]), *(line(r) for r in cells)])


def markdown_table(columns, rows) -> str:
    def esc(s):
        return s.replace("|", "\\|")
    lines = ["| " + " | ".join(esc(c) for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(esc(_cell(row.get(c))) for c in columns) + " |" for row in rows]
    return "\n".join(lines)


def spread_rows(columns, rows, skip=()) -> list[dict]:
    """Mean, standard deviation (n - 1), smallest and largest value over the finished runs
    of every numeric column with at least two finite values (not the columns in skip), and
    the spread (max - min) / |mean| (None for a zero mean): how far one run's value can be
    from another's."""
    done = [r for r in rows if r.get("status") == "finished"]
    out = []
    for c in columns:
        if c in skip:
            continue
        vals = [r.get(c) for r in done]
        nums = [float(v) for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)
                and math.isfinite(v)]
        if len(nums) < 2:
            continue
        mean = sum(nums) / len(nums)
        std = math.sqrt(sum((x - mean) ** 2 for x in nums) / (len(nums) - 1))
        out.append({"column": c, "runs": len(nums), "mean": mean, "std": std, "min": min(nums), "max": max(nums),
                    "spread": (max(nums) - min(nums)) / abs(mean) if mean else None})
    return out


# Paper figures and other report pages: functions f(out, columns, rows) -> paths
# written, called by report() after the tables.
FIGURES: list = [varied_figure,         # any sweep: its headline results against the varied keys
                 paper_study_figures]   # the paper's study, for sweeps of its layout (materials, barrier comparison)


def report(out, columns=None, log=print) -> list[Path]:
    """Rebuild results.csv, print it as an aligned table, write results.md and run the
    FIGURES; returns the files written."""
    out = Path(out)
    all_columns, rows = write_results(out)
    if columns:
        for c in columns:
            if c not in all_columns:
                raise InputError("--columns", None, None,
                                 f"'{c}' is not a column of {out / 'results.csv'}" + _suggest(c, all_columns))
    shown = list(columns) if columns else all_columns
    log(text_table(shown, rows))
    manifest = _load_json(out / "sweep.json") or {}
    done = sum(r["status"] == "finished" for r in rows)
    md = [f"# Sweep {manifest.get('name', out.name)}", "",
          f"Sweep file `{manifest.get('sweep_file')}`, base scene `{manifest.get('base')}`, "
          f"mode `{manifest.get('mode')}`; {done} of {len(rows)} runs finished. Runs made with dasph "
          f"{manifest.get('dasph_version', '?')} (git commit {manifest.get('git_commit') or 'unknown'}); this report "
          f"with dasph {build_info()['dasph_version']} (git commit {build_info()['git_commit'] or 'unknown'}). "
          "Run folders are `runs/<hash>/`; every column is in `results.csv`.", "",
          markdown_table(shown, rows), ""]
    md += varied_table(manifest.get("keys", []), all_columns, rows)
    skip = {"run", "hash", *manifest.get("keys", [])}
    heads = [c for c, _, _ in headline_columns(all_columns, rows)]
    shown_first = heads + [c for c in shown if c not in heads]  # the headline numbers first
    spread = spread_rows(shown_first, rows, skip)
    if spread:
        md += ["## Spread over the finished runs", "",
               "Mean, standard deviation, smallest and largest value of every numeric column (the headline "
               "results first), and (max - min) / |mean|.", "",
               markdown_table(["column", "runs", "mean", "std", "min", "max", "spread"], spread), ""]
    atomic_write_text(out / "results.md", "\n".join(md))
    written = [out / "results.csv", out / "results.md"]
    for figure in FIGURES:
        written += list(figure(out, all_columns, rows) or [])
    return written


# ---------------------------------------------------------------------------
# ensembles: one scene, several discretisations

ENSEMBLE_SPREAD = 0.04  # release spacings within +-4 % of the scene's (as the USGS ensemble)


def ensemble_spacings(spacing: float, n: int) -> list[float]:
    """n release spacings spread evenly over spacing x (1 -+ ENSEMBLE_SPREAD), the scene's
    own among them when n is odd."""
    return [spacing * (1.0 + ENSEMBLE_SPREAD * (2.0 * k / (n - 1) - 1.0)) for k in range(n)]


def run_ensemble(sc, out, n: int, jobs: int | None = None, progress: bool = True, log=print) -> int:
    """`dasph run SCENE --ensemble N`: the scene (with its --set changes) run with N release
    spacings (ensemble_spacings) as a sweep in out (ensemble_base.nml: the resolved scene,
    ensemble.nml: the sweep file; rerunning resumes it), then the report with the mean,
    standard deviation and range of every headline number.  Returns the exit status."""
    from .config import write_namelist
    from .output import holds_run
    if n < 2:
        raise InputError("--ensemble", None, None, f"needs at least 2 runs, got {n}")
    if sc.release.kind != "box":
        raise InputError(sc.path, "release", "kind", "--ensemble perturbs a box release's spacing; a release file "
                         "fixes its lattice")
    out = Path(out)
    if holds_run(out) and not (out / "sweep.json").is_file():
        raise InputError(out, None, None, "holds a single run; give the ensemble another folder with --out")
    check_writable(out)
    write_namelist(sc, out / "ensemble_base.nml")
    values = ", ".join(repr(round(x, 12)) for x in ensemble_spacings(sc.release.spacing, n))
    atomic_write_text(out / "ensemble.nml", f"! {n} discretisations of {sc.path} (dasph run --ensemble {n})\n"
                      f"&sweep\n  base = 'ensemble_base.nml'\n  name = '{Path(sc.path).stem}_ensemble'\n"
                      f"  threads_per_run = 1\n/\n&vary\n  key = 'release.spacing'\n  values = {values}\n/\n"
                      "&fixed\n  output%plots = .false.\n/\n")
    sweep = load_sweep(out / "ensemble.nml")
    _, rows = run_sweep(sweep, out, jobs=jobs, progress=progress)
    columns, rows = results_table(out)
    heads = [c for c, _, _ in headline_columns(columns, rows)]
    report(out, ["run", "release.spacing", "status", *heads], log=log)
    log(f"dasph: ensemble of {n} (spacing {sc.release.spacing:g} m -+ {100 * ENSEMBLE_SPREAD:g} %): mean, standard "
        "deviation and range of the headline numbers")
    for r in spread_rows(heads, rows):
        log(f"dasph:   {r['column']}: {r['mean']:.4g} +- {r['std']:.2g} ({r['min']:.4g} .. {r['max']:.4g}, "
            f"{r['runs']} runs)")
    finished = sum(r["status"] == "finished" for r in rows)
    log(f"dasph: {finished} of {n} runs finished; table and spread in {out / 'results.md'}")
    return 0 if finished == n else 1


# ---------------------------------------------------------------------------
# command line (registered by dasph.cli)

def add_commands(sub) -> None:
    """Add the sweep and report subcommands to the dasph argument parser."""
    sw = sub.add_parser("sweep", help="run a parametric sweep (docs/sweep.md)")
    sw.add_argument("sweep", help="sweep file (namelist, .nml)")
    sw.add_argument("--out", help="output folder (default: out/<sweep name>)")
    sw.add_argument("--jobs", type=int, help="runs at once (default: &sweep jobs, else CPUs / threads_per_run)")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://host:8786")
    where.add_argument("--dask", choices=["local"], help="'local': start a Dask LocalCluster with --jobs workers")
    sw.add_argument("--dry-run", action="store_true", help="validate and list the runs, run nothing")
    sw.add_argument("--quiet", action="store_true", help="only the final line")
    sw.set_defaults(handler=_cmd_sweep)
    rp = sub.add_parser("report", help="print a sweep's results table and write results.md")
    rp.add_argument("dir", help="the sweep's output folder")
    rp.add_argument("--columns", help="comma-separated columns to show (default: all)")
    rp.set_defaults(handler=_cmd_report)


def _cmd_sweep(args) -> int:
    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs", None, None, f"must be >= 1, got {args.jobs}")
    sweep = load_sweep(args.sweep)
    out = Path(args.out) if args.out else Path("out") / sweep.name
    if args.dry_run:
        for r in sweep.runs:
            print(f"{r.index:4d}  {r.hash}  {sweep.describe(r)}")
        print(f"{args.sweep}: ok ({len(sweep.runs)} runs, mode '{sweep.mode}')")
        return 0
    try:
        check_writable(out)
    except OSError as exc:
        raise InputError("--out", None, None, f"cannot write the output folder '{out}' ({exc.strerror or exc})") from None
    try:
        _, rows = run_sweep(sweep, out, jobs=args.jobs, scheduler=args.scheduler,
                            dask_local=args.dask == "local", progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"dasph sweep: interrupted; the same command resumes it (table so far: {out / 'results.csv'})",
              file=sys.stderr)
        return 130
    finished = sum(r["status"] == "finished" for r in rows)
    print(f"dasph sweep {sweep.name}: {finished} of {len(rows)} runs finished; results in {out / 'results.csv'}")
    return 0 if finished == len(rows) else 1


def _cmd_report(args) -> int:
    columns = [c.strip() for c in args.columns.split(",")] if args.columns else None
    for path in report(args.dir, columns):
        print(f"dasph: wrote {path}")
    return 0
