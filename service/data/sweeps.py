"""The sweep catalogue (table ``sweeps`` and the tasks of each sweep): submitting, resuming,
cancelling, reading a sweep's progress and its results.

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
from typing import Any, Iterable

from fraglab.engine.result import RealisationResult
from fraglab.engine.sweepgrid import SweepSpec, refuse_repeated
from fraglab.engine.version import MODEL_VERSION

from .. import db
from ..db import CANCELLED, FAILED, QUEUED, RUNNING, SUCCEEDED
from . import results as store
from .states import SWEEP_STATE_SQL, SWEEP_STATES, TERMINAL, SweepState, cell_state, sweep_state
from .views import (
    FailedTask,
    GridCell,
    GridRow,
    PacedSweep,
    QueueStats,
    RunningTask,
    SweepDetail,
    SweepView,
    TaskCounts,
)

#: the window over which a sweep's rate of completed tasks is measured (seconds)
RATE_WINDOW_S = 300.0
#: the running and the failed tasks a sweep's detail lists (the first ones, by task id)
MAX_RUNNING_LISTED, MAX_ERRORS_LISTED = 20, 10


def sweep_key(sweep: SweepSpec) -> str:
    """Idempotency key of a sweep: its canonical hash and the engine's model version."""
    return hashlib.sha256(f"{sweep.sweep_hash()}:{MODEL_VERSION}".encode()).hexdigest()


class QuotaExceeded(RuntimeError):
    """A submission would put more tasks in the queue than its quota allows."""

    def __init__(self, open_now: int, adding: int, quota: int):
        self.open_now, self.adding, self.quota = open_now, adding, quota
        super().__init__(
            f"queue quota exceeded: {open_now} tasks are queued or running and this sweep would "
            f"add {adding}, above the quota of {quota} (max_queued_tasks); wait for sweeps to "
            "finish or cancel some"
        )


class UserQuotaExceeded(QuotaExceeded):
    """A submission would put more of one user's tasks in the queue than the per-user quota allows."""

    def __init__(self, owner: str, open_now: int, adding: int, quota: int):
        self.owner, self.open_now, self.adding, self.quota = owner, open_now, adding, quota
        RuntimeError.__init__(
            self,
            f"per-user queue quota exceeded: user {owner!r} has {open_now} tasks queued or running and "
            f"this sweep would add {adding}, above the per-user quota of {quota} (max_queued_per_user); "
            "wait for your sweeps to finish or cancel some",
        )


class NotYourSweep(PermissionError):
    """Resubmitting someone else's cancelled or failed sweep would resume it under its owner."""

    def __init__(self, sweep_id: str, owner: str, who: str):
        self.sweep_id, self.owner, self.who = sweep_id, owner, who
        super().__init__(
            f"an identical sweep {sweep_id} exists and belongs to {owner!r}; it has cancelled or "
            f"failed tasks, and only its owner or an admin token may resume it (this token is "
            f"{who!r}): its results so far are readable at /api/v1/sweeps/{sweep_id}, or submit "
            "with another seed"
        )


def finish_sweeps(conn: sqlite3.Connection, sweep_ids: Iterable[str], now: float) -> None:
    """Stamp ``finished_at`` on those sweeps with nothing queued or running any more (inside
    the caller's write transaction)."""
    for sid in set(sweep_ids):
        conn.execute(
            "UPDATE sweeps SET finished_at = ? WHERE id = ? AND finished_at IS NULL AND n_queued = 0 AND n_running = 0",
            (now, sid),
        )


def _search_where(state: str | None, search: str) -> tuple[str, list[str]]:
    """The WHERE clause of a listing: a sweep state (:data:`SWEEP_STATE_SQL`) and a search
    in names and ids (``LIKE``, its wildcards escaped)."""
    if state and state not in SWEEP_STATE_SQL:
        raise ValueError(f"state {state!r} is not one of {', '.join(SWEEP_STATES)}")
    where, args = [], []
    if state:
        where.append(SWEEP_STATE_SQL[SweepState(state)])
    if search:
        like = "%" + search.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
        where.append("(name LIKE ? ESCAPE '\\' OR id LIKE ? ESCAPE '\\')")
        args += [like, like]
    return (" WHERE " + " AND ".join(where)) if where else "", args


