"""The resumable PSO database: sample plan, crash-safe SQLite store, parallel runner, export.

Sample plan
-----------
The paper's training set (Sec. IV.C) by default: a ``grid_points``^n grid of goals over
the goal box (``np.linspace(lower, upper, grid_points)`` per joint, joint 1 varying
slowest) followed by ``random_goals`` uniform random goals in the same box, every
motion from rest at the start position to rest at the goal.  Start positions and
durations are drawn uniformly from their ranges (a degenerate range gives a constant:
by default every motion starts at 0 and lasts 1 s).  Each sample has a fixed index
(its position in the plan) and its own PSO seed derived from (plan seed, index), so
any worker, in any order, on any machine, computes the same result.

Store
-----
One SQLite file (WAL journal, ``synchronous=FULL``): table ``meta`` (key -> JSON value:
format, format version, plan, PSO settings and their hash, arm dict and fingerprint,
creation time), table ``samples`` (one row per finished sample, ``idx`` PRIMARY KEY,
arrays as little-endian float64 BLOBs) and table ``runs`` (one row per invocation).
Only the parent process writes, one transaction per finished sample, with
``INSERT OR IGNORE``: a kill at any moment (``kill -9`` included) loses only the
samples in flight, and rerunning the same command skips the finished ones and never
duplicates a sample.  Opening checks ``PRAGMA integrity_check`` and the identity
(plan, PSO settings, arm) so a corrupt file or a rerun with other settings is
refused with a clear message.

Runner
------
``workers > 1``: local worker processes (``concurrent.futures.ProcessPoolExecutor``,
spawn context, one thread each); ``workers == 1``: in this process; ``scheduler``:
the same function on an existing Dask distributed cluster (``client.map`` +
``as_completed``).
No ROS imports.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import json
import math
import os
import signal
import socket
import sqlite3
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from flexarm_planner.errors import ConfigurationError
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import suppression
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.pso import PsoSettings, pso_search

__all__ = ["FORMAT", "FORMAT_VERSION", "SLEEP_ENV", "DatabaseError", "DatabaseCorruptError",
           "DatabaseMismatchError", "SamplePlan", "Sample", "BuildSummary", "pso_hash",
           "sample_seed", "run_sample", "open_database", "build_database", "load_database",
           "export_npz", "load_export", "database_summary"]

FORMAT = "flexarm-pso-database"
FORMAT_VERSION = 1

#: Size of the paper's training set (7^3 grid + 300 random goals).
PAPER_SAMPLES = 7 ** 3 + 300

#: Test hook: seconds each sample sleeps after its search (makes a run slow enough to kill).
SLEEP_ENV = "FLEXARM_TRAINER_SAMPLE_SLEEP"

_THREAD_VARS = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


class DatabaseError(ConfigurationError, RuntimeError):
    """A PSO database that cannot be used (missing, corrupt, another format or settings)."""


class DatabaseCorruptError(DatabaseError):
    """The file is truncated, corrupt or not an SQLite database."""


class DatabaseMismatchError(DatabaseError):
    """The database was built with another plan, other PSO settings or another arm."""


# ---------------------------------------------------------------------------- plan
def _tuple(v: Any, n: int, name: str) -> tuple[float, ...]:
    a = np.asarray(v, dtype=float).ravel()
    if a.size == 1:
        a = np.repeat(a, n)
    if a.size != n:
        raise ValueError(f"{name}: expected 1 or {n} values (one per joint), got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: values must be finite, got {a.tolist()}")
    return tuple(float(x) for x in a)


@dataclasses.dataclass(frozen=True)
class SamplePlan:
    """Which motions the database holds (defaults: the paper's 7^3 grid + 300 random goals).

    Attributes:
        grid_points: goals per joint of the grid (0: no grid).
        random_goals: uniform random goals after the grid.
        goal_lower, goal_upper: the goal box, rad (None: the arm's joint limits).
        duration_min, duration_max: motion duration range, s (uniform; equal: constant).
        start_lower, start_upper: start position range, rad (None: 0; uniform per joint).
        seed: seed of the random goals, starts, durations and of every sample's PSO.
    """

    grid_points: int = 7
    random_goals: int = 300
    goal_lower: tuple[float, ...] | None = None
    goal_upper: tuple[float, ...] | None = None
    duration_min: float = 1.0
    duration_max: float = 1.0
    start_lower: tuple[float, ...] | None = None
    start_upper: tuple[float, ...] | None = None
    seed: int = 0

    def resolved(self, arm) -> "SamplePlan":
        """The plan with every default filled in for ``arm`` and checked (ValueError)."""
        n = arm.n
        if int(self.grid_points) < 0 or int(self.random_goals) < 0:
            raise ValueError("grid_points and random_goals must be >= 0")
        gl = _tuple(arm.lower if self.goal_lower is None else self.goal_lower, n, "goal_lower")
        gu = _tuple(arm.upper if self.goal_upper is None else self.goal_upper, n, "goal_upper")
        sl = _tuple(0.0 if self.start_lower is None else self.start_lower, n, "start_lower")
        su = _tuple(sl if self.start_upper is None else self.start_upper, n, "start_upper")
        for name, lo, hi in (("goal", gl, gu), ("start", sl, su)):
            for j in range(n):
                if lo[j] > hi[j]:
                    raise ValueError(f"{name} box: lower {lo[j]} > upper {hi[j]} for joint {j + 1}")
                if lo[j] < arm.lower[j] - 1e-12 or hi[j] > arm.upper[j] + 1e-12:
                    raise ValueError(
                        f"{name} box [{lo[j]:.6g}, {hi[j]:.6g}] of joint {j + 1} leaves the joint "
                        f"limits [{arm.lower[j]:.6g}, {arm.upper[j]:.6g}]")
        dmin, dmax = float(self.duration_min), float(self.duration_max)
        if not (math.isfinite(dmin) and math.isfinite(dmax) and 0 < dmin <= dmax):
            raise ValueError(f"duration range [{dmin}, {dmax}] s: need 0 < min <= max")
        plan = dataclasses.replace(self, grid_points=int(self.grid_points),
                                   random_goals=int(self.random_goals), goal_lower=gl,
                                   goal_upper=gu, start_lower=sl, start_upper=su,
                                   duration_min=dmin, duration_max=dmax, seed=int(self.seed))
        if plan.size(n) == 0:
            raise ValueError("the sample plan is empty (grid_points = random_goals = 0)")
        return plan

    def size(self, n: int) -> int:
        return int(self.grid_points) ** n * (1 if self.grid_points else 0) + int(self.random_goals)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SamplePlan":
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})

    def samples(self, arm) -> list["Sample"]:
        """Every sample of the plan, in index order (deterministic for a given seed)."""
        p = self.resolved(arm)
        n = arm.n
        gl, gu = np.array(p.goal_lower), np.array(p.goal_upper)
        goals = []
        if p.grid_points > 0:
            axes = [np.linspace(gl[j], gu[j], p.grid_points) for j in range(n)]
            mesh = np.meshgrid(*axes, indexing="ij")
            goals.append(np.stack([m.ravel() for m in mesh], axis=-1))
        if p.random_goals > 0:
            rng = np.random.default_rng([p.seed, 1])
            goals.append(rng.uniform(gl, gu, size=(p.random_goals, n)))
        goal_pos = np.concatenate(goals, axis=0)
        S = goal_pos.shape[0]
        sl, su = np.array(p.start_lower), np.array(p.start_upper)
        if np.any(su > sl):
            start_pos = np.random.default_rng([p.seed, 2]).uniform(sl, su, size=(S, n))
        else:
            start_pos = np.broadcast_to(sl, (S, n))
        if p.duration_max > p.duration_min:
            durations = np.random.default_rng([p.seed, 3]).uniform(p.duration_min, p.duration_max,
                                                                   size=S)
        else:
            durations = np.full(S, p.duration_min)
        out = []
        for i in range(S):
            out.append(Sample(i, rest_state(start_pos[i]), rest_state(goal_pos[i]),
                              float(durations[i]), sample_seed(p.seed, i)))
        return out


@dataclasses.dataclass
class Sample:
    """One motion of the plan: index, start and goal states (n, 3), duration, PSO seed."""

    index: int
    start: np.ndarray
    goal: np.ndarray
    duration: float
    pso_seed: int

    def task(self) -> dict[str, Any]:
        """Small picklable form sent to a worker."""
        return {"index": self.index, "start": self.start.tolist(), "goal": self.goal.tolist(),
                "duration": self.duration, "pso_seed": self.pso_seed}


def sample_seed(seed: int, index: int) -> int:
    """The PSO seed of sample ``index`` of a plan with ``seed`` (uint32, order independent)."""
    return int(np.random.SeedSequence([int(seed), 0x5053_4F00, int(index)]).generate_state(1)[0])


def pso_hash(pso: dict[str, Any]) -> str:
    """16 hex chars identifying a set of PSO settings."""
    return hashlib.sha256(json.dumps(pso, sort_keys=True).encode()).hexdigest()[:16]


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


# ---------------------------------------------------------------------------- store
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL              -- JSON
);
CREATE TABLE IF NOT EXISTS samples (
    idx         INTEGER PRIMARY KEY, -- position in the sample plan
    start       BLOB NOT NULL,       -- (n, 3) float64 little-endian: theta, omega, alpha
    goal        BLOB NOT NULL,       -- (n, 3)
    duration    REAL NOT NULL,       -- s
    x0          BLOB NOT NULL,       -- (N, n, 3) QC state at the via times
    via_points  BLOB NOT NULL,       -- (N, n, 3) best PSO via-points
    j_qc        REAL NOT NULL,       -- J of the quintic (X0)
    j_pso       REAL NOT NULL,       -- best J (after the polish)
    j_swarm     REAL,                -- best J of the swarm before the polish
    j_coupled_qc REAL,               -- J of QC on the coupled model (NULL: not measured)
    j_coupled   REAL,                -- J of the PSO result on the coupled model
    pso_seed    INTEGER NOT NULL,
    pso_hash    TEXT NOT NULL,
    wall_time   REAL,                -- s, of the search on its worker
    cpu_time    REAL,                -- s, CPU time of the search (robust on a loaded machine)
    evaluations INTEGER,
    worker      TEXT,                -- host:pid
    finished_at TEXT                 -- UTC ISO time
);
CREATE TABLE IF NOT EXISTS runs (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    started_at  TEXT NOT NULL,
    finished_at TEXT,
    status      TEXT NOT NULL,       -- running (or killed) | finished | interrupted | failed
    command     TEXT,
    backend     TEXT,
    stored      INTEGER NOT NULL DEFAULT 0,
    wall_time   REAL NOT NULL DEFAULT 0
);
"""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _blob(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def _array(b: bytes, shape: tuple[int, ...]) -> np.ndarray:
    return np.frombuffer(b, dtype="<f8").reshape(shape).astype(float)


def _connect(path: Path) -> sqlite3.Connection:
    conn = sqlite3.connect(str(path), timeout=60.0, isolation_level=None)
    return conn


def _check_integrity(conn: sqlite3.Connection, path: Path) -> None:
    try:
        rows = conn.execute("PRAGMA integrity_check").fetchall()
    except sqlite3.DatabaseError as exc:
        raise DatabaseCorruptError(
            f"{path} is corrupt, truncated or not an SQLite file ({exc}); it cannot be used as a "
            f"PSO database. Move it away and rerun to rebuild it (or restore a copy).") from None
    if rows != [("ok",)]:
        detail = "; ".join(r[0] for r in rows[:3])
        raise DatabaseCorruptError(
            f"{path} is corrupt (integrity check: {detail}); move it away and rerun to rebuild "
            f"it (or restore a copy).")


def _read_meta(conn: sqlite3.Connection, path: Path) -> dict[str, Any]:
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"meta", "samples"} <= tables:
            raise DatabaseError(f"{path} is an SQLite file but not a flexarm PSO database "
                                f"(no meta/samples tables)")
        meta = {k: json.loads(v) for k, v in conn.execute("SELECT key, value FROM meta")}
    except sqlite3.DatabaseError as exc:
        raise DatabaseCorruptError(f"{path} is corrupt ({exc}); move it away and rerun to "
                                   f"rebuild it.") from None
    if meta.get("format") != FORMAT:
        raise DatabaseError(f"{path} is not a flexarm PSO database (format {meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise DatabaseError(f"{path} has database format version {meta.get('format_version')}; "
                            f"this flexarm reads version {FORMAT_VERSION}")
    return meta


def _identity_diff(stored: dict[str, Any], wanted: dict[str, Any]) -> list[str]:
    diffs = []
    for section in ("plan", "pso"):
        a, b = stored.get(section, {}), wanted[section]
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                diffs.append(f"{section}.{key}: database has {a.get(key)!r}, this run asks for "
                             f"{b.get(key)!r}")
    if stored.get("arm_fingerprint") != wanted["arm_fingerprint"]:
        diffs.append(f"arm: database was built for arm {stored.get('arm_fingerprint')}, this run "
                     f"uses arm {wanted['arm_fingerprint']}")
    return diffs


def open_database(path: str | Path, identity: dict[str, Any] | None = None
                  ) -> tuple[sqlite3.Connection, dict[str, Any]]:
    """Open (and with ``identity``, create if missing) a PSO database.

    ``identity``: the ``meta`` entries of a new database (format, plan, pso, arm, ...);
    an existing database must match its plan, PSO settings and arm fingerprint.
    Without ``identity`` the file must exist (read access for fit/export).
    Returns (connection in autocommit mode, meta).
    """
    path = Path(path)
    exists = path.is_file() and path.stat().st_size > 0
    if not exists and identity is None:
        raise DatabaseError(f"PSO database not found: {path} (build it with "
                            f"`flexarm train database --db {path}`)")
    if path.is_dir():
        raise DatabaseError(f"{path} is a directory, not a PSO database file")
    path.parent.mkdir(parents=True, exist_ok=True)
    conn = _connect(path)
    try:
        if exists:
            _check_integrity(conn, path)
            meta = _read_meta(conn, path)
        try:
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
        except sqlite3.DatabaseError as exc:
            raise DatabaseCorruptError(f"{path} cannot be opened as a database ({exc})") from None
        if not exists:
            assert identity is not None
            conn.execute("BEGIN IMMEDIATE")
            for stmt in _SCHEMA.split(";"):  # (executescript would COMMIT early)
                if stmt.strip():
                    conn.execute(stmt)
            rows = [(k, json.dumps(v, sort_keys=True)) for k, v in identity.items()]
            rows.append(("created", json.dumps(_now())))
            conn.executemany("INSERT OR IGNORE INTO meta(key, value) VALUES (?, ?)", rows)
            conn.execute("COMMIT")
            meta = _read_meta(conn, path)
        if identity is not None:
            diffs = _identity_diff(meta, identity)
            if diffs:
                raise DatabaseMismatchError(
                    f"{path} was built with other settings, refusing to mix samples:\n  "
                    + "\n  ".join(diffs) + "\nRerun with the database's settings to resume it, "
                    f"or use another --db (or delete {path}) to build a new one.")
        return conn, meta
    except BaseException:
        conn.close()
        raise


def _identity(arm, plan: SamplePlan, pso: dict[str, Any]) -> dict[str, Any]:
    plan = plan.resolved(arm)
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "plan": plan.to_dict(),
            "pso": pso, "pso_hash": pso_hash(pso), "arm": arm.to_dict(),
            "arm_fingerprint": arm.fingerprint(), "n_joints": arm.n,
            "n_via": int(pso["n_via"]), "samples_planned": plan.size(arm.n)}


def _finished_indices(conn: sqlite3.Connection) -> set[int]:
    return {r[0] for r in conn.execute("SELECT idx FROM samples")}


def _store(conn: sqlite3.Connection, row: dict[str, Any], run_id: int, run_t0: float) -> bool:
    """One transaction: the sample (if new) and the run's counters. True if it was new."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        cur = conn.execute(
            "INSERT OR IGNORE INTO samples(idx, start, goal, duration, x0, via_points, j_qc, j_pso,"
            " j_swarm, j_coupled_qc, j_coupled, pso_seed, pso_hash, wall_time, cpu_time,"
            " evaluations, worker, finished_at)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (row["index"], _blob(row["start"]), _blob(row["goal"]), row["duration"],
             _blob(row["x0"]), _blob(row["via_points"]), row["j_qc"], row["j_pso"],
             row["j_swarm"], row["j_coupled_qc"], row["j_coupled"], row["pso_seed"], row["pso_hash"], row["wall_time"],
             row["cpu_time"], row["evaluations"], row["worker"], _now()))
        new = cur.rowcount == 1
        conn.execute("UPDATE runs SET stored = stored + ?, wall_time = ? WHERE id = ?",
                     (int(new), time.perf_counter() - run_t0, run_id))
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    return new


def _check_stored_against_plan(conn: sqlite3.Connection, samples: Sequence[Sample],
                               path: Path) -> None:
    """Stored rows must be the plan's samples (guards against a changed RNG or plan code)."""
    n = samples[0].start.shape[0] if samples else 0
    by_index = {s.index: s for s in samples}
    for idx, start, goal, duration, seed in conn.execute(
            "SELECT idx, start, goal, duration, pso_seed FROM samples"):
        s = by_index.get(idx)
        if (s is None or seed != s.pso_seed or duration != s.duration
                or not np.array_equal(_array(start, (n, 3)), s.start)
                or not np.array_equal(_array(goal, (n, 3)), s.goal)):
            raise DatabaseMismatchError(
                f"{path}: stored sample {idx} is not sample {idx} of this plan (the plan "
                f"generator or numpy's random streams changed?); use another --db")


# ---------------------------------------------------------------------------- runner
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
    identity = _identity(arm, plan, pso_d)
    conn, _meta = open_database(path, identity)
    try:
        samples = plan.samples(arm)
        _check_stored_against_plan(conn, samples, path)
        done = _finished_indices(conn)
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
                           "VALUES (?, 'running', ?, ?)", (_now(), command, backend))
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
                new += _store(conn, row, run_id, t0)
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
                             "WHERE id = ?", (status, _now(), time.perf_counter() - t0, run_id))
            if status == "interrupted":
                stored = len(_finished_indices(conn))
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


