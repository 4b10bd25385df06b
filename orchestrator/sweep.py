"""`rrmpc sweep SPEC.toml`: many closed loops on Dask distributed, a resumable cache, one tidy table.

The spec and its points come from `rrmpc.orchestrator.sweep_spec` (pure). This module runs
them and writes what they give:

* **Execution.** Each point is one closed loop through `rrmpc.orchestrator.harness.run_in_process`
  (the pure cores on a memory bus, bit-identical to the distributed run), evaluated in a
  Dask worker. By default an embedded ``LocalCluster`` with one single-threaded worker
  process per core (``workers``); with ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``) the
  tasks go to an existing cluster, whose workers need rrmpc installed. ``workers = 0``
  evaluates in this process without Dask (debugging). Workers never oversubscribe:
  ``OMP_NUM_THREADS`` and friends are 1 in every embedded worker, one thread each.
* **Cache.** Every finished point is one JSON file ``cache/<key>.json``, ``key`` the hash of
  the resolved point (`rrmpc.orchestrator.sweep_spec.point_key`), written by the client
  atomically as soon as its result arrives. A point whose file exists is never recomputed,
  so an interrupted sweep resumes where it stopped, and a grown sweep computes only its new
  points. A worker lost mid-task (not an exception of the loop) is reported but not cached.
* **Table.** ``sweep.csv``: one row per point in point-id order; the columns are the point
  id, its key, method, seed, every swept key, ``error``, ``feasible``, ``in_terminal_set``,
  every scalar metric of the run's ``metrics.json`` (a list of booleans as ``<name>_all``, of
  numbers as ``<name>_max``; per-agent and per-edge tables left out), then the wall-clock
  columns ``wall_s`` and ``solve_ms_*``. Those last are the only columns that depend on the
  machine; `table_digest` hashes every other one, and it is the same on 1 worker, 2 workers
  or a cluster.
* **Figures** (`rrmpc.orchestrator.sweep_figures`) and ``sweep.json`` (counts, executor,
  digest, definitions).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rrmpc.orchestrator.progress import Progress
from rrmpc.orchestrator.sweep_spec import Point, SweepSpec, expand
from rrmpc.wire.errors import SweepError

__all__ = ["Executor", "Task", "closed_loop_metrics", "flatten_metrics", "is_timing", "run_sweep", "run_tasks",
           "table_columns", "table_digest", "table_rows", "write_table"]

#: Environment variable naming an existing Dask scheduler (Dask's own).
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: What every embedded worker process gets in its environment: one thread per numeric library.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
#: The cache files' format.
CACHE_FORMAT = 1
#: The table's leading columns, in order (swept keys follow `seed`).
LEAD = ("point", "key", "method", "seed")
OUTCOME = ("error", "feasible", "in_terminal_set")
#: What `feasible` and `in_terminal_set` mean (written to sweep.json).
DEFINITIONS = {
    "feasible": "the closed loop finished without error and no hard NLP solve failed (metric infeasible_solves == 0; "
                "empty when the system has no such metric)",
    "in_terminal_set": "every agent ends in its Omega_i* (metric final_in_omega_star, fleet); empty when the system "
                       "reports no terminal-set membership (AUV)",
    "identity": "every column except the wall-clock ones (wall_s, solve_ms_*) is a pure function of the spec",
}


# --------------------------------------------------------------------------- evaluation (runs in a worker)
def closed_loop_metrics(data: dict[str, Any]) -> dict[str, Any]:
    """One closed loop of the resolved scenario tree `data`, in process; its metrics.

    Parameters
    ----------
    data : dict
        A resolved scenario tree (``Scenario.data``).

    Returns
    -------
    dict
        The metrics the run's ``metrics.json`` would hold (``Sink.finish``).
    """
    from rrmpc.orchestrator.harness import run_in_process
    from rrmpc.orchestrator.system import registry
    from rrmpc.scenario import scenario_from_dict

    registry()  # plug-in systems named in RRMPC_SYSTEMS
    scn = scenario_from_dict(data, source="sweep point")
    with tempfile.TemporaryDirectory(prefix="rrmpc-sweep-") as tmp:
        t0 = time.monotonic()
        sink = run_in_process(scn)
        return dict(sink.finish(Path(tmp), time.monotonic() - t0))


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (bool, int, float, str)) or v is None:
        return v
    item = getattr(v, "item", None)  # numpy scalars
    if callable(item):
        return _jsonable(item())
    tolist = getattr(v, "tolist", None)
    if callable(tolist):
        return _jsonable(tolist())
    return str(v)


def _guarded(fn: Callable[[Any], Any], payload: Any) -> dict[str, Any]:
    """Run ``fn(payload)`` in a worker: its JSON-able value, or the exception as one line."""
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)  # for anything the loop spawns
    t0 = time.monotonic()
    try:
        value = _jsonable(fn(payload))
        return {"ok": True, "value": value, "error": None, "wall_s": time.monotonic() - t0}
    except Exception as exc:  # noqa: BLE001 (a failing point is a row, not a crash of the sweep)
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        return {"ok": False, "value": None, "error": msg[:500], "wall_s": time.monotonic() - t0}


# --------------------------------------------------------------------------- executor
@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(payload)`` in a worker, cached under `key`.

    Attributes
    ----------
    key : str
        The content hash of everything the result depends on.
    fn : callable
        An importable module-level function (Dask ships it by reference).
    payload : object
        Its JSON-able argument (stored in the cache file and compared on a hit).
    """

    key: str
    fn: Callable[[Any], Any]
    payload: Any


