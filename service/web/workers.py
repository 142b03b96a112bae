"""The workers page: each worker, its task and progress while it runs one, its last heartbeat::

GET  /workers
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import HTMLResponse
from starlette.concurrency import run_in_threadpool

from ..db import WorkerState
from ..deps import Readable, Services, Svc
from .pages import NEED_READ, PageDep, Pages

router = APIRouter(include_in_schema=False)


@router.get("/workers", response_class=HTMLResponse)
async def workers_page(pages: PageDep, readable: Readable, svc: Svc, fragment: str = ""):
    if not readable:
        return pages.login(NEED_READ)
    return await run_in_threadpool(_workers_page, pages, svc, fragment)


def _workers_page(pages: Pages, svc: Services, fragment: str):
    queue = svc.queue
    workers = queue.list_workers(stale_s=svc.settings.worker_stale_s)
    tasks = queue.task_summaries([w.task_id for w in workers if w.task_id])
    now = queue.db.now()
    # a row of the page: the worker's fields, its task while it runs one, seconds since heard from
    rows = [
        {
            **w.to_json(),
            "task": tasks.get(w.task_id) if w.state == WorkerState.RUNNING and w.task_id else None,
            "ago": max(0.0, now - w.last_seen),
        }
        for w in workers
    ]
    if fragment == "rows":
        return pages.render("_worker_rows.html", {"workers": rows})
    s = svc.settings
    return pages.render(
        "workers.html",
        {
            "workers": rows,
            "usage": queue.usage(),
            "quota_user": s.max_queued_per_user,
            "quota_all": s.max_queued_tasks,
        },
    )
