"""SQLite plumbing: connections, pragmas, schema and migrations.

One database file, ``<data dir>/fraglab.sqlite``, holds the queue (sweeps,
tasks), the shared result store (results), the worker registry (workers) and
the per-user tokens (tokens).  The data layer (:mod:`fraglab.service.data`) is
the only code that reads or writes them; :class:`Database` gives it one
connection per thread and the clock.

Rules (SQLite's own advice for many processes on one host):
  * WAL journal, ``synchronous=NORMAL``, a busy timeout on every connection,
    foreign keys on; all processes on one host (WAL does not work over NFS).
  * ``isolation_level=None`` (autocommit) and explicit ``BEGIN IMMEDIATE`` for
    every write transaction that reads first, so no deferred transaction ever
    has to upgrade to a writer (which fails with SQLITE_BUSY despite the timeout).
  * Schema version in ``PRAGMA user_version``; migrations are applied in order,
    each in its own IMMEDIATE transaction, by whichever process opens first.
"""

from __future__ import annotations

import contextlib
import enum
import hashlib
import os
import sqlite3
import threading
import time
from pathlib import Path
from typing import Callable

DB_NAME = "fraglab.sqlite"
MIN_SQLITE = (3, 35, 0)  # UPDATE ... RETURNING
BUSY_TIMEOUT_S = 30.0


class TaskState(enum.StrEnum):
    """The states of a task of any kind (:class:`TaskKind`): the values stored in
    ``tasks.status``, checked there by the CHECK constraint made from this enum."""

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED = TaskState
TASK_STATES = tuple(TaskState)
#: the states of a task that is still to run or running
OPEN_STATES = (QUEUED, RUNNING)


class TaskKind(enum.StrEnum):
    """What a task does: the values stored in ``tasks.kind`` (schema versions 6 and 7).  A realisation
    belongs to a sweep and counts in its counters; the other kinds (jobs) make a file from the
    store for the API (:mod:`fraglab.service.jobs`), one task per file (``tasks.job_key``)."""

    REALISATION = "realisation"
    EXPORT = "export"  # a sweep's HDF5 file
    SUMMARY = "summary"  # a sweep's analysis table (the bootstrap errors)
    PICTURE = "picture"  # a stored realisation's pictures, by running it again
    FIGURE = "figure"  # a sweep's figure for the web page (schema version 7)


TASK_KINDS = tuple(TaskKind)
#: the kinds each version's CHECK allows (frozen: a new kind needs a new migration)
_V6_KINDS = (TaskKind.REALISATION, TaskKind.EXPORT, TaskKind.SUMMARY, TaskKind.PICTURE)
_V7_KINDS = (*_V6_KINDS, TaskKind.FIGURE)
JOB_KINDS = tuple(k for k in TaskKind if k != TaskKind.REALISATION)


class WorkerState(enum.StrEnum):
    """The states of a worker in the registry: the values stored in ``workers.state``,
    checked there by the CHECK constraint made from this enum (schema version 5)."""

    IDLE = "idle"  # polling for work
    RUNNING = "running"  # holds at least one task's lease
    UNAVAILABLE = "unavailable"  # its executor is gone (a lost Dask scheduler): claims nothing
    DRAINING = "draining"  # stopping (SIGTERM): gives its unfinished tasks back
    STOPPED = "stopped"  # exited cleanly
    LOST = "lost"  # died, or not heard from for too long
    REFUSED = "refused"  # its code failed the fingerprint check: claims nothing


WORKER_STATES = tuple(WorkerState)

#: Retry delay after a failed or lost attempt: base * 2**(attempts - 1), at most this.
RETRY_CAP_S = 60.0


def retry_delay(attempts: int, base: float) -> float:
    """Seconds before a task that failed its ``attempts``-th attempt may run again: the one
    back-off formula, used from Python and, as the SQL function ``retry_delay(attempts,
    base)`` that :func:`connect` registers, from SQL."""
    return min(RETRY_CAP_S, float(base) * 2.0 ** max(0, int(attempts) - 1))


def sha256_hex(data: bytes) -> str:
    """Hex SHA-256 of stored bytes (the checksum of ``results.data``); also the SQL function
    ``sha256_hex(blob)`` that :func:`connect` registers."""
    return hashlib.sha256(bytes(data)).hexdigest()


def sql_list(values) -> str:
    """``('a', 'b')``: constant strings (an enum's values) as an SQL list."""
    return "(" + ", ".join(f"'{v}'" for v in values) + ")"


