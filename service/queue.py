"""The queue: one object over the data layer (:mod:`fraglab.service.data`) of a data directory.

:class:`Queue` composes the sweep catalogue (its writes and its reads), the task state machine,
the result store, the worker registry and the token table over one
:class:`fraglab.service.db.Database`, and
keeps the callers' one vocabulary (``submit_sweep``, ``claim``, ``sweep_points``, ...).
The rules live in the parts; this module only wires them together.
"""

from __future__ import annotations

import os
import sqlite3
import time
from typing import Callable, Iterable

from fraglab.engine.result import RealisationResult
from fraglab.engine.run.sweepgrid import SweepSpec

from . import db, health
from .data import removal
from .data.jobs import Job, JobRefused, JobTable
from .data.removal import Removed, SweepBusy
from .data.results import CorruptResult, ResultConflict, ResultStore, decode_result, encode_result, read_stored
from .data.states import SWEEP_STATE_SQL, SWEEP_STATES, SweepState, sweep_state
from .data.sweep_reads import SweepReads
from .data.sweeps import NotYourSweep, QuotaExceeded, SweepCatalogue, UserQuotaExceeded, sweep_key
from .data.tasks import FENCE, Heartbeat, Task, TaskQueue
from .data.tokens import TokenTable
from .data.views import GridRow, QueueStats, SweepDetail, SweepView, TaskBrief, WorkerView
from .data.workers import GONE, WorkerRegistry, worker_identity
from .db import TASK_KINDS, TaskKind, TaskState, WorkerState


