"""``fraglab salvage``: a fresh store from whatever can still be read of a damaged one.

A database whose WAL was removed or cut, or whose file was truncated, may refuse a whole
query and still hold most of its rows.  Salvage reads every table it needs (sweeps, tokens,
tasks, results) row by row where a whole read fails, from three sources, the first that
holds a row winning:

1. the damaged database with its WAL (copied first: the damaged files are never written);
2. the damaged database file alone (a WAL cut or damaged may make (1) fail where (2) reads);
3. the newest snapshot that passes its check (``<data dir>/snapshots/``),

then adds every spooled result (:mod:`fraglab.service.spool`).  A result is kept only if its
bytes match their SHA-256; a task whose result did not survive, or that was running, is
queued again, so a restore costs recomputation, never a wrong or a silently missing result.
The sweeps' counters are rebuilt by the schema's own triggers as the tasks go in.  The new
file is checked and put in place of the damaged database like a backup (``restore``: the
damaged files go to ``<data dir>/damaged-<time>/`` with the failure marker and the spool).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sqlite3
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .. import db
from ..backup import BackupError, restore, snapshots, stamp
from ..db import QUEUED, RUNNING, SUCCEEDED
from ..health import failed_marker, integrity_problem
from ..instance import server_is_running
from ..spool import SPOOL_DIR, spooled
from .results import decode_result

log = logging.getLogger(__name__)

#: what a store needs, in the order foreign keys want
TABLES = ("sweeps", "tokens", "tasks", "results")
_COUNTERS = ("n_queued", "n_running", "n_succeeded", "n_failed", "n_cancelled", "n_from_store")
#: rowids past the last one read that are still tried when whole reads fail
ROWID_SLACK = 10_000


@dataclass
class SalvageReport:
    """How many rows of each table the fresh store got, from where, and what was lost."""

    rows: dict[str, int] = field(default_factory=dict)
    sources: list[str] = field(default_factory=list)
    bad_results: int = 0  # result rows whose bytes failed their SHA-256
    spooled: int = 0
    requeued: int = 0

    def text(self) -> str:
        got = ", ".join(f"{n} {t}" for t, n in self.rows.items())
        return (
            f"salvaged {got} from {'; '.join(self.sources) or 'nothing readable'}"
            f" ({self.spooled} result(s) from the spool, {self.bad_results} damaged result(s) dropped,"
            f" {self.requeued} task(s) queued again)"
        )


def readable_rows(conn: sqlite3.Connection, table: str) -> Iterator[sqlite3.Row]:
    """Every row of ``table`` that can be read: one whole read, else rowid by rowid (a damaged
    page costs its own rows only)."""
    try:
        rows = conn.execute(f"SELECT rowid AS _rowid, * FROM {table}").fetchall()
    except sqlite3.DatabaseError as e:
        log.warning("salvage: %s cannot be read whole (%s): reading it row by row", table, e)
    else:
        yield from rows
        return
    last, rowid = 0, 1
    while rowid <= last + ROWID_SLACK:
        try:
            row = conn.execute(f"SELECT rowid AS _rowid, * FROM {table} WHERE rowid = ?", (rowid,)).fetchone()
        except sqlite3.DatabaseError:
            row = None
        if row is not None:
            last = rowid
            yield row
        rowid += 1


def _copy(files: list[Path], into: Path) -> Path | None:
    """Copy the database (and, if given, its WAL) into ``into``; the copy's path or None."""
    into.mkdir(parents=True, exist_ok=True)
    if not files[0].is_file():
        return None
    for f in files:
        if f.is_file():
            shutil.copyfile(f, into / f.name)
    return into / files[0].name


def _sources(data_dir: Path, tmp: Path) -> list[tuple[str, Path]]:
    target = db.db_path(data_dir)
    wal = target.with_name(target.name + "-wal")
    out = []
    for name, files in (("the database with its WAL", [target, wal]), ("the database file alone", [target])):
        copy = _copy(files, tmp / name.replace(" ", "-"))
        if copy is not None:
            out.append((name, copy))
    sound = []
    for snap in reversed(snapshots(data_dir)):
        try:
            conn = sqlite3.connect(f"file:{snap}?mode=ro", uri=True)
            try:
                ok = integrity_problem(conn) is None
            finally:
                conn.close()
        except sqlite3.Error:
            ok = False
        if ok:
            sound.append((f"snapshot {snap.name}", snap))
            break
    return out + sound


def _insert(new: sqlite3.Connection, table: str, row: sqlite3.Row, columns: set[str]) -> bool:
    names = [k for k in row.keys() if k in columns]
    values = {k: row[k] for k in names}
    if table == "sweeps":  # the triggers count the tasks as they go in
        values.update({k: 0 for k in _COUNTERS if k in columns})
    if table == "tasks" and values.get("status") == RUNNING:  # its lease died with the store
        values.update(status=QUEUED, lease_owner=None, lease_expires_at=None, run_after=0)
    cols = list(values)
    cur = new.execute(
        f"INSERT OR IGNORE INTO {table} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
        [values[c] for c in cols],
    )
    return cur.rowcount == 1