def _insert_counts() -> str:
    return ",\n            ".join(f"n_{st} = n_{st} + (NEW.status = '{st}')" for st in TASK_STATES) + ","


def _counter_expr(state: str) -> str:
    return f"n_{state} = n_{state} + (NEW.status = '{state}') - (OLD.status = '{state}')"


#: the triggers that keep a sweep's ``n_<state>`` counters (a task without a sweep, a job,
#: counts nowhere); made in version 1, again in versions 6 and 7 (their tasks table is rebuilt)
_COUNT_TRIGGERS = f"""
    CREATE TRIGGER tasks_insert_count AFTER INSERT ON tasks BEGIN
        UPDATE sweeps SET
            {_insert_counts()}
            n_from_store = n_from_store + (NEW.status = 'succeeded' AND NEW.from_store = 1)
        WHERE id = NEW.sweep_id;
    END;

    CREATE TRIGGER tasks_status_count AFTER UPDATE OF status ON tasks
    WHEN OLD.status <> NEW.status BEGIN
        UPDATE sweeps SET
            {", ".join(_counter_expr(s) for s in TASK_STATES)},
            n_from_store = n_from_store + (NEW.status = 'succeeded' AND NEW.from_store = 1)
                                        - (OLD.status = 'succeeded' AND OLD.from_store = 1),
            started_at = CASE WHEN NEW.status = 'running' THEN coalesce(started_at, NEW.started_at)
                              ELSE started_at END
        WHERE id = NEW.sweep_id;
    END;
"""

#: the tasks table's indexes (made in version 1, again in versions 6 and 7)
_TASK_INDEXES = """
    CREATE INDEX tasks_claim ON tasks (status, priority DESC, id);
    CREATE INDEX tasks_sweep ON tasks (sweep_id, status, finished_at);
    CREATE INDEX tasks_hash ON tasks (spec_hash, status);
    CREATE INDEX tasks_lease ON tasks (status, lease_expires_at);
"""


def _tasks_table(name: str, kinds) -> str:
    """The tasks table of version 6 on (made in version 6, made again in version 7 for its
    kind CHECK): ``kinds`` are the kinds its CHECK allows."""
    return f"""
    CREATE TABLE {name} (
        id               INTEGER PRIMARY KEY AUTOINCREMENT,
        kind             TEXT NOT NULL DEFAULT '{TaskKind.REALISATION}'
                         CHECK (kind IN {sql_list(kinds)}),
        sweep_id         TEXT REFERENCES sweeps(id) ON DELETE CASCADE,
        h                REAL,
        v0               REAL,
        realisation      INTEGER,
        seed             INTEGER,
        spec_hash        TEXT,                        -- a realisation's (also a picture's)
        job_key          TEXT UNIQUE,                 -- a job: the file it makes
        args_json        TEXT,                        -- a job: its input
        status           TEXT NOT NULL DEFAULT 'queued'
                         CHECK (status IN {sql_list(TASK_STATES)}),
        priority         INTEGER NOT NULL DEFAULT 0,
        attempts         INTEGER NOT NULL DEFAULT 0,
        max_attempts     INTEGER NOT NULL DEFAULT 3,
        run_after        REAL NOT NULL DEFAULT 0,
        lease_owner      TEXT,
        lease_expires_at REAL,
        heartbeat_at     REAL,
        cancel_requested INTEGER NOT NULL DEFAULT 0,
        from_store       INTEGER NOT NULL DEFAULT 0,
        progress_json    TEXT,
        error            TEXT,
        created_at       REAL NOT NULL,
        started_at       REAL,
        finished_at      REAL,
        UNIQUE (sweep_id, h, v0, realisation),
        CHECK (CASE WHEN kind = '{TaskKind.REALISATION}'
               THEN sweep_id IS NOT NULL AND h IS NOT NULL AND v0 IS NOT NULL AND realisation IS NOT NULL
                    AND seed IS NOT NULL AND spec_hash IS NOT NULL AND job_key IS NULL
               ELSE sweep_id IS NULL AND h IS NULL AND v0 IS NULL AND realisation IS NULL AND seed IS NULL
                    AND job_key IS NOT NULL END)
    );
"""


