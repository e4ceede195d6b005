"""The resumable PSO database's runner: every missing sample of a plan searched by PSO and stored.

:func:`build_database` runs the searches of a sample plan (:class:`~.sample_plan.SamplePlan`,
:mod:`.sample_plan`) and stores each finished sample in the crash-safe SQLite store
(:mod:`.database_store`: its format, reading it back, the ``.npz`` export; every name of both is
re-exported here).  :func:`run_sample` is the one search every backend runs.

``workers > 1``: local worker processes (``concurrent.futures.ProcessPoolExecutor``,
spawn context, one thread each); ``workers == 1``: in this process; ``scheduler``:
the same function on an existing Dask distributed cluster (``client.map`` +
``as_completed``).  No ROS imports.
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
import socket
import sqlite3
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import suppression
from flexarm_planner.planning.pso import PsoSettings, pso_search
from flexarm_planner.trainer.database_store import (FORMAT, FORMAT_VERSION, DatabaseCorruptError,
                                                    DatabaseError, DatabaseMismatchError,
                                                    check_stored_against_plan,
                                                    database_identity, database_summary,
                                                    export_npz, finished_indices, load_database,
                                                    load_export, open_database, pso_hash,
                                                    store_sample, utc_now)
from flexarm_planner.trainer.sample_plan import PAPER_SAMPLES, Sample, SamplePlan, sample_seed

__all__ = ["FORMAT", "FORMAT_VERSION", "SLEEP_ENV", "DatabaseError", "DatabaseCorruptError",
           "DatabaseMismatchError", "SamplePlan", "Sample", "BuildSummary", "pso_hash",
           "sample_seed", "run_sample", "open_database", "build_database", "load_database",
           "export_npz", "load_export", "database_summary"]

#: Test hook: seconds each sample sleeps after its search (makes a run slow enough to kill).
SLEEP_ENV = "FLEXARM_TRAINER_SAMPLE_SLEEP"

_THREAD_VARS = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


# ---------------------------------------------------------------------------- worker side
def _limit_threads() -> None:
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")


def run_sample(task: dict[str, Any], arm: dict[str, Any], pso: dict[str, Any]) -> dict[str, Any]:
    """One PSO search (the function every backend runs): a worker-independent result row.

    Args:
        task: :meth:`Sample.task`; arm: ``ArmParameters.to_dict()``; pso: ``PsoSettings.to_dict()``.
    """
    _limit_threads()
    arm_p = ArmParameters.from_dict(arm)
    settings = PsoSettings(**pso)
    start = np.asarray(task["start"], float)
    goal = np.asarray(task["goal"], float)
    cpu0 = time.process_time()
    res = pso_search(arm_p, start, goal, float(task["duration"]), settings,
                     seed=int(task["pso_seed"]))
    cpu = time.process_time() - cpu0
    delay = float(os.environ.get(SLEEP_ENV, "0") or 0.0)
    if delay > 0:
        time.sleep(delay)
    return {"index": int(task["index"]), "start": start, "goal": goal,
            "duration": float(task["duration"]), "x0": np.asarray(res.x0, float),
            "via_points": np.asarray(res.via_points, float), "j_qc": float(res.objective_qc),
            "j_pso": float(res.objective), "j_swarm": float(res.objective_swarm),
            "j_coupled_qc": _opt_float(getattr(res, "objective_coupled_qc", None)),
            "j_coupled": _opt_float(getattr(res, "objective_coupled", None)),
            "pso_seed": int(task["pso_seed"]), "pso_hash": pso_hash(pso),
            "wall_time": float(res.wall_time), "cpu_time": float(cpu),
            "evaluations": int(res.evaluations),
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def _opt_float(v: Any) -> float | None:
    """A finite float or None (stored as SQL NULL)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _init_worker() -> None:  # ProcessPoolExecutor initializer
    _limit_threads()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # A pool worker blocks on its task queue forever when the parent dies by SIGKILL: watch
    # the parent and exit with it (the sample in flight is lost, as documented).
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="flexarm-parent-watch", daemon=True).start()