@dataclass(frozen=True)
class Executor:
    """Where tasks run.

    Attributes
    ----------
    workers : int or None
        Embedded ``LocalCluster`` worker processes (None: one per core; 0: this process, no Dask).
    scheduler : str or None
        Address of an existing Dask scheduler (``tcp://HOST:8786``); then `workers` is unused.
    """

    workers: int | None = None
    scheduler: str | None = None

    @staticmethod
    def choose(workers: int | None, scheduler: str | None, env: dict[str, str] | None = None) -> Executor:
        """The executor of the command line: ``--scheduler``, else ``--workers``, else the environment.

        Parameters
        ----------
        workers : int or None
            ``--workers`` (an embedded cluster of that many workers; 0 runs in this process).
        scheduler : str or None
            ``--scheduler``.
        env : dict, optional
            The environment (default ``os.environ``): ``DASK_SCHEDULER_ADDRESS`` is used when
            neither flag is given.

        Returns
        -------
        Executor
            The choice.

        Raises
        ------
        SweepError
            Both flags, or a negative worker count.
        """
        env = dict(os.environ if env is None else env)
        if workers is not None and scheduler is not None:
            raise SweepError("--workers and --scheduler exclude each other (an existing cluster has its own workers)")
        if workers is not None and workers < 0:
            raise SweepError(f"--workers must be >= 0, got {workers}")
        if scheduler is None and workers is None and env.get(SCHEDULER_ENV):
            scheduler = env[SCHEDULER_ENV]
        if scheduler is not None and not scheduler.strip():
            raise SweepError("--scheduler: empty address")
        return Executor(workers, scheduler)

    def describe(self) -> str:
        """One line: where the tasks run.

        Returns
        -------
        str
            E.g. ``"2 Dask workers (embedded LocalCluster)"``.
        """
        if self.scheduler:
            return f"the Dask cluster at {self.scheduler}"
        if self.workers == 0:
            return "this process (no Dask)"
        n = self.workers or default_workers()
        return f"{n} Dask worker{'s' if n != 1 else ''} (embedded LocalCluster, 1 thread each)"