MIGRATIONS: list[str] = [
    # ---- version 1 -------------------------------------------------------------
    f"""
    CREATE TABLE sweeps (
        id               TEXT PRIMARY KEY,            -- first 12 hex digits of sweep_key
        sweep_key        TEXT NOT NULL UNIQUE,        -- idempotency key: sweep hash + model version
        name             TEXT NOT NULL DEFAULT '',
        spec_json        TEXT NOT NULL,               -- SweepSpec.to_dict()
        model_version    TEXT NOT NULL,
        priority         INTEGER NOT NULL DEFAULT 0,
        n_tasks          INTEGER NOT NULL,
        n_queued         INTEGER NOT NULL DEFAULT 0,  -- counters kept by triggers
        n_running        INTEGER NOT NULL DEFAULT 0,
        n_succeeded      INTEGER NOT NULL DEFAULT 0,
        n_failed         INTEGER NOT NULL DEFAULT 0,
        n_cancelled      INTEGER NOT NULL DEFAULT 0,
        n_from_store     INTEGER NOT NULL DEFAULT 0,  -- succeeded without running (shared store)
        cancel_requested INTEGER NOT NULL DEFAULT 0,
        created_at       REAL NOT NULL,
        started_at       REAL,
        finished_at      REAL
    );

    CREATE TABLE tasks (
        id               INTEGER PRIMARY KEY AUTOINCREMENT,
        sweep_id         TEXT NOT NULL REFERENCES sweeps(id) ON DELETE CASCADE,
        h                REAL NOT NULL,
        v0               REAL NOT NULL,
        realisation      INTEGER NOT NULL,
        seed             INTEGER NOT NULL,
        spec_hash        TEXT NOT NULL,
        status           TEXT NOT NULL DEFAULT 'queued'
                         CHECK (status IN {sql_list(TASK_STATES)}),
        priority         INTEGER NOT NULL DEFAULT 0,
        attempts         INTEGER NOT NULL DEFAULT 0,
        max_attempts     INTEGER NOT NULL DEFAULT 3,
        run_after        REAL NOT NULL DEFAULT 0,
        lease_owner      TEXT,
        lease_expires_at REAL,
        heartbeat_at     REAL,
        cancel_requested INTEGER NOT NULL DEFAULT 0,
        from_store       INTEGER NOT NULL DEFAULT 0,  -- completed from the shared store, not run
        progress_json    TEXT,
        error            TEXT,
        created_at       REAL NOT NULL,
        started_at       REAL,
        finished_at      REAL,
        UNIQUE (sweep_id, h, v0, realisation)
    );
{_TASK_INDEXES}
    -- The shared lab store: one row per realisation result, addressed by the hash
    -- of the canonical spec (which already includes the model version) and the
    -- model version itself.
    CREATE TABLE results (
        spec_hash     TEXT NOT NULL,
        model_version TEXT NOT NULL,
        encoding      TEXT NOT NULL DEFAULT 'json+zlib',
        data          BLOB NOT NULL,
        n_fragments   INTEGER,
        wall_time     REAL,
        task_id       INTEGER,                         -- the task that computed it
        created_at    REAL NOT NULL,
        PRIMARY KEY (spec_hash, model_version)
    );

    CREATE TABLE workers (
        id          TEXT PRIMARY KEY,
        pid         INTEGER NOT NULL,
        host        TEXT NOT NULL,
        state       TEXT NOT NULL,                     -- idle, running, draining, stopped
        task_id     INTEGER,
        started_at  REAL NOT NULL,
        last_seen   REAL NOT NULL,
        n_done      INTEGER NOT NULL DEFAULT 0
    );

{_COUNT_TRIGGERS}    """,
    # ---- version 2: per-user tokens (hashed) and sweep owners -------------------------
    # Sweeps that existed before were all submitted with the data dir's single token, the
    # admin token of the zero-configuration mode: their owner is "admin".
    """
    ALTER TABLE sweeps ADD COLUMN owner TEXT NOT NULL DEFAULT 'admin';
    CREATE INDEX sweeps_owner ON sweeps (owner);

    -- One row per named token: only the SHA-256 of the token is stored, never the token.
    CREATE TABLE tokens (
        name        TEXT PRIMARY KEY,
        token_hash  TEXT NOT NULL UNIQUE,              -- hex SHA-256 of the token
        admin       INTEGER NOT NULL DEFAULT 0,
        created_at  REAL NOT NULL,
        revoked_at  REAL                               -- NULL: valid
    );
    """,
    # ---- version 3: a checksum of every stored result -------------------------------
    # The SHA-256 of the stored bytes (results.data), verified on every read; rows stored
    # before this version get the checksum of the bytes they hold at migration.
    """
    ALTER TABLE results ADD COLUMN sha256 TEXT NOT NULL DEFAULT '';
    UPDATE results SET sha256 = sha256_hex(data);
    """,
    # ---- version 4: results tied to the code that made them; damaged rows set aside ------
    # engine_digest: the engine source digest of the worker that stored the row ('' before).
    # results_damaged: rows whose bytes failed their checksum, kept for inspection while the
    # realisation is computed again (service/data/results.py).
    """
    ALTER TABLE results ADD COLUMN engine_digest TEXT NOT NULL DEFAULT '';
    CREATE TABLE results_damaged (
        id            INTEGER PRIMARY KEY AUTOINCREMENT,
        spec_hash     TEXT NOT NULL,
        model_version TEXT NOT NULL,
        encoding      TEXT NOT NULL,
        data          BLOB NOT NULL,
        sha256        TEXT NOT NULL,
        engine_digest TEXT NOT NULL,
        created_at    REAL NOT NULL,
        set_aside_at  REAL NOT NULL,
        reason        TEXT NOT NULL
    );
    """,
    # ---- version 5: worker states checked by the schema -------------------------------
    # SQLite cannot add a CHECK to a column: the table is rebuilt.  A state this version
    # does not know (none was ever written) would become 'lost'.
    f"""
    CREATE TABLE workers_v5 (
        id          TEXT PRIMARY KEY,
        pid         INTEGER NOT NULL,
        host        TEXT NOT NULL,
        state       TEXT NOT NULL CHECK (state IN {sql_list(WORKER_STATES)}),
        task_id     INTEGER,
        started_at  REAL NOT NULL,
        last_seen   REAL NOT NULL,
        n_done      INTEGER NOT NULL DEFAULT 0
    );
    INSERT INTO workers_v5 (id, pid, host, state, task_id, started_at, last_seen, n_done)
        SELECT id, pid, host, CASE WHEN state IN {sql_list(WORKER_STATES)} THEN state ELSE 'lost' END,
               task_id, started_at, last_seen, n_done FROM workers;
    DROP TABLE workers;
    ALTER TABLE workers_v5 RENAME TO workers;
    """,
    # ---- version 6: one task table for every kind of work -------------------------------
    # kind: a realisation (every task before this version) or a job (an export, a summary, a
    # picture), which has no sweep point: its sweep_id, h, v0, realisation and seed are NULL, its
    # job_key names the file it makes (one task per file), args_json holds its input.  The table
    # is rebuilt (SQLite cannot relax NOT NULL), its rows, ids, indexes and triggers kept.
    f"""
    {_tasks_table("tasks_v6", _V6_KINDS)}
    INSERT INTO tasks_v6 (id, sweep_id, h, v0, realisation, seed, spec_hash, status, priority, attempts,
                          max_attempts, run_after, lease_owner, lease_expires_at, heartbeat_at, cancel_requested,
                          from_store, progress_json, error, created_at, started_at, finished_at)
        SELECT id, sweep_id, h, v0, realisation, seed, spec_hash, status, priority, attempts,
               max_attempts, run_after, lease_owner, lease_expires_at, heartbeat_at, cancel_requested,
               from_store, progress_json, error, created_at, started_at, finished_at FROM tasks;
    DROP TABLE tasks;
    ALTER TABLE tasks_v6 RENAME TO tasks;
    {_TASK_INDEXES}
    CREATE INDEX tasks_kind ON tasks (kind, status);
    {_COUNT_TRIGGERS}
    """,
    # ---- version 7: a figure of a sweep is a job too ---------------------------------------
    # The kind CHECK allows 'figure'; SQLite cannot change a CHECK, so the table is rebuilt, its
    # rows, ids (and the ids' sequence: no id of a deleted job is given again), indexes and
    # triggers kept.
    f"""
    {_tasks_table("tasks_v7", _V7_KINDS)}
    INSERT INTO tasks_v7 (id, kind, sweep_id, h, v0, realisation, seed, spec_hash, job_key, args_json, status,
                          priority, attempts, max_attempts, run_after, lease_owner, lease_expires_at, heartbeat_at,
                          cancel_requested, from_store, progress_json, error, created_at, started_at, finished_at)
        SELECT id, kind, sweep_id, h, v0, realisation, seed, spec_hash, job_key, args_json, status,
               priority, attempts, max_attempts, run_after, lease_owner, lease_expires_at, heartbeat_at,
               cancel_requested, from_store, progress_json, error, created_at, started_at, finished_at FROM tasks;
    DELETE FROM sqlite_sequence WHERE name = 'tasks_v7';
    INSERT INTO sqlite_sequence (name, seq) SELECT 'tasks_v7', seq FROM sqlite_sequence WHERE name = 'tasks';
    DROP TABLE tasks;
    ALTER TABLE tasks_v7 RENAME TO tasks;
    {_TASK_INDEXES}
    CREATE INDEX tasks_kind ON tasks (kind, status);
    {_COUNT_TRIGGERS}
    """,
]

