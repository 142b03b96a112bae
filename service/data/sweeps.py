"""The sweep catalogue's writes (table ``sweeps`` and the tasks of each sweep): submitting,
resuming and cancelling sweeps, with their quotas.  Its reads are :mod:`.sweep_reads`.

* A sweep (``SweepSpec``) expands into one task per realisation, created with it in one
  write transaction; its idempotency key is its canonical hash and the model version, so
  resubmitting an identical sweep returns the existing one (and resumes its failed or
  cancelled tasks).
* A sweep's counters (``n_<task state>``) are kept by triggers (:mod:`fraglab.service.db`);
  its state is derived from them (:func:`fraglab.service.data.states.sweep_state`).
* Quotas on queued + running tasks are checked inside the write transaction, so
  concurrent submissions cannot overshoot them together.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
from typing import Iterable

from fraglab.engine.run.sweepgrid import SweepSpec, refuse_repeated
from fraglab.engine.version import MODEL_VERSION

from .. import db
from ..db import CANCELLED, FAILED, QUEUED, RUNNING, SUCCEEDED
from . import results as store
from .sweep_reads import SweepReads
from .views import SweepDetail, SweepView


def sweep_key(sweep: SweepSpec) -> str:
    """Idempotency key of a sweep: its canonical hash and the engine's model version."""
    return hashlib.sha256(f"{sweep.sweep_hash()}:{MODEL_VERSION}".encode()).hexdigest()


class QuotaExceeded(RuntimeError):
    """A submission would put more tasks in the queue than its quota allows."""

    def __init__(self, open_now: int, adding: int, quota: int, message: str = ""):
        self.open_now, self.adding, self.quota = open_now, adding, quota
        super().__init__(
            message
            or f"queue quota exceeded: {open_now} tasks are queued or running and this sweep would "
            f"add {adding}, above the quota of {quota} (max_queued_tasks); wait for sweeps to "
            "finish or cancel some"
        )


class UserQuotaExceeded(QuotaExceeded):
    """A submission would put more of one user's tasks in the queue than the per-user quota allows."""

    def __init__(self, owner: str, open_now: int, adding: int, quota: int):
        self.owner = owner
        super().__init__(
            open_now,
            adding,
            quota,
            f"per-user queue quota exceeded: user {owner!r} has {open_now} tasks queued or running and "
            f"this sweep would add {adding}, above the per-user quota of {quota} (max_queued_per_user); "
            "wait for your sweeps to finish or cancel some",
        )


class NotYourSweep(PermissionError):
    """Resubmitting someone else's cancelled, cancelling or failed sweep would resume it under its owner."""

    def __init__(self, sweep_id: str, owner: str, who: str):
        self.sweep_id, self.owner, self.who = sweep_id, owner, who
        super().__init__(
            f"an identical sweep {sweep_id} exists and belongs to {owner!r}; it was cancelled or has "
            f"failed tasks, and only its owner or an admin token may resume it (this token is "
            f"{who!r}): its results so far are readable at /api/v1/sweeps/{sweep_id}, or submit "
            "with another seed"
        )


def finish_sweeps(conn: sqlite3.Connection, sweep_ids: Iterable[str | None], now: float) -> None:
    """Stamp ``finished_at`` on those sweeps with nothing queued or running any more (inside
    the caller's write transaction; None, a job's, is no sweep)."""
    for sid in set(sweep_ids) - {None}:
        conn.execute(
            "UPDATE sweeps SET finished_at = ? WHERE id = ? AND finished_at IS NULL AND n_queued = 0 AND n_running = 0",
            (now, sid),
        )


