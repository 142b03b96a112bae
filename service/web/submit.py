"""The submit form: the grid flags of `fraglab submit` in a web form (login + CSRF)::

    GET  /submit, POST /submit

The form becomes the REST body (:func:`form_body`), as `fraglab submit` builds it from its
flags, and goes through the API's own model and submission (:mod:`fraglab.service.writes`):
the same rules, the same messages.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse
from fraglab.engine.run.sweepgrid import grid_from_flags, parse_override
from fraglab.engine.spec import SpecError
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from ..deps import TOKEN_COOKIE, Svc
from ..schemas import SweepIn, validation_message
from ..writes import submit_sweep
from .pages import Form, PageDep, set_login_cookie

FIELDS = ("name", "H", "v0", "realisations", "seed", "L", "sound_speed", "set", "priority")
#: the form's name for each list field of the request, as the page labels it
FORM_LABELS = {"thicknesses": "H", "velocities": "v0"}

router = APIRouter(include_in_schema=False)


class FormError(ValueError):
    """A form field that cannot be turned into the REST body (with the CLI's message)."""


def _number(text: str, conv):
    """``text`` as a number of type ``conv`` (an integral float for an int), else the text itself."""
    try:
        return conv(text)
    except ValueError:
        try:
            return conv(float(text)) if conv is int and float(text).is_integer() else text
        except ValueError:
            return text


def form_body(form: dict) -> dict:
    """The REST body from the form, as `fraglab submit` builds it from its flags; values that
    are not numbers stay strings so that the API's model names them."""

    def value(key, conv):
        text = form.get(key, "").strip()
        return _number(text, conv) if text else None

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


@router.get("/submit", response_class=HTMLResponse)
async def submit_form(pages: PageDep):
    return pages.render("submit.html", {"form": {}, "message": ""})


@router.post("/submit", response_class=HTMLResponse)
async def submit(request: Request, form: Form, pages: PageDep, svc: Svc):
    kept = {k: form.get(k, "") for k in FIELDS}
    logged_in = pages.logged_in()
    # logged out, the form carries its own token field: what was typed is never lost
    token = (request.cookies.get(TOKEN_COOKIE) or "") if logged_in else str(form.get("token", "")).strip()
    who = svc.tokens.identify(token)
    if who is None:
        message = (
            "Wrong token: `fraglab token` prints the current one."
            if token
            else "Submitting a sweep needs the write token: give it below."
        )
        return pages.render("submit.html", {"form": kept, "message": message}, 401)
    try:
        model = SweepIn.model_validate(form_body(form))
    except FormError as e:
        return pages.render("submit.html", {"form": kept, "message": str(e)}, 422)
    except ValidationError as e:
        return pages.render("submit.html", {"form": kept, "message": form_message(e.errors())}, 422)
    status, content, _ = await run_in_threadpool(submit_sweep, model, who, svc)
    if status >= 400:
        return pages.render("submit.html", {"form": kept, "message": content["message"]}, status)
    resp = RedirectResponse(f"/sweeps/{content['id']}", status_code=303)
    if not logged_in:  # the token typed into the form logs in, as /login does
        set_login_cookie(request, resp, token)
    return resp