@dataclasses.dataclass
class BuildSummary:
    path: str
    planned: int
    stored: int          # samples in the database after this run
    new: int             # samples stored by this run
    failed: int
    skipped: int         # already present at the start
    wall_time: float     # s, this run
    mean_suppression: float  # over all stored samples, 1 - J_pso / J_qc
    backend: str
    workers: int
    search_wall: float = math.nan   # mean wall time of one search (this run's samples), s
    search_cpu: float = math.nan    # mean CPU time of one search, s
    mean_suppression_coupled: float = math.nan  # where the search measured it

    @property
    def rate(self) -> float:
        return self.new / self.wall_time if self.wall_time > 0 and self.new else 0.0

    def projected(self, samples: int | None = None) -> float:
        """Seconds this backend would need for ``samples`` (default: the whole plan)."""
        return (samples if samples is not None else self.planned) / self.rate if self.rate else math.nan

    def lines(self) -> list[str]:
        out = [f"database {self.path}: {self.stored}/{self.planned} samples "
               f"({self.new} new, {self.skipped} already there, {self.failed} failed)",
               f"mean PSO suppression over QC: {100 * self.mean_suppression:.1f} % "
               f"(training set, paper model)"
               + (f"; {100 * self.mean_suppression_coupled:.1f} % on the coupled model"
                  if math.isfinite(self.mean_suppression_coupled) else ""),
               f"wall time {self.wall_time:.1f} s on {self.backend}"]
        if self.rate:
            out.append(f"throughput {self.rate:.3f} samples/s -> the full {self.planned}-sample plan "
                       f"takes about {self.projected() / 60:.1f} min on this backend")
        if math.isfinite(self.search_cpu):
            out.append(f"one search: {self.search_wall:.2f} s wall, {self.search_cpu:.2f} s CPU "
                       f"(mean of this run's samples)")
        if math.isfinite(self.search_cpu) and self.workers >= 1:  # local backends only
            cores = self.workers
            est = [f"the full {self.planned}-sample plan "
                   f"{self.planned * self.search_cpu / cores / 60:.1f} min"]
            if self.planned != PAPER_SAMPLES:
                est.append(f"the paper's {PAPER_SAMPLES} samples (these PSO settings) "
                           f"{PAPER_SAMPLES * self.search_cpu / cores / 60:.1f} min")
            out.append(f"CPU-bound estimate on {cores} free core(s) (no other load): "
                       + ", ".join(est))
        return out


def _dask_results(scheduler: str | Any, tasks: list[dict], arm: dict, pso: dict, tag: str
                  ) -> Iterator[tuple[dict, dict | None, BaseException | None]]:
    from distributed import Client, as_completed  # optional backend: only with --dask

    own = isinstance(scheduler, str)
    client = Client(scheduler) if own else scheduler
    try:
        keys = [f"flexarm-pso-{tag}-{t['index']}" for t in tasks]
        futures = client.map(run_sample, tasks, arm=arm, pso=pso, key=keys)
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        try:
            for fut in as_completed(futures):
                task = by_key[fut.key]
                try:
                    yield task, fut.result(), None
                except Exception as exc:  # noqa: BLE001 - reported per sample
                    yield task, None, exc
                fut.release()
        finally:
            client.cancel(futures)
    finally:
        if own:
            client.close()


def _pool_results(workers: int, tasks: list[dict], arm: dict, pso: dict
                  ) -> Iterator[tuple[dict, dict | None, BaseException | None]]:
    # the local backend's own names (as_completed is also distributed's, in _dask_results)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")  # numba/BLAS state is not fork-safe
    with _thread_env():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
        clean = False
        try:
            futures = {pool.submit(run_sample, t, arm, pso): t for t in tasks}
            for fut in as_completed(futures):
                try:
                    yield futures[fut], fut.result(), None
                except Exception as exc:  # noqa: BLE001
                    yield futures[fut], None, exc
            clean = True
        finally:
            # interrupted: do not wait for the searches in flight (their results are lost anyway)
            pool.shutdown(wait=clean, cancel_futures=True)


def _serial_results(tasks: list[dict], arm: dict, pso: dict
                    ) -> Iterator[tuple[dict, dict | None, BaseException | None]]:
    for t in tasks:
        try:
            yield t, run_sample(t, arm, pso), None
        except Exception as exc:  # noqa: BLE001
            yield t, None, exc