# ---------------------------------------------------------------------------- read side
def database_summary(conn: sqlite3.Connection) -> dict[str, Any]:
    """Counts, suppression statistics (:func:`flexarm_planner.physics.cost.suppression`; the
    means and minimum over the samples where it is defined) and recorded run time of an open
    database."""
    cols = conn.execute("SELECT j_pso, j_qc, j_coupled, j_coupled_qc FROM samples").fetchall()
    times = conn.execute("SELECT SUM(wall_time), SUM(cpu_time) FROM samples").fetchone()
    runs = conn.execute("SELECT COALESCE(SUM(wall_time), 0), COUNT(*) FROM runs").fetchone()
    j = np.array(cols, dtype=float).reshape(-1, 4)  # NULL (not measured) -> nan
    paper = suppression(j[:, 0], j[:, 1])
    paper = paper[np.isfinite(paper)]
    coupled = suppression(j[:, 2], j[:, 3])
    coupled = coupled[np.isfinite(coupled)]
    return {"samples": len(cols),
            "mean_suppression": float(np.mean(paper)) if paper.size else math.nan,
            "min_suppression": float(np.min(paper)) if paper.size else math.nan,
            "search_time": float(times[0] or 0.0), "search_cpu_time": float(times[1] or 0.0),
            "run_wall_time": float(runs[0]),
            "runs": int(runs[1]),
            "mean_suppression_coupled": float(np.mean(coupled)) if coupled.size else math.nan,
            "coupled_samples": int(coupled.size)}


