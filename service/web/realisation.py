"""Pages of a sweep's grid point and of one realisation, with its pictures.

    GET /sweeps/{id}/point?H=&v0=                  the realisations of a grid point
    GET /sweeps/{id}/realisation?H=&v0=&k=[&animate=1]
                                                   pictures 1-3 of realisation k (recomputed on
                                                   demand, progress shown) and, asked, picture 4
    GET /sweeps/{id}/realisation/{kind}?H=&v0=&k=  one picture file (PNG, the animation a GIF)

The sweep's grid links each point here: a realisation's pictures are two clicks from the
sweep's page.  The pictures are made by a worker (a picture task: :mod:`fraglab.service.jobs`);
the page asks for the task and shows its state until they are there.
"""

from __future__ import annotations

import urllib.parse

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse, Response
from fraglab.engine.figures.pictures import KINDS, sweep_origin
from starlette.concurrency import run_in_threadpool

from ..db import TaskState
from ..deps import Readable, Services, Svc
from ..jobs import ask_pictures
from ..pictures import ANIMATION, have, picture_path, wanted
from ..queue import CorruptResult, JobRefused
from .pages import FILE_HEADERS, NEED_READ, NEED_READ_FILE, PageDep, Pages, text

TITLES = {
    "plate": "The reassembled plate, spheres coloured by their final fragment",
    "regions": "Where each part of p(m) comes from",
    "classes": "The largest bulk, surface and spanning fragments with their boxes",
    "frames": "The breakup in time (four frames)",
    "animation": "The breakup in time (animation)",
}


router = APIRouter(include_in_schema=False)


def link(sweep_id, what, **q) -> str:
    return f"/sweeps/{sweep_id}/{what}?" + urllib.parse.urlencode(
        {k: f"{v:g}" if isinstance(v, float) else v for k, v in q.items()}
    )


def locate(pages: Pages, svc: Services, sweep_id, H, v0, k=None):
    """(view, tasks, task) or an error page."""
    view = svc.queue.get_sweep(sweep_id, detail=False)
    if view is None:
        return pages.error(404, f"no sweep with id {sweep_id!r}")
    tasks = svc.queue.point_tasks(sweep_id, H, v0)
    if not tasks:
        return pages.error(404, f"H = {H:g}, v0 = {v0:g} is not a grid point of sweep {sweep_id}")
    if k is None:
        return view, tasks, None
    task = next((t for t in tasks if t["realisation"] == k), None)
    if task is None:
        return pages.error(404, f"realisation = {k} is out of range: the point has 0 to {len(tasks) - 1}")
    return view, tasks, task


@router.get("/sweeps/{sweep_id}/point", response_class=HTMLResponse)
async def point_page(pages: PageDep, readable: Readable, svc: Svc, sweep_id: str, H: float, v0: float):
    if not readable:
        return pages.login(NEED_READ)
    return await run_in_threadpool(_point_page, pages, svc, sweep_id, H, v0)


def _point_page(pages: Pages, svc: Services, sweep_id, H, v0):
    found = locate(pages, svc, sweep_id, H, v0)
    if isinstance(found, Response):
        return found
    view, tasks, _ = found
    for t in tasks:
        t["url"] = link(sweep_id, "realisation", H=H, v0=v0, k=t["realisation"])
    return pages.render("point.html", {"view": view, "H": H, "v0": v0, "tasks": tasks})


@router.get("/sweeps/{sweep_id}/realisation", response_class=HTMLResponse)
async def realisation_page(
    pages: PageDep, readable: Readable, svc: Svc, sweep_id: str, H: float, v0: float, k: int, animate: int = 0
):
    if not readable:
        return pages.login(NEED_READ)
    return await run_in_threadpool(_realisation_page, pages, svc, sweep_id, H, v0, k, bool(animate))


def _realisation_page(pages: Pages, svc: Services, sweep_id, H, v0, k, animate):
    found = locate(pages, svc, sweep_id, H, v0, k)
    if isinstance(found, Response):
        return found
    view, _, task = found
    ctx = {
        "view": view,
        "H": H,
        "v0": v0,
        "k": k,
        "task": task,
        "job": None,
        "pictures": [],
        "point_url": link(sweep_id, "point", H=H, v0=v0),
        "animate_url": link(sweep_id, "realisation", H=H, v0=v0, k=k, animate=1),
    }
    if task["status"] != TaskState.SUCCEEDED:
        ctx["message"] = f"this realisation is {task['status']}: its pictures come once it has succeeded"
        return pages.render("realisation.html", ctx)
    try:
        result = svc.queue.get_result(task["spec_hash"])
    except CorruptResult as e:
        result, ctx["message"] = None, str(e)
    sweep = svc.queue.sweep_spec(sweep_id)
    spec = sweep.point_spec(task["h"], task["v0"], k)
    if result is None or spec.spec_hash() != task["spec_hash"]:
        ctx.setdefault("message", "the stored result of this realisation cannot be found")
        return pages.render("realisation.html", ctx)
    data = svc.settings.data_dir
    try:
        animate = animate or have(data, task["spec_hash"], ANIMATION)
        done = have(data, task["spec_hash"], wanted(animate))
        ctx["job"] = None if done else ask_pictures(svc.queue, spec, animate, sweep_origin(sweep.seed, k))
    except JobRefused as e:
        done, ctx["refused"] = False, f"{e}: reload this page in a minute"
    except OSError as e:  # an unusable exports/: the storage, said on the page
        return pages.error(
            503, f"storage error: the pictures cannot be kept in {data}/exports/pictures: {e.strerror or e}"
        )
    ctx.update(result=result, animate=animate)
    if done:
        ctx["pictures"] = [
            {"kind": kind, "title": TITLES[kind], "url": link(sweep_id, f"realisation/{kind}", H=H, v0=v0, k=k)}
            for kind in wanted(animate)
        ]
    return pages.render("realisation.html", ctx)


@router.get("/sweeps/{sweep_id}/realisation/{kind}")
async def picture_file(
    pages: PageDep, readable: Readable, svc: Svc, sweep_id: str, kind: str, H: float, v0: float, k: int
):
    if not readable:
        return text(NEED_READ_FILE, 401)
    found = await run_in_threadpool(locate, pages, svc, sweep_id, H, v0, k)
    if isinstance(found, Response) or kind not in KINDS:
        return text("no such picture", 404)
    try:
        path = picture_path(svc.settings.data_dir, found[2]["spec_hash"], kind)
    except OSError as e:
        return text(f"storage error: {e.strerror or e}", 503)
    if not path.exists():
        return text("this picture is not made yet: open the realisation's page", 404)
    media = "image/gif" if path.suffix == ".gif" else "image/png"
    return FileResponse(path, media_type=media, headers=FILE_HEADERS)
