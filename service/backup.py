"""Keeping the store: WAL checkpoints, online backups, snapshots and restore.

* **Checkpoints**: ``fraglab serve`` checkpoints the WAL into the database file when it
  starts and stops (``TRUNCATE``: the WAL is emptied) and every ``checkpoint_interval_s``
  (:class:`Maintenance`), so the results never live only in ``fraglab.sqlite-wal``, where
  one damaged file would take them all.
* **Backups**: ``fraglab backup DIR`` copies the live database through SQLite's online
  backup API (a consistent copy while the service runs), checks the copy
  (``integrity_check``) and writes it as one self-contained file (rollback journal, no WAL).
* **Snapshots**: ``serve`` makes such a copy in ``<data dir>/snapshots/`` every
  ``snapshot_interval_s`` after the database passed its check, keeping the newest
  ``snapshots_keep``.  A database that fails its check is never snapshotted (it would push
  the good copies out) and stops every write (:mod:`fraglab.service.health`).
* **Restore**: ``fraglab restore FILE`` (no server running) checks FILE, moves the damaged
  database, its WAL and the failure marker aside into ``<data dir>/damaged-<time>/`` and puts
  FILE in its place.  ``fraglab salvage`` (:mod:`fraglab.service.data.salvage`) restores what can
  still be read of the damaged database itself, merged with the newest snapshot and the
  workers' spool: the restore that loses no readable finished result.
"""

from __future__ import annotations

import logging
import os
import shutil
import sqlite3
import threading
import time
from pathlib import Path

from . import db
from .health import StoreHealth, failed_marker, integrity_problem
from .instance import server_is_running

log = logging.getLogger(__name__)

SNAPSHOT_DIR = "snapshots"
CHECKPOINT_BUSY_S = 2.0  # a scheduled checkpoint waits at most this long for readers and writers


class BackupError(RuntimeError):
    """A backup or restore cannot be made (one line for the CLI)."""


def checkpoint(path, mode: str = "TRUNCATE", busy_s: float = CHECKPOINT_BUSY_S) -> tuple[int, int, int]:
    """``PRAGMA wal_checkpoint(mode)`` on a connection of its own: ``(busy, wal frames,
    frames checkpointed)``; busy = 1 when readers or writers kept it from finishing."""
    conn = db.connect(path, busy_s)
    try:
        return tuple(conn.execute(f"PRAGMA wal_checkpoint({mode})").fetchone())  # type: ignore[return-value]
    finally:
        conn.close()


def backup_file(data_dir, dest: Path) -> Path:
    """An online, checked copy of the data directory's database at ``dest``."""
    src_path = db.db_path(data_dir)
    if not src_path.is_file():
        raise BackupError(f"no database to back up: {src_path} does not exist")
    dest = Path(dest)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.part")
    try:
        src = db.connect(src_path)
    except (sqlite3.Error, db.DatabaseError) as e:
        raise BackupError(f"cannot open {src_path}: {e}") from None
    try:
        dst = sqlite3.connect(str(tmp))
        try:
            src.backup(dst)
            dst.execute("PRAGMA journal_mode = DELETE")  # one self-contained file
            problem = integrity_problem(dst)
        finally:
            dst.close()
    except sqlite3.Error as e:
        tmp.unlink(missing_ok=True)
        raise BackupError(f"cannot back up {src_path} to {dest}: {e}") from None
    finally:
        src.close()
    if problem:
        tmp.unlink(missing_ok=True)
        raise BackupError(
            f"the database {src_path} fails its integrity check ({problem}): not backed up "
            "(restore an earlier backup instead)"
        )
    os.replace(tmp, dest)
    return dest


def stamp(t: float | None = None) -> str:
    t = time.time() if t is None else t
    return time.strftime("%Y%m%d-%H%M%S", time.gmtime(t)) + f"-{int(t * 1000) % 1000:03d}"


def backup_to_dir(data_dir, out_dir) -> Path:
    """``fraglab backup DIR``: ``DIR/fraglab-<UTC time>.sqlite``."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise BackupError(f"cannot create the backup directory {out}: {e.strerror or e}") from None
    return backup_file(data_dir, out / f"fraglab-{stamp()}.sqlite")


def snapshots(data_dir) -> list[Path]:
    """The data directory's snapshots, oldest first."""
    return sorted((Path(data_dir) / SNAPSHOT_DIR).glob("fraglab-*.sqlite"))


