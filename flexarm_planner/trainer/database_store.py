"""The PSO database's store: the crash-safe SQLite file, reading it back and its ``.npz`` export.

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

Reading: :func:`load_database` (the SQLite file or its export), :func:`load_export`,
:func:`database_summary`; :func:`export_npz` writes the export.  The runner that fills the store
is :mod:`flexarm_planner.trainer.database`'s.  No ROS imports.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import sqlite3
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from flexarm_planner.errors import ConfigurationError
from flexarm_planner.physics.cost import suppression
from flexarm_planner.trainer.sample_plan import Sample, SamplePlan

__all__ = ["FORMAT", "FORMAT_VERSION", "DatabaseError", "DatabaseCorruptError",
           "DatabaseMismatchError", "pso_hash", "utc_now", "open_database", "database_identity",
           "finished_indices", "store_sample", "check_stored_against_plan", "database_summary",
           "load_export", "load_database", "export_npz"]

FORMAT = "flexarm-pso-database"
FORMAT_VERSION = 1


class DatabaseError(ConfigurationError, RuntimeError):
    """A PSO database that cannot be used (missing, corrupt, another format or settings)."""


class DatabaseCorruptError(DatabaseError):
    """The file is truncated, corrupt or not an SQLite database."""


class DatabaseMismatchError(DatabaseError):
    """The database was built with another plan, other PSO settings or another arm."""


def pso_hash(pso: dict[str, Any]) -> str:
    """16 hex chars identifying a set of PSO settings."""
    return hashlib.sha256(json.dumps(pso, sort_keys=True).encode()).hexdigest()[:16]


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


def utc_now() -> str:
    """The UTC time now, ISO format to the second (the store's timestamps)."""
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
            rows.append(("created", json.dumps(utc_now())))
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


def database_identity(arm, plan: SamplePlan, pso: dict[str, Any]) -> dict[str, Any]:
    """The ``meta`` entries of a database of ``plan`` with PSO settings ``pso`` for ``arm``
    (what :func:`open_database` writes into a new one and checks an existing one against)."""
    plan = plan.resolved(arm)
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "plan": plan.to_dict(),
            "pso": pso, "pso_hash": pso_hash(pso), "arm": arm.to_dict(),
            "arm_fingerprint": arm.fingerprint(), "n_joints": arm.n,
            "n_via": int(pso["n_via"]), "samples_planned": plan.size(arm.n)}


def finished_indices(conn: sqlite3.Connection) -> set[int]:
    """The plan indices of the samples stored."""
    return {r[0] for r in conn.execute("SELECT idx FROM samples")}


def store_sample(conn: sqlite3.Connection, row: dict[str, Any], run_id: int,
                 run_t0: float) -> bool:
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
             row["cpu_time"], row["evaluations"], row["worker"], utc_now()))
        new = cur.rowcount == 1
        conn.execute("UPDATE runs SET stored = stored + ?, wall_time = ? WHERE id = ?",
                     (int(new), time.perf_counter() - run_t0, run_id))
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    return new


def check_stored_against_plan(conn: sqlite3.Connection, samples: Sequence[Sample],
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