def _fields(row) -> dict[str, Any]:
    """The fields of a :class:`SweepView` from a sweeps row: its counters, state and progress."""
    done = row["n_succeeded"] + row["n_failed"]  # cancelled tasks are not progress
    return {
        "id": row["id"],
        "name": row["name"],
        "owner": row["owner"],
        "state": sweep_state(row),
        "priority": row["priority"],
        "model_version": row["model_version"],
        "n_tasks": row["n_tasks"],
        "counts": TaskCounts(**{s.value: row[f"n_{s}"] for s in db.TASK_STATES}),
        "from_store": row["n_from_store"],
        "done": done,
        "progress": done / row["n_tasks"] if row["n_tasks"] else 1.0,
        "cancel_requested": bool(row["cancel_requested"]),
        "created_at": row["created_at"],
        "started_at": row["started_at"],
        "finished_at": row["finished_at"],
        "spec": json.loads(row["spec_json"]),
    }


def _rate_window(now: float, started_at: float) -> float:
    return max(1e-9, min(RATE_WINDOW_S, now - started_at))


def _pace(row, recent: int, now: float) -> tuple[float | None, float | None]:
    """``(rate_per_s, eta_s)`` of a sweep from the tasks it completed (not from the store)
    in the last :data:`RATE_WINDOW_S`; none while it is cancelling (what remains is being
    stopped, not run) or when it has not run yet."""
    state = sweep_state(row)
    if row["started_at"] is None or state in TERMINAL:
        rate = None
    else:
        window = _rate_window(now, row["started_at"])
        rate = recent / window if window >= 1.0 else None
    remaining = row["n_queued"] + row["n_running"]
    if state == SweepState.CANCELLING:
        return None, None
    return rate, (remaining / rate) if rate else (0.0 if remaining == 0 else None)


