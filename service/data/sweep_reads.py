"""The read side of the sweep catalogue (table ``sweeps`` and the tasks of each sweep): a sweep's
view and detail (its pace, its running and failed tasks), the listings, the grid, a grid
point's tasks, the counts, and the results of a sweep.

A sweep's state is derived from its trigger-kept counters (:func:`fraglab.service.data.states.sweep_state`);
its pace from the tasks it completed in the last :data:`RATE_WINDOW_S` (:func:`_pace`).
"""

from __future__ import annotations

import json
from typing import Any

from fraglab.engine.result import RealisationResult
from fraglab.engine.run.sweepgrid import SweepSpec

from .. import db
from ..db import FAILED, RUNNING, SUCCEEDED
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


def _listed_tasks(conn, sweep_id: str, status: str, extra: tuple[str, ...], limit: int) -> list[tuple[dict, tuple]]:
    """The first ``limit`` tasks of the sweep in ``status`` (by task id), each as ``(the fields every
    listed task has: task, H, v0, realisation, attempts; the values of the columns extra)``."""
    rows = conn.execute(
        f"SELECT id, h, v0, realisation, attempts, {', '.join(extra)} FROM tasks"
        f" WHERE sweep_id = ? AND status = '{status}' ORDER BY id LIMIT ?",
        (sweep_id, limit),
    )
    return [
        (
            {"task": r["id"], "H": r["h"], "v0": r["v0"], "realisation": r["realisation"], "attempts": r["attempts"]},
            tuple(r[c] for c in extra),
        )
        for r in rows
    ]


class SweepReads:
    """The reads of the sweeps of one database (:class:`fraglab.service.db.Database`)."""

    def __init__(self, database: db.Database):
        self.db = database
        self._spec_cache: dict[str, SweepSpec] = {}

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
                RunningTask(**task, worker=worker, progress=json.loads(progress) if progress else None)
                for task, (worker, progress) in _listed_tasks(
                    conn, sweep_id, RUNNING, ("lease_owner", "progress_json"), MAX_RUNNING_LISTED
                )
            ]
            errors = [
                FailedTask(**task, error=error)
                for task, (error,) in _listed_tasks(conn, sweep_id, FAILED, ("error",), MAX_ERRORS_LISTED)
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
            "SELECT t.h, t.v0, t.spec_hash, r.encoding, r.data, r.sha256, r.engine_digest FROM tasks t JOIN results r"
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
