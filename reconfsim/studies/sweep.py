"""``python -m reconfsim sweep``: a study's points on Dask, stored as they finish, resumable.

A point is the base scenario with its overrides, run through the library exactly as ``run``
does (:func:`reconfsim.runs.pipeline.run_scenario`, no figures). Its result is stored on the client
side as ``OUT/points/<key>.json`` (atomically, when its future completes), keyed by a sha256 of
the fully resolved :class:`~reconfsim.scenarios.arm.Scenario` and the package version; a rerun into
the same folder computes only the keys that are missing. Then ``OUT/results.parquet`` and
``OUT/results.csv`` (a row per point), ``OUT/figures/`` and ``OUT/summary.json``.

The cluster is a ``dask.distributed.LocalCluster`` with one single-threaded worker process per
core, or an existing scheduler (``--scheduler tcp://HOST:8786``, started with ``dask
scheduler`` and ``dask worker``). Workers keep their caches between points: the expanded URDF per
model-argument set (:func:`reconfsim.arm.model.expand_urdf`) and numba's compiled kernels.

BLAS runs on one thread in every worker and in every run (:mod:`reconfsim.core.blas`): with one
thread everywhere a point's metrics are bit-identical in a sweep, on any worker, or alone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import ipaddress
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

from ..core.blas import single_thread_blas
from ..core.errors import ReconfsimError
from ..core.validation import show
from . import study as studies

# Metrics that measure the machine, not the physics: kept in the table, never compared.
TIMING_METRICS = ("wall_s", "realtime_factor")
# Summary keys that are not a point's figures (they are in its scenario or in summary.json).
NOT_METRICS = ("versions", "scenario", "description", "mode", "source", "integrator",
               "unlocked", "constrained_directions", "partial", "message", "targets")
CONNECT_TIMEOUT_S = 5.0
# What a warm worker process holds (Python, numpy, Pinocchio, numba's kernels, a point's
# arrays): 470 MB measured; a LocalCluster starts no more workers than the memory holds.
WORKER_MEMORY = 512 * 2**20  # [bytes]
# A scheduler's address: SCHEME://HOST:PORT, the schemes a dask client reaches over a network
SCHEMES = ("tcp", "tls", "ws", "wss")
_HOSTNAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?"
                       r"(\.[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?)*$")


def package_version() -> str:
    """The version and a hash of the package's sources (:func:`reconfsim.core.cache.source_key`): a
    point stored by other code, even of the same version number, is computed again."""
    from .. import __version__
    from ..core.cache import source_key

    return f"{__version__}+{source_key()}"


def point_key(sc) -> str:
    """sha256 of the fully resolved scenario (every field, overrides applied) and the code
    (:func:`package_version`)."""
    text = json.dumps({"scenario": dataclasses.asdict(sc), "reconfsim": package_version()},
                      sort_keys=True, default=_plain)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _plain(value):
    """JSON for what :func:`point_key` meets besides JSON's types: sets (sorted), paths."""
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    return str(value)