SCHEMA_VERSION = len(MIGRATIONS)


class DatabaseError(RuntimeError):
    """The database cannot be used (too old SQLite, newer schema, unreadable file)."""


def check_sqlite_version() -> None:
    if sqlite3.sqlite_version_info < MIN_SQLITE:
        raise DatabaseError(
            f"SQLite {sqlite3.sqlite_version} is too old: fraglab needs >= "
            f"{'.'.join(map(str, MIN_SQLITE))} (UPDATE ... RETURNING)"
        )


def db_path(data_dir: str | os.PathLike) -> Path:
    return Path(data_dir) / DB_NAME


def connect(path: str | os.PathLike, busy_timeout: float = BUSY_TIMEOUT_S) -> sqlite3.Connection:
    """Open one connection with fraglab's pragmas (autocommit; use :func:`write_txn`)."""
    check_sqlite_version()
    conn = sqlite3.connect(str(path), timeout=busy_timeout, isolation_level=None, check_same_thread=False)
    conn.row_factory = sqlite3.Row
    conn.execute(f"PRAGMA busy_timeout = {int(busy_timeout * 1000)}")
    mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
    if mode.lower() != "wal":
        raise DatabaseError(
            f"cannot switch {path} to WAL mode (got {mode!r}); is the data directory on a network file system?"
        )
    conn.execute("PRAGMA synchronous = NORMAL")
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA temp_store = MEMORY")
    conn.create_function("retry_delay", 2, retry_delay, deterministic=True)
    conn.create_function("sha256_hex", 1, sha256_hex, deterministic=True)
    return conn