def _rebuild_missing_tasks(new: sqlite3.Connection) -> int:
    """Make again the tasks of a salvaged sweep whose rows did not survive, from the sweep's own
    spec (only for sweeps of this engine's MODEL_VERSION, whose spec hashes it can make):
    succeeded where the result survived, queued otherwise; returns how many were queued."""
    from fraglab.engine.run.sweepgrid import SweepSpec
    from fraglab.engine.version import MODEL_VERSION

    n = 0
    for s in new.execute(
        "SELECT s.id, s.spec_json, s.priority FROM sweeps s WHERE s.model_version = ?"
        " AND s.n_tasks > (SELECT count(*) FROM tasks t WHERE t.sweep_id = s.id)",
        (MODEL_VERSION,),
    ).fetchall():
        have = {
            (r[0], r[1], r[2]) for r in new.execute("SELECT h, v0, realisation FROM tasks WHERE sweep_id = ?", (s[0],))
        }
        now = time.time()
        for H, v0, r, spec in SweepSpec.from_dict(json.loads(s[1])).tasks():
            if (float(H), float(v0), int(r)) not in have:
                h = spec.spec_hash()
                stored = new.execute(
                    "SELECT 1 FROM results WHERE spec_hash = ? AND model_version = ?", (h, MODEL_VERSION)
                ).fetchone()
                new.execute(
                    "INSERT INTO tasks (sweep_id, h, v0, realisation, seed, spec_hash, status, from_store, priority,"
                    " created_at, finished_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        s[0],
                        H,
                        v0,
                        r,
                        spec.seed,
                        h,
                        SUCCEEDED if stored else QUEUED,
                        int(bool(stored)),
                        s[2],
                        now,
                        now if stored else None,
                    ),
                )
                n += not stored
    return n


def build_salvaged(data_dir, out: Path) -> SalvageReport:
    """Write the fresh store of ``data_dir`` to ``out`` (see the module); the damaged files
    are only read."""
    data_dir = Path(data_dir)
    report = SalvageReport(rows={t: 0 for t in TABLES})
    bad: set[tuple[str, str]] = set()  # damaged result rows (a sound copy in another source wins)
    new = db.connect(out)
    try:
        db.migrate(new)
        columns = {t: {r[1] for r in new.execute(f"PRAGMA table_info({t})")} for t in TABLES}
        with tempfile.TemporaryDirectory(dir=data_dir) as tmp:
            for name, path in _sources(data_dir, Path(tmp)):
                try:
                    src = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
                except sqlite3.Error as e:
                    log.warning("salvage: %s cannot be opened: %s", name, e)
                    continue
                src.row_factory = sqlite3.Row
                got = 0
                with db.write_txn(new):
                    for table in TABLES:
                        for row in readable_rows(src, table):
                            if table == "results" and db.sha256_hex(bytes(row["data"])) != row["sha256"]:
                                bad.add((row["spec_hash"], row["model_version"]))
                                continue
                            if _insert(new, table, row, columns[table]):
                                report.rows[table] += 1
                                got += 1
                src.close()
                if got:
                    report.sources.append(f"{name} ({got} rows)")
        report.bad_results = sum(
            new.execute("SELECT 1 FROM results WHERE spec_hash = ? AND model_version = ?", k).fetchone() is None
            for k in bad
        )
        with db.write_txn(new):
            for model, spec_hash, blob, sha in spooled(data_dir):
                res = decode_result(blob)
                report.spooled += new.execute(
                    "INSERT OR IGNORE INTO results (spec_hash, model_version, encoding, data, sha256, n_fragments,"
                    " wall_time, task_id, created_at, engine_digest) VALUES (?, ?, 'json+zlib', ?, ?, ?, ?, 0, ?, ?)",
                    (spec_hash, model, blob, sha, res.n_fragments, res.wall_time, time.time(), res.engine_digest),
                ).rowcount
            report.rows["results"] += report.spooled
            report.requeued = new.execute(
                f"UPDATE tasks SET status = '{QUEUED}', from_store = 0, lease_owner = NULL, finished_at = NULL"
                f" WHERE status = '{SUCCEEDED}' AND NOT EXISTS (SELECT 1 FROM results r WHERE r.spec_hash ="
                " tasks.spec_hash AND r.model_version = (SELECT model_version FROM sweeps s WHERE s.id = tasks.sweep_id))"
            ).rowcount
            report.requeued += _rebuild_missing_tasks(new)
            new.execute("UPDATE sweeps SET finished_at = NULL WHERE n_queued > 0 OR n_running > 0")
        problem = integrity_problem(new)
        if problem:
            raise BackupError(f"the salvaged store fails its check ({problem}): nothing was replaced")
    finally:
        new.close()
    return report


def salvage(data_dir) -> tuple[SalvageReport, Path]:
    """``fraglab salvage``: build the fresh store and put it in place (no server running);
    returns the report and the folder the damaged files went to."""
    data_dir = Path(data_dir)
    if server_is_running(data_dir):
        raise BackupError(f"a fraglab serve is running on {data_dir}: stop it (and its workers) before salvaging")
    out = data_dir / f"salvaged-{stamp()}.sqlite"
    report = build_salvaged(data_dir, out)
    aside = restore(data_dir, out)
    for extra in (failed_marker(data_dir), data_dir / SPOOL_DIR):
        if extra.exists():
            os.replace(extra, aside / extra.name)
    out.unlink(missing_ok=True)
    log.info("%s; the damaged files are in %s", report.text(), aside)
    return report, aside
