"""The durable job queue and the shared result store, on one SQLite file.

A sweep (``SweepSpec``) expands into one task per realisation.  Task life cycle::

    queued --claim--> running --complete--> succeeded
      ^                 |  \\--fail (attempts left)--> queued (after a back-off)
      |                 |   \\-fail (no attempts left)-> failed
      |                 |--lease expired (reaper)----> queued / failed / cancelled
      |                 \\--cancel seen at heartbeat--> cancelled
      \\---release (worker draining on SIGTERM)---------/

* Claiming is one ``UPDATE ... WHERE id = (SELECT ... LIMIT 1) RETURNING`` inside
  ``BEGIN IMMEDIATE``: no two workers ever hold the same task.  The claim skips a
  task whose spec hash is already running elsewhere (another sweep asked for the
  same realisation): it waits and then completes from the store.
* Heartbeat, completion, failure and release are *fenced* on ``lease_owner``: a
  worker that lost its lease (it was presumed dead and the task re-claimed)
  cannot overwrite the new owner's state.
* The store (table ``results``) is keyed by (spec hash, model version).  Writing
  a result and marking its task succeeded happen in one transaction, and the
  insert is ``INSERT OR IGNORE``: a realisation is a pure function of its spec, so
  a duplicate run (at-least-once delivery) stores nothing twice.
"""
from __future__ import annotations

import enum
import hashlib
import json
import os
import socket
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from fraglab.engine.spec import RealisationResult
from fraglab.engine.sweepgrid import SweepSpec
from fraglab.engine.version import MODEL_VERSION, engine_source_digest

from . import db, store
from .db import CANCELLED, FAILED, QUEUED, RUNNING, SUCCEEDED, TaskState
from .store import CorruptResult, ResultConflict, decode_result, encode_result, read_stored

RATE_WINDOW_S = 300.0
#: worker states of a worker that runs nothing any more: exited cleanly, died, or refused to
#: claim work (its code failed the fingerprint, :mod:`fraglab.service.fingerprint`)
GONE = ("stopped", "lost", "refused")

#: The fence of every transition of a running task: it applies only while the worker
#: (``:owner``) still holds the lease of task ``:task_id`` (heartbeat, complete, fail,
#: mark-cancelled, release; :meth:`Queue._end_run`).
FENCE = f"id = :task_id AND lease_owner = :owner AND status = '{RUNNING}'"


class SweepState(enum.StrEnum):
    """The state of a sweep, derived from its task counters (:func:`sweep_state`)."""

    QUEUED = "queued"
    RUNNING = "running"
    CANCELLING = "cancelling"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


SWEEP_STATES = tuple(SweepState)

_OPEN = "(n_queued + n_running)"
_DONE = "(n_succeeded + n_failed + n_cancelled)"
#: :func:`sweep_state` as SQL conditions on a sweeps row, so that listing by state filters
#: before paging (tests check that both agree on every row).
SWEEP_STATE_SQL = {
    SweepState.SUCCEEDED: f"{_OPEN} = 0 AND n_cancelled = 0 AND n_failed = 0",
    SweepState.FAILED: f"{_OPEN} = 0 AND n_cancelled = 0 AND n_failed > 0",
    SweepState.CANCELLED: f"{_OPEN} = 0 AND n_cancelled > 0",
    SweepState.CANCELLING: f"{_OPEN} > 0 AND cancel_requested",
    SweepState.RUNNING: f"{_OPEN} > 0 AND NOT cancel_requested AND (n_running > 0 OR {_DONE} > 0)",
    SweepState.QUEUED: f"{_OPEN} > 0 AND NOT cancel_requested AND n_running = 0 AND {_DONE} = 0",
}


@dataclass(frozen=True)
class Task:
    """A claimed task, as a worker sees it."""

    id: int
    sweep_id: str
    h: float
    v0: float
    realisation: int
    seed: int
    spec_hash: str
    attempts: int
    max_attempts: int
    owner: str


@dataclass(frozen=True)
class Heartbeat:
    ok: bool                  # False: the lease is lost, stop and forget the task
    cancel_requested: bool    # True: the sweep was cancelled, stop the run


def sweep_key(sweep: SweepSpec) -> str:
    """Idempotency key of a sweep: its canonical hash and the engine's model version."""
    return hashlib.sha256(f"{sweep.sweep_hash()}:{MODEL_VERSION}".encode()).hexdigest()