@contextlib.contextmanager
def write_txn(conn: sqlite3.Connection):
    """``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on any exception)."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")


@contextlib.contextmanager
def read_txn(conn: sqlite3.Connection):
    """A read transaction: every SELECT inside sees one snapshot."""
    conn.execute("BEGIN")
    try:
        yield conn
    finally:
        conn.execute("COMMIT")


def migrate(conn: sqlite3.Connection) -> int:
    """Bring the schema to :data:`SCHEMA_VERSION`; safe when several processes start at once."""
    while True:
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise DatabaseError(
                f"database schema version {version} is newer than this fraglab ({SCHEMA_VERSION}); upgrade fraglab"
            )
        if version == SCHEMA_VERSION:
            return version
        with write_txn(conn):
            # Re-read inside the write lock: another process may have migrated meanwhile.
            current = conn.execute("PRAGMA user_version").fetchone()[0]
            if current == version:
                for stmt in _split_sql(MIGRATIONS[version]):
                    conn.execute(stmt)
                conn.execute(f"PRAGMA user_version = {version + 1}")


def _split_sql(script: str) -> list[str]:
    """Split a migration into statements (``executescript`` would commit our transaction)."""
    out, buf = [], []
    for line in script.splitlines():
        s = line.split("--", 1)[0].rstrip() if "--" in line else line.rstrip()
        if not s.strip():
            continue
        buf.append(s)
        joined = "\n".join(buf)
        if s.strip().endswith(";") and sqlite3.complete_statement(joined):
            out.append(joined)
            buf = []
    if buf and "\n".join(buf).strip():
        out.append("\n".join(buf))
    return out


class Database:
    """The database of a data directory: one connection per thread (opened on first use,
    the schema migrated on opening) and the clock every timestamp comes from (``clock``:
    ``time.time`` in production, a fake clock that a test advances)."""

    def __init__(
        self, data_dir: str | os.PathLike, busy_timeout: float = BUSY_TIMEOUT_S, clock: Callable[[], float] = time.time
    ):
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.path = db_path(self.data_dir)
        self.busy_timeout = busy_timeout
        self.now = clock
        self._local = threading.local()
        migrate(self.conn)

    @property
    def conn(self) -> sqlite3.Connection:
        c = getattr(self._local, "conn", None)
        if c is None:
            c = self._local.conn = connect(self.path, self.busy_timeout)
        return c

    def close(self) -> None:
        """Close this thread's connection (another use opens a new one)."""
        c = getattr(self._local, "conn", None)
        if c is not None:
            c.close()
            self._local.conn = None
