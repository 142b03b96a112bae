"""What the server knows about its store, for ``/health`` and for refusing writes.

* **check**: SQLite's ``PRAGMA quick_check``, run when the server starts, on the snapshot
  schedule (:mod:`fraglab.service.backup`), by ``/health`` when the last check is older than
  :data:`CHECK_EVERY_S`, and at once whenever a request meets a storage error.  Once the database fails it, :meth:`StoreHealth.ensure_writable` refuses every
  write (a 503 ``storage error``) until the store is restored: writing into a damaged file
  would spread the damage.
* **files**: the database file and its WAL keep the identity (device, inode) they had when
  this process first saw them, and the file is not shorter than its header says: a file
  removed, replaced or truncated under a running service is found by every write
  (:meth:`StoreHealth.ensure_writable`, two ``stat`` calls and a 100-byte read), not only
  by the next check.  A failure is left in ``<data dir>/store-failed.json``
  (:data:`FAILED_MARKER`), so that the workers, the API and a restarted server stop writing
  too, until ``fraglab salvage`` or ``fraglab restore`` replaces the database.
* **writable**: a probe transaction that must allocate pages (rolled back, so nothing
  reaches the disk: it sees a read-only file, SQLite's own limits and a lock that never
  goes) and the free space of the data directory's file system (at least ``min_free_bytes``).
"""

from __future__ import annotations

import json
import logging
import os
import sqlite3
import struct
import threading
import time
from pathlib import Path

from . import db

log = logging.getLogger(__name__)

PROBE_BUSY_S = 1.0  # the write probe waits at most this long for the write lock
CHECK_EVERY_S = 60.0  # /health runs the integrity check again when the last one is older
DAMAGE_MARKERS = ("malformed", "not a database", "corrupt")
#: the file, in the data directory, that tells every process the store failed (and why)
FAILED_MARKER = "store-failed.json"


class StoreFailed(RuntimeError):
    """The database failed its integrity check: writes are stopped."""


def integrity_problem(conn: sqlite3.Connection) -> str | None:
    """None when ``PRAGMA quick_check`` says ok; otherwise its first lines (or the error)."""
    try:
        rows = [r[0] for r in conn.execute("PRAGMA quick_check(5)").fetchall()]
    except sqlite3.DatabaseError as e:
        return str(e)
    return None if rows == ["ok"] else "; ".join(rows)[:500]


