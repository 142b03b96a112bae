"""The service's web pages: server-rendered (Jinja2) views of the store on the API's origin.

Pages::

    GET  /                       sweeps: state filter, name search, paging, live progress
    GET  /sweeps/{id}            one sweep: grid by progress, analysis table, figures,
                                 downloads, failed tasks, cancel
    GET  /sweeps/{id}/figures/{kind}.png[?H=]   a figure (cached until the result count changes)
    POST /sweeps/{id}/cancel     cancel (login + CSRF)
    GET  /sweeps/{id}/point?H=&v0=, /sweeps/{id}/realisation?H=&v0=&k=
                                 a grid point's realisations; one realisation's pictures
                                 (realisation.py, picture_jobs.py)
    GET  /workers                workers, their task and progress, last heartbeat
    GET  /submit, POST /submit   the grid flags of `fraglab submit` (login + CSRF)
    GET  /login, POST /login, POST /logout

Reads follow the API's read-auth rule (``Settings.read_auth``); a page a reader may not
see shows the login form (401).  Writes need the write token, asked once on the login
page and kept in the cookie ``fraglab_token`` (HttpOnly, SameSite=Strict, Secure over
TLS).  Every form carries a CSRF token: an HMAC, under a per-process key, of a random
``fraglab_csrf`` cookie (double submit, signed), and a POST whose ``Origin`` is another
host, or whose ``Sec-Fetch-Site`` says cross-site, is refused.  The pages work without
JavaScript; ``static/live.js`` only refreshes the live parts (``?fragment=...``).
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
import urllib.parse
from pathlib import Path
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from ..api import API_PREFIX, TOKEN_COOKIE, SweepIn, validation_message
from ..data.states import CANCELLABLE, SWEEP_STATES, TERMINAL
from ..data.views import SweepView
from ..db import WorkerState
from ..queue import CorruptResult
from . import figures
from .helpers import fmt_eta, fmt_num, fmt_time, iso_time, safe_next, same_origin

HERE = Path(__file__).resolve().parent
CSRF_COOKIE = "fraglab_csrf"
PAGE_SIZE = 25
MAX_PAGE = 1_000_000
STATES = tuple(s.value for s in SWEEP_STATES)
LIVE_MS = 2000

SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self'; style-src 'self'; script-src 'self'; "
    "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "X-Frame-Options": "DENY",
}


def mount_web(app: FastAPI) -> None:
    """Add the pages to the API's app (same origin; uses the app's queue, settings and auth)."""
    settings, queue, tokens = app.state.settings, app.state.queue, app.state.tokens
    require_read, submit_body = app.state.require_read, app.state.submit_body
    templates = Jinja2Templates(directory=str(HERE / "templates"))
    env = templates.env
    env.filters.update(eta=fmt_eta, time=fmt_time, iso=iso_time, num=fmt_num)
    env.globals.update(
        version=FRAGLAB_VERSION, model_version=MODEL_VERSION, api=API_PREFIX, live_ms=LIVE_MS, states=STATES
    )
    csrf_key = secrets.token_bytes(32)

    # ---- auth, CSRF ------------------------------------------------------------------------
    async def can_read(request: Request) -> bool:
        try:
            await require_read(request)
            return True
        except HTTPException:
            return False

    def logged_in(request: Request) -> bool:
        return tokens.check(request.cookies.get(TOKEN_COOKIE))

    def csrf_seed(request: Request) -> tuple[str, bool]:
        seed = request.cookies.get(CSRF_COOKIE, "")
        if 16 <= len(seed) <= 64 and seed.replace("-", "").replace("_", "").isalnum():
            return seed, False
        return secrets.token_urlsafe(24), True

    def csrf_token(seed: str) -> str:
        return hmac.new(csrf_key, seed.encode(), hashlib.sha256).hexdigest()

    def csrf_ok(request: Request, form: dict) -> str | None:
        """None if the form is ours; otherwise why not."""
        site = request.headers.get("sec-fetch-site")
        if site and site not in ("same-origin", "none"):
            return "cross-site form submission refused"
        origin = request.headers.get("origin")
        if origin and origin != "null" and not same_origin(origin, request.url.scheme, request.headers.get("host", "")):
            return f"form posted from another origin ({origin}) refused"
        seed = request.cookies.get(CSRF_COOKIE, "")
        sent = form.get("csrf", "")
        if not seed or not sent or not hmac.compare_digest(sent, csrf_token(seed)):
            return (
                "the form has expired or did not come from this site (the server may have restarted): "
                "reload the page and submit it again"
            )
        return None

    def page(request: Request, name: str, ctx: dict | None = None, status: int = 200) -> HTMLResponse:
        ctx = dict(ctx or {})
        seed, new = csrf_seed(request)
        ctx.update(
            request=request,
            csrf=csrf_token(seed),
            logged_in=logged_in(request),
            read_auth=settings.read_auth,
            path=request.url.path,
        )
        resp = templates.TemplateResponse(request, name, ctx, status_code=status, headers=SECURITY_HEADERS)
        if new:
            resp.set_cookie(
                CSRF_COOKIE, seed, httponly=True, samesite="strict", path="/", secure=request.url.scheme == "https"
            )
        resp.headers["Cache-Control"] = "no-store"
        return resp

    def login_page(request: Request, message: str = "", status: int = 401, next_url: str | None = None):
        nxt = next_url or (request.url.path + (f"?{request.url.query}" if request.url.query else ""))
        return page(request, "login.html", {"message": message, "next": safe_next(nxt)}, status)

    def error_page(request: Request, status: int, message: str) -> HTMLResponse:
        return page(request, "error.html", {"status": status, "message": message}, status)

    async def read_form(request: Request) -> dict:
        raw = (await request.body()).decode("utf-8", "replace")
        return {k: v[-1] for k, v in urllib.parse.parse_qs(raw, keep_blank_values=True).items()}

    def need_read_message() -> str:
        return "Reading this store needs the token here: log in with the write token (`fraglab token` prints it)."

    # ---- sweeps list ----------------------------------------------------------------------
    def list_rows(state: str | None, q: str, page_no: int) -> tuple[list[SweepView], int]:
        rows = queue.list_sweeps(limit=PAGE_SIZE, offset=(page_no - 1) * PAGE_SIZE, state=state, search=q, pace=True)
        return rows, queue.count_sweeps(state, search=q)

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    async def sweeps_page(request: Request, state: str = "", q: str = "", page: str = "1", fragment: str = ""):
        if not await can_read(request):
            return login_page(request, need_read_message())
        return await run_in_threadpool(_sweeps_page, request, state, q, page, fragment)

    def _sweeps_page(request: Request, state: str, q: str, page_arg: str, fragment: str):
        notice = ""
        if state and state not in STATES:
            notice, state = f"unknown state {state!r}: showing every state", ""
        try:
            page_no = min(max(1, int(page_arg)), MAX_PAGE)
        except ValueError:
            page_no = 1
        q = q.strip()[:200]
        rows, total = list_rows(state or None, q, page_no)
        pages = max(1, math.ceil(total / PAGE_SIZE))
        ctx = {
            "rows": rows,
            "total": total,
            "state": state,
            "q": q,
            "page_no": page_no,
            "pages": pages,
            "notice": notice,
            "live": any(r.state not in TERMINAL for r in rows) or page_no == 1,
        }

        def link(p):
            return "/?" + urllib.parse.urlencode({k: v for k, v in (("state", state), ("q", q), ("page", p)) if v})

        ctx["prev_url"] = link(page_no - 1) if page_no > 1 else None
        ctx["next_url"] = link(page_no + 1) if page_no < pages else None
        ctx["live_url"] = link(page_no) + "&fragment=rows"
        if fragment == "rows":
            return page(request, "_sweep_rows.html", ctx)
        return page(request, "sweeps.html", ctx)

    # ---- one sweep ------------------------------------------------------------------------
    def sweep_context(view: SweepView) -> dict:
        return {
            "view": view,
            "spec": view.spec,
            "grid": queue.sweep_grid(view.id) or [],
            "done": view.done,
            "final": view.state in TERMINAL,
            "can_cancel": view.state in CANCELLABLE,
            "n_results": view.n_results,
        }

    def results_context(view: SweepView) -> dict:
        """The analysis table and the figures (needs the results: may take a while)."""
        from ..export import sweep_summary_json

        n = view.n_results
        out: dict[str, Any] = {"n_results": n, "summary": None, "summary_error": "", "figures": []}
        if n == 0:
            return out
        if n > settings.max_export_results:
            out["summary_error"] = (
                f"{n} results: above the limit of {settings.max_export_results} that one "
                "request may analyse (FRAGLAB_MAX_EXPORT_RESULTS); download the HDF5 file"
            )
            return out
        try:
            summ = (sweep_summary_json(queue, view.id, settings.data_dir) or {}).get("summary") or {}
        except (CorruptResult, OSError, ImportError, ValueError) as e:
            out["summary_error"] = f"analysis failed: {e}"
            summ = {}
        out["summary"] = summ
        pts = summ.get("points", [])
        Hs = sorted({p["H"] for p in pts})
        thickness = summ.get("thickness", [])
        for kind, (title, per_h) in figures.KINDS.items():
            for H in Hs[: figures.MAX_H_FIGURES] if per_h else [None]:
                v0s = sorted({p["v0"] for p in pts if H is None or p["H"] == H})
                query = {"n": n} if H is None else {"H": f"{H:g}", "n": n}
                out["figures"].append(
                    {
                        "kind": kind,
                        "H": H,
                        "title": title + (f", H = {H:g} <d>" if H is not None else ""),
                        "url": f"/sweeps/{view.id}/figures/{kind}.png?" + urllib.parse.urlencode(query),
                        "alt": figures.alt_text(kind, H, Hs, v0s, thickness),
                    }
                )
        return out

    @app.get("/sweeps/{sweep_id}", response_class=HTMLResponse, include_in_schema=False)
    async def sweep_page(request: Request, sweep_id: str, fragment: str = "", cancelled: str = ""):
        if not await can_read(request):
            return login_page(request, need_read_message())
        return await run_in_threadpool(_sweep_page, request, sweep_id, fragment, cancelled)

    def _sweep_page(request: Request, sweep_id: str, fragment: str, cancelled: str):
        view = queue.get_sweep(sweep_id)
        if view is None:
            return error_page(request, 404, f"no sweep with id {sweep_id!r}")
        ctx = sweep_context(view)
        ctx["flash"] = "Cancel requested." if cancelled else ""
        if fragment == "live":
            return page(request, "_sweep_live.html", ctx)
        ctx.update(results_context(view))
        if fragment == "results":
            return page(request, "_sweep_results.html", ctx)
        return page(request, "sweep.html", ctx)

    @app.get("/sweeps/{sweep_id}/figures/{kind}.png", include_in_schema=False)
    async def figure(request: Request, sweep_id: str, kind: str, H: float | None = None):
        if not await can_read(request):
            return Response("reading needs the token: log in at /login", status_code=401, media_type="text/plain")
        return await run_in_threadpool(_figure, sweep_id, kind, H)

    def _figure(sweep_id: str, kind: str, H: float | None):
        view = queue.get_sweep(sweep_id, detail=False)
        if view is None or kind not in figures.KINDS:
            return Response("no such figure", status_code=404, media_type="text/plain")
        per_h = figures.KINDS[kind][1]
        if per_h:
            Hs = [float(h) for h in view.spec["thicknesses"]]
            if H is None:
                H = min(Hs)
            elif not any(abs(H - h) < 1e-9 for h in Hs):
                return Response(f"H = {H:g} is not a thickness of this sweep", status_code=404, media_type="text/plain")
        else:
            H = None
        if view.n_results > settings.max_export_results:
            return Response(
                "too many results to draw here: download the HDF5 file", status_code=413, media_type="text/plain"
            )
        try:
            path = figures.figure_png(queue, settings.data_dir, view, kind, H)
        except figures.NoResults as e:
            return Response(str(e), status_code=404, media_type="text/plain")
        except OSError as e:  # a full disk, an unusable exports/: the storage, in the API's JSON shape
            msg = (
                f"storage error: the figure cannot be written to {settings.data_dir}/exports/figures: {e.strerror or e}"
            )
            return JSONResponse(status_code=503, content={"detail": msg, "message": msg})
        except Exception as e:  # noqa: BLE001 - a figure that cannot be drawn is a message, not a crash
            return Response(f"figure failed: {type(e).__name__}: {e}", status_code=500, media_type="text/plain")
        return FileResponse(
            path, media_type="image/png", headers={"Cache-Control": "private, max-age=300", **SECURITY_HEADERS}
        )

    @app.post("/sweeps/{sweep_id}/cancel", response_class=HTMLResponse, include_in_schema=False)
    async def cancel(request: Request, sweep_id: str):
        form = await read_form(request)
        bad = csrf_ok(request, form)
        if bad:
            return error_page(request, 403, bad)
        if not logged_in(request):
            return login_page(
                request, "Cancelling a sweep needs the write token: log in first.", next_url=f"/sweeps/{sweep_id}"
            )
        try:
            app.state.may_cancel(sweep_id, tokens.identify(request.cookies.get(TOKEN_COOKIE)))
        except HTTPException as e:
            return error_page(request, e.status_code, str(e.detail))
        view = await run_in_threadpool(queue.cancel_sweep, sweep_id)
        if view is None:
            return error_page(request, 404, f"no sweep with id {sweep_id!r}")
        return RedirectResponse(f"/sweeps/{sweep_id}?cancelled=1", status_code=303)

    # ---- workers --------------------------------------------------------------------------
    @app.get("/workers", response_class=HTMLResponse, include_in_schema=False)
    async def workers_page(request: Request, fragment: str = ""):
        if not await can_read(request):
            return login_page(request, need_read_message())
        return await run_in_threadpool(_workers_page, request, fragment)

    def _workers_page(request: Request, fragment: str):
        workers = queue.list_workers(stale_s=settings.worker_stale_s)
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
        ctx = {"workers": rows}
        if fragment == "rows":
            return page(request, "_worker_rows.html", ctx)
        return page(request, "workers.html", ctx)

    # ---- submit ---------------------------------------------------------------------------
    FIELDS = ("name", "H", "v0", "realisations", "seed", "L", "sound_speed", "set", "priority")

    def form_body(form: dict) -> dict:
        """The REST body from the form, as `fraglab submit` builds it from its flags; values that
        are not numbers stay strings so that the API's model names them."""
        from fraglab.engine.spec import SpecError
        from fraglab.engine.sweepgrid import grid_from_flags, parse_override

        def number(text, conv):
            try:
                return conv(text)
            except ValueError:
                try:
                    return conv(float(text)) if conv is int and float(text).is_integer() else text
                except ValueError:
                    return text

        def value(key, conv):
            text = form.get(key, "").strip()
            return number(text, conv) if text else None

        try:  # the grid as `fraglab sweep` and `fraglab submit` read their flags
            body = grid_from_flags(
                {},
                H=form.get("H", "").replace(";", " ").split(),
                v0=form.get("v0", "").replace(";", " ").split(),
                realisations=value("realisations", int),
                seed=value("seed", int),
                L=value("L", float),
                sound_speed=value("sound_speed", float),
            )
        except SpecError as e:
            raise FormError(str(e)) from None
        if value("priority", int) is not None:
            body["priority"] = value("priority", int)
        if form.get("name", "").strip():
            body["name"] = form["name"].strip()
        for line in form.get("set", "").splitlines():  # as `fraglab submit --set` reads them
            if line.strip():
                try:
                    part, field, val = parse_override(line.strip())
                except SpecError as e:
                    raise FormError(f"set: {e}") from None
                body.setdefault(part, {})[field] = val
        return body

    @app.get("/submit", response_class=HTMLResponse, include_in_schema=False)
    async def submit_form(request: Request):
        return page(request, "submit.html", {"form": {}, "message": ""})

    @app.post("/submit", response_class=HTMLResponse, include_in_schema=False)
    async def submit(request: Request):
        form = await read_form(request)
        bad = csrf_ok(request, form)
        if bad:
            return error_page(request, 403, bad)
        kept = {k: form.get(k, "") for k in FIELDS}
        # logged out, the form carries its own token field: what was typed is never lost
        token = (request.cookies.get(TOKEN_COOKIE) or "") if logged_in(request) else str(form.get("token", "")).strip()
        if not tokens.check(token):
            message = (
                "Wrong token: `fraglab token` prints the current one."
                if token
                else "Submitting a sweep needs the write token: give it below."
            )
            return page(request, "submit.html", {"form": kept, "message": message}, 401)
        try:
            body = form_body(form)
            model = SweepIn.model_validate(body)
        except FormError as e:
            return page(request, "submit.html", {"form": kept, "message": str(e)}, 422)
        except ValidationError as e:
            return page(request, "submit.html", {"form": kept, "message": form_message(e.errors())}, 422)
        status, content, _ = await run_in_threadpool(submit_body, model, tokens.identify(token))
        if status >= 400:
            return page(request, "submit.html", {"form": kept, "message": content["message"]}, status)
        resp = RedirectResponse(f"/sweeps/{content['id']}", status_code=303)
        if not logged_in(request):  # the token typed into the form logs in, as /login does
            set_login_cookie(request, resp, token)
        return resp

    # ---- login ----------------------------------------------------------------------------
    @app.get("/login", response_class=HTMLResponse, include_in_schema=False)
    async def login_form(request: Request, next: str = "/"):
        return page(request, "login.html", {"message": "", "next": safe_next(next)})

    @app.post("/login", response_class=HTMLResponse, include_in_schema=False)
    async def login(request: Request):
        form = await read_form(request)
        bad = csrf_ok(request, form)
        if bad:
            return error_page(request, 403, bad)
        token = form.get("token", "").strip()
        nxt = safe_next(form.get("next"))
        if not tokens.check(token):
            return login_page(request, "Wrong token: `fraglab token` prints the current one.", next_url=nxt)
        resp = RedirectResponse(nxt, status_code=303)
        set_login_cookie(request, resp, token)
        return resp

    @app.post("/logout", include_in_schema=False)
    async def logout(request: Request):
        form = await read_form(request)
        bad = csrf_ok(request, form)
        if bad:
            return error_page(request, 403, bad)
        resp = RedirectResponse("/", status_code=303)
        resp.delete_cookie(
            TOKEN_COOKIE, path="/", httponly=True, samesite="strict", secure=request.url.scheme == "https"
        )
        return resp

    from .realisation import mount_realisations

    mount_realisations(app, page, error_page, can_read, login_page, need_read_message)

    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon():
        return RedirectResponse("/static/favicon.svg", status_code=301)

    app.mount("/static", StaticFiles(directory=str(HERE / "static")), name="static")