class SweepCatalogue:
    """The sweeps of one database (:class:`fraglab.service.db.Database`)."""

    def __init__(self, database: db.Database):
        self.db = database
        self._spec_cache: dict[str, SweepSpec] = {}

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
        queued again (resubmitting resumes), which only its owner or an ``admin`` may do
        (:class:`NotYourSweep` otherwise).  Tasks whose result is already in the store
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
                "SELECT id, owner, n_failed + n_cancelled AS resuming FROM sweeps WHERE sweep_key = ?", (key,)
            ).fetchone()
            if row is not None:
                if row["resuming"] and row["owner"] != owner and not admin:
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
        view = self.get(sid)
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
        stored = store.stored_hashes(conn, {r[4] for r in rows})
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
        return self.get(sweep_id)

    # ---- reading ---------------------------------------------------------------------------
    def owner(self, sweep_id: str) -> str | None:
        """The user who submitted the sweep (None: no such sweep)."""
        row = self.db.conn.execute("SELECT owner FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
        return None if row is None else row[0]

    def spec(self, sweep_id: str) -> SweepSpec:
        """The sweep's spec (KeyError: no such sweep); cached, a sweep never changes its spec."""
        spec = self._spec_cache.get(sweep_id)
        if spec is None:
            row = self.db.conn.execute("SELECT spec_json FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
            if row is None:
                raise KeyError(sweep_id)
            spec = self._spec_cache[sweep_id] = SweepSpec.from_dict(json.loads(row["spec_json"]))
        return spec

    def _recent(self, rows: list, now: float) -> dict[str, int]:
        """Per sweep of ``rows`` that is still going, the tasks it ran to success in its rate
        window (:func:`_pace`), in one query."""
        live = [r["id"] for r in rows if r["started_at"] is not None and sweep_state(r) not in TERMINAL]
        if not live:
            return {}
        return dict(
            self.db.conn.execute(
                "SELECT t.sweep_id, count(*) FROM tasks t JOIN sweeps s ON s.id = t.sweep_id"
                f" WHERE t.sweep_id IN ({','.join('?' * len(live))}) AND t.status = '{SUCCEEDED}' AND t.from_store = 0"
                f" AND t.finished_at >= ? - max(1e-9, min({RATE_WINDOW_S}, ? - s.started_at))"
                " GROUP BY t.sweep_id",
                (*live, now, now),
            ).fetchall()
        )

    def get(self, sweep_id: str, detail: bool = True) -> SweepView | None:
        """The sweep's view (None: no such sweep); ``detail`` gives a :class:`SweepDetail`:
        its pace (rate, ETA), its first running tasks and its first failed ones, read in one
        snapshot."""
        conn = self.db.conn
        with db.read_txn(conn):
            row = conn.execute("SELECT * FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
            if row is None:
                return None
            if not detail:
                return SweepView(**_fields(row))
            now = self.db.now()
            rate, eta = _pace(row, self._recent([row], now).get(sweep_id, 0), now)
            running = [
                RunningTask(
                    task=r["id"],
                    H=r["h"],
                    v0=r["v0"],
                    realisation=r["realisation"],
                    worker=r["lease_owner"],
                    attempts=r["attempts"],
                    progress=json.loads(r["progress_json"]) if r["progress_json"] else None,
                )
                for r in conn.execute(
                    "SELECT id, h, v0, realisation, lease_owner, attempts, progress_json"
                    f" FROM tasks WHERE sweep_id = ? AND status = '{RUNNING}' ORDER BY id"
                    " LIMIT ?",
                    (sweep_id, MAX_RUNNING_LISTED),
                )
            ]
            errors = [
                FailedTask(
                    task=r["id"],
                    H=r["h"],
                    v0=r["v0"],
                    realisation=r["realisation"],
                    attempts=r["attempts"],
                    error=r["error"],
                )
                for r in conn.execute(
                    "SELECT id, h, v0, realisation, attempts, error FROM tasks"
                    f" WHERE sweep_id = ? AND status = '{FAILED}' ORDER BY id LIMIT ?",
                    (sweep_id, MAX_ERRORS_LISTED),
                )
            ]
        return SweepDetail(**_fields(row), rate_per_s=rate, eta_s=eta, running=running, errors=errors)

    def listing(
        self, limit: int = 100, offset: int = 0, state: str | None = None, *, search: str = "", pace: bool = False
    ) -> list[SweepView]:
        """Newest first; ``state`` (a :class:`SweepState`) and ``search`` (in names and ids)
        filter in SQL, before LIMIT/OFFSET (full pages).  ``pace`` gives :class:`PacedSweep`
        views, with each sweep's rate and ETA (one more query for the whole page)."""
        where, args = _search_where(state, search)
        conn = self.db.conn
        with db.read_txn(conn):
            rows = conn.execute(
                f"SELECT * FROM sweeps{where} ORDER BY created_at DESC, id LIMIT ? OFFSET ?", (*args, limit, offset)
            ).fetchall()
            if not pace:
                return [SweepView(**_fields(r)) for r in rows]
            now = self.db.now()
            recent = self._recent(rows, now)
        paced: list[SweepView] = []
        for r in rows:
            rate, eta = _pace(r, recent.get(r["id"], 0), now)
            paced.append(PacedSweep(**_fields(r), rate_per_s=rate, eta_s=eta))
        return paced

    def count(self, state: str | None = None, *, search: str = "") -> int:
        """How many sweeps :meth:`listing` pages over."""
        where, args = _search_where(state, search)
        return self.db.conn.execute(f"SELECT count(*) FROM sweeps{where}", args).fetchone()[0]

    def grid(self, sweep_id: str) -> list[GridRow] | None:
        """The (H x v0) grid of the sweep, one row per H: per point the number of its tasks in
        each task state and its state (:func:`cell_state`); None for no such sweep."""
        try:
            spec = self.spec(sweep_id)
        except KeyError:
            return None
        counts: dict[tuple[float, float], dict[str, int]] = {}
        for r in self.db.conn.execute(
            "SELECT h, v0, status, count(*) AS n FROM tasks WHERE sweep_id = ? GROUP BY h, v0, status", (sweep_id,)
        ):
            counts.setdefault((float(r["h"]), float(r["v0"])), {})[r["status"]] = r["n"]
        rows = []
        for H in spec.thicknesses:
            cells = []
            for v in spec.velocities:
                c = counts.get((float(H), float(v)), {})
                cells.append(
                    GridCell(v0=v, state=cell_state(c), counts=c, total=sum(c.values()), done=c.get("succeeded", 0))
                )
            rows.append(GridRow(H=H, cells=cells))
        return rows

    def point_tasks(self, sweep_id: str, H: float, v0: float) -> list[dict]:
        """The tasks of one grid point in realisation order: realisation, h, v0, status,
        spec_hash and the stored result's fragment count (None before it is stored)."""
        rows = self.db.conn.execute(
            "SELECT t.realisation, t.h, t.v0, t.status, t.spec_hash, r.n_fragments FROM tasks t"
            " JOIN sweeps s ON s.id = t.sweep_id"
            " LEFT JOIN results r ON r.spec_hash = t.spec_hash AND r.model_version = s.model_version"
            " WHERE t.sweep_id = ? AND abs(t.h - ?) < 1e-9 AND abs(t.v0 - ?) < 1e-9 ORDER BY t.realisation",
            (sweep_id, H, v0),
        ).fetchall()
        return [dict(r) for r in rows]

    def task_rows(self, sweep_id: str) -> list[dict]:
        """Every column of every task of the sweep (for tests and inspection)."""
        return [
            dict(r) for r in self.db.conn.execute("SELECT * FROM tasks WHERE sweep_id = ? ORDER BY id", (sweep_id,))
        ]

    def stats(self) -> QueueStats:
        """The number of sweeps and of tasks in each task state."""
        row = self.db.conn.execute(
            "SELECT count(*), " + ", ".join(f"coalesce(sum(n_{s}), 0)" for s in db.TASK_STATES) + " FROM sweeps"
        ).fetchone()
        return QueueStats(sweeps=row[0], tasks=TaskCounts(*row[1:]))

    # ---- the results of a sweep ------------------------------------------------------------
    def points(
        self, sweep_id: str, results: store.ResultStore
    ) -> list[tuple[float, float, list[RealisationResult]]] | None:
        """``[(H, v0, [results in realisation order])]`` over the whole grid (points without
        results have an empty list); None for an unknown sweep.  A stored result that fails
        its checksum is set aside (``results``) and the read raises :class:`CorruptResult`."""
        try:
            spec = self.spec(sweep_id)
        except KeyError:
            return None
        row = self.db.conn.execute("SELECT model_version FROM sweeps WHERE id = ?", (sweep_id,)).fetchone()
        points: dict[tuple[float, float], list] = {
            (float(H), float(v)): [] for H in spec.thicknesses for v in spec.velocities
        }
        for r in self.db.conn.execute(
            "SELECT t.h, t.v0, t.spec_hash, r.encoding, r.data, r.sha256 FROM tasks t JOIN results r"
            " ON r.spec_hash = t.spec_hash AND r.model_version = ?"
            f" WHERE t.sweep_id = ? AND t.status = '{SUCCEEDED}' ORDER BY t.h, t.v0, t.realisation",
            (row["model_version"], sweep_id),
        ):
            try:
                res = store.read_stored(r, f"H = {r['h']}, v0 = {r['v0']} (spec hash {r['spec_hash'][:16]})")
            except store.CorruptResult as e:
                results.set_aside_or_keep(r["spec_hash"], e)
                raise store.CorruptResult(
                    f"{e}; it has been set aside and its realisation queued again: it will "
                    "be computed afresh (retry once it is done)"
                ) from None
            points.setdefault((float(r["h"]), float(r["v0"])), []).append(res)
        return [(H, v, res) for (H, v), res in points.items()]
