"""What the server knows about its store, for ``/health`` and for refusing writes.

* **check**: SQLite's ``PRAGMA quick_check``, run when the server starts, on the snapshot
  schedule (:mod:`fraglab.service.backup`), by ``/health`` when the last check is older than
  :data:`CHECK_EVERY_S`, and at once whenever a request meets a storage error.  Once the database fails it, :meth:`StoreHealth.ensure_writable` refuses every
  write (a 503 ``storage error``) until the store is restored: writing into a damaged file
  would spread the damage.
* **writable**: a probe transaction that must allocate pages (rolled back, so nothing
  reaches the disk: it sees a read-only file, SQLite's own limits and a lock that never
  goes) and the free space of the data directory's file system (at least ``min_free_bytes``).
"""

from __future__ import annotations

import logging
import os
import sqlite3
import threading
import time

from . import db

log = logging.getLogger(__name__)

PROBE_BUSY_S = 1.0  # the write probe waits at most this long for the write lock
CHECK_EVERY_S = 60.0  # /health runs the integrity check again when the last one is older
DAMAGE_MARKERS = ("malformed", "not a database", "corrupt")


class StoreFailed(RuntimeError):
    """The database failed its integrity check: writes are stopped."""


def integrity_problem(conn: sqlite3.Connection) -> str | None:
    """None when ``PRAGMA quick_check`` says ok; otherwise its first lines (or the error)."""
    try:
        rows = [r[0] for r in conn.execute("PRAGMA quick_check(5)").fetchall()]
    except sqlite3.DatabaseError as e:
        return str(e)
    return None if rows == ["ok"] else "; ".join(rows)[:500]


def is_transient(exc: BaseException) -> bool:
    text = str(exc).lower()
    return "locked" in text or "busy" in text


class StoreHealth:
    def __init__(self, data_dir, min_free_bytes: int):
        self.path = db.db_path(data_dir)
        self.data_dir = data_dir
        self.min_free_bytes = min_free_bytes
        self.failed: str | None = None  # the failed check: sticky until a restore and restart
        self._lock = threading.Lock()
        self._checked_at: float | None = None  # time.monotonic() of the last check

    def _connect(self, busy_s: float = db.BUSY_TIMEOUT_S) -> sqlite3.Connection:
        return db.connect(self.path, busy_s)

    def check(self) -> str | None:
        """Run the integrity check now; a failure stops writes.  Returns the problem or None."""
        with self._lock:
            try:
                conn = self._connect()
            except (sqlite3.Error, db.DatabaseError) as e:
                problem: str | None = str(e)
            else:
                try:
                    problem = integrity_problem(conn)
                finally:
                    conn.close()
            self._checked_at = time.monotonic()
            if problem and not self.failed:
                log.error(
                    "the database %s failed its integrity check: %s; writes are stopped until it is "
                    "restored (fraglab restore BACKUP --data %s)",
                    self.path,
                    problem,
                    self.data_dir,
                )
                self.failed = problem
            return problem

    def note_error(self, exc: BaseException) -> None:
        """A request met a storage error: a damaged file is checked at once."""
        if any(m in str(exc).lower() for m in DAMAGE_MARKERS):
            self.check()

    def ensure_writable(self) -> None:
        if self.failed:
            raise StoreFailed(
                f"storage error: the database failed its integrity check ({self.failed}): writes "
                "are stopped until it is restored from a backup (fraglab restore BACKUP --data DIR; "
                f"snapshots in {os.path.join(str(self.data_dir), 'snapshots')})"
            )

    def free_bytes(self) -> int | None:
        try:
            st = os.statvfs(self.data_dir)
        except OSError:
            return None
        return st.f_bavail * st.f_frsize

    def probe(self) -> str | None:
        """Why the store cannot be written now, or None."""
        free = self.free_bytes()
        if free is not None and free < self.min_free_bytes:
            return (
                f"the data directory's file system has {free} bytes free, below min_free_bytes = {self.min_free_bytes}"
            )
        try:
            conn = self._connect(PROBE_BUSY_S)
        except (sqlite3.Error, db.DatabaseError) as e:
            return f"cannot open the database: {e}"
        try:
            conn.execute("BEGIN IMMEDIATE")
            try:
                size = conn.execute("PRAGMA page_size").fetchone()[0]
                conn.execute("CREATE TABLE fraglab_write_probe (pad BLOB)")
                conn.execute("INSERT INTO fraglab_write_probe VALUES (zeroblob(?))", (4 * size,))
            finally:
                if conn.in_transaction:  # a full database may have rolled it back already
                    conn.execute("ROLLBACK")
        except sqlite3.DatabaseError as e:
            if is_transient(e):
                return None  # a long writer holds the lock: it is writing, so the store is
            return f"a write fails: {e}"
        finally:
            conn.close()
        return None

    def report(self) -> dict:
        """``{"writable", "check", "free_bytes", "problems"}`` for /health."""
        problems = []
        if self._checked_at is None or time.monotonic() - self._checked_at > CHECK_EVERY_S:
            self.check()
        if self.failed:
            problems.append(f"the database failed its integrity check: {self.failed}")
        not_writable = self.probe()
        if not_writable:
            problems.append(f"the store cannot be written: {not_writable}")
        return {
            "writable": not_writable is None and not self.failed,
            "check": "failed" if self.failed else "ok",
            "free_bytes": self.free_bytes(),
            "problems": problems,
            "checked_at": time.time(),
        }
