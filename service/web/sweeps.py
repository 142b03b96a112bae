"""The pages of the sweeps: the list, one sweep (its grid, analysis table and figures), a figure,
and the cancel and delete forms::

    GET  /                       sweeps: state filter, name search, paging, live progress
    GET  /sweeps/{id}            one sweep: grid by progress, analysis table, figures,
                                 downloads, failed tasks, cancel
    GET  /sweeps/{id}/figures/{kind}.png[?H=]   a figure (drawn by a worker, cached until the result
                                 count changes; 503 with Retry-After while it is drawn)
    POST /sweeps/{id}/cancel     cancel (login + CSRF)
    POST /sweeps/{id}/delete     delete a finished sweep (login + CSRF; owner or admin)
"""

from __future__ import annotations

import math
import urllib.parse
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse
from starlette.concurrency import run_in_threadpool

from .. import figures as sweep_figures
from ..data.states import CANCELLABLE, TERMINAL
from ..data.views import SweepView
from ..deps import TOKEN_COOKIE, Readable, Services, Svc
from ..export import read_summary, summary_path
from ..jobs import ask_figure, ask_summary
from ..queue import JobRefused, SweepBusy
from ..schemas import error_response
from ..writes import may_cancel
from .figures import alt_text
from .pages import FILE_HEADERS, NEED_READ, NEED_READ_FILE, STATES, Form, PageDep, Pages, text

PAGE_SIZE = 25
FIGURE_RETRY_S = 2  # a figure being drawn: the page asks again after this many seconds
MAX_PAGE = 1_000_000

router = APIRouter(include_in_schema=False)


@router.get("/", response_class=HTMLResponse)
async def sweeps_page(
    pages: PageDep, readable: Readable, svc: Svc, state: str = "", q: str = "", page: str = "1", fragment: str = ""
):
    if not readable:
        return pages.login(NEED_READ)
    return await run_in_threadpool(_sweeps_page, pages, svc, state, q, page, fragment)


def _sweeps_page(pages: Pages, svc: Services, state: str, q: str, page_arg: str, fragment: str):
    notice = ""
    if state and state not in STATES:
        notice, state = f"unknown state {state!r}: showing every state", ""
    try:
        page_no = min(max(1, int(page_arg)), MAX_PAGE)
    except ValueError:
        page_no = 1
    q = q.strip()[:200]
    offset = (page_no - 1) * PAGE_SIZE
    rows = svc.queue.list_sweeps(limit=PAGE_SIZE, offset=offset, state=state or None, search=q, pace=True)
    total = svc.queue.count_sweeps(state or None, search=q)
    pages_n = max(1, math.ceil(total / PAGE_SIZE))
    ctx = {
        "rows": rows,
        "total": total,
        "state": state,
        "q": q,
        "page_no": page_no,
        "pages": pages_n,
        "notice": notice,
        "live": any(r.state not in TERMINAL for r in rows) or page_no == 1,
    }

    def link(p):
        return "/?" + urllib.parse.urlencode({k: v for k, v in (("state", state), ("q", q), ("page", p)) if v})

    ctx["prev_url"] = link(page_no - 1) if page_no > 1 else None
    ctx["next_url"] = link(page_no + 1) if page_no < pages_n else None
    ctx["live_url"] = link(page_no) + "&fragment=rows"
    return pages.render("_sweep_rows.html" if fragment == "rows" else "sweeps.html", ctx)


def sweep_context(view: SweepView, svc: Services) -> dict:
    return {
        "view": view,
        "spec": view.spec,
        "grid": svc.queue.sweep_grid(view.id) or [],
        "done": view.done,
        "final": view.state in TERMINAL,
        "can_cancel": view.state in CANCELLABLE,
        "can_delete": view.state in TERMINAL,
        "n_results": view.n_results,
    }