def file_identity(path) -> tuple[int, int] | None:
    """(device, inode) of ``path``; None when it does not exist."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_dev, st.st_ino


def truncation_problem(fd: int) -> str | None:
    """Why the database file open as ``fd`` is shorter than its header says, or None.  The
    header's page count (offset 28) is valid when its version-valid-for number (offset 92)
    equals the change counter (offset 24) (SQLite's file format, section 1.3).

    ``fd`` must stay open as long as SQLite connections of this process use the file: closing
    any descriptor of a file drops every POSIX lock the process holds on it, SQLite's
    included, and another process may then delete the WAL under them."""
    try:
        head = os.pread(fd, 100, 0)
        size = os.fstat(fd).st_size
    except OSError as e:
        return f"cannot read the database file: {e.strerror or e}"
    if len(head) < 100:
        return None if size == 0 else f"the database file is {size} bytes, shorter than its 100-byte header"
    page = struct.unpack(">H", head[16:18])[0]
    page = 65536 if page == 1 else page
    counter, pages, valid_for = (struct.unpack(">I", head[o : o + 4])[0] for o in (24, 28, 92))
    if counter == valid_for and pages * page > size:
        return f"the database file is {size} bytes, shorter than the {pages} pages of {page} bytes its header counts"
    return None


def failed_marker(data_dir) -> Path:
    return Path(data_dir) / FAILED_MARKER


def recorded_failure(data_dir) -> str | None:
    """The failure another process recorded for this data directory's store, or None."""
    try:
        return str(json.loads(failed_marker(data_dir).read_text()).get("problem") or "unknown")
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        return f"a failure was recorded, but {FAILED_MARKER} cannot be read: {e}"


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
        self._wal = self.path.with_name(self.path.name + "-wal")
        self._ids: dict[Path, tuple[int, int] | None] = {}
        # SQLite deletes the WAL when its last connection closes: one held open here means a
        # WAL removed or replaced while this object lives was removed by someone else
        self._keeper: sqlite3.Connection | None = None
        self._fd: int | None = None  # the database file, read for its header (never reopened)
        self._keep()

    def _keep(self) -> None:
        if self._keeper is None and self.path.exists():
            try:
                self._keeper = self._connect()
                self._keeper.execute("SELECT count(*) FROM sqlite_master").fetchone()  # the WAL exists now
            except (sqlite3.Error, db.DatabaseError):
                return
            self._fd = os.open(self.path, os.O_RDONLY)
            self._ids = {self.path: file_identity(self.path), self._wal: file_identity(self._wal)}

    def close(self) -> None:
        """Close the held connection and descriptor: only once this process's other
        connections to the store are closed (see :func:`truncation_problem`)."""
        if self._keeper is not None:
            self._keeper.close()
            self._keeper = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def files_problem(self) -> str | None:
        """Why the store's files cannot be trusted (a failure recorded by another process, the
        database or its WAL removed or replaced since this object first opened them, the file
        truncated), or None."""
        recorded = recorded_failure(self.data_dir)
        if recorded:
            return recorded
        self._keep()
        for path, seen in self._ids.items():
            now = file_identity(path)
            if seen is None:
                self._ids[path] = now
            elif now != seen:
                what = "database file" if path == self.path else "database's WAL file"
                return f"the {what} {path} was {'removed' if now is None else 'replaced'} while the service used it"
        return truncation_problem(self._fd) if self._fd is not None else None

    def fail(self, problem: str) -> None:
        """Stop writes for good (until a restore and restart) and record why for every process."""
        if self.failed:
            return
        log.error(
            "the store in %s cannot be trusted: %s; writes are stopped until it is salvaged "
            "(fraglab salvage --data %s) or restored (fraglab restore BACKUP --data %s)",
            self.data_dir,
            problem,
            self.data_dir,
            self.data_dir,
        )
        self.failed = problem
        marker = failed_marker(self.data_dir)
        if not marker.exists():
            try:
                tmp = marker.with_name(f".{marker.name}.{os.getpid()}")
                tmp.write_text(json.dumps({"problem": problem, "at": time.time(), "pid": os.getpid()}))
                os.replace(tmp, marker)
            except OSError as e:  # a full disk: this process still refuses writes
                log.warning("cannot record the store's failure in %s: %s", marker, e)

    def _connect(self, busy_s: float = db.BUSY_TIMEOUT_S) -> sqlite3.Connection:
        return db.connect(self.path, busy_s)

    def check(self) -> str | None:
        """Check the files and run the integrity check now; a failure stops writes.  Returns the
        problem or None."""
        with self._lock:
            problem = self.files_problem()
            if problem is None:
                try:
                    conn = self._connect()
                except (sqlite3.Error, db.DatabaseError) as e:
                    problem = str(e)
                else:
                    try:
                        problem = integrity_problem(conn)
                    finally:
                        conn.close()
            self._checked_at = time.monotonic()
            if problem:
                self.fail(problem)
            return problem

    def note_error(self, exc: BaseException) -> None:
        """A request met a storage error: a damaged file is checked at once."""
        if any(m in str(exc).lower() for m in DAMAGE_MARKERS):
            self.check()

    def ensure_writable(self) -> None:
        """Raise :class:`StoreFailed` when the store failed, or when its files fail
        :meth:`files_problem` now."""
        if not self.failed:
            problem = self.files_problem()
            if problem:
                self.fail(problem)
        if self.failed:
            raise StoreFailed(
                f"storage error: the store cannot be trusted ({self.failed}): writes are stopped until "
                "it is salvaged (fraglab salvage --data DIR) or restored from a backup (fraglab restore "
                f"BACKUP --data DIR; snapshots in {os.path.join(str(self.data_dir), 'snapshots')})"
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
            problems.append(f"the store cannot be trusted: {self.failed}")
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
