"""What every web page shares: the templates, the security headers, the CSRF token of the forms and
the login cookie, given to the page routes as dependencies (:data:`PageDep`, :data:`Form`).

Writes need the write token, asked once on the login page and kept in the cookie ``fraglab_token``
(HttpOnly, SameSite=Strict, Secure over TLS).  Every form carries a CSRF token: an HMAC, under the
app's key, of a random ``fraglab_csrf`` cookie (double submit, signed), and a POST whose ``Origin``
is another host, or whose ``Sec-Fetch-Site`` says cross-site, is refused (:func:`posted_form`).
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import urllib.parse
from pathlib import Path
from typing import Annotated

from fastapi import Depends, FastAPI, Request
from fastapi.responses import HTMLResponse, Response
from fastapi.templating import Jinja2Templates
from fraglab.engine.textfmt import fmt_eta
from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION

from ..data.states import SWEEP_STATES, SweepState
from ..db import TaskState
from ..deps import TOKEN_COOKIE, Svc
from ..schemas import API_PREFIX
from .helpers import fmt_num, fmt_time, iso_time, safe_next, same_origin

HERE = Path(__file__).resolve().parent
CSRF_COOKIE = "fraglab_csrf"
STATES = tuple(s.value for s in SWEEP_STATES)
LIVE_MS = 2000
NEED_READ = "Reading this store needs the token here: log in with the write token (`fraglab token` prints it)."
#: the answer of a figure or a picture file to a reader who may not read
NEED_READ_FILE = "reading needs the token: log in at /login"

SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self'; style-src 'self'; script-src 'self'; "
    "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "X-Frame-Options": "DENY",
}
#: a figure's or a picture's file: cached by the browser for 5 minutes
FILE_HEADERS = {"Cache-Control": "private, max-age=300", **SECURITY_HEADERS}

templates = Jinja2Templates(directory=str(HERE / "templates"))
templates.env.filters.update(eta=fmt_eta, time=fmt_time, iso=iso_time, num=fmt_num)
templates.env.globals.update(
    version=FRAGLAB_VERSION,
    model_version=MODEL_VERSION,
    api=API_PREFIX,
    live_ms=LIVE_MS,
    states=STATES,
    TaskState=TaskState,
    SweepState=SweepState,
)


def text(message: str, status: int) -> Response:
    """A plain-text answer (where an image was asked for)."""
    return Response(message, status_code=status, media_type="text/plain")


def csrf_token(key: bytes, seed: str) -> str:
    return hmac.new(key, seed.encode(), hashlib.sha256).hexdigest()


def csrf_seed(request: Request) -> tuple[str, bool]:
    """``(seed, new)``: the request's ``fraglab_csrf`` cookie, or a new random one."""
    seed = request.cookies.get(CSRF_COOKIE, "")
    if 16 <= len(seed) <= 64 and seed.replace("-", "").replace("_", "").isalnum():
        return seed, False
    return secrets.token_urlsafe(24), True


class Pages:
    """The pages of one request: rendered with its CSRF token and login state."""

    def __init__(self, request: Request, svc: Svc):
        self.request, self.svc = request, svc

    def logged_in(self) -> bool:
        return self.svc.tokens.check(self.request.cookies.get(TOKEN_COOKIE))

    def render(self, name: str, ctx: dict | None = None, status: int = 200) -> HTMLResponse:
        request = self.request
        ctx = dict(ctx or {})
        seed, new = csrf_seed(request)
        ctx.update(
            request=request,
            csrf=csrf_token(self.svc.csrf_key, seed),
            logged_in=self.logged_in(),
            read_auth=self.svc.settings.read_auth,
            path=request.url.path,
        )
        resp = templates.TemplateResponse(request, name, ctx, status_code=status, headers=SECURITY_HEADERS)
        if new:
            resp.set_cookie(
                CSRF_COOKIE, seed, httponly=True, samesite="strict", path="/", secure=request.url.scheme == "https"
            )
        resp.headers["Cache-Control"] = "no-store"
        return resp

    def login(self, message: str = "", status: int = 401, next_url: str | None = None) -> HTMLResponse:
        url = self.request.url
        nxt = next_url or (url.path + (f"?{url.query}" if url.query else ""))
        return self.render("login.html", {"message": message, "next": safe_next(nxt)}, status)

    def error(self, status: int, message: str) -> HTMLResponse:
        return self.render("error.html", {"status": status, "message": message}, status)

    def csrf_problem(self, form: dict) -> str | None:
        """None if the form is ours; otherwise why not."""
        request = self.request
        site = request.headers.get("sec-fetch-site")
        if site and site not in ("same-origin", "none"):
            return "cross-site form submission refused"
        origin = request.headers.get("origin")
        if origin and origin != "null" and not same_origin(origin, request.url.scheme, request.headers.get("host", "")):
            return f"form posted from another origin ({origin}) refused"
        seed = request.cookies.get(CSRF_COOKIE, "")
        sent = form.get("csrf", "")
        if not seed or not sent or not hmac.compare_digest(sent, csrf_token(self.svc.csrf_key, seed)):
            return (
                "the form has expired or did not come from this site (the server may have restarted): "
                "reload the page and submit it again"
            )
        return None


async def get_pages(request: Request, svc: Svc) -> Pages:
    return Pages(request, svc)


PageDep = Annotated[Pages, Depends(get_pages)]


class Refused(Exception):
    """A request that a dependency answers itself (a refused form): ``response`` is the answer."""

    def __init__(self, response: Response):
        super().__init__(response.status_code)
        self.response = response


async def _refused(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, Refused)
    return exc.response


def add_refusal_handler(app: FastAPI) -> None:
    """Let the page dependencies answer with :class:`Refused`."""
    app.add_exception_handler(Refused, _refused)


async def posted_form(request: Request, pages: PageDep) -> dict:
    """The fields of a posted form (the last of a repeated one), its CSRF token checked: a form
    that is not ours is answered with the error page (403) before the route runs."""
    raw = (await request.body()).decode("utf-8", "replace")
    form = {k: v[-1] for k, v in urllib.parse.parse_qs(raw, keep_blank_values=True).items()}
    bad = pages.csrf_problem(form)
    if bad:
        raise Refused(pages.error(403, bad))
    return form


Form = Annotated[dict, Depends(posted_form)]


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
