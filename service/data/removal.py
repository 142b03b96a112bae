"""Taking things out of the shared store: deleting a sweep, collecting the results no sweep
refers to, and what each user holds.

* A sweep is deleted whole (its row and its tasks) by its owner or an admin once none of its
  tasks is queued or running (:class:`SweepBusy` otherwise: cancel it first).  Archiving is
  the export (its HDF5 file with the provenance of every realisation) followed by the
  deletion (``fraglab archive``).
* A result is removed only when no task of any sweep of its model version refers to it: a
  result that another sweep still uses, or will take from the store when its task comes up,
  is never removed.  A deletion collects the results of its own sweep; :func:`collect_garbage`
  the whole store.
* :func:`usage`: per owner, the sweeps, the open (queued + running) tasks and the stored
  results their sweeps refer to (a result two users share counts for both).
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass

from .. import db
from ..db import QUEUED, RUNNING


class SweepBusy(RuntimeError):
    """The sweep still has queued or running tasks."""


@dataclass(frozen=True)
class Removed:
    """What a deletion or a collection took out of the store."""

    sweeps: int
    tasks: int
    results: int
    bytes: int

    def to_json(self) -> dict:
        return {"sweeps": self.sweeps, "tasks": self.tasks, "results": self.results, "bytes": self.bytes}


_UNREFERENCED = (
    "NOT EXISTS (SELECT 1 FROM tasks t JOIN sweeps s ON s.id = t.sweep_id"
    " WHERE t.spec_hash = results.spec_hash AND s.model_version = results.model_version)"
)


def _collect(conn: sqlite3.Connection, where: str, params: tuple = ()) -> tuple[int, int]:
    """Delete the results that meet ``where`` and that no task refers to: (rows, bytes)."""
    cond = f"{where} AND {_UNREFERENCED}"
    n, size = conn.execute(
        f"SELECT count(*), coalesce(sum(length(data)), 0) FROM results WHERE {cond}", params
    ).fetchone()
    conn.execute(f"DELETE FROM results WHERE {cond}", params)
    return int(n), int(size)


def delete_sweep(database: db.Database, sweep_id: str) -> Removed | None:
    """Delete sweep ``sweep_id``, its tasks and the results only it referred to; None if there
    is no such sweep, :class:`SweepBusy` while a task of it is queued or running."""
    conn = database.conn
    with db.write_txn(conn):
        row = conn.execute(
            f"SELECT model_version, n_{QUEUED} + n_{RUNNING} AS busy FROM sweeps WHERE id = ?", (sweep_id,)
        ).fetchone()
        if row is None:
            return None
        if row["busy"]:
            raise SweepBusy(
                f"sweep {sweep_id} still has {row['busy']} queued or running task(s): cancel it first "
                "(and wait for its running tasks to stop), then delete it"
            )
        conn.execute(
            "CREATE TEMP TABLE IF NOT EXISTS removal_hashes (spec_hash TEXT PRIMARY KEY)"
        )  # the sweep's spec hashes, for the collection after its tasks are gone
        conn.execute("DELETE FROM temp.removal_hashes")
        conn.execute(
            "INSERT OR IGNORE INTO temp.removal_hashes SELECT spec_hash FROM tasks WHERE sweep_id = ?", (sweep_id,)
        )
        tasks = conn.execute("DELETE FROM tasks WHERE sweep_id = ?", (sweep_id,)).rowcount
        conn.execute("DELETE FROM sweeps WHERE id = ?", (sweep_id,))
        n, size = _collect(
            conn,
            "model_version = ? AND spec_hash IN (SELECT spec_hash FROM temp.removal_hashes)",
            (row["model_version"],),
        )
        conn.execute("DELETE FROM temp.removal_hashes")
    return Removed(1, tasks, n, size)


def collect_garbage(database: db.Database) -> Removed:
    """Remove every stored result that no task of any sweep refers to (any model version)."""
    conn = database.conn
    with db.write_txn(conn):
        n, size = _collect(conn, "1")
    return Removed(0, 0, n, size)


def usage(database: db.Database) -> list[dict]:
    """Per owner (sorted): ``owner``, ``sweeps``, ``open_tasks``, ``results`` and ``bytes``
    of the stored results its sweeps refer to."""
    conn = database.conn
    with db.read_txn(conn):
        out = {
            r["owner"]: {"owner": r["owner"], "sweeps": r["n"], "open_tasks": r["open"], "results": 0, "bytes": 0}
            for r in conn.execute(
                f"SELECT owner, count(*) AS n, coalesce(sum(n_{QUEUED} + n_{RUNNING}), 0) AS open"
                " FROM sweeps GROUP BY owner"
            )
        }
        for r in conn.execute(
            "SELECT owner, count(*) AS n, coalesce(sum(size), 0) AS size FROM ("
            " SELECT DISTINCT s.owner AS owner, r.spec_hash, r.model_version, length(r.data) AS size"
            " FROM sweeps s JOIN tasks t ON t.sweep_id = s.id"
            " JOIN results r ON r.spec_hash = t.spec_hash AND r.model_version = s.model_version"
            ") GROUP BY owner"
        ):
            out[r["owner"]].update(results=r["n"], bytes=r["size"])
    return [out[k] for k in sorted(out)]