def default_workers() -> int:
    """One worker per core this process may use.

    Returns
    -------
    int
        The number of usable cores.
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class _Cache:
    def __init__(self, root: Path | None) -> None:
        self.root = root

    def path(self, key: str) -> Path | None:
        return None if self.root is None else self.root / f"{key}.json"

    def get(self, task: Task) -> dict[str, Any] | None:
        path = self.path(task.key)
        if path is None or not path.is_file():
            return None
        try:
            entry = json.loads(path.read_text())
        except (OSError, ValueError):
            return None  # unreadable: computed again and rewritten
        if entry.get("format") != CACHE_FORMAT or _canon(entry.get("payload")) != _canon(_jsonable(task.payload)):
            return None
        result = entry.get("result")
        return result if isinstance(result, dict) else None

    def put(self, task: Task, result: dict[str, Any]) -> None:
        path = self.path(task.key)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp-{os.getpid()}")
        tmp.write_text(json.dumps({"format": CACHE_FORMAT, "key": task.key, "fn": _name(task.fn),
                                   "payload": _jsonable(task.payload), "result": result}, indent=0) + "\n")
        os.replace(tmp, path)  # atomic: a killed sweep leaves whole files or none


def _canon(v: Any) -> str:
    return json.dumps(v, sort_keys=True, separators=(",", ":"))


def _name(fn: Callable[..., Any]) -> str:
    return f"{fn.__module__}:{fn.__qualname__}"


def run_tasks(tasks: Sequence[Task], executor: Executor, cache_dir: Path | None, *, label: str = "sweep",
              quiet: bool = False, prepare: Callable[[], None] | None = None
              ) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """Run every task not in the cache, on the executor; results in task order.

    Parameters
    ----------
    tasks : sequence of Task
        The work (tasks with the same key run once).
    executor : Executor
        Where to run.
    cache_dir : Path or None
        The cache directory (None: no cache).
    label : str
        The progress line's label.
    quiet : bool
        No progress on stderr.
    prepare : callable, optional
        Called once the executor is reached, before any task runs (e.g. to create the
        output directory only when the sweep can start).

    Returns
    -------
    results : list of dict
        Per task: ``ok``, ``value``, ``error`` (one line or None), ``wall_s``, ``cached``.
    stats : dict
        ``points``, ``unique``, ``cached``, ``computed``, ``failed``.

    Raises
    ------
    SweepError
        If the Dask scheduler cannot be reached.
    """
    cache = _Cache(cache_dir)
    by_key: dict[str, dict[str, Any]] = {}
    todo: list[Task] = []
    queued: set[str] = set()
    for t in tasks:
        if t.key in by_key or t.key in queued:
            continue
        hit = cache.get(t)
        if hit is not None:
            by_key[t.key] = {**hit, "cached": True}
        else:
            todo.append(t)
            queued.add(t.key)
    n_cached = len(by_key)
    failed = sum(not r["ok"] for r in by_key.values())
    progress = Progress(len(todo), label, enabled=not quiet and bool(todo), unit="loop")
    done = 0

    def finished(task: Task, result: dict[str, Any], cacheable: bool) -> None:
        nonlocal done, failed
        if cacheable:
            cache.put(task, result)
        by_key[task.key] = {**result, "cached": False}
        done += 1
        failed += not result["ok"]
        progress.update(done, cached=n_cached, failed=failed)

    serial = executor.workers == 0 and not executor.scheduler
    with contextlib.ExitStack() as stack:
        client = None if serial or not todo else stack.enter_context(_dask_client(executor))
        if prepare is not None:
            prepare()
        if not quiet:
            sys.stderr.write(f"{label}: {len(tasks)} points, {n_cached} cached, {len(todo)} to run"
                             + (f" on {executor.describe()}\n" if todo else "\n"))
            sys.stderr.flush()
        progress.t0 = time.monotonic()
        if serial:
            for t in todo:
                finished(t, _guarded(t.fn, t.payload), True)
        elif todo:
            _run_dask(client, todo, finished)
        progress.close()
    results = [by_key[t.key] for t in tasks]
    stats = {"points": len(tasks), "unique": len(by_key), "cached": n_cached, "computed": len(todo),
             "failed": sum(not r["ok"] for r in results)}
    return results, stats


@contextlib.contextmanager
def _dask_client(executor: Executor) -> Iterator[Any]:
    """A Dask client of the executor: an embedded LocalCluster, or the cluster at its address."""
    import dask
    from distributed import Client, LocalCluster

    env = {**dask.config.get("distributed.nanny.pre-spawn-environ", default={}), **WORKER_ENV}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": env, "distributed.worker.daemon": True}):
        cluster = None
        try:
            if executor.scheduler:
                # Dask's own connect timeout (30 s; DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT sets it).
                client = Client(executor.scheduler, timeout=dask.config.get("distributed.comm.timeouts.connect"))
            else:
                cluster = LocalCluster(n_workers=executor.workers or default_workers(), threads_per_worker=1,
                                       processes=True, dashboard_address=None, silence_logs=logging.ERROR)
                client = Client(cluster)
        except (OSError, TimeoutError, ValueError) as exc:
            if cluster is not None:
                cluster.close()
            where = executor.scheduler or "the embedded LocalCluster"
            raise SweepError(f"cannot reach the Dask scheduler at {where}: {' '.join(str(exc).split())}") from None
        try:
            yield client
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def _run_dask(client: Any, todo: Sequence[Task], finished: Callable[[Task, dict[str, Any], bool], None]) -> None:
    """Submit every task; hand each result over as it arrives (any order: rows are sorted later)."""
    from distributed import as_completed

    futures = {}
    for t in todo:
        fut = client.submit(_guarded, t.fn, t.payload, key=f"rrmpc-{t.key}", pure=False, retries=0)
        futures[fut.key] = (fut, t)
    for fut in as_completed([f for f, _ in futures.values()]):
        task = futures.pop(fut.key)[1]
        try:
            result = fut.result()
        except Exception as exc:  # noqa: BLE001 (a lost worker: reported, not cached, retried next time)
            msg = " ".join(f"{type(exc).__name__}: {exc}".split())
            finished(task, {"ok": False, "value": None, "error": f"worker failed: {msg}"[:500], "wall_s": None}, False)
        else:
            finished(task, result, True)
        fut.release()


# --------------------------------------------------------------------------- the table
def is_timing(column: str) -> bool:
    """Whether a column holds wall-clock time (left out of the sweep's identity).

    Parameters
    ----------
    column : str
        A column of the table.

    Returns
    -------
    bool
        True for ``wall_s`` and the solve times ``*solve_ms*``.
    """
    return column == "wall_s" or "solve_ms" in column


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def flatten_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The table columns of one run's metrics.

    Parameters
    ----------
    metrics : dict
        A run's ``metrics.json``.

    Returns
    -------
    dict
        Scalars as they are; a non-empty list of booleans as ``<name>_all`` (all true), of
        numbers as ``<name>_max``; tables left out. Names the table already has (method,
        seed, ...) get the prefix ``run_``; the run's own ``wall_s`` gives way to the worker's.
    """
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        if k == "wall_s":
            continue
        name = f"run_{k}" if k in LEAD or k in OUTCOME else k
        if _scalar(v):
            out[name] = v
        elif isinstance(v, list) and v and all(isinstance(x, bool) for x in v):
            out[f"{name}_all"] = all(v)
        elif isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            out[f"{name}_max"] = max(v)
    return out


def _outcome(result: dict[str, Any]) -> dict[str, Any]:
    if not result["ok"]:
        return {"error": result["error"], "feasible": False, "in_terminal_set": False}
    m = result["value"]
    feasible = None if not isinstance(m.get("infeasible_solves"), int) else m["infeasible_solves"] == 0
    omega = m.get("final_in_omega_star")
    terminal = all(omega) if isinstance(omega, list) and omega else None
    return {"error": None, "feasible": feasible, "in_terminal_set": terminal}


def table_rows(points: Sequence[Point], results: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per point, in point-id order.

    Parameters
    ----------
    points : sequence of Point
        The sweep's points.
    results : sequence of dict
        Their results (`run_tasks`), aligned with `points`.

    Returns
    -------
    list of dict
        Column -> value.
    """
    rows = []
    for p, r in sorted(zip(points, results), key=lambda pr: pr[0].index):
        row: dict[str, Any] = {"point": p.index, "key": p.key, "method": p.method, "seed": p.seed, **p.values}
        row.update(_outcome(r))
        if r["ok"]:
            row.update(flatten_metrics(r["value"]))
        row["wall_s"] = r.get("wall_s")
        rows.append(row)
    return rows


def table_columns(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> list[str]:
    """The table's columns: lead, swept keys, outcome, metrics (first seen first), wall-clock.

    Parameters
    ----------
    rows : sequence of dict
        The rows.
    keys : sequence of str
        The swept key paths.

    Returns
    -------
    list of str
        Column names, in order.
    """
    fixed = [*LEAD, *keys, *OUTCOME]
    seen: dict[str, None] = {}
    for row in rows:
        for c in row:
            if c not in fixed:
                seen.setdefault(c)
    metrics = [c for c in seen if not is_timing(c)]
    timing = ["wall_s", *[c for c in seen if is_timing(c) and c != "wall_s"]]
    return [*fixed, *metrics, *timing]


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, (int, str)):
        return str(v)
    return json.dumps(v, separators=(",", ":"), sort_keys=True)


def _csv(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def write_table(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    """Write the rows as CSV (empty cell for a missing value, booleans true/false, floats exact).

    Parameters
    ----------
    path : Path
        ``sweep.csv``.
    rows : sequence of dict
        The rows.
    columns : sequence of str
        The columns, in order.
    """
    tmp = path.with_suffix(".csv.tmp")
    tmp.write_text(_csv(rows, columns))
    os.replace(tmp, path)


def table_digest(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """SHA-256 of the table without its wall-clock columns: the sweep's identity.

    Parameters
    ----------
    rows : sequence of dict
        The rows.
    columns : sequence of str
        The columns.

    Returns
    -------
    str
        Hex digest; equal for the same spec on any executor.
    """
    import hashlib

    return hashlib.sha256(_csv(rows, [c for c in columns if not is_timing(c)]).encode()).hexdigest()


# --------------------------------------------------------------------------- the command
def run_sweep(spec: SweepSpec, out: Path, executor: Executor, *, figures: bool = True,
              quiet: bool = False) -> dict[str, Any]:
    """Run a sweep into `out`: cache, ``sweep.csv``, figures, ``sweep.json``.

    Parameters
    ----------
    spec : SweepSpec
        The validated spec.
    out : Path
        The output directory (created; an existing one is resumed from its cache).
    executor : Executor
        Where the closed loops run.
    figures : bool
        Draw the figures.
    quiet : bool
        No progress on stderr.

    Returns
    -------
    dict
        What ``sweep.json`` holds.
    """
    t0 = time.monotonic()
    points = expand(spec)

    def prepare() -> None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepError(f"--out {out}: cannot create the directory: {exc.strerror or exc}") from None
        (out / "spec.toml").write_text(spec.text)
        (out / "base.toml").write_text(spec.base.to_toml())

    tasks = [Task(p.key, closed_loop_metrics, p.data) for p in points]
    try:
        results, stats = run_tasks(tasks, executor, out / "cache", label=f"sweep {spec.name}", quiet=quiet,
                                   prepare=prepare)
    except KeyboardInterrupt:
        n = len(list((out / "cache").glob("*.json"))) if (out / "cache").is_dir() else 0
        print(f"\nsweep {spec.name}: interrupted; {n} finished point(s) cached in {out / 'cache'}: the same command "
              f"resumes", file=sys.stderr)
        raise
    keys = [k.text for k in spec.keys]
    rows = table_rows(points, results)
    columns = table_columns(rows, keys)
    write_table(out / "sweep.csv", rows, columns)
    drawn: list[str] = []
    if figures:
        from rrmpc.orchestrator.sweep_figures import draw

        drawn = draw(spec, rows, out)
    summary: dict[str, Any] = {
        "sweep": spec.name, "spec": spec.source, "base": spec.base_ref, "system": spec.base.system,
        "mode": spec.mode, "keys": keys, "methods": list(spec.method_labels), "seeds": list(spec.seeds),
        **stats, "executor": executor.describe(), "table": "sweep.csv", "columns": columns,
        "table_digest": table_digest(rows, columns), "identity_excludes": [c for c in columns if is_timing(c)],
        "definitions": DEFINITIONS, "figures": drawn, "wall_s": time.monotonic() - t0,
    }
    (out / "sweep.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"sweep {spec.name}: {stats['points']} closed loops ({stats['computed']} run, {stats['cached']} cached, "
          f"{stats['failed']} failed) -> {out}/sweep.csv (digest {summary['table_digest'][:12]})")
    return summary