def snapshot(data_dir, keep: int) -> Path:
    """A new snapshot in ``<data dir>/snapshots/``; only the newest ``keep`` are kept."""
    out = Path(data_dir) / SNAPSHOT_DIR
    out.mkdir(parents=True, exist_ok=True)
    path = backup_file(data_dir, out / f"fraglab-{stamp()}.sqlite")
    for old in snapshots(data_dir)[:-keep] if keep > 0 else []:
        old.unlink(missing_ok=True)
    return path


def restore(data_dir, backup: Path) -> Path:
    """Put ``backup`` in place of the data directory's database; the files it replaces go to
    ``<data dir>/damaged-<time>/`` (returned).  Refused while a server runs on the directory."""
    backup = Path(backup)
    if server_is_running(data_dir):
        raise BackupError(f"a fraglab serve is running on {data_dir}: stop it (and its workers) before restoring")
    if not backup.is_file():
        raise BackupError(f"no backup file {backup}")
    try:
        conn = sqlite3.connect(f"file:{backup}?mode=ro", uri=True)
        try:
            problem = integrity_problem(conn)
        finally:
            conn.close()
    except sqlite3.Error as e:
        problem = str(e)
    if problem:
        raise BackupError(f"{backup} is not a sound fraglab database ({problem}): choose another backup")
    target = db.db_path(data_dir)
    aside = Path(data_dir) / f"damaged-{stamp()}"
    aside.mkdir(parents=True)
    for f in [target.with_name(target.name + suffix) for suffix in ("", "-wal", "-shm")] + [failed_marker(data_dir)]:
        if f.exists():
            os.replace(f, aside / f.name)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.restore")
    shutil.copyfile(backup, tmp)
    os.replace(tmp, target)
    return aside


class Maintenance:
    """``fraglab serve``'s keeper of the store: a checkpoint at start, every
    ``checkpoint_interval_s`` and at stop; a check and a snapshot every ``snapshot_interval_s``
    (0: no snapshots).  :meth:`tick` is one round (the thread calls it; tests too)."""

    def __init__(self, settings, store: StoreHealth):
        self.settings, self.store = settings, store
        self.path = db.db_path(settings.data_dir)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_checkpoint = 0.0
        self._next_snapshot = 0.0

    def start(self) -> "Maintenance":
        self.checkpoint("TRUNCATE")
        problem = self.store.check()
        existing = snapshots(self.settings.data_dir)
        if existing and self.settings.snapshot_interval_s > 0:  # the schedule goes on across restarts
            self._next_snapshot = existing[-1].stat().st_mtime + self.settings.snapshot_interval_s
        if problem is None:
            self.tick(time.time())
        self._thread = threading.Thread(target=self._run, name="fraglab-maintenance", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        self.checkpoint("TRUNCATE")

    def checkpoint(self, mode: str) -> None:
        try:
            busy, frames, done = checkpoint(self.path, mode)
            if busy:
                log.info(
                    "checkpoint (%s) of %s: %d of %d WAL frames (readers or writers kept it short)",
                    mode,
                    self.path,
                    done,
                    frames,
                )
        except (sqlite3.Error, db.DatabaseError) as e:
            log.warning("checkpoint (%s) of %s failed: %s", mode, self.path, e)
            self.store.note_error(e)

    def tick(self, now: float) -> None:
        s = self.settings
        if now >= self._next_checkpoint:
            self.checkpoint("PASSIVE")
            self._next_checkpoint = now + s.checkpoint_interval_s
        if s.snapshot_interval_s > 0 and now >= self._next_snapshot:
            self._next_snapshot = now + s.snapshot_interval_s
            if self.store.check() is None:
                try:
                    path = snapshot(s.data_dir, s.snapshots_keep)
                    log.info("snapshot of the store: %s", path)
                except (BackupError, OSError) as e:
                    log.warning("no snapshot: %s", e)

    def _run(self) -> None:
        while not self._stop.wait(min(5.0, self.settings.checkpoint_interval_s)):
            self.tick(time.time())