def _figure_list(view: SweepView, summ: dict) -> list[dict]:
    """The figures of the sweep's page: each kind, per thickness where it is drawn per H."""
    n, pts = view.n_results, summ.get("points", [])
    Hs = sorted({p["H"] for p in pts})
    thickness = summ.get("thickness", [])
    out = []
    for kind, (title, per_h) in sweep_figures.KINDS.items():
        for H in Hs[: sweep_figures.MAX_H_FIGURES] if per_h else [None]:
            v0s = sorted({p["v0"] for p in pts if H is None or p["H"] == H})
            query = {"n": n} if H is None else {"H": f"{H:g}", "n": n}
            out.append(
                {
                    "kind": kind,
                    "H": H,
                    "title": title + (f", H = {H:g} <d>" if H is not None else ""),
                    "url": f"/sweeps/{view.id}/figures/{kind}.png?" + urllib.parse.urlencode(query),
                    "alt": alt_text(kind, H, Hs, v0s, thickness),
                }
            )
    return out


def results_context(view: SweepView, svc: Services) -> dict:
    """The analysis table (cached; a summary task asked for where it is not) and the figures."""
    n, limit = view.n_results, svc.settings.max_export_results
    out: dict[str, Any] = {"n_results": n, "summary": None, "summary_error": "", "figures": []}
    if n == 0:
        return out
    if n > limit:
        out["summary_error"] = (
            f"{n} results: above the limit of {limit} that one "
            "request may analyse (FRAGLAB_MAX_EXPORT_RESULTS); download the HDF5 file"
        )
        return out
    try:
        target = summary_path(svc.settings.data_dir, view)
        if (summ := read_summary(target)) is None:
            _, job = ask_summary(svc.queue, svc.settings.data_dir, view)
            out["summary_pending"] = job.open
            if not job.open:
                out["summary_error"] = f"analysis failed: {job.error or 'not written'}"
            summ = {}
    except (JobRefused, OSError) as e:
        out["summary_error"] = f"analysis failed: {e}"
        summ = {}
    out["summary"] = summ
    out["figures"] = _figure_list(view, summ)
    if summ:  # the page shows the figures
        _ask_figures(svc, view, out["figures"])
    return out


def _ask_figures(svc: Services, view: SweepView, figs: list[dict]) -> None:
    """Ask a worker for each listed figure not drawn yet, so that it is being drawn before the
    browser asks (a figure the queue refuses now is asked for by its image)."""
    for f in figs:
        try:
            if not sweep_figures.figure_path(svc.settings.data_dir, view, f["kind"], f["H"]).exists():
                ask_figure(svc.queue, svc.settings.data_dir, view, f["kind"], f["H"])
        except (JobRefused, OSError):
            return


@router.get("/sweeps/{sweep_id}", response_class=HTMLResponse)
async def sweep_page(
    pages: PageDep, readable: Readable, svc: Svc, sweep_id: str, fragment: str = "", cancelled: str = ""
):
    if not readable:
        return pages.login(NEED_READ)
    return await run_in_threadpool(_sweep_page, pages, svc, sweep_id, fragment, cancelled)


def _sweep_page(pages: Pages, svc: Services, sweep_id: str, fragment: str, cancelled: str):
    view = svc.queue.get_sweep(sweep_id)
    if view is None:
        return pages.error(404, f"no sweep with id {sweep_id!r}")
    ctx = sweep_context(view, svc)
    ctx["flash"] = "Cancel requested." if cancelled else ""
    if fragment == "live":
        return pages.render("_sweep_live.html", ctx)
    ctx.update(results_context(view, svc))
    return pages.render("_sweep_results.html" if fragment == "results" else "sweep.html", ctx)


@router.get("/sweeps/{sweep_id}/figures/{kind}.png")
async def figure(readable: Readable, svc: Svc, sweep_id: str, kind: str, H: float | None = None):
    if not readable:
        return text(NEED_READ_FILE, 401)
    return await run_in_threadpool(_figure, svc, sweep_id, kind, H)