class QuotaExceeded(RuntimeError):
    """A submission would put more tasks in the queue than its quota allows."""

    def __init__(self, open_now: int, adding: int, quota: int):
        self.open_now, self.adding, self.quota = open_now, adding, quota
        super().__init__(f"queue quota exceeded: {open_now} tasks are queued or running and this sweep would "
                         f"add {adding}, above the quota of {quota} (max_queued_tasks); wait for sweeps to "
                         "finish or cancel some")


class UserQuotaExceeded(QuotaExceeded):
    """A submission would put more of one user's tasks in the queue than the per-user quota allows."""

    def __init__(self, owner: str, open_now: int, adding: int, quota: int):
        self.owner, self.open_now, self.adding, self.quota = owner, open_now, adding, quota
        RuntimeError.__init__(
            self, f"per-user queue quota exceeded: user {owner!r} has {open_now} tasks queued or running and "
                  f"this sweep would add {adding}, above the per-user quota of {quota} (max_queued_per_user); "
                  "wait for your sweeps to finish or cancel some")


class NotYourSweep(PermissionError):
    """Resubmitting someone else's cancelled or failed sweep would resume it under its owner."""

    def __init__(self, sweep_id: str, owner: str, who: str):
        self.sweep_id, self.owner, self.who = sweep_id, owner, who
        super().__init__(f"an identical sweep {sweep_id} exists and belongs to {owner!r}; it has cancelled or "
                         f"failed tasks, and only its owner or an admin token may resume it (this token is "
                         f"{who!r}): its results so far are readable at /api/v1/sweeps/{sweep_id}, or submit "
                         "with another seed")


def sweep_state(row) -> SweepState:
    """queued, running, cancelling, succeeded, failed or cancelled, from a sweeps row
    (in SQL: :data:`SWEEP_STATE_SQL`)."""
    open_ = row["n_queued"] + row["n_running"]
    if open_ == 0:
        if row["n_cancelled"]:
            return SweepState.CANCELLED
        return SweepState.FAILED if row["n_failed"] else SweepState.SUCCEEDED
    if row["cancel_requested"]:
        return SweepState.CANCELLING
    if row["n_running"] or row["n_succeeded"] + row["n_failed"] + row["n_cancelled"]:
        return SweepState.RUNNING
    return SweepState.QUEUED