def _failed_key(study: studies.Study, sets: list[str]) -> str:
    """A point whose scenario does not load has no resolved scenario: key its inputs."""
    text = json.dumps({"scenario": study.scenario, "set": list(study.fixed) + sets,
                       "reconfsim": package_version()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


@dataclasses.dataclass
class Point:
    """One row: its parameters, its scenario (None if it failed to load) and its key."""

    index: int
    params: dict
    key: str
    scenario: Any = None
    error: str = ""


def resolve_points(study: studies.Study) -> list[Point]:
    """Load every point's scenario as ``run --set`` would, through the one loader
    (:func:`reconfsim.scenarios.load`); a point that does not load is kept with its one-line
    error (it becomes a failed row, not the end of the sweep)."""
    from .. import scenarios

    out = []
    for i, params in enumerate(studies.points(study)):
        sets = studies.overrides(params)
        try:
            sc = scenarios.load(study.scenario, list(study.fixed) + sets)
            out.append(Point(i, params, point_key(sc), sc))
        except ReconfsimError as exc:
            out.append(Point(i, params, _failed_key(study, sets), error=str(exc)))
    return out


def metrics(summary: dict) -> dict[str, Any]:
    """A summary's scalar figures, nested tables flattened as ``table.key`` (e.g.
    ``final_error.L1``); the names are summary.json's."""
    out: dict[str, Any] = {}
    for key, value in summary.items():
        if key in NOT_METRICS:
            continue
        if isinstance(value, dict):
            for k, v in value.items():
                if v is None or isinstance(v, (int, float)):
                    out[f"{key}.{k}"] = v
        elif value is None or isinstance(value, (int, float)):
            out[key] = value
    return out


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def run_point(sc) -> dict[str, Any]:
    """Run one point on a worker; never raises (a failure is a result with its message)."""
    single_thread_blas()
    from ..api import run as run_scenario

    start = time.perf_counter()
    try:
        summary = run_scenario(sc).summary
    except ReconfsimError as exc:
        return {"status": "error", "message": _one_line(exc), "metrics": {},
                "point_wall_s": time.perf_counter() - start}
    except Exception as exc:  # a bug or a library failure: this point's row says which
        return {"status": "error", "message": _one_line(f"{type(exc).__name__}: {exc}"),
                "metrics": {}, "point_wall_s": time.perf_counter() - start}
    return {"status": "partial" if summary["partial"] else "ok",
            "message": _one_line(summary["message"]), "metrics": metrics(summary),
            "point_wall_s": time.perf_counter() - start}


def warm_worker(sc) -> float:
    """Import, pin threads, expand the model and load the compiled kernels on a worker (a run of
    two samples of ``sc``), so the first point costs what the others do. Returns its wall [s]."""
    start = time.perf_counter()
    single_thread_blas()
    if sc.mode == "mechanism":
        run_point(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, duration=2 * sc.sim.dt)))
    elif sc.mode == "mission":  # its phases' runs load their kernels on the first point
        from .. import api  # noqa: F401
    else:
        run_point(dataclasses.replace(sc, duration=2 * sc.dt))
    return time.perf_counter() - start


# --- storage ------------------------------------------------------------------------------------
def _point_path(out: Path, key: str) -> Path:
    return out / "points" / f"{key}.json"