def _figure(svc: Services, sweep_id: str, kind: str, H: float | None):
    """The cached PNG; while a worker draws it (a figure job), the one of fewer results if there
    is one, else a 503 with ``Retry-After``."""
    view = svc.queue.get_sweep(sweep_id, detail=False)
    if view is None or kind not in sweep_figures.KINDS:
        return text("no such figure", 404)
    if sweep_figures.KINDS[kind][1]:  # drawn per thickness
        Hs = [float(h) for h in view.spec["thicknesses"]]
        if H is None:
            H = min(Hs)
        elif not any(abs(H - h) < 1e-9 for h in Hs):
            return text(f"H = {H:g} is not a thickness of this sweep", 404)
    else:
        H = None
    if view.n_results > svc.settings.max_export_results:
        return text("too many results to draw here: download the HDF5 file", 413)
    if view.counts.succeeded == 0:
        return text(f"sweep {view.id} has no result yet", 404)
    data_dir = svc.settings.data_dir
    try:
        return _figure_file(svc, view, kind, H)
    except OSError as e:  # a full disk, an unusable exports/: the storage, in the API's JSON shape
        return error_response(
            503, f"storage error: the figure cannot be written to {data_dir}/exports/figures: {e.strerror or e}"
        )


def _figure_file(svc: Services, view: SweepView, kind: str, H: float | None):
    """The figure's file, drawn or asked for (see :func:`_figure`)."""
    data_dir = svc.settings.data_dir
    path = sweep_figures.figure_path(data_dir, view, kind, H)
    if path.exists():
        return FileResponse(path, media_type="image/png", headers=FILE_HEADERS)
    retry = {"Retry-After": str(FIGURE_RETRY_S)}
    try:
        _, job = ask_figure(svc.queue, data_dir, view, kind, H)
    except JobRefused as e:
        job, refused = None, str(e)
    if path.exists():  # drawn meanwhile
        return FileResponse(path, media_type="image/png", headers=FILE_HEADERS)
    if job is not None and not job.open:
        return text(f"figure failed: {job.error or 'not drawn'}", 500)
    if (older := sweep_figures.latest_figure(path, view.id, kind, H)) is not None:
        return FileResponse(older, media_type="image/png", headers=FILE_HEADERS)
    if job is None:
        return error_response(503, refused, retry)
    return error_response(503, "the figure is being drawn by a worker", retry)


_GERUND = {"cancel": "Cancelling", "delete": "Deleting"}


def _refusal(request: Request, pages: Pages, svc: Services, sweep_id: str, verb: str):
    """The page that refuses the login-and-owner check for ``verb`` (:data:`_GERUND`) on the
    sweep, or None when the logged-in token may do it."""
    need = f"{_GERUND[verb]} a sweep needs the write token: log in first."
    if not pages.logged_in():
        return pages.login(need, next_url=f"/sweeps/{sweep_id}")
    who = svc.tokens.identify(request.cookies.get(TOKEN_COOKIE))
    try:
        if who is None:  # the token was revoked or rotated since the check above
            raise HTTPException(401, need)
        may_cancel(sweep_id, who, svc, verb=verb)
    except HTTPException as e:
        return pages.error(e.status_code, str(e.detail))
    return None


@router.post("/sweeps/{sweep_id}/cancel", response_class=HTMLResponse)
async def cancel(request: Request, form: Form, pages: PageDep, svc: Svc, sweep_id: str):
    refused = _refusal(request, pages, svc, sweep_id, "cancel")
    if refused is not None:
        return refused
    view = await run_in_threadpool(svc.queue.cancel_sweep, sweep_id)
    if view is None:
        return pages.error(404, f"no sweep with id {sweep_id!r}")
    return RedirectResponse(f"/sweeps/{sweep_id}?cancelled=1", status_code=303)


@router.post("/sweeps/{sweep_id}/delete", response_class=HTMLResponse)
async def delete(request: Request, form: Form, pages: PageDep, svc: Svc, sweep_id: str):
    """Delete a finished sweep (its owner or an admin), then show the list of sweeps."""
    refused = _refusal(request, pages, svc, sweep_id, "delete")
    if refused is not None:
        return refused
    try:
        removed = await run_in_threadpool(svc.queue.delete_sweep, sweep_id)
    except SweepBusy as e:
        return pages.error(409, str(e))
    if removed is None:
        return pages.error(404, f"no sweep with id {sweep_id!r}")
    return RedirectResponse(f"/sweeps?deleted={sweep_id}", status_code=303)