class SweepCatalogue:
    """The sweeps of one database (:class:`fraglab.service.db.Database`): the writes; ``reads``
    (:class:`~.sweep_reads.SweepReads`) gives the views they return."""

    def __init__(self, database: db.Database, reads: SweepReads):
        self.db, self.reads = database, reads

    # ---- submitting ----------------------------------------------------------------------
    def submit(
        self,
        sweep: SweepSpec,
        *,
        name: str = "",
        priority: int = 0,
        max_attempts: int = 3,
        max_open_tasks: int | None = None,
        owner: str = "admin",
        max_open_per_owner: int | None = None,
        admin: bool = True,
    ) -> tuple[SweepDetail, bool]:
        """Create the sweep and its tasks; return ``(sweep view, created)``.

        The caller validates ``sweep`` first.  Resubmitting an identical sweep (same
        key) returns the existing one; if it had cancelled or failed tasks, those are
        queued again and a cancel still stopping running tasks is withdrawn (resubmitting
        resumes), which only its owner or an ``admin`` may do (:class:`NotYourSweep`
        otherwise).  Tasks whose result is already in the store
        are created as succeeded (``from_store``) and never run; a stored result that
        fails its checksum is set aside and computed again (:mod:`fraglab.service.data.results`).

        ``max_open_tasks``: quota on queued + running tasks over all sweeps; a submission
        that would queue tasks beyond it raises :class:`QuotaExceeded` and writes
        nothing.  ``max_open_per_owner``: the same quota on the queued + running tasks of
        the sweeps of one owner: the user submitting a new sweep, the sweep's owner for a
        resumed one (:class:`UserQuotaExceeded`).
        """
        # one task per (H, v0, r): UNIQUE in tasks (a SpecError, so a ValueError naming the field)
        refuse_repeated(sweep.thicknesses, "thicknesses")
        refuse_repeated(sweep.velocities, "velocities")
        key = sweep_key(sweep)
        now = self.db.now()
        conn = self.db.conn
        rows = None
        if conn.execute("SELECT id FROM sweeps WHERE sweep_key = ?", (key,)).fetchone() is None:
            rows = [(H, v0, r, spec.seed, spec.spec_hash()) for H, v0, r, spec in sweep.tasks()]
        quotas = (max_open_tasks, max_open_per_owner)
        with db.write_txn(conn):
            row = conn.execute(
                "SELECT id, owner, n_failed + n_cancelled AS resuming,"
                " cancel_requested AND n_queued + n_running > 0 AS stopping FROM sweeps WHERE sweep_key = ?",
                (key,),
            ).fetchone()
            if row is not None:
                # a cancel whose running tasks have not stopped yet is the owner's too: resuming
                # would clear its flags (:meth:`_resume`)
                if (row["resuming"] or row["stopping"]) and row["owner"] != owner and not admin:
                    raise NotYourSweep(row["id"], row["owner"], owner)
                self._check_quotas(row["owner"], row["resuming"], *quotas)  # the resumed tasks are the owner's
                self._resume(row["id"], now)
                sid, created = row["id"], False
            else:
                if rows is None:  # created by another process between the two reads
                    rows = [(H, v0, r, spec.seed, spec.spec_hash()) for H, v0, r, spec in sweep.tasks()]
                sid, created = key[:12], True
                self._create(
                    sid,
                    key,
                    sweep,
                    rows,
                    name=name,
                    priority=priority,
                    max_attempts=max_attempts,
                    owner=owner,
                    quotas=quotas,
                    now=now,
                )
        view = self.reads.get(sid)
        assert isinstance(view, SweepDetail)  # written in the transaction above
        return view, created

    def _create(
        self,
        sid: str,
        key: str,
        sweep: SweepSpec,
        rows: list,
        *,
        name: str,
        priority: int,
        max_attempts: int,
        owner: str,
        quotas: tuple[int | None, int | None],
        now: float,
    ) -> None:
        """Insert a new sweep and its tasks (inside the write transaction of :meth:`submit`)."""
        conn = self.db.conn
        stored = store.reusable_hashes(conn, {r[4] for r in rows})
        damaged = store.damaged_hashes(conn, stored)
        store.set_aside(conn, damaged, "its bytes do not match their SHA-256 (found when a sweep wanted it)", now)
        stored -= damaged
        self._check_quotas(owner, sum(1 for r in rows if r[4] not in stored), *quotas)
        conn.execute(
            "INSERT INTO sweeps (id, sweep_key, name, spec_json, model_version, priority, n_tasks,"
            " created_at, owner) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                sid,
                key,
                name,
                json.dumps(sweep.to_dict(), sort_keys=True),
                MODEL_VERSION,
                int(priority),
                len(rows),
                now,
                owner,
            ),
        )
        conn.executemany(
            "INSERT INTO tasks (sweep_id, h, v0, realisation, seed, spec_hash, status, priority,"
            " max_attempts, from_store, created_at, finished_at)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [
                (
                    sid,
                    H,
                    v0,
                    r,
                    seed,
                    h,
                    SUCCEEDED if h in stored else QUEUED,
                    int(priority),
                    int(max_attempts),
                    int(h in stored),
                    now,
                    now if h in stored else None,
                )
                for H, v0, r, seed, h in rows
            ],
        )
        finish_sweeps(conn, [sid], now)

    def _resume(self, sid: str, now: float) -> None:
        """Queue the failed and cancelled tasks of an existing sweep again; its results that
        fail their checksum are set aside (inside the write transaction of :meth:`submit`)."""
        c = self.db.conn
        c.execute("UPDATE sweeps SET cancel_requested = 0 WHERE id = ?", (sid,))
        c.execute(f"UPDATE tasks SET cancel_requested = 0 WHERE sweep_id = ? AND status = '{RUNNING}'", (sid,))
        cur = c.execute(
            f"UPDATE tasks SET status = '{QUEUED}', attempts = 0, error = NULL, run_after = 0,"
            f" finished_at = NULL WHERE sweep_id = ? AND status IN {db.sql_list((FAILED, CANCELLED))}",
            (sid,),
        )
        if cur.rowcount:
            c.execute("UPDATE sweeps SET finished_at = NULL WHERE id = ?", (sid,))
        done = [
            t[0]
            for t in c.execute(f"SELECT spec_hash FROM tasks WHERE sweep_id = ? AND status = '{SUCCEEDED}'", (sid,))
        ]
        store.set_aside(
            c,
            store.damaged_hashes(c, done),
            "its bytes do not match their SHA-256 (found when the sweep was submitted again)",
            now,
        )

    def _check_quotas(self, owner: str, adding: int, max_open: int | None, max_per_owner: int | None) -> None:
        if adding <= 0:
            return
        if max_open is not None:
            open_now = self.open_tasks()
            if open_now + adding > max_open:
                raise QuotaExceeded(open_now, adding, max_open)
        if max_per_owner is not None:
            open_now = self.open_tasks(owner)
            if open_now + adding > max_per_owner:
                raise UserQuotaExceeded(owner, open_now, adding, max_per_owner)

    def open_tasks(self, owner: str | None = None) -> int:
        """Queued + running tasks over all sweeps, or over those of ``owner`` (from the
        trigger-kept counters)."""
        where, args = ("", ()) if owner is None else (" WHERE owner = ?", (owner,))
        return self.db.conn.execute(
            f"SELECT coalesce(sum(n_queued + n_running), 0) FROM sweeps{where}", args
        ).fetchone()[0]

    def cancel(self, sweep_id: str) -> SweepView | None:
        """Cancel queued tasks now; flag running ones (their workers stop at the next heartbeat)."""
        conn = self.db.conn
        now = self.db.now()
        with db.write_txn(conn):
            if conn.execute("SELECT 1 FROM sweeps WHERE id = ?", (sweep_id,)).fetchone() is None:
                return None
            conn.execute("UPDATE sweeps SET cancel_requested = 1 WHERE id = ?", (sweep_id,))
            conn.execute(
                f"UPDATE tasks SET status = '{CANCELLED}', finished_at = ? WHERE sweep_id = ? AND status = '{QUEUED}'",
                (now, sweep_id),
            )
            conn.execute(
                f"UPDATE tasks SET cancel_requested = 1 WHERE sweep_id = ? AND status = '{RUNNING}'", (sweep_id,)
            )
            finish_sweeps(conn, [sweep_id], now)
        return self.reads.get(sweep_id)
