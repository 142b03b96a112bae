"""The jobs: the tasks that make a file for the API (an export, a summary, a picture), asked
for by the API and run by the workers like realisations (:mod:`.tasks`).

One task per file: a job's ``job_key`` names what it makes, so however many requests ask
for the same file, one task makes it.  Bounded: at most ``max_pending`` jobs of a kind are
queued or running (:class:`JobRefused` beyond), and at most :data:`KEEP_FINISHED` finished
ones of a kind are kept (the oldest are removed when a new one is asked for).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from .. import db
from ..db import FAILED, OPEN_STATES, QUEUED, TaskKind, TaskState

KEEP_FINISHED = 64
#: a failed job that may be retried is asked for again only this long after it failed
RETRY_FAILED_S = 60.0
#: jobs go before realisations: a page or a download waits for them
JOB_PRIORITY = 1 << 40


class JobRefused(RuntimeError):
    """Too many jobs of this kind are queued or running: ask again later."""


@dataclass(frozen=True)
class Job:
    """A job's state as the API answers it."""

    id: int
    kind: TaskKind
    key: str
    state: TaskState
    progress: dict[str, Any]
    error: str

    @property
    def open(self) -> bool:
        """Still to run or running."""
        return self.state in OPEN_STATES


def _job(row) -> Job:
    progress = json.loads(row["progress_json"]) if row["progress_json"] else {}
    return Job(row["id"], TaskKind(row["kind"]), row["job_key"], TaskState(row["status"]), progress, row["error"] or "")


def _stands(row, now: float, retry_failed: bool) -> bool:
    """Whether the job ``row`` is the answer as it is (not to be queued again)."""
    if row["status"] in OPEN_STATES:
        return True
    return row["status"] == FAILED and not (retry_failed and row["finished_at"] <= now - RETRY_FAILED_S)


class JobTable:
    """The jobs of one database (:class:`fraglab.service.db.Database`)."""

    def __init__(self, database: db.Database):
        self.db = database

    def get(self, key: str) -> Job | None:
        row = self.db.conn.execute("SELECT * FROM tasks WHERE job_key = ?", (key,)).fetchone()
        return None if row is None else _job(row)

    def request(
        self,
        kind: TaskKind,
        key: str,
        args: dict[str, Any],
        *,
        max_pending: int,
        retry_failed: bool = True,
        max_attempts: int = 3,
        spec_hash: str | None = None,
    ) -> Job:
        """The job that makes ``key``: the open one, else a new one (or the finished one queued
        again: its file is gone, the caller found) -- a failed one stays failed, unless
        ``retry_failed`` and it failed :data:`RETRY_FAILED_S` ago.  :class:`JobRefused` when
        ``max_pending`` jobs of ``kind`` are open."""
        conn = self.db.conn
        now = self.db.now()
        with db.write_txn(conn):
            row = conn.execute("SELECT * FROM tasks WHERE job_key = ?", (key,)).fetchone()
            if row is not None and _stands(row, now, retry_failed):
                return _job(row)
            n_open = conn.execute(
                f"SELECT count(*) FROM tasks WHERE kind = ? AND status IN {db.sql_list(OPEN_STATES)}", (kind,)
            ).fetchone()[0]
            if n_open >= max_pending:
                raise JobRefused(f"{n_open} {kind} jobs are queued or running already: retry later")
            conn.execute("DELETE FROM tasks WHERE job_key = ?", (key,))
            conn.execute(
                "INSERT INTO tasks (kind, spec_hash, job_key, args_json, status, priority, max_attempts, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (kind, spec_hash, key, json.dumps(args), QUEUED, JOB_PRIORITY, max_attempts, now),
            )
            conn.execute(
                f"DELETE FROM tasks WHERE id IN (SELECT id FROM tasks WHERE kind = ? AND status NOT IN"
                f" {db.sql_list(OPEN_STATES)} ORDER BY coalesce(finished_at, created_at) DESC LIMIT -1 OFFSET ?)",
                (kind, KEEP_FINISHED),
            )
            row = conn.execute("SELECT * FROM tasks WHERE job_key = ?", (key,)).fetchone()
        return _job(row)
