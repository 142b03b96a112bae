"""The task state machine, as the workers drive it (table ``tasks``).

A sweep (:mod:`fraglab.service.data.sweeps`) expands into one task per realisation; the API
asks for the other kinds, the jobs (:mod:`fraglab.service.data.jobs`).  Every kind has the
one life cycle::

    queued --claim--> running --complete--> succeeded
      ^                 |  \\--fail (attempts left)--> queued (after a back-off)
      |                 |   \\-fail (no attempts left)-> failed
      |                 |--lease expired (reaper)----> queued / failed / cancelled
      |                 \\--cancel seen at heartbeat--> cancelled
      \\---release (worker draining on SIGTERM)---------/

* Claiming is one ``UPDATE ... WHERE id = (SELECT ... LIMIT 1) RETURNING`` inside
  ``BEGIN IMMEDIATE``: no two workers ever hold the same task.  The claim skips a
  realisation whose spec hash is already running elsewhere (another sweep asked for the
  same realisation): it waits and then completes from the store.
* Heartbeat, completion, failure and release are *fenced* on ``lease_owner``: a
  worker that lost its lease (it was presumed dead and the task re-claimed)
  cannot overwrite the new owner's state.
* Writing a result and marking its task succeeded happen in one transaction
  (:func:`fraglab.service.data.results.insert_result`).
* Every time (leases, back-offs, finish times) comes from the database's clock
  (:class:`fraglab.service.db.Database`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Iterable

from fraglab.engine.result import RealisationResult
from fraglab.engine.version import engine_source_digest

from .. import db
from ..db import CANCELLED, FAILED, QUEUED, RUNNING, SUCCEEDED, TASK_KINDS, TaskKind, TaskState, WorkerState
from . import results as store
from . import workers
from .sweeps import finish_sweeps
from .views import TaskBrief

#: The fence of every transition of a running task: it applies only while the worker
#: (``:owner``) still holds the lease of task ``:task_id`` (heartbeat, complete, fail,
#: mark-cancelled, release; :meth:`TaskQueue._end_run`).
FENCE = f"id = :task_id AND lease_owner = :owner AND status = '{RUNNING}'"


@dataclass(frozen=True)
class Task:
    """A claimed task, as a worker sees it: a realisation (its sweep point) or a job (its
    ``args``; ``sweep_id``, ``h``, ``v0``, ``realisation`` and ``seed`` are then None)."""

    id: int
    sweep_id: str | None
    h: float | None
    v0: float | None
    realisation: int | None
    seed: int | None
    spec_hash: str | None
    attempts: int
    max_attempts: int
    owner: str
    kind: TaskKind = TaskKind.REALISATION
    args: dict[str, Any] = field(default_factory=dict)


def _float(v) -> float | None:
    return None if v is None else float(v)


@dataclass(frozen=True)
class Heartbeat:
    ok: bool  # False: the lease is lost, stop and forget the task
    cancel_requested: bool  # True: the sweep was cancelled, stop the run


class TaskQueue:
    """Claims, heartbeats and the ends of runs on one database (:class:`fraglab.service.db.Database`)."""

    def __init__(self, database: db.Database):
        self.db = database

    def claim(self, worker_id: str, lease_s: float, kinds: Iterable[TaskKind] = TASK_KINDS) -> Task | None:
        """Atomically take the highest-priority runnable task of one of ``kinds``, or None."""
        now = self.db.now()
        conn = self.db.conn
        real = TaskKind.REALISATION
        with db.write_txn(conn):
            row = conn.execute(
                f"UPDATE tasks SET status = '{RUNNING}', lease_owner = :w, lease_expires_at = :exp,"
                " heartbeat_at = :now, attempts = attempts + 1, started_at = coalesce(started_at, :now),"
                " cancel_requested = 0, progress_json = NULL"
                f" WHERE id = (SELECT t.id FROM tasks t WHERE t.status = '{QUEUED}' AND t.run_after <= :now"
                f"   AND t.kind IN {db.sql_list(TaskKind(k) for k in kinds)}"
                f"   AND (t.kind <> '{real}' OR NOT EXISTS (SELECT 1 FROM tasks o WHERE o.spec_hash = t.spec_hash"
                f"                   AND o.status = '{RUNNING}' AND o.kind = '{real}'))"
                "   ORDER BY t.priority DESC, t.id LIMIT 1)"
                " RETURNING id, kind, sweep_id, h, v0, realisation, seed, spec_hash, args_json, attempts, max_attempts",
                {"w": worker_id, "exp": now + lease_s, "now": now},
            ).fetchone()
            if row is not None:  # busy from the claim on, not from its first heartbeat
                workers.mark(conn, worker_id, WorkerState.RUNNING, now, task_id=row["id"])
        if row is None:
            return None
        return Task(
            row["id"],
            row["sweep_id"],
            _float(row["h"]),
            _float(row["v0"]),
            row["realisation"],
            row["seed"],
            row["spec_hash"],
            row["attempts"],
            row["max_attempts"],
            worker_id,
            TaskKind(row["kind"]),
            json.loads(row["args_json"]) if row["args_json"] else {},
        )

    def heartbeat(self, task: Task, lease_s: float, progress: dict | None = None) -> Heartbeat:
        """Renew the lease (fenced); the reply carries the cancel flag."""
        return self.heartbeat_many([(task, progress)], lease_s)[0]

    def heartbeat_many(self, runs: list[tuple[Task, dict | None]], lease_s: float) -> list[Heartbeat]:
        """:meth:`heartbeat` for several ``(task, progress)`` of one worker, in one transaction."""
        now = self.db.now()
        conn = self.db.conn
        beats = []
        with db.write_txn(conn):
            for task, progress in runs:
                row = conn.execute(
                    f"UPDATE tasks SET lease_expires_at = :exp, heartbeat_at = :now, progress_json = :progress"
                    f" WHERE {FENCE} RETURNING cancel_requested",
                    {
                        "exp": now + lease_s,
                        "now": now,
                        "progress": json.dumps(progress) if progress is not None else None,
                        "task_id": task.id,
                        "owner": task.owner,
                    },
                ).fetchone()
                beats.append(Heartbeat(False, False) if row is None else Heartbeat(True, bool(row["cancel_requested"])))
            task = runs[-1][0]
            workers.mark(conn, task.owner, WorkerState.RUNNING, now, task_id=task.id)
        return beats

    def _end_run(
        self,
        task: Task,
        set_sql: str,
        params: dict | None = None,
        *,
        worker_state: WorkerState = WorkerState.IDLE,
        count_done: bool = False,
        before=None,
        after=None,
    ) -> bool:
        """The one fenced transition out of ``running``: in one write transaction, run
        ``before(conn, now)``, then ``UPDATE tasks SET <set_sql>`` (plus the lease cleared)
        where this worker still holds the task's lease, then ``after(conn, now, ok)`` (which
        may return more sweep ids touched), then mark the worker ``worker_state`` and close
        finished sweeps.  ``set_sql`` may use ``:now`` and the keys of ``params``.  Returns
        False when the lease was lost (the task is not changed)."""
        now = self.db.now()
        conn = self.db.conn
        with db.write_txn(conn):
            if before is not None:
                before(conn, now)
            cur = conn.execute(
                f"UPDATE tasks SET {set_sql}, lease_owner = NULL, lease_expires_at = NULL WHERE {FENCE}",
                {**(params or {}), "now": now, "task_id": task.id, "owner": task.owner},
            )
            ok = cur.rowcount == 1
            touched = list(after(conn, now, ok) or ()) if after is not None else []
            workers.mark(conn, task.owner, worker_state, now, done=int(ok and count_done))
            finish_sweeps(conn, [task.sweep_id, *touched], now)
        return ok

    def complete(self, task: Task, result: RealisationResult | None, *, from_store: bool = False) -> bool:
        """Store the result and mark the task succeeded, in one transaction.

        Returns False when the lease was lost (the result is still kept in the store:
        it is the same for whoever computes it).  ``result=None`` with
        ``from_store=True`` completes a task whose result is already stored.  A result that
        differs from the one already stored for its spec raises :class:`ResultConflict`
        (nothing is written; :func:`fraglab.service.data.results.insert_result`).
        """
        blob = store.encode_result(result) if result is not None else None

        def keep(conn, now):
            if result is not None and blob is not None:
                # the digest of the code that computed it (a Dask worker's may differ from this process's)
                made_by = result.engine_digest or engine_source_digest()
                store.insert_result(conn, task.spec_hash, result, blob, task_id=task.id, now=now, engine_digest=made_by)
            elif not store.is_reusable(conn, task.spec_hash):
                raise ValueError(f"task {task.id}: no stored result for spec {task.spec_hash[:12]}")

        def share(conn, now, ok):
            # Everyone else waiting for the same realisation is done too.
            return [
                r[0]
                for r in conn.execute(
                    f"UPDATE tasks SET status = '{SUCCEEDED}', from_store = 1, finished_at = ?"
                    f" WHERE spec_hash = ? AND status = '{QUEUED}' AND kind = '{TaskKind.REALISATION}'"
                    " RETURNING sweep_id",
                    (now, task.spec_hash),
                )
            ]

        return self._end_run(
            task,
            f"status = '{SUCCEEDED}', finished_at = :now, from_store = :fs, error = NULL",
            {"fs": int(from_store)},
            count_done=not from_store,
            before=keep,
            after=share,
        )

    def complete_job(self, task: Task) -> bool:
        """Mark a job succeeded (its file is written); False when the lease was lost."""
        return self._end_run(task, f"status = '{SUCCEEDED}', finished_at = :now, error = NULL", count_done=True)

    def fail(self, task: Task, error: str, *, backoff_s: float = 2.0, permanent: bool = False) -> TaskState | None:
        """Record a failed attempt: back to the queue after a back-off, or failed when
        no attempts are left (or ``permanent``).  Returns the new state, None if the lease was lost."""
        final = permanent or task.attempts >= task.max_attempts
        state = FAILED if final else QUEUED
        err = f"attempt {task.attempts}/{task.max_attempts}: {error}"[:4000]
        ok = self._end_run(
            task,
            "status = :state, error = :err, run_after = :now + :delay,"
            " finished_at = CASE WHEN :final THEN :now ELSE NULL END",
            {
                "state": state,
                "err": err,
                "final": int(final),
                "delay": 0.0 if final else db.retry_delay(task.attempts, backoff_s),
            },
        )
        return state if ok else None

    def mark_cancelled(self, task: Task) -> bool:
        """The worker stopped a run because its sweep was cancelled."""
        return self._end_run(task, f"status = '{CANCELLED}', finished_at = :now")

    def release(self, task: Task) -> bool:
        """Give a task back unharmed (a draining worker): queued again, the attempt not counted."""
        return self._end_run(
            task,
            f"status = CASE WHEN cancel_requested = 1 THEN '{CANCELLED}' ELSE '{QUEUED}' END,"
            " attempts = max(attempts - 1, 0), run_after = 0, progress_json = NULL,"
            " finished_at = CASE WHEN cancel_requested = 1 THEN :now ELSE NULL END",
            worker_state=WorkerState.DRAINING,
        )

    def reap(self, backoff_s: float = 2.0) -> dict[str, int]:
        """Expired leases (the worker died or hung): back to the queue, or failed when no
        attempts are left, or cancelled when their sweep was cancelled."""
        now = self.db.now()
        conn = self.db.conn
        if (
            conn.execute(
                f"SELECT 1 FROM tasks WHERE status = '{RUNNING}' AND lease_expires_at < ? LIMIT 1", (now,)
            ).fetchone()
            is None
        ):
            return {}
        counts: dict[str, int] = {}
        with db.write_txn(conn):
            rows = conn.execute(
                "UPDATE tasks SET"
                f" status = CASE WHEN cancel_requested = 1 THEN '{CANCELLED}'"
                f"               WHEN attempts >= max_attempts THEN '{FAILED}' ELSE '{QUEUED}' END,"
                " error = 'attempt ' || attempts || '/' || max_attempts || ': lease expired (worker '"
                "         || coalesce(lease_owner, '?') || ' lost)',"
                " run_after = :now + retry_delay(attempts, :base),"
                " finished_at = CASE WHEN cancel_requested = 1 OR attempts >= max_attempts THEN :now"
                "                    ELSE NULL END,"
                " lease_owner = NULL, lease_expires_at = NULL, progress_json = NULL"
                f" WHERE status = '{RUNNING}' AND lease_expires_at < :now RETURNING sweep_id, status",
                {"now": now, "base": backoff_s},
            ).fetchall()
            for r in rows:
                counts[r["status"]] = counts.get(r["status"], 0) + 1
            finish_sweeps(conn, [r["sweep_id"] for r in rows], now)
        return counts

    def summaries(self, task_ids: list[int]) -> dict[int, TaskBrief]:
        """Where the tasks ``task_ids`` are (their sweep, point, state and last progress), by id."""
        if not task_ids:
            return {}
        return {
            r["id"]: TaskBrief(
                id=r["id"],
                kind=TaskKind(r["kind"]),
                sweep_id=r["sweep_id"],
                h=r["h"],
                v0=r["v0"],
                realisation=r["realisation"],
                status=TaskState(r["status"]),
                progress=json.loads(r["progress_json"]) if r["progress_json"] else None,
            )
            for r in self.db.conn.execute(
                "SELECT id, kind, sweep_id, h, v0, realisation, status, progress_json"
                f" FROM tasks WHERE id IN ({','.join('?' * len(task_ids))})",
                task_ids,
            )
        }