def read_point(out: Path, key: str) -> dict | None:
    """A stored point, or None if missing or unreadable (then it is computed again)."""
    try:
        stored = json.loads(_point_path(out, key).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return stored if stored.get("key") == key and "status" in stored else None


def store_point(out: Path, point: Point, result: dict) -> None:
    from ..output.store import write_json

    write_json(_point_path(out, point.key), {"key": point.key, "params": point.params,
                                             "reconfsim": package_version(), **result})


# --- the cluster --------------------------------------------------------------------------------
def scheduler_address(text: str, src: str) -> str:
    """``--scheduler`` as ``SCHEME://HOST:PORT`` (``tcp://`` when no scheme is given), checked
    before anything starts: Dask's own parser lets ``tcp://h:99999`` and ``tcp://a b:1`` through
    and fails on others with errors of its own."""
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    host, colon, port = rest.rpartition(":")
    ok = scheme in SCHEMES and bool(colon) and port.isascii() and port.isdigit() \
        and 1 <= int(port) <= 65535
    if ok and host.startswith("[") and host.endswith("]"):  # IPv6, in brackets
        try:
            ok = ipaddress.ip_address(host[1:-1]).version == 6
        except ValueError:
            ok = False
    elif ok:
        ok = bool(_HOSTNAME.match(host))
    if not ok:
        raise ReconfsimError.at(src, "--scheduler", f"{show(text)} is not a scheduler address; "
                                f"allowed: [{'|'.join(SCHEMES)}://]HOST:PORT with PORT 1-65535 "
                                "and an IPv6 HOST in brackets, e.g. tcp://127.0.0.1:8786")
    return f"{scheme}://{host}:{int(port)}"


def max_workers() -> tuple[int, str]:
    """The most LocalCluster workers this machine holds: one per core this process may use,
    and no more than the available memory holds at :data:`WORKER_MEMORY` each; and why."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = cores or 1
    try:
        import psutil

        available = psutil.virtual_memory().available
    except (ImportError, OSError):  # psutil comes with distributed; without it, cores only
        return cores, f"{cores} cores"
    by_memory = max(1, available // WORKER_MEMORY)
    return min(cores, by_memory), (f"{cores} cores; {available / 2**30:.1f} GB available at "
                                   f"~{WORKER_MEMORY / 2**30:.1f} GB per worker")


def check_workers(workers: int | None, scheduler: str | None, src: str) -> int | None:
    """``--workers``: a LocalCluster's size, from 1 to :func:`max_workers`; refused with
    ``--scheduler`` (that cluster's workers are its own)."""
    if workers is None:
        return None
    if scheduler is not None:
        raise ReconfsimError.at(src, "--workers", "sets the size of the LocalCluster; with "
                                "--scheduler the workers are the scheduler's (start them with "
                                "`dask worker ADDRESS`); allowed: one of the two")
    most, why = max_workers()
    if not 1 <= workers <= most:
        raise ReconfsimError.at(src, "--workers", f"must be in [1, {most}] ({why}), got "
                                f"{workers}; for more, start workers on other machines and "
                                "use --scheduler")
    return workers


def connect(scheduler: str | None, workers: int | None, src: str):
    """(client, cluster or None, worker count): an existing scheduler, or a LocalCluster with
    ``workers`` single-threaded processes (default: one per core, as memory allows)."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler is not None:
        scheduler = scheduler_address(scheduler, src)
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError, TypeError) as exc:  # e.g. tls:// w/o keys
            raise ReconfsimError.at(src, "--scheduler", f"cannot reach {scheduler} within "
                                    f"{CONNECT_TIMEOUT_S:g} s ({_one_line(exc)[:120]}); start "
                                    "one with `dask scheduler` and `dask worker`") from None
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            client.close()
            raise ReconfsimError.at(src, "--scheduler", f"{scheduler} has no worker after 60 s; "
                                    "start one with `dask worker ADDRESS`") from None
        return client, None, len(client.scheduler_info()["workers"])
    n = workers or max_workers()[0]
    # the workers are fresh processes: BLAS and OpenMP read these before numpy loads
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "NUMBA_NUM_THREADS"):
        os.environ[var] = "1"
    import dask

    # the workers' statistical profiler samples every running task's stack each 10 ms: off
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        # on 127.0.0.1 only; the dashboard (bokeh) on a free port of it
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0",
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster, n


def peak_rss_mb() -> float:
    """This process's peak resident memory [MiB] (Linux reports ru_maxrss in KiB)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def dashboard_link(client) -> str | None:
    """The scheduler's dashboard address (http://HOST:PORT/status), or None without one."""
    try:
        return client.dashboard_link or None
    except (KeyError, AttributeError):  # a scheduler started without its dashboard
        return None


def compute(client, points: list[Point], out: Path, bar=None) -> dict[str, dict]:
    """Submit the points (one task each, keyed by the point), store each result as it arrives."""
    from distributed import as_completed

    futures = {}
    for p in points:
        futures[client.submit(run_point, p.scenario, key=f"point-{p.key}", pure=False,
                              retries=1)] = p
    results = {}
    for future, result in as_completed(futures, with_results=True):
        point = futures.pop(future)
        future.release()  # the cluster forgets it: memory does not grow with the points done
        store_point(out, point, result)
        results[point.key] = result
        if bar is not None:
            bar(result)
    return results


# --- the table ----------------------------------------------------------------------------------
def table_columns(study: studies.Study, points: list[Point],
                  results: dict[str, dict]) -> dict[str, list]:
    """Columns: point, the parameters (TABLE.KEY), the metrics (summary.json names), status,
    message, key; a row per point in the spec's order."""
    names: dict[str, None] = {}
    for p in points:
        names.update(dict.fromkeys(results[p.key]["metrics"]))
    cols: dict[str, list] = {"point": [p.index for p in points]}
    for key in study.keys:
        cols[key] = [p.params[key] for p in points]
    for name in names:
        cols[name] = [results[p.key]["metrics"].get(name) for p in points]
    cols["status"] = [results[p.key]["status"] for p in points]
    cols["message"] = [results[p.key]["message"] for p in points]
    cols["key"] = [p.key for p in points]
    return cols


def write_tables(out: Path, cols: dict[str, list]) -> None:
    """results.parquet (pyarrow) and results.csv (floats by repr: they read back exactly)."""
    import csv
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..output.store import write_bytes_atomic

    arrays = {}
    for name, values in cols.items():
        if any(isinstance(v, (list, dict)) for v in values):
            values = [None if v is None else json.dumps(v) for v in values]
        if all(v is None for v in values):  # e.g. nothing settled: still a float column
            arrays[name] = pa.array(values, type=pa.float64())
            continue
        floats = any(isinstance(v, float) for v in values)
        arrays[name] = pa.array([float(v) if floats and v is not None and not isinstance(v, bool)
                                 else v for v in values])
    table = pa.table(arrays)
    write_bytes_atomic(out / "results.parquet", lambda fh: pq.write_table(table, fh))
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(list(cols))
    for row in zip(*cols.values()):
        writer.writerow(["" if v is None else repr(v) if isinstance(v, float) else
                         json.dumps(v) if isinstance(v, (list, dict)) else v for v in row])
    write_bytes_atomic(out / "results.csv", lambda fh: fh.write(text.getvalue().encode()))


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    from ..output.report import package_versions

    out = package_versions()
    for name in ("dask", "distributed", "pyarrow"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


class _Bar:
    """tqdm on a terminal: points done, failed, time left; otherwise nothing until the end."""

    def __init__(self, total: int, reused: int):
        self.failed, self.bar = 0, None
        if sys.stderr.isatty() and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="pt", leave=False, desc="sweep",
                            bar_format="{desc}: {n}/{total} points, {postfix} [{elapsed}<"
                            "{remaining}]", postfix=f"0 failed, {reused} stored")

    def __call__(self, result: dict) -> None:
        self.failed += result["status"] != "ok"
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.failed} failed", refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep(spec: str, out: Path | None = None, scheduler: str | None = None,
          workers: int | None = None, resume: bool = False, progress: bool = True) -> dict:
    """Run a study; returns its summary (also written to OUT/summary.json).

    Raises:
        ReconfsimError: a bad spec, an unusable OUT, an unreachable scheduler; nothing written.
    """
    from ..output.paths import check_folder, folder_name

    start = time.perf_counter()
    study = studies.load(spec)
    # every option is checked before a point is built, a cluster started or a file written
    if scheduler is not None:
        scheduler_address(scheduler, study.source)
    check_workers(workers, scheduler, study.source)
    out = Path(out) if out is not None else Path("runs") / f"sweep-{folder_name(study.name)}"
    check_folder(out, "--out")
    if resume and not (out / "points").is_dir():
        raise ReconfsimError.at(str(out), "--resume", "no stored points to resume here")
    points = resolve_points(study)
    if points and all(p.scenario is None for p in points):  # an all-error table, refused
        raise ReconfsimError.at(study.source, "grid" if study.grid else "random",
                                f"no point loads (all {len(points)} are refused); the first: "
                                f"{_one_line(points[0].error)}")

    results: dict[str, dict] = {}
    for p in points:
        stored = read_point(out, p.key)
        if stored is not None:
            results[p.key] = stored
    reused = len(results)
    todo = {p.key: p for p in points if p.key not in results and p.scenario is not None}
    failed_to_load = {p.key: p for p in points if p.scenario is None and p.key not in results}

    client = cluster = dashboard = None
    worker_rss: dict = {}
    n_workers = 0
    startup_s = compute_s = 0.0
    try:
        if todo:
            client, cluster, n_workers = connect(scheduler, workers, study.source)
            dashboard = dashboard_link(client)
            if progress:
                print(f"dashboard: {dashboard or 'none (the scheduler serves no dashboard)'}",
                      flush=True)
        (out / "points").mkdir(parents=True, exist_ok=True)
        for p in failed_to_load.values():
            results[p.key] = {"status": "error", "message": _one_line(p.error), "metrics": {}}
            store_point(out, p, results[p.key])
        if todo:
            client.run(warm_worker, next(iter(todo.values())).scenario)  # on every worker
            t0 = time.perf_counter()
            startup_s = t0 - start
            bar = _Bar(len(todo), reused) if progress else None
            try:
                results.update(compute(client, list(todo.values()), out, bar))
            finally:
                if bar is not None:
                    bar.close()
            compute_s = time.perf_counter() - t0
            worker_rss = client.run(peak_rss_mb)  # {address: MiB}, before the cluster goes
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    cols = table_columns(study, points, results)
    write_tables(out, cols)
    summary = summarize(study, points, results, out, computed=len(todo), reused=reused,
                        workers=n_workers, scheduler=scheduler, startup_s=startup_s,
                        compute_s=compute_s, wall_s=time.perf_counter() - start)
    summary.update(dashboard=dashboard, client_peak_rss_mb=peak_rss_mb(),
                   worker_peak_rss_mb=max(worker_rss.values(), default=None))
    from ..output.store import write_json
    from . import figures as sweep_figures

    sweep_figures.sweep_figures(study, cols, out / "figures")
    if study.random:  # draws: the spread of each metric
        summary["spread"] = sweep_figures.spread(cols)
    summary["wall_s"] = time.perf_counter() - start
    write_json(out / "summary.json", summary)
    return summary


