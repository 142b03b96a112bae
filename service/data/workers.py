"""The worker registry (table ``workers``): who is working, on what, and who is gone.

A worker registers when it starts, says it is alive (``last_seen``) while it polls and at
every heartbeat, and takes the state ``running`` from its claim on (the claim and the
worker's row change in one transaction: :mod:`fraglab.service.data.tasks`).  A worker's
state is a :class:`fraglab.service.db.WorkerState`, checked by the schema.
"""

from __future__ import annotations

import os
import socket
import sqlite3

from .. import db
from ..db import WorkerState
from .views import WorkerView

#: worker states of a worker that runs nothing any more: exited cleanly, died, or refused to
#: claim work (its code failed the fingerprint, :mod:`fraglab.service.fingerprint`)
GONE = (WorkerState.STOPPED, WorkerState.LOST, WorkerState.REFUSED)


def mark(
    conn: sqlite3.Connection,
    worker_id: str,
    state: WorkerState,
    now: float,
    *,
    task_id: int | None = None,
    done: int = 0,
) -> None:
    """Set a worker's state and task (``done``: tasks it finished now), inside the caller's
    write transaction (a claim or the end of a run)."""
    conn.execute(
        "UPDATE workers SET state = ?, task_id = ?, last_seen = ?, n_done = n_done + ? WHERE id = ?",
        (state, task_id, now, int(done), worker_id),
    )


class WorkerRegistry:
    """The registry of one database (:class:`fraglab.service.db.Database`)."""

    def __init__(self, database: db.Database):
        self.db = database

    def register(self, worker_id: str, pid: int | None = None) -> None:
        now = self.db.now()
        with db.write_txn(self.db.conn):
            self.db.conn.execute(
                "INSERT OR REPLACE INTO workers (id, pid, host, state, started_at, last_seen)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                (worker_id, pid or os.getpid(), socket.gethostname(), WorkerState.IDLE, now, now),
            )

    def seen(self, worker_id: str, state: WorkerState | None = None) -> None:
        """The worker is alive (and now in ``state``, if given)."""
        now = self.db.now()
        if state is None:
            self.db.conn.execute("UPDATE workers SET last_seen = ? WHERE id = ?", (now, worker_id))
        else:
            self.db.conn.execute(
                "UPDATE workers SET last_seen = ?, state = ? WHERE id = ?", (now, WorkerState(state), worker_id)
            )

    def listing(self, stale_s: float = 30.0) -> list[WorkerView]:
        """The registry.  A worker shows as ``lost`` once its supervisor saw it exit
        (:meth:`exited`), when it ran on this host and its pid is gone, or when it has not
        been heard from for ``stale_s`` (the API passes the lease: a busy worker heartbeats
        every lease / 3, an idle one every few seconds)."""
        now = self.db.now()
        here = socket.gethostname()
        out = []
        for r in self.db.conn.execute(
            "SELECT id, pid, host, state, task_id, started_at, last_seen, n_done FROM workers ORDER BY started_at"
        ):
            d = dict(r)
            state = WorkerState(d.pop("state"))
            if state not in GONE and (
                now - d["last_seen"] > stale_s or (d["host"] == here and not pid_alive(d["pid"]))
            ):
                state = WorkerState.LOST
            out.append(WorkerView(state=state, **d))
        return out

    def exited(self, pid: int, host: str | None = None) -> int:
        """The supervisor saw worker process ``pid`` exit: its row (unless it stopped
        cleanly) is ``lost`` at once.  Returns the rows changed."""
        with db.write_txn(self.db.conn):
            return self.db.conn.execute(
                f"UPDATE workers SET state = '{WorkerState.LOST}', last_seen = ? WHERE pid = ? AND host = ?"
                f" AND state NOT IN {db.sql_list(GONE)}",
                (self.db.now(), int(pid), host or socket.gethostname()),
            ).rowcount

    def prune(self, older_than_s: float = 3600.0) -> None:
        """Forget the workers gone for longer than ``older_than_s``."""
        self.db.conn.execute(
            f"DELETE FROM workers WHERE state IN {db.sql_list(GONE)} AND last_seen < ?", (self.db.now() - older_than_s,)
        )


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host (a zombie counts as gone)."""
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    try:
        with open(f"/proc/{int(pid)}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def worker_identity() -> str:
    """A new worker's id: host, pid and a random tag."""
    return f"{socket.gethostname()}:{os.getpid()}:{os.urandom(3).hex()}"