class Queue:
    """Queue, catalogue, store, registry and tokens on ``<data_dir>/fraglab.sqlite``; one
    connection per thread; every timestamp from ``clock`` (a fake one in tests)."""

    def __init__(
        self,
        data_dir: str | os.PathLike,
        busy_timeout: float = db.BUSY_TIMEOUT_S,
        clock: Callable[[], float] = time.time,
    ):
        self.db = db.Database(data_dir, busy_timeout, clock)
        self.data_dir, self.path = self.db.data_dir, self.db.path
        self.sweep_reads = SweepReads(self.db)
        self.sweeps = SweepCatalogue(self.db, self.sweep_reads)
        self.tasks = TaskQueue(self.db)
        self.jobs = JobTable(self.db)
        self.results = ResultStore(self.db)
        self.workers = WorkerRegistry(self.db)
        self.tokens = TokenTable(self.db)

    @property
    def conn(self) -> sqlite3.Connection:
        """This thread's connection (for the health checks and tests; the data layer's SQL is its own)."""
        return self.db.conn

    def close(self) -> None:
        self.db.close()

    def integrity_problem(self) -> str | None:
        """SQLite's quick check of the database file (:func:`fraglab.service.health.integrity_problem`)."""
        return health.integrity_problem(self.db.conn)

    # ---- sweeps (SweepCatalogue: the writes) ------------------------------------------------
    def submit_sweep(self, sweep: SweepSpec, **kw) -> tuple[SweepDetail, bool]:
        """:meth:`SweepCatalogue.submit`."""
        return self.sweeps.submit(sweep, **kw)

    def cancel_sweep(self, sweep_id: str) -> SweepView | None:
        return self.sweeps.cancel(sweep_id)

    def open_tasks(self) -> int:
        return self.sweeps.open_tasks()

    def open_tasks_of(self, owner: str) -> int:
        return self.sweeps.open_tasks(owner)

    # ---- sweeps (SweepReads) ----------------------------------------------------------------
    def get_sweep(self, sweep_id: str, detail: bool = True) -> SweepView | None:
        return self.sweep_reads.get(sweep_id, detail)

    def list_sweeps(self, limit: int = 100, offset: int = 0, state: str | None = None, **kw) -> list[SweepView]:
        """:meth:`SweepReads.listing`."""
        return self.sweep_reads.listing(limit, offset, state, **kw)

    def count_sweeps(self, state: str | None = None, *, search: str = "") -> int:
        return self.sweep_reads.count(state, search=search)

    def sweep_grid(self, sweep_id: str) -> list[GridRow] | None:
        return self.sweep_reads.grid(sweep_id)

    def point_tasks(self, sweep_id: str, H: float, v0: float) -> list[dict]:
        return self.sweep_reads.point_tasks(sweep_id, H, v0)

    def sweep_owner(self, sweep_id: str) -> str | None:
        return self.sweep_reads.owner(sweep_id)

    # ---- taking things out (removal) ---------------------------------------------------------
    def delete_sweep(self, sweep_id: str) -> Removed | None:
        """:func:`removal.delete_sweep`."""
        return removal.delete_sweep(self.db, sweep_id)

    def collect_garbage(self) -> Removed:
        """:func:`removal.collect_garbage`."""
        return removal.collect_garbage(self.db)

    def usage(self) -> list[dict]:
        """:func:`removal.usage`."""
        return removal.usage(self.db)

    def sweep_spec(self, sweep_id: str) -> SweepSpec:
        return self.sweep_reads.spec(sweep_id)

    def sweep_points(self, sweep_id: str) -> list[tuple[float, float, list[RealisationResult]]] | None:
        """:meth:`SweepReads.points`: ``[(H, v0, [results])]`` over the grid, None for no such sweep."""
        return self.sweep_reads.points(sweep_id, self.results)

    def task_rows(self, sweep_id: str) -> list[dict]:
        return self.sweep_reads.task_rows(sweep_id)

    def stats(self) -> QueueStats:
        return self.sweep_reads.stats()

    # ---- the worker side (TaskQueue) --------------------------------------------------------
    def claim(self, worker_id: str, lease_s: float, kinds: Iterable[TaskKind] = TASK_KINDS) -> Task | None:
        return self.tasks.claim(worker_id, lease_s, kinds)

    def heartbeat(self, task: Task, lease_s: float, progress: dict | None = None) -> Heartbeat:
        return self.tasks.heartbeat(task, lease_s, progress)

    def heartbeat_many(self, runs: list[tuple[Task, dict | None]], lease_s: float) -> list[Heartbeat]:
        return self.tasks.heartbeat_many(runs, lease_s)

    def complete(self, task: Task, result: RealisationResult | None, *, from_store: bool = False) -> bool:
        return self.tasks.complete(task, result, from_store=from_store)

    def complete_job(self, task: Task) -> bool:
        return self.tasks.complete_job(task)

    def fail(self, task: Task, error: str, *, backoff_s: float = 2.0, permanent: bool = False) -> TaskState | None:
        return self.tasks.fail(task, error, backoff_s=backoff_s, permanent=permanent)

    def mark_cancelled(self, task: Task) -> bool:
        return self.tasks.mark_cancelled(task)

    def release(self, task: Task) -> bool:
        return self.tasks.release(task)

    def reap(self, backoff_s: float = 2.0) -> dict[str, int]:
        return self.tasks.reap(backoff_s)

    def task_summaries(self, task_ids: list[int]) -> dict[int, TaskBrief]:
        return self.tasks.summaries(task_ids)

    def backoff(self, attempts: int, base: float) -> float:
        """The retry delay after ``attempts`` attempts (:func:`fraglab.service.db.retry_delay`)."""
        return db.retry_delay(attempts, base)

    # ---- the result store (ResultStore) -----------------------------------------------------
    def has_result(self, spec_hash: str) -> bool:
        return self.results.has_result(spec_hash)

    def get_result(self, spec_hash: str) -> RealisationResult | None:
        return self.results.get_result(spec_hash)

    def set_aside(self, spec_hashes: Iterable[str], reason: str) -> set[str]:
        return self.results.set_aside(spec_hashes, reason)

    # ---- workers (WorkerRegistry) -----------------------------------------------------------
    def register_worker(self, worker_id: str, pid: int | None = None) -> None:
        self.workers.register(worker_id, pid)

    def worker_seen(self, worker_id: str, state: WorkerState | None = None) -> None:
        self.workers.seen(worker_id, state)

    def list_workers(self, stale_s: float = 30.0) -> list[WorkerView]:
        return self.workers.listing(stale_s)

    def worker_exited(self, pid: int, host: str | None = None) -> int:
        return self.workers.exited(pid, host)

    def prune_workers(self, older_than_s: float = 3600.0) -> None:
        self.workers.prune(older_than_s)


__all__ = [
    "FENCE",
    "GONE",
    "SWEEP_STATES",
    "SWEEP_STATE_SQL",
    "CorruptResult",
    "Heartbeat",
    "Job",
    "JobRefused",
    "NotYourSweep",
    "Queue",
    "QuotaExceeded",
    "Removed",
    "ResultConflict",
    "SweepBusy",
    "SweepState",
    "Task",
    "TaskKind",
    "TaskState",
    "UserQuotaExceeded",
    "WorkerState",
    "decode_result",
    "encode_result",
    "read_stored",
    "sweep_key",
    "sweep_state",
    "worker_identity",
]
