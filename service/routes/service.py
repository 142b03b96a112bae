"""``/api/v1/health``: the state of the service itself (and ``/api/v1/docs``, which says where the schema is)."""

from __future__ import annotations

import sqlite3
from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION

from .. import db
from ..config import Settings
from ..data.views import WorkerView
from ..deps import Svc
from ..openapi import responses
from ..queue import GONE
from ..schemas import API_PREFIX, ErrorOut, HealthOut, error_response

router = APIRouter(prefix=API_PREFIX, tags=["service"])


def executor_health(settings: Settings, live_workers: list[WorkerView]) -> dict[str, Any]:
    """The executor on /health: its kind and state, "available" (a live worker can run
    tasks), "unavailable" (every live worker has lost its executor, e.g. the Dask scheduler
    is away: tasks wait in the queue) or "none" (no live worker)."""
    states = {w.state for w in live_workers}
    state = "none" if not states else "unavailable" if states == {"unavailable"} else "available"
    out: dict[str, Any] = {"kind": settings.executor, "state": state}
    if settings.executor == "dask":
        out["scheduler"] = settings.dask_scheduler or f"LocalCluster of {settings.dask_local} processes"
    return out


@router.get(
    "/health",
    response_model=HealthOut,
    responses={
        **responses(),
        503: {
            "model": HealthOut | ErrorOut,
            "description": "degraded: see `problems` (HealthOut); a database error that /health itself "
            "meets is the error shape",
        },
    },
)
def health(svc: Svc):  # in the thread pool: the write probe may wait a moment for the write lock
    problems: list[str] = []
    n_sweeps: int | None = None
    tasks: dict[str, int] = {}
    workers: list[WorkerView] = []
    try:
        stats = svc.queue.stats()
        n_sweeps, tasks = stats.sweeps, stats.tasks.to_json()
        workers = [w for w in svc.queue.list_workers(stale_s=svc.settings.worker_stale_s) if w.state not in GONE]
    except sqlite3.DatabaseError as e:
        svc.store_health.note_error(e)
        problems.append(f"the database cannot be read: {e}")
    store = svc.store_health.report()
    problems += store.pop("problems")
    executor = executor_health(svc.settings, workers)
    if executor["state"] == "unavailable":
        problems.append("every live worker has lost its executor: tasks wait in the queue")
    queued = tasks.get("queued", 0)
    if queued and not workers:
        problems.append(f"no live worker while {queued} tasks are queued")
    out = HealthOut(
        status="degraded" if problems else "ok",
        problems=problems,
        version=FRAGLAB_VERSION,
        model_version=MODEL_VERSION,
        schema_version=db.SCHEMA_VERSION,
        sweeps=n_sweeps,
        tasks=tasks,
        workers=len(workers),
        executor=executor,
        store=store,
    )
    return JSONResponse(status_code=503 if problems else 200, content=out.model_dump())


@router.get("/docs", include_in_schema=False)
async def no_docs_ui():
    return error_response(
        404,
        f"no interactive API docs here: Swagger UI loads from a CDN, which needs the internet; the OpenAPI "
        f"schema is at {API_PREFIX}/openapi.json (open it with any OpenAPI viewer)",
    )