@contextlib.contextmanager
def _thread_env():
    """One thread per worker process for numba/BLAS (inherited by spawned children only)."""
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    for v in _THREAD_VARS:
        os.environ[v] = "1"
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def build_database(path: str | Path, arm, plan: SamplePlan | None = None, pso=None, *,
                   workers: int | None = None, scheduler: str | Any | None = None,
                   limit: int | None = None, progress: bool = True, command: str | None = None,
                   log: Callable[[str], None] | None = None) -> BuildSummary:
    """Run every missing sample of ``plan`` and store it in the database at ``path``.

    Args:
        arm: ArmParameters; pso: PsoSettings (default: the paper's).
        workers: local worker processes (default os.cpu_count(); 1 = in this process).
        scheduler: a Dask scheduler address (or a ``distributed.Client``): run there instead.
        limit: only the first ``limit`` samples of the plan (a partial run; resumable).
        progress: show a tqdm bar on stderr.
        command: the command line, recorded in the ``runs`` table.
        log: where summary/error lines go (default: print to stderr).
    Raises:
        DatabaseError (corrupt file, other settings), ValueError (invalid plan).
    """
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    plan = (plan or SamplePlan()).resolved(arm)
    pso = pso or PsoSettings()
    pso_d = pso.to_dict()
    arm_d = arm.to_dict()
    path = Path(path)
    t0 = time.perf_counter()
    identity = database_identity(arm, plan, pso_d)
    conn, _meta = open_database(path, identity)
    try:
        samples = plan.samples(arm)
        check_stored_against_plan(conn, samples, path)
        done = finished_indices(conn)
        wanted = samples if limit is None else samples[:max(0, int(limit))]
        tasks = [s.task() for s in wanted if s.index not in done]
        skipped = len(wanted) - len(tasks)
        if scheduler is not None:
            backend, nworkers = f"dask scheduler {scheduler}", 0
            results = _dask_results(scheduler, tasks, arm_d, pso_d, identity["pso_hash"]
                                    + arm.fingerprint()[:8] + str(plan.seed)) if tasks else iter(())
        else:
            nworkers = max(1, int(workers or os.cpu_count() or 1))
            nworkers = min(nworkers, max(1, len(tasks)))
            if nworkers == 1:
                backend = "1 process (in-process)"
                results = _serial_results(tasks, arm_d, pso_d)
            else:
                backend = f"{nworkers} local worker processes"
                results = _pool_results(nworkers, tasks, arm_d, pso_d)
        cur = conn.execute("INSERT INTO runs(started_at, status, command, backend) "
                           "VALUES (?, 'running', ?, ?)", (utc_now(), command, backend))
        run_id = cur.lastrowid
        new = failed = 0
        status = "interrupted"
        from tqdm import tqdm  # the progress bar only

        bar = tqdm(total=len(wanted), initial=skipped, unit="sample", file=sys.stderr,
                   disable=not progress, dynamic_ncols=True, smoothing=0.1,
                   desc="PSO database")
        supp, walls, cpus = [], [], []
        try:
            for task, row, exc in results:
                if exc is not None:
                    failed += 1
                    log(f"sample {task['index']} failed: {type(exc).__name__}: {exc}")
                    continue
                new += store_sample(conn, row, run_id, t0)
                walls.append(row["wall_time"])
                cpus.append(row["cpu_time"])
                s = suppression(row["j_pso"], row["j_qc"])
                if math.isfinite(s):  # as database_summary: a sample whose QC breaks the
                    supp.append(s)    # motor limits has J = inf, no suppression
                bar.update(1)
                if supp:
                    bar.set_postfix_str(f"mean suppression {100 * np.mean(supp):.1f} %",
                                        refresh=False)
            status = "failed" if failed else "finished"
        finally:
            bar.close()
            with contextlib.suppress(sqlite3.Error):
                conn.execute("UPDATE runs SET status = ?, finished_at = ?, wall_time = ? "
                             "WHERE id = ?",
                             (status, utc_now(), time.perf_counter() - t0, run_id))
            if status == "interrupted":
                stored = len(finished_indices(conn))
                log(f"interrupted: {stored}/{len(samples)} samples are stored in {path}; rerun the "
                    f"same command to resume")
        stats = database_summary(conn)
        return BuildSummary(path=str(path), planned=len(samples), stored=stats["samples"],
                            new=new, failed=failed, skipped=skipped,
                            wall_time=time.perf_counter() - t0,
                            mean_suppression=stats["mean_suppression"], backend=backend,
                            workers=nworkers,
                            search_wall=float(np.mean(walls)) if walls else math.nan,
                            search_cpu=float(np.mean(cpus)) if cpus else math.nan,
                            mean_suppression_coupled=stats["mean_suppression_coupled"])
    finally:
        conn.close()