def set_login_cookie(request: Request, resp: Response, token: str) -> None:
    """The web login: the token as an HttpOnly, SameSite=Strict cookie for 30 days."""
    resp.set_cookie(
        TOKEN_COOKIE,
        token,
        httponly=True,
        samesite="strict",
        path="/",
        secure=request.url.scheme == "https",
        max_age=30 * 24 * 3600,
    )


#: the form's name for each list field of the request, as the page labels it
FORM_LABELS = {"thicknesses": "H", "velocities": "v0"}


def form_message(errors) -> str:
    """The web form's message of a refused request: an entry of a list names the value the
    user typed (``v0 = 0: Input should be greater than 0``), not its zero-based index as
    the REST answer does (``velocities.3: ...``)."""
    first = errors[0] if errors else {}
    loc = [x for x in first.get("loc", ()) if x != "body"]
    if len(loc) >= 2 and loc[0] in FORM_LABELS and isinstance(loc[1], int) and "input" in first:
        value = first["input"]
        shown = f"{value:g}" if isinstance(value, float) else str(value)
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        return f"{FORM_LABELS[loc[0]]} = {shown}: {first.get('msg', '')}{more}"
    return validation_message(errors)[1]


class FormError(ValueError):
    """A form field that cannot be turned into the REST body (with the CLI's message)."""