def summarize(study, points, results, out, **kw) -> dict:
    statuses = [results[p.key]["status"] for p in points]
    walls = [results[k]["metrics"].get("wall_s") for k in {p.key for p in points}]
    walls = [w for w in walls if isinstance(w, float)]
    return {
        "study": study.name, "description": study.description, "spec_source": study.source,
        "spec": study.raw, "out": str(out), "points": len(points),
        "ok": statuses.count("ok"), "partial": statuses.count("partial"),
        "error": statuses.count("error"),
        # the first failed row's message, in the spec's order (None: no point failed)
        "first_error": next((results[p.key]["message"] for p in points
                             if results[p.key]["status"] == "error"), None),
        "computed": kw["computed"], "reused": kw["reused"], "workers": kw["workers"],
        "scheduler": kw["scheduler"] or "LocalCluster", "startup_s": kw["startup_s"],
        "compute_wall_s": kw["compute_s"], "wall_s": kw["wall_s"],
        "mean_simulation_wall_s": sum(walls) / len(walls) if walls else None,
        "versions": versions(),
    }


def format_summary(s: dict) -> str:
    lines = [f"  study       {s['study']} ({s['spec_source']}): {s['points']} points",
             f"  status      {s['ok']} ok, {s['partial']} partial, {s['error']} failed",
             f"  computed    {s['computed']} (stored before: {s['reused']}) on {s['workers']} "
             f"workers ({s['scheduler']})",
             f"  wall time   {s['wall_s']:.1f} s (start-up {s['startup_s']:.1f} s, points "
             f"{s['compute_wall_s']:.1f} s)"]
    for metric, st in (s.get("spread") or {}).items():
        lines.append(f"  spread      {metric}: mean {st['mean']:.4g}, std {st['std']:.3g}, "
                     f"5-95 % [{st['p5']:.4g}, {st['p95']:.4g}] ({st['n']} points)")
    if s.get("worker_peak_rss_mb") is not None:
        lines.append(f"  memory      peak RSS {s['client_peak_rss_mb']:.0f} MiB here, "
                     f"{s['worker_peak_rss_mb']:.0f} MiB in the largest worker")
    return "\n".join(lines)