class Queue:
    """Queue, catalogue and store on ``<data_dir>/fraglab.sqlite``; one connection per thread."""

    def __init__(self, data_dir: str | os.PathLike, busy_timeout: float = db.BUSY_TIMEOUT_S):
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.path = db.db_path(self.data_dir)
        self.busy_timeout = busy_timeout
        self._local = threading.local()
        self._sweep_cache: dict[str, SweepSpec] = {}
        db.migrate(self.conn)

    # ---- connections -----------------------------------------------------------------
    @property
    def conn(self) -> sqlite3.Connection:
        c = getattr(self._local, "conn", None)
        if c is None:
            c = self._local.conn = db.connect(self.path, self.busy_timeout)
        return c

    def close(self) -> None:
        c = getattr(self._local, "conn", None)
        if c is not None:
            c.close()
            self._local.conn = None

    # ---- sweeps ----------------------------------------------------------------------
    def submit_sweep(self, sweep: SweepSpec, *, name: str = "", priority: int = 0,
                     max_attempts: int = 3, max_open_tasks: int | None = None, owner: str = "admin",
                     max_open_per_owner: int | None = None, admin: bool = True) -> tuple[dict, bool]:
        """Create the sweep and its tasks; return ``(sweep view, created)``.

        The caller validates ``sweep`` first.  Resubmitting an identical sweep (same
        key) returns the existing one; if it had cancelled or failed tasks, those are
        queued again (resubmitting resumes), which only its owner or an ``admin`` may do
        (:class:`NotYourSweep` otherwise).  Tasks whose result is already in the store
        are created as succeeded (``from_store``) and never run; a stored result that
        fails its checksum is set aside and computed again (:mod:`fraglab.service.store`).

        ``max_open_tasks``: quota on queued + running tasks over all sweeps; a submission
        that would queue tasks beyond it raises :class:`QuotaExceeded` and writes
        nothing (checked inside the write transaction, so concurrent submissions cannot
        overshoot it together).  ``max_open_per_owner``: the same quota on the queued +
        running tasks of the sweeps of one owner: the user submitting a new sweep, the
        sweep's owner for a resumed one (:class:`UserQuotaExceeded`).
        """
        for field, values in (("thicknesses", sweep.thicknesses), ("velocities", sweep.velocities)):
            if len(set(values)) != len(values):       # one task per (H, v0, r): UNIQUE in tasks
                raise ValueError(f"{field}: a value is repeated: each value must be given once")
        key = sweep_key(sweep)
        sid = key[:12]
        now = db.now()
        conn = self.conn
        row = conn.execute("SELECT id FROM sweeps WHERE sweep_key = ?", (key,)).fetchone()
        if row is None:
            rows = [(H, v0, r, spec.seed, spec.spec_hash()) for H, v0, r, spec in sweep.tasks()]
        with db.write_txn(conn):
            row = conn.execute("SELECT id FROM sweeps WHERE sweep_key = ?", (key,)).fetchone()
            if row is not None:
                sid = row["id"]
                r = conn.execute("SELECT n_failed + n_cancelled, owner FROM sweeps WHERE id = ?", (sid,)).fetchone()
                resuming, sweep_owner = r[0], r[1]
                if resuming and sweep_owner != owner and not admin:
                    raise NotYourSweep(sid, sweep_owner, owner)
                if max_open_tasks is not None:
                    self._check_quota(resuming, max_open_tasks)
                if max_open_per_owner is not None:        # the resumed tasks are the owner's
                    self._check_owner_quota(sweep_owner, resuming, max_open_per_owner)
                self._resume(sid, now)
                done = [t[0] for t in conn.execute(f"SELECT spec_hash FROM tasks WHERE sweep_id = ?"
                                                   f" AND status = '{SUCCEEDED}'", (sid,))]
                store.set_aside(conn, store.damaged_hashes(conn, done), "its bytes do not match their SHA-256 "
                                "(found when the sweep was submitted again)", now)
                created = False
            else:
                stored = self._stored_hashes({r[4] for r in rows})
                damaged = store.damaged_hashes(conn, stored)
                store.set_aside(conn, damaged, "its bytes do not match their SHA-256 (found when a sweep "
                                "wanted it)", now)
                stored -= damaged
                if max_open_tasks is not None:
                    self._check_quota(sum(1 for r in rows if r[4] not in stored), max_open_tasks)
                if max_open_per_owner is not None:
                    self._check_owner_quota(owner, sum(1 for r in rows if r[4] not in stored), max_open_per_owner)
                conn.execute(
                    "INSERT INTO sweeps (id, sweep_key, name, spec_json, model_version, priority, n_tasks,"
                    " created_at, owner) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (sid, key, name, json.dumps(sweep.to_dict(), sort_keys=True), MODEL_VERSION,
                     int(priority), len(rows), now, owner))
                conn.executemany(
                    "INSERT INTO tasks (sweep_id, h, v0, realisation, seed, spec_hash, status, priority,"
                    " max_attempts, from_store, created_at, finished_at)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    [(sid, H, v0, r, seed, h, SUCCEEDED if h in stored else QUEUED, int(priority),
                      int(max_attempts), int(h in stored), now, now if h in stored else None)
                     for H, v0, r, seed, h in rows])
                self._finish_sweeps([sid], now)
                created = True
        view = self.get_sweep(sid)
        assert view is not None          # written in the transaction above
        return view, created

    def open_tasks(self) -> int:
        """Queued + running tasks over all sweeps (from the trigger-kept counters)."""
        return self.conn.execute("SELECT coalesce(sum(n_queued + n_running), 0) FROM sweeps").fetchone()[0]

    def _check_quota(self, adding: int, quota: int) -> None:
        if adding <= 0:
            return
        open_now = self.open_tasks()
        if open_now + adding > quota:
            raise QuotaExceeded(open_now, adding, quota)

    def open_tasks_of(self, owner: str) -> int:
        """Queued + running tasks of the sweeps of ``owner``."""
        return self.conn.execute("SELECT coalesce(sum(n_queued + n_running), 0) FROM sweeps WHERE owner = ?",
                                 (owner,)).fetchone()[0]

    def _check_owner_quota(self, owner: str, adding: int, quota: int) -> None:
        if adding <= 0:
            return
        open_now = self.open_tasks_of(owner)
        if open_now + adding > quota:
            raise UserQuotaExceeded(owner, open_now, adding, quota)

    def sweep_owner(self, sweep_id: str) -> str | None:
        """The user who submitted the sweep (None: no such sweep)."""
        row = self.conn.execute("SELECT owner FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
        return None if row is None else row[0]

    def _stored_hashes(self, hashes: set[str]) -> set[str]:
        out: set[str] = set()
        todo = list(hashes)
        for i in range(0, len(todo), 500):
            chunk = todo[i:i + 500]
            q = ",".join("?" * len(chunk))
            out.update(r[0] for r in self.conn.execute(
                f"SELECT spec_hash FROM results WHERE model_version = ? AND spec_hash IN ({q})",
                (MODEL_VERSION, *chunk)))
        return out

    def _resume(self, sid: str, now: float) -> None:
        c = self.conn
        c.execute("UPDATE sweeps SET cancel_requested = 0 WHERE id = ?", (sid,))
        c.execute(f"UPDATE tasks SET cancel_requested = 0 WHERE sweep_id = ? AND status = '{RUNNING}'", (sid,))
        cur = c.execute(f"UPDATE tasks SET status = '{QUEUED}', attempts = 0, error = NULL, run_after = 0,"
                        f" finished_at = NULL WHERE sweep_id = ? AND status IN {db.sql_list((FAILED, CANCELLED))}",
                        (sid,))
        if cur.rowcount:
            c.execute("UPDATE sweeps SET finished_at = NULL WHERE id = ?", (sid,))

    def _finish_sweeps(self, sweep_ids: Iterable[str], now: float) -> None:
        for sid in set(sweep_ids):
            self.conn.execute("UPDATE sweeps SET finished_at = ? WHERE id = ? AND finished_at IS NULL"
                              " AND n_queued = 0 AND n_running = 0", (now, sid))

    def sweep_spec(self, sweep_id: str) -> SweepSpec:
        spec = self._sweep_cache.get(sweep_id)
        if spec is None:
            row = self.conn.execute("SELECT spec_json FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
            if row is None:
                raise KeyError(sweep_id)
            spec = self._sweep_cache[sweep_id] = SweepSpec.from_dict(json.loads(row["spec_json"]))
        return spec

    def get_sweep(self, sweep_id: str, detail: bool = True) -> dict | None:
        conn = self.conn
        with db.read_txn(conn):
            row = conn.execute("SELECT * FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
            if row is None:
                return None
            view = self._sweep_view(row)
            if not detail:
                return view
            now = db.now()
            started = view["started_at"]
            if started is not None and view["state"] in (SweepState.RUNNING, SweepState.CANCELLING, SweepState.QUEUED):
                window = max(1e-9, min(RATE_WINDOW_S, now - started))
                n = conn.execute(f"SELECT count(*) FROM tasks WHERE sweep_id = ? AND status = '{SUCCEEDED}'"
                                 " AND from_store = 0 AND finished_at >= ?", (sweep_id, now - window)).fetchone()[0]
                rate = n / window if window >= 1.0 else None
            else:
                rate = None
            remaining = row["n_queued"] + row["n_running"]
            view["rate_per_s"] = rate
            view["eta_s"] = (remaining / rate) if rate else (0.0 if remaining == 0 else None)
            if view["state"] == SweepState.CANCELLING:     # what remains is being stopped, not run
                view["rate_per_s"] = view["eta_s"] = None
            view["running"] = [
                {"task": r["id"], "H": r["h"], "v0": r["v0"], "realisation": r["realisation"],
                 "worker": r["lease_owner"], "attempts": r["attempts"],
                 "progress": json.loads(r["progress_json"]) if r["progress_json"] else None}
                for r in conn.execute("SELECT id, h, v0, realisation, lease_owner, attempts, progress_json"
                                      f" FROM tasks WHERE sweep_id = ? AND status = '{RUNNING}' ORDER BY id"
                                      " LIMIT 20", (sweep_id,))]
            view["errors"] = [
                {"task": r["id"], "H": r["h"], "v0": r["v0"], "realisation": r["realisation"],
                 "attempts": r["attempts"], "error": r["error"]}
                for r in conn.execute("SELECT id, h, v0, realisation, attempts, error FROM tasks"
                                      f" WHERE sweep_id = ? AND status = '{FAILED}' ORDER BY id LIMIT 10",
                                      (sweep_id,))]
        return view

    @staticmethod
    def _sweep_view(row) -> dict:
        spec = json.loads(row["spec_json"])
        # done: the tasks that ran to an end (cancelled ones are not progress: a cancelled
        # sweep's bar stops where its work stopped)
        done = row["n_succeeded"] + row["n_failed"]
        return {
            "id": row["id"], "name": row["name"], "owner": row["owner"], "state": sweep_state(row).value, "priority": row["priority"],
            "model_version": row["model_version"], "n_tasks": row["n_tasks"],
            "counts": {s.value: row[f"n_{s}"] for s in db.TASK_STATES}, "from_store": row["n_from_store"],
            "done": done, "progress": done / row["n_tasks"] if row["n_tasks"] else 1.0,
            "cancel_requested": bool(row["cancel_requested"]),
            "created_at": row["created_at"], "started_at": row["started_at"],
            "finished_at": row["finished_at"], "spec": spec,
        }

    def list_sweeps(self, limit: int = 100, offset: int = 0, state: str | None = None) -> list[dict]:
        """Newest first; ``state`` filters in SQL, before LIMIT/OFFSET (full pages)."""
        if state and state not in SWEEP_STATE_SQL:
            raise ValueError(f"state {state!r} is not one of {', '.join(SWEEP_STATES)}")
        where = f" WHERE {SWEEP_STATE_SQL[SweepState(state)]}" if state else ""
        rows = self.conn.execute(f"SELECT * FROM sweeps{where} ORDER BY created_at DESC, id LIMIT ? OFFSET ?",
                                 (limit, offset)).fetchall()
        return [self._sweep_view(r) for r in rows]

    def cancel_sweep(self, sweep_id: str) -> dict | None:
        """Cancel queued tasks now; flag running ones (their workers stop at the next heartbeat)."""
        conn = self.conn
        now = db.now()
        with db.write_txn(conn):
            if conn.execute("SELECT 1 FROM sweeps WHERE id = ?", (sweep_id,)).fetchone() is None:
                return None
            conn.execute("UPDATE sweeps SET cancel_requested = 1 WHERE id = ?", (sweep_id,))
            conn.execute(f"UPDATE tasks SET status = '{CANCELLED}', finished_at = ? WHERE sweep_id = ?"
                         f" AND status = '{QUEUED}'", (now, sweep_id))
            conn.execute(f"UPDATE tasks SET cancel_requested = 1 WHERE sweep_id = ? AND status = '{RUNNING}'",
                         (sweep_id,))
            self._finish_sweeps([sweep_id], now)
        return self.get_sweep(sweep_id)

    # ---- the worker side -------------------------------------------------------------
    def claim(self, worker_id: str, lease_s: float) -> Task | None:
        """Atomically take the highest-priority runnable task, or None."""
        now = db.now()
        conn = self.conn
        with db.write_txn(conn):
            row = conn.execute(
                f"UPDATE tasks SET status = '{RUNNING}', lease_owner = :w, lease_expires_at = :exp,"
                " heartbeat_at = :now, attempts = attempts + 1, started_at = coalesce(started_at, :now),"
                " cancel_requested = 0, progress_json = NULL"
                f" WHERE id = (SELECT t.id FROM tasks t WHERE t.status = '{QUEUED}' AND t.run_after <= :now"
                "   AND NOT EXISTS (SELECT 1 FROM tasks o WHERE o.spec_hash = t.spec_hash"
                f"                   AND o.status = '{RUNNING}')"
                "   ORDER BY t.priority DESC, t.id LIMIT 1)"
                " RETURNING id, sweep_id, h, v0, realisation, seed, spec_hash, attempts, max_attempts",
                {"w": worker_id, "exp": now + lease_s, "now": now}).fetchone()
            if row is not None:         # busy from the claim on, not from its first heartbeat
                conn.execute(f"UPDATE workers SET state = '{RUNNING}', task_id = ?, last_seen = ? WHERE id = ?",
                             (row["id"], now, worker_id))
        if row is None:
            return None
        return Task(row["id"], row["sweep_id"], float(row["h"]), float(row["v0"]), row["realisation"], row["seed"],
                    row["spec_hash"], row["attempts"], row["max_attempts"], worker_id)

    def heartbeat(self, task: Task, lease_s: float, progress: dict | None = None) -> Heartbeat:
        """Renew the lease (fenced); the reply carries the cancel flag."""
        return self.heartbeat_many([(task, progress)], lease_s)[0]

    def heartbeat_many(self, runs: list[tuple[Task, dict | None]], lease_s: float) -> list[Heartbeat]:
        """:meth:`heartbeat` for several ``(task, progress)`` of one worker, in one transaction."""
        now = db.now()
        conn = self.conn
        beats = []
        with db.write_txn(conn):
            for task, progress in runs:
                row = conn.execute(
                    f"UPDATE tasks SET lease_expires_at = :exp, heartbeat_at = :now, progress_json = :progress"
                    f" WHERE {FENCE} RETURNING cancel_requested",
                    {"exp": now + lease_s, "now": now,
                     "progress": json.dumps(progress) if progress is not None else None,
                     "task_id": task.id, "owner": task.owner}).fetchone()
                beats.append(Heartbeat(False, False) if row is None else Heartbeat(True, bool(row["cancel_requested"])))
            task = runs[-1][0]
            conn.execute(f"UPDATE workers SET last_seen = ?, state = '{RUNNING}', task_id = ? WHERE id = ?",
                         (now, task.id, task.owner))
        return beats

    def _end_run(self, task: Task, set_sql: str, params: dict | None = None, *, worker_state: str = "idle",
                 count_done: bool = False, before=None, after=None) -> bool:
        """The one fenced transition out of ``running``: in one write transaction, run
        ``before(conn, now)``, then ``UPDATE tasks SET <set_sql>`` (plus the lease cleared)
        where this worker still holds the task's lease, then ``after(conn, now, ok)`` (which
        may return more sweep ids touched), then mark the worker ``worker_state`` and close
        finished sweeps.  ``set_sql`` may use ``:now`` and the keys of ``params``.  Returns
        False when the lease was lost (the task is not changed)."""
        now = db.now()
        conn = self.conn
        with db.write_txn(conn):
            if before is not None:
                before(conn, now)
            cur = conn.execute(f"UPDATE tasks SET {set_sql}, lease_owner = NULL, lease_expires_at = NULL"
                               f" WHERE {FENCE}",
                               {**(params or {}), "now": now, "task_id": task.id, "owner": task.owner})
            ok = cur.rowcount == 1
            touched = list(after(conn, now, ok) or ()) if after is not None else []
            conn.execute("UPDATE workers SET state = ?, task_id = NULL, last_seen = ?, n_done = n_done + ?"
                         " WHERE id = ?", (worker_state, now, int(ok and count_done), task.owner))
            self._finish_sweeps([task.sweep_id, *touched], now)
        return ok

    def complete(self, task: Task, result: RealisationResult | None, *, from_store: bool = False) -> bool:
        """Store the result and mark the task succeeded, in one transaction.

        Returns False when the lease was lost (the result is still kept in the store:
        it is the same for whoever computes it).  ``result=None`` with
        ``from_store=True`` completes a task whose result is already stored.  A result that
        differs from the one already stored for its spec raises :class:`ResultConflict`
        (nothing is written; :func:`fraglab.service.store.insert_result`).
        """
        blob = encode_result(result) if result is not None else None

        def keep(conn, now):
            if result is not None and blob is not None:
                store.insert_result(conn, task.spec_hash, result, blob, task_id=task.id, now=now,
                                    engine_digest=engine_source_digest())
            elif conn.execute("SELECT 1 FROM results WHERE spec_hash = ? AND model_version = ?",
                              (task.spec_hash, MODEL_VERSION)).fetchone() is None:
                raise ValueError(f"task {task.id}: no stored result for spec {task.spec_hash[:12]}")

        def share(conn, now, ok):
            # Everyone else waiting for the same realisation is done too.
            return [r[0] for r in conn.execute(
                f"UPDATE tasks SET status = '{SUCCEEDED}', from_store = 1, finished_at = ?"
                f" WHERE spec_hash = ? AND status = '{QUEUED}' RETURNING sweep_id", (now, task.spec_hash))]

        return self._end_run(task, f"status = '{SUCCEEDED}', finished_at = :now, from_store = :fs, error = NULL",
                             {"fs": int(from_store)}, count_done=not from_store, before=keep, after=share)

    def has_result(self, spec_hash: str) -> bool:
        """Whether a sound result is stored; a damaged one is set aside (and counts as missing)."""
        if self.conn.execute("SELECT 1 FROM results WHERE spec_hash = ? AND model_version = ?",
                             (spec_hash, MODEL_VERSION)).fetchone() is None:
            return False
        if not store.damaged_hashes(self.conn, [spec_hash]):
            return True
        self.set_aside([spec_hash], "its bytes do not match their SHA-256 (found before reuse)")
        return False

    def set_aside(self, spec_hashes: Iterable[str], reason: str) -> set[str]:
        """Set damaged stored results aside and queue their tasks again (:func:`store.set_aside`)."""
        now = db.now()
        with db.write_txn(self.conn):
            touched = store.set_aside(self.conn, spec_hashes, reason, now)
        return touched

    def get_result(self, spec_hash: str) -> RealisationResult | None:
        """The stored result (checksum verified: :class:`CorruptResult` otherwise), or None."""
        row = self.conn.execute("SELECT encoding, data, sha256 FROM results WHERE spec_hash = ? AND model_version = ?",
                                (spec_hash, MODEL_VERSION)).fetchone()
        return read_stored(row, f"spec hash {spec_hash[:16]}") if row else None

    def backoff(self, attempts: int, base: float) -> float:
        """The retry delay after ``attempts`` attempts (:func:`fraglab.service.db.retry_delay`)."""
        return db.retry_delay(attempts, base)

    def fail(self, task: Task, error: str, *, backoff_s: float = 2.0, permanent: bool = False) -> str | None:
        """Record a failed attempt: back to the queue after a back-off, or failed when
        no attempts are left (or ``permanent``).  Returns the new state, None if the lease was lost."""
        final = permanent or task.attempts >= task.max_attempts
        state = FAILED if final else QUEUED
        err = f"attempt {task.attempts}/{task.max_attempts}: {error}"[:4000]
        ok = self._end_run(task, "status = :state, error = :err, run_after = :now + :delay,"
                                 " finished_at = CASE WHEN :final THEN :now ELSE NULL END",
                           {"state": state, "err": err, "final": int(final),
                            "delay": 0.0 if final else db.retry_delay(task.attempts, backoff_s)})
        return state.value if ok else None

    def mark_cancelled(self, task: Task) -> bool:
        """The worker stopped a run because its sweep was cancelled."""
        return self._end_run(task, f"status = '{CANCELLED}', finished_at = :now")

    def release(self, task: Task) -> bool:
        """Give a task back unharmed (a draining worker): queued again, the attempt not counted."""
        return self._end_run(
            task, f"status = CASE WHEN cancel_requested = 1 THEN '{CANCELLED}' ELSE '{QUEUED}' END,"
                  " attempts = max(attempts - 1, 0), run_after = 0, progress_json = NULL,"
                  " finished_at = CASE WHEN cancel_requested = 1 THEN :now ELSE NULL END",
            worker_state="draining")

    def reap(self, backoff_s: float = 2.0) -> dict[str, int]:
        """Expired leases (the worker died or hung): back to the queue, or failed when no
        attempts are left, or cancelled when their sweep was cancelled."""
        now = db.now()
        conn = self.conn
        if conn.execute(f"SELECT 1 FROM tasks WHERE status = '{RUNNING}' AND lease_expires_at < ? LIMIT 1",
                        (now,)).fetchone() is None:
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
                {"now": now, "base": backoff_s}).fetchall()
            for r in rows:
                counts[r["status"]] = counts.get(r["status"], 0) + 1
            self._finish_sweeps([r["sweep_id"] for r in rows], now)
        return counts

    # ---- results of a sweep ------------------------------------------------------------
    def sweep_points(self, sweep_id: str) -> list[tuple[float, float, list[RealisationResult]]] | None:
        """``[(H, v0, [results in realisation order])]`` over the whole grid (points without
        results have an empty list); None for an unknown sweep."""
        try:
            spec = self.sweep_spec(sweep_id)
        except KeyError:
            return None
        row = self.conn.execute("SELECT model_version FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
        points: dict[tuple[float, float], list] = {(float(H), float(v)): [] for H in spec.thicknesses
                                                   for v in spec.velocities}
        for r in self.conn.execute(
                "SELECT t.h, t.v0, t.spec_hash, r.encoding, r.data, r.sha256 FROM tasks t JOIN results r"
                " ON r.spec_hash = t.spec_hash AND r.model_version = ?"
                f" WHERE t.sweep_id = ? AND t.status = '{SUCCEEDED}' ORDER BY t.h, t.v0, t.realisation",
                (row["model_version"], sweep_id)):
            try:
                res = read_stored(r, f"H = {r['h']}, v0 = {r['v0']} (spec hash {r['spec_hash'][:16]})")
            except CorruptResult as e:
                self._set_aside_or_keep(r["spec_hash"], e)
                raise CorruptResult(f"{e}; it has been set aside and its realisation queued again: it will be "
                                    "computed afresh (retry once it is done)") from None
            points.setdefault((float(r["h"]), float(r["v0"])), []).append(res)
        return [(H, v, res) for (H, v), res in points.items()]

    def _set_aside_or_keep(self, spec_hash: str, error: CorruptResult) -> None:
        """Set a damaged result found by a read aside; if the store cannot be written now, the
        read still reports the damage (and the next submission or claim sets it aside)."""
        try:
            self.set_aside([spec_hash], str(error))
        except sqlite3.Error:
            raise error from None

    def task_rows(self, sweep_id: str) -> list[dict]:
        return [dict(r) for r in self.conn.execute("SELECT * FROM tasks WHERE sweep_id = ? ORDER BY id",
                                                   (sweep_id,))]

    # ---- workers -----------------------------------------------------------------------
    def register_worker(self, worker_id: str, pid: int | None = None) -> None:
        now = db.now()
        with db.write_txn(self.conn):
            self.conn.execute("INSERT OR REPLACE INTO workers (id, pid, host, state, started_at, last_seen)"
                              " VALUES (?, ?, ?, 'idle', ?, ?)",
                              (worker_id, pid or os.getpid(), socket.gethostname(), now, now))

    def worker_seen(self, worker_id: str, state: str | None = None) -> None:
        now = db.now()
        if state is None:
            self.conn.execute("UPDATE workers SET last_seen = ? WHERE id = ?", (now, worker_id))
        else:
            self.conn.execute("UPDATE workers SET last_seen = ?, state = ? WHERE id = ?", (now, state, worker_id))

    def list_workers(self, stale_s: float = 30.0) -> list[dict]:
        """The registry.  A worker shows as ``lost`` once its supervisor saw it exit
        (:meth:`worker_exited`), when it ran on this host and its pid is gone, or when it
        has not been heard from for ``stale_s`` (the API passes the lease: a busy worker
        heartbeats every lease / 3, an idle one every few seconds)."""
        now = db.now()
        here = socket.gethostname()
        out = []
        for r in self.conn.execute("SELECT * FROM workers ORDER BY started_at"):
            d = dict(r)
            if d["state"] not in GONE and (now - d["last_seen"] > stale_s
                                                          or (d["host"] == here and not _pid_alive(d["pid"]))):
                d["state"] = "lost"
            out.append(d)
        return out

    def worker_exited(self, pid: int, host: str | None = None) -> int:
        """The supervisor saw worker process ``pid`` exit: its row (unless it stopped
        cleanly) is ``lost`` at once.  Returns the rows changed."""
        with db.write_txn(self.conn):
            return self.conn.execute("UPDATE workers SET state = 'lost', last_seen = ? WHERE pid = ? AND host = ?"
                                     f" AND state NOT IN {db.sql_list(GONE)}",
                                     (db.now(), int(pid), host or socket.gethostname())).rowcount

    def prune_workers(self, older_than_s: float = 3600.0) -> None:
        self.conn.execute(f"DELETE FROM workers WHERE state IN {db.sql_list(GONE)} AND last_seen < ?",
                          (db.now() - older_than_s,))

    def stats(self) -> dict[str, Any]:
        row = self.conn.execute("SELECT count(*), " + ", ".join(f"coalesce(sum(n_{s}), 0)" for s in db.TASK_STATES)
                                + " FROM sweeps").fetchone()
        return {"sweeps": row[0], "tasks": {s.value: row[i + 1] for i, s in enumerate(db.TASK_STATES)}}


def _pid_alive(pid: int) -> bool:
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
    return f"{socket.gethostname()}:{os.getpid()}:{os.urandom(3).hex()}"


__all__ = ["Queue", "GONE", "CorruptResult", "ResultConflict", "NotYourSweep", "read_stored", "QuotaExceeded", "UserQuotaExceeded", "Task", "Heartbeat", "sweep_key", "sweep_state",
           "SweepState", "SWEEP_STATES", "SWEEP_STATE_SQL", "TaskState", "FENCE", "encode_result", "decode_result",
           "worker_identity", "time"]