#: arrays an exported database (:func:`export_npz`) must hold to be read back
_EXPORT_KEYS = ("index", "starts", "goals", "durations", "x0", "via_points", "j_qc", "j_pso",
                "j_swarm", "wall_time", "cpu_time", "j_coupled_qc", "j_coupled", "evaluations",
                "pso_seed", "worker", "meta")


def load_export(path: str | Path) -> dict[str, Any]:
    """An exported database (``.npz`` written by :func:`export_npz`, e.g. the committed
    ``models/pso_database.npz``) as :func:`load_database` returns it.

    Raises DatabaseError (file missing), DatabaseCorruptError (not a readable export or an
    array missing), DatabaseMismatchError (another format, or samples of other PSO settings
    than the ones recorded)."""
    import zipfile

    path = Path(path)
    if not path.is_file():
        raise DatabaseError(f"database export {path} not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _EXPORT_KEYS if k not in z.files]
            if missing:
                raise DatabaseCorruptError(f"{path} is not a flexarm database export: no "
                                           f"{', '.join(missing)}")
            data = {k: z[k] for k in _EXPORT_KEYS}
        extra = json.loads(str(data.pop("meta")))
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise DatabaseCorruptError(f"{path} is corrupt or not an .npz export ({exc})") from None
    meta = extra.get("meta", {})
    if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise DatabaseMismatchError(f"{path} holds format {meta.get('format')!r} version "
                                    f"{meta.get('format_version')!r}, this flexarm reads "
                                    f"{FORMAT!r} version {FORMAT_VERSION}")
    data["worker"] = data["worker"].astype(str)
    data.update(meta=meta, runs=extra.get("runs", []), summary=extra.get("summary", {}))
    return data


def load_database(path: str | Path) -> dict[str, Any]:
    """All stored samples as arrays (index order) plus ``meta``, ``runs`` and ``summary``.

    ``path`` is the SQLite database, or its export (a name ending in ``.npz``, read by
    :func:`load_export`).
    Keys: index (S,), starts (S, n, 3), goals (S, n, 3), durations (S,), x0 (S, N, n, 3),
    via_points (S, N, n, 3), j_qc, j_pso, j_swarm, wall_time (S,), evaluations (S,),
    pso_seed (S,), worker (S,) str; meta (dict); runs (list of dicts); summary (dict).
    """
    path = Path(path)
    if path.suffix == ".npz":
        return load_export(path)
    conn, meta = open_database(path)
    try:
        n, N = int(meta["n_joints"]), int(meta["n_via"])
        try:
            rows = conn.execute(
                "SELECT idx, start, goal, duration, x0, via_points, j_qc, j_pso, j_swarm, "
                "wall_time, evaluations, pso_seed, worker, pso_hash, cpu_time, j_coupled_qc, "
                "j_coupled FROM samples ORDER BY idx"
            ).fetchall()
            runs = [dict(zip(("id", "started_at", "finished_at", "status", "command", "backend",
                              "stored", "wall_time"), r))
                    for r in conn.execute("SELECT id, started_at, finished_at, status, command, "
                                          "backend, stored, wall_time FROM runs ORDER BY id")]
            summary = database_summary(conn)
        except sqlite3.DatabaseError as exc:
            raise DatabaseCorruptError(f"{path} is corrupt ({exc})") from None
    finally:
        conn.close()
    bad = {r[13] for r in rows} - {meta["pso_hash"]}
    if bad:
        raise DatabaseMismatchError(f"{path} holds samples made with other PSO settings {sorted(bad)}")
    S = len(rows)

    def arr(col: int, shape: tuple[int, ...]) -> np.ndarray:
        return (np.stack([_array(r[col], shape) for r in rows]) if S
                else np.zeros((0,) + shape))

    return {"index": np.array([r[0] for r in rows], dtype=np.int64),
            "starts": arr(1, (n, 3)), "goals": arr(2, (n, 3)),
            "durations": np.array([r[3] for r in rows], dtype=float),
            "x0": arr(4, (N, n, 3)), "via_points": arr(5, (N, n, 3)),
            "j_qc": np.array([r[6] for r in rows], dtype=float),
            "j_pso": np.array([r[7] for r in rows], dtype=float),
            "j_swarm": np.array([np.nan if r[8] is None else r[8] for r in rows], dtype=float),
            "wall_time": np.array([r[9] or 0.0 for r in rows], dtype=float),
            "cpu_time": np.array([r[14] or 0.0 for r in rows], dtype=float),
            "j_coupled_qc": np.array([np.nan if r[15] is None else r[15] for r in rows], float),
            "j_coupled": np.array([np.nan if r[16] is None else r[16] for r in rows], float),
            "evaluations": np.array([r[10] or 0 for r in rows], dtype=np.int64),
            "pso_seed": np.array([r[11] for r in rows], dtype=np.int64),
            "worker": np.array([r[12] or "" for r in rows], dtype=str),
            "meta": meta, "runs": runs, "summary": summary}


def export_npz(db_path: str | Path, out: str | Path) -> int:
    """Write the database as a ``.npz`` (arrays of :func:`load_database`, ``meta`` as JSON).

    Returns the number of samples written.  The file is written atomically."""
    data = load_database(db_path)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in data.items() if isinstance(v, np.ndarray)}
    arrays["meta"] = np.array(json.dumps({"meta": data["meta"], "runs": data["runs"],
                                          "summary": data["summary"]}, sort_keys=True))
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    tmp.replace(out)
    return int(data["index"].size)
