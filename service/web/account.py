"""The login and logout forms (CSRF-checked) and the site icon::

GET  /login, POST /login, POST /logout, GET /favicon.ico
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse

from ..deps import TOKEN_COOKIE, Svc
from .helpers import safe_next
from .pages import Form, PageDep, set_login_cookie

router = APIRouter(include_in_schema=False)


@router.get("/login", response_class=HTMLResponse)
async def login_form(pages: PageDep, next: str = "/"):
    return pages.render("login.html", {"message": "", "next": safe_next(next)})


@router.post("/login", response_class=HTMLResponse)
async def login(request: Request, form: Form, pages: PageDep, svc: Svc):
    token = form.get("token", "").strip()
    nxt = safe_next(form.get("next"))
    if not svc.tokens.check(token):
        return pages.login("Wrong token: `fraglab token` prints the current one.", next_url=nxt)
    resp = RedirectResponse(nxt, status_code=303)
    set_login_cookie(request, resp, token)
    return resp


@router.post("/logout")
async def logout(request: Request, form: Form):
    resp = RedirectResponse("/", status_code=303)
    resp.delete_cookie(TOKEN_COOKIE, path="/", httponly=True, samesite="strict", secure=request.url.scheme == "https")
    return resp


@router.get("/favicon.ico")
async def favicon():
    return RedirectResponse("/static/favicon.svg", status_code=301)
