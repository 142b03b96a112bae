"""The REST API (FastAPI) under ``/api/v1``.

Endpoints::

    GET  /api/v1/health                   liveness + queue counts (always open)
    POST /api/v1/sweeps                   submit (token)   -> 201 new, 200 existing identical sweep
    GET  /api/v1/sweeps                   list
    GET  /api/v1/sweeps/{id}              counts per state, progress, rate, ETA, running tasks, errors
    POST /api/v1/sweeps/{id}/cancel       cancel (the owner's token or an admin token; 403 otherwise)
    GET  /api/v1/sweeps/{id}/results.h5   HDF5 mass distributions (partial while running)
    GET  /api/v1/sweeps/{id}/summary      the analysis table as JSON
    GET  /api/v1/workers                  the worker registry

Access: writes always need ``Authorization: Bearer <token>`` (401 otherwise): the
data directory's token (the admin) or a per-user token (:mod:`fraglab.service.auth`);
a sweep's owner is the user who submitted it.
Reads are open to clients on the loopback interface and need the token from
anywhere else (``Settings.read_auth``: "loopback" default, "all", "none").
Behind a reverse proxy on the same host, requests arrive from loopback: set
``read_auth="none"`` there (``FRAGLAB_READ_AUTH=none``).

Every error is a JSON body :class:`ErrorOut`: ``message`` (one line naming the field and its
allowed range) and ``detail`` (the same, or for a 422 the list of ``{loc, msg, type}``).  The
OpenAPI schema documents every status of every operation (``_responses``); a 405 names all the
methods of the path and OPTIONS answers them (``allowed_methods``).  Nothing is written before a
request is fully validated.
"""

from __future__ import annotations

import asyncio
import dataclasses
import sqlite3
import time
from typing import Annotated, Any, Literal, Union

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.routing import APIRoute
from fraglab.engine.spec import (
    H_BOUND,
    SEED_LIMIT,
    V0_BOUND,
    ControlSpec,
    ImpactSpec,
    MaterialSpec,
    SampleSpec,
    SpecError,
)
from fraglab.engine.sweepgrid import SweepSpec, refuse_repeated
from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION
from pydantic import BaseModel, ConfigDict, Field, field_validator
from starlette.exceptions import HTTPException as StarletteHTTPException

from . import db
from .auth import ADMIN_NAME, Principal, TokenChecker
from .config import Settings
from .data.views import SweepView, WorkerView
from .export import ExportBusy, Exporter, export_is_valid, export_path, sweep_summary_json
from .health import StoreFailed, StoreHealth, is_transient
from .limits import LimitExceeded, check_limits
from .queue import GONE, SWEEP_STATES, CorruptResult, NotYourSweep, Queue, QuotaExceeded

API_PREFIX = "/api/v1"
LOOPBACK = {"127.0.0.1", "::1", "localhost"}
MAX_LIST_OFFSET = 1_000_000_000  # GET /sweeps?offset= (SQLite integers overflow at 2**63)

Scalar = Union[bool, int, float, str, None]
Overrides = Annotated[dict[str, Scalar], Field(default_factory=dict, max_length=64)]


def _bound(b) -> dict[str, float]:
    """pydantic Field constraints of an engine :class:`~fraglab.engine.spec.Bound`."""
    return {("gt" if b.lo_open else "ge"): b.lo, ("lt" if b.hi_open else "le"): b.hi}


#: the grid lists refuse a repeated value (``SweepIn._distinct``): the schema says so. JSON Schema compares
#: numbers by value, so 3 and 3.0 are one item there as they are for the API.
UNIQUE_ITEMS = {"uniqueItems": True}


class SweepIn(BaseModel):
    """Body of ``POST /sweeps``: a grid of thicknesses x velocities with realisations per point."""

    model_config = ConfigDict(extra="forbid")

    # strict: a JSON number only (3 or 3.0), never "3" or true
    # the bounds are those of fraglab.engine.spec (H_BOUND, V0_BOUND, SEED_LIMIT)
    thicknesses: Annotated[
        list[Annotated[float, Field(**_bound(H_BOUND), allow_inf_nan=False, strict=True)]],
        Field(min_length=1, max_length=1000, json_schema_extra=UNIQUE_ITEMS),
    ] = Field(description=f"plate thicknesses H in <d> (each {H_BOUND.text(unit=False)} and not above sample.L)")
    velocities: Annotated[
        list[Annotated[float, Field(**_bound(V0_BOUND), allow_inf_nan=False, strict=True)]],
        Field(min_length=1, max_length=1000, json_schema_extra=UNIQUE_ITEMS),
    ] = Field(description=f"impact velocities v0 in units of the sound speed c (each {V0_BOUND.text(unit=False)})")
    realisations: int = Field(ge=1, le=1_000_000, strict=True, description="realisations per (H, v0) point")
    seed: int = Field(0, ge=0, lt=SEED_LIMIT, strict=True, description="sweep seed")
    sample: Overrides
    material: Overrides
    impact: Overrides
    control: Overrides
    priority: int = Field(0, ge=-100, le=100, strict=True, description="larger runs first")
    name: str = Field("", max_length=200)

    @field_validator("thicknesses", "velocities")
    @classmethod
    def _distinct(cls, values: list[float], info) -> list[float]:
        """A grid value given twice is refused (a sweep point is one (H, v0) pair)."""
        refuse_repeated(values, info.field_name)
        return values


class HealthOut(BaseModel):
    """``GET /health``: ``ok`` (200), or ``degraded`` (503) with the reasons in ``problems``."""

    status: str
    problems: list[str]
    version: str
    model_version: str
    schema_version: int
    sweeps: int | None
    tasks: dict[str, int]
    workers: int
    executor: dict[str, Any]
    store: dict[str, Any]


class SweepCreated(BaseModel):
    id: str
    created: bool
    n_tasks: int
    state: str
    counts: dict[str, int]
    url: str


class ErrorItem(BaseModel):
    """One entry of a 422's ``detail``: where (``loc``), what (``msg``) and pydantic's ``type``."""

    loc: list[str | int]
    msg: str
    type: str
    ctx: dict[str, Any] | None = None


class ErrorOut(BaseModel):
    """The body of every error answer (4xx and 5xx, the exception handlers and the middleware alike):
    ``message`` is one line; ``detail`` is the same text, or for a 422 the list of every problem."""

    detail: str | list[ErrorItem]
    message: str


class ExportPending(BaseModel):
    """``202`` of ``GET /sweeps/{id}/results.h5``: the export is being written; retry after ``Retry-After`` s."""

    state: Literal["exporting"]
    id: str
    n_results: int
    detail: str
    message: str


def _header(description: str, required: bool = False) -> dict[str, Any]:
    return {"description": description, "required": required, "schema": {"type": "integer", "minimum": 0}}


RETRY_AFTER = {"Retry-After": _header("seconds to wait before retrying")}
#: what each error status of the API means; ``_responses`` picks those a route can return
ERRORS: dict[int, dict[str, Any]] = {
    401: {
        "description": "missing, wrong or revoked token (reads need one off loopback)",
        "headers": {"WWW-Authenticate": {"description": "`Bearer`", "required": True, "schema": {"type": "string"}}},
    },
    403: {"description": "the Host header is not a name of this server (DNS rebinding guard)"},
    404: {"description": "no sweep with this id"},
    413: {"description": "request body above the limit (1 MiB)"},
    415: {"description": "a Content-Type charset other than UTF-8"},
    422: {"description": "invalid request: `message` names the first field and its allowed range, `detail` lists all"},
    429: {"description": "queue quota exceeded (all users, or this user)", "headers": RETRY_AFTER},
    500: {"description": "internal error (a bug), in the same JSON shape"},
    503: {
        "description": "storage error, database busy (with `Retry-After`), or writes stopped after a failed "
        "integrity check",
        "headers": RETRY_AFTER,
    },
}
#: where a POST body is checked by the body middleware before any handler: too large, another charset, not UTF-8
BODY_ERRORS = (413, 415, 422)


def _responses(*codes: int, **special: str) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` for the error statuses ``codes``, each with the :class:`ErrorOut` model;
    ``special`` (``e404="..."``) replaces a status's description for this route."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in sorted({403, 500, *codes}):  # the Host check and the JSON 500 apply everywhere
        doc = {**ERRORS[code], "model": ErrorOut}
        if f"e{code}" in special:
            doc["description"] = special[f"e{code}"]
        out[code] = doc
    return out


#: the security of the operations, for the schema: writes need the bearer token, reads need it off loopback
BEARER_SCHEME = {
    "bearer": {
        "type": "http",
        "scheme": "bearer",
        "description": "the data directory's admin token or a per-user token (`fraglab token`)",
    }
}
WRITE_SECURITY: dict[str, Any] = {"security": [{"bearer": []}]}
READ_SECURITY: dict[str, Any] = {"security": [{}, {"bearer": []}]}  # {}: open on loopback (`--read-auth loopback`)


def allowed_methods(app, scope) -> list[str]:
    """The methods that the app's own routing sends to an endpoint for ``scope``'s path (Starlette
    names only the first route of the path in a 405's ``Allow``: ``POST`` for ``/sweeps``, not ``GET``)."""
    from starlette.routing import Match

    keys = (
        "type",
        "path",
        "raw_path",
        "root_path",
        "app_root_path",
        "headers",
        "query_string",
        "scheme",
        "server",
        "client",
        "http_version",
    )
    found = []
    for method in ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE"):
        probe = {k: scope[k] for k in keys if k in scope} | {"method": method}
        if any(route.matches(dict(probe))[0] == Match.FULL for route in app.router.routes):
            found.append(method)
    return found + ["OPTIONS"] if found else []


def _route_id(route: APIRoute) -> str:
    return f"{route.tags[0]}-{route.name}" if route.tags else route.name


_PART_CLASSES = {"sample": SampleSpec, "material": MaterialSpec, "impact": ImpactSpec, "control": ControlSpec}


def _normalise(part: str, values: dict) -> dict:
    """Give override values the type of their field (6 -> 6.0 for a float field), so that
    equal specs written differently hash alike."""
    types = {f.name: str(f.type) for f in dataclasses.fields(_PART_CLASSES[part])}
    out = {}
    for k, v in values.items():
        t = types.get(k, "")
        if isinstance(v, int) and not isinstance(v, bool) and t.startswith("float"):
            v = float(v)
        elif isinstance(v, float) and t.startswith("int") and v.is_integer():
            v = int(v)
        out[k] = v
    return out


#: a realisation's fields that a sweep sets through its grid, by the request field that holds them
_GRID_FIELDS = {"sample.H": "thicknesses", "impact.v0": "velocities"}


def _spec_error_field(e: SpecError) -> str:
    """The request field a SpecError is about (``e.field``; "body" where it names none)."""
    return _GRID_FIELDS.get(e.field, e.field) if e.field else "body"


def _error_content(field: str | None, msg: str, typ: str = "value_error") -> dict:
    detail = [{"loc": ["body", *field.split(".")] if field and field != "body" else ["body"], "msg": msg, "type": typ}]
    return {"detail": detail, "message": msg}


def _error(status: int, field: str | None, msg: str, typ: str = "value_error") -> JSONResponse:
    return JSONResponse(status_code=status, content=_error_content(field, msg, typ))


LOCAL_HOST_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
WILDCARD_BINDS = ("0.0.0.0", "::", "")


def parse_host(value: str) -> str | None:
    """The name of a Host header value without its port, lower case (``[::1]:80`` -> ``::1``);
    None for anything that is not ``name[:port]`` or ``[v6][:port]``."""
    v = value.strip().lower()
    if not v or any(c in v for c in "@/ \\?#"):
        return None
    if v.startswith("["):
        end = v.find("]")
        name, rest = v[1:end], v[end + 1 :]
        if end < 0 or (rest and not (rest[0] == ":" and rest[1:].isdigit())):
            return None
        return name
    if v.count(":") > 1:
        return None
    name, _, port = v.partition(":")
    if _ and not port.isdigit():
        return None
    return name.rstrip(".") or None


def host_policy(settings: Settings) -> tuple[frozenset[str] | None, bool]:
    """``(allowed Host names or None for no check, strict)``.  Strict: a request with any
    other Host is refused (403); not strict (bound to a wildcard address, whose public
    names are unknown): such a request gets no open loopback read."""
    extra = {h.strip().lower().strip("[]").rstrip(".") for h in settings.allowed_hosts.split(",") if h.strip()}
    if "*" in extra:
        return None, False
    bind = settings.bind_host
    if bind is None and not extra:
        return None, False
    allowed = set(LOCAL_HOST_NAMES) | extra
    bind = (bind or "").strip("[]").lower()
    if bind not in WILDCARD_BINDS:
        allowed.add(bind)
    return frozenset(allowed), bind not in WILDCARD_BINDS or bool(extra)


class HostCheck:
    """Refuse (403) a request whose Host is not one of the server's own names: a web page
    that rebinds its DNS name to 127.0.0.1 then cannot read the store through a browser."""

    def __init__(self, app, allowed: frozenset[str]):
        self.app, self.allowed = app, allowed

    async def __call__(self, scope, receive, send):
        if scope["type"] in ("http", "websocket"):
            raw = dict(scope.get("headers") or []).get(b"host", b"").decode("latin-1")
            if parse_host(raw) not in self.allowed:
                msg = (
                    f"Host {raw!r} is not a name of this server (DNS rebinding guard): use one of "
                    f"{', '.join(sorted(self.allowed))}, or start the server with --allowed-hosts NAME"
                )
                return await JSONResponse(status_code=403, content={"detail": msg, "message": msg})(
                    scope, receive, send
                )
        return await self.app(scope, receive, send)


def _charset(content_type: bytes) -> str | None:
    """The ``charset`` parameter of a Content-Type header value, lower case, or None."""
    for part in content_type.decode("latin-1").split(";")[1:]:
        key, _, value = part.strip().partition("=")
        if key.strip().lower() == "charset":
            return value.strip().strip('"').lower()
    return None


class BodyLimit:
    """Reject request bodies above ``limit`` bytes with 413, and bodies that are not
    UTF-8 with 422 (415 for a declared other charset), before any handler runs.

    JSON text must be UTF-8 (RFC 8259); ``json.loads(bytes)`` would otherwise guess
    UTF-16 or UTF-32.  UTF-16/32 of ASCII text is valid UTF-8 byte-wise but holds NUL
    bytes, which JSON text never contains unescaped, so a NUL is refused as well."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        charset = _charset(headers.get(b"content-type", b""))
        if charset is not None and charset not in ("utf-8", "utf8"):
            msg = f"Content-Type charset {charset!r} is not supported: send the JSON body as UTF-8"
            return await JSONResponse(status_code=415, content={"detail": msg, "message": msg})(scope, receive, send)
        length = headers.get(b"content-length")
        too_big = JSONResponse(
            status_code=413,
            content={
                "detail": f"request body too large: the limit is {self.limit} bytes",
                "message": f"request body too large: the limit is {self.limit} bytes",
            },
        )
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                n = self.limit + 1
            if n > self.limit:
                return await too_big(scope, receive, send)
        # Read it all, up to the limit (no length: chunked), check it, then replay it.
        chunks, size, more = [], 0, True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                break
            chunks.append(msg.get("body", b""))
            size += len(chunks[-1])
            if size > self.limit:
                return await too_big(scope, receive, send)
            more = msg.get("more_body", False)
        body = b"".join(chunks)
        try:
            body.decode("utf-8")
            bad = b"\x00" in body
        except UnicodeDecodeError:
            bad = True
        if bad:
            msg = "body: not UTF-8 JSON: a JSON body must be UTF-8 (RFC 8259), not UTF-16, UTF-32 or Latin-1"
            return await _error(422, "body", msg, "json_invalid")(scope, receive, send)
        done = False

        async def replay():
            nonlocal done
            if not done:
                done = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)


def validation_message(errors) -> tuple[list[dict], str]:
    """``(detail, message)`` of a 422 from pydantic's error list: the message names the
    first field and its rule (``thicknesses.0: Input should be greater than or equal to 2``).
    Shared by the API and the web submit form, so both say the same."""
    detail = []
    for e in errors:
        item: dict[str, Any] = {
            "loc": list(e.get("loc", ())),
            "msg": str(e.get("msg", "")),
            "type": str(e.get("type", "")),
        }
        ctx = e.get("ctx")
        if ctx:
            item["ctx"] = {
                k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v)) for k, v in ctx.items()
            }
        detail.append(item)
    first = detail[0] if detail else {"loc": [], "msg": "invalid request"}
    loc = ".".join(str(x) for x in first["loc"] if x != "body") or "body"
    if first.get("type") == "json_invalid":
        loc = "body"
    n = len(detail)
    more = f" (and {n - 1} more)" if n > 1 else ""
    return detail, f"{loc}: {first['msg']}{more}"


#: the cookie of the web pages' login (service/web): the write token, HttpOnly, SameSite=Strict
TOKEN_COOKIE = "fraglab_token"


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


def create_app(settings: Settings | None = None, queue: Queue | None = None) -> FastAPI:
    settings = settings or Settings.from_env()
    queue = queue or Queue(settings.data_dir)
    tokens = TokenChecker(settings.data_dir, queue.tokens)
    store_health = StoreHealth(settings.data_dir, settings.min_free_bytes)

    def bearer(request: Request) -> str | None:
        h = request.headers.get("authorization", "")
        scheme, _, value = h.partition(" ")
        return value.strip() if scheme.lower() == "bearer" and value.strip() else None

    # The auth dependencies stat a small file and do one indexed read: async, so they do not
    # cost a thread hop.
    async def require_write(request: Request) -> Principal:
        presented = bearer(request)
        who = tokens.identify(presented)
        if who is None:
            if tokens.revoked(presented):
                raise HTTPException(
                    401,
                    "this token has been revoked: ask for a new one (`fraglab token create NAME`)",
                    headers={"WWW-Authenticate": "Bearer"},
                )
            raise HTTPException(
                401,
                "missing or wrong token: send 'Authorization: Bearer <token>' "
                "(the token is printed by `fraglab token`)",
                headers={"WWW-Authenticate": "Bearer"},
            )
        return who

    allowed_hosts, strict_hosts = host_policy(settings)

    async def require_read(request: Request) -> None:
        if settings.read_auth == "all":
            return
        host = request.client.host if request.client else ""
        local_name = allowed_hosts is None or parse_host(request.headers.get("host", "")) in allowed_hosts
        if settings.read_auth == "loopback" and host in LOOPBACK and local_name:
            return
        # a read may also carry the web login's cookie (SameSite=Strict: never sent cross-site);
        # writes never accept it (the API has no CSRF token)
        if not tokens.check(bearer(request) or request.cookies.get(TOKEN_COOKIE)):
            if host in LOOPBACK and settings.read_auth == "loopback":
                raise HTTPException(
                    401,
                    f"Host {request.headers.get('host', '')!r} is not a local name: reading "
                    "needs the token (send 'Authorization: Bearer <token>', or add the name "
                    "with --allowed-hosts)",
                    headers={"WWW-Authenticate": "Bearer"},
                )
            raise HTTPException(
                401,
                "reading from a non-loopback address needs the token: send 'Authorization: Bearer <token>'",
                headers={"WWW-Authenticate": "Bearer"},
            )

    Writer = Depends(require_write)  # a parameter default: the annotations are strings here
    Read = Depends(require_read)

    app = FastAPI(
        title="fraglab sweep service",
        version=FRAGLAB_VERSION,
        description="Impact-fragmentation parameter sweeps: submit, watch, download HDF5.",
        generate_unique_id_function=_route_id,
        openapi_url=f"{API_PREFIX}/openapi.json",
        docs_url=None,
        redoc_url=None,
    )  # Swagger UI would load from a CDN: not offline
    exporter = Exporter(queue, settings.data_dir, workers=settings.export_workers)
    app.state.settings, app.state.queue, app.state.exporter = settings, queue, exporter
    app.state.store_health = store_health
    router = APIRouter(prefix=API_PREFIX)

    def get_or_404(sweep_id: str) -> SweepView:
        view = queue.get_sweep(sweep_id)
        if view is None:
            raise HTTPException(404, f"no sweep with id {sweep_id!r}")
        return view

    @router.get(
        "/health",
        tags=["service"],
        response_model=HealthOut,
        responses={
            **_responses(),
            503: {
                "model": HealthOut | ErrorOut,
                "description": "degraded: see `problems` (HealthOut); a database error that /health itself "
                "meets is the error shape",
            },
        },
    )
    def health():  # in the thread pool: the write probe may wait a moment for the write lock
        problems: list[str] = []
        n_sweeps: int | None = None
        tasks: dict[str, int] = {}
        workers: list[WorkerView] = []
        try:
            stats = queue.stats()
            n_sweeps, tasks = stats.sweeps, stats.tasks.to_json()
            workers = [w for w in queue.list_workers(stale_s=settings.worker_stale_s) if w.state not in GONE]
        except sqlite3.DatabaseError as e:
            store_health.note_error(e)
            problems.append(f"the database cannot be read: {e}")
        store = store_health.report()
        problems += store.pop("problems")
        executor = executor_health(settings, workers)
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

    @router.post(
        "/sweeps",
        tags=["sweeps"],
        status_code=201,
        response_model=SweepCreated,
        openapi_extra=WRITE_SECURITY,
        responses={
            200: {"model": SweepCreated, "description": "an identical sweep exists"},
            **_responses(
                401,
                *BODY_ERRORS,
                429,
                503,
                e403="the Host check, or resubmitting another user's cancelled or failed "
                "sweep (only its owner or an admin may)",
                e422="invalid sweep: `message` names the field and its allowed range "
                "(the schema's bounds, H <= sample.L, and the service's limits), "
                "`detail` lists every problem",
            ),
        },
    )
    def submit_sweep(body: SweepIn, request: Request, who: Principal = Writer):
        status, content, headers = submit_body(body, who)
        return JSONResponse(status_code=status, content=content, headers=headers)

    def submit_body(body: SweepIn, who: Principal | None = None) -> tuple[int, dict, dict]:
        """Validate and queue a parsed body: ``(status, JSON content, headers)``; the web
        submit form calls it too (same rules, same messages)."""

        def refuse(status, field, msg, typ="value_error", headers=None):
            return status, _error_content(field, msg, typ), headers or {}

        try:
            sweep = SweepSpec(
                thicknesses=body.thicknesses,
                velocities=body.velocities,
                realisations=body.realisations,
                seed=body.seed,
                sample=_normalise("sample", body.sample),
                material=_normalise("material", body.material),
                impact=_normalise("impact", body.impact),
                control=_normalise("control", body.control),
            )
            sweep.validate(max_realisations=settings.max_realisations, max_tasks=settings.max_tasks)
            check_limits(
                sweep,
                max_particles=settings.max_particles,
                max_task_steps=settings.max_task_steps,
                max_n_quiet=settings.max_n_quiet,
            )
        except LimitExceeded as e:
            return refuse(422, e.field, str(e))
        except SpecError as e:
            return refuse(422, _spec_error_field(e), str(e))
        except (TypeError, ValueError, OverflowError) as e:
            return refuse(422, "body", f"invalid sweep: {e}")
        try:
            store_health.ensure_writable()
            view, created = queue.submit_sweep(
                sweep,
                name=body.name,
                priority=body.priority,
                max_attempts=settings.max_attempts,
                max_open_tasks=settings.max_queued_tasks,
                owner=who.name if who else ADMIN_NAME,
                max_open_per_owner=settings.max_queued_per_user,
                admin=who.admin if who else True,
            )
        except StoreFailed as e:
            return refuse(503, "body", str(e), "storage_error")
        except QuotaExceeded as e:
            return refuse(429, "body", str(e), "quota_exceeded", {"Retry-After": "60"})
        except NotYourSweep as e:
            return refuse(403, "body", str(e), "not_owner")
        out = SweepCreated(
            id=view.id,
            created=created,
            n_tasks=view.n_tasks,
            state=view.state,
            counts=view.counts.to_json(),
            url=f"{API_PREFIX}/sweeps/{view.id}",
        )
        return (201 if created else 200), out.model_dump(), {}

    @router.get(
        "/sweeps",
        tags=["sweeps"],
        dependencies=[Read],
        openapi_extra=READ_SECURITY,
        responses=_responses(401, 422, 503, e422="a query parameter out of range: `message` names it"),
    )
    def list_sweeps(
        limit: Annotated[int, Query(ge=1, le=1000)] = 100,
        offset: Annotated[int, Query(ge=0, le=MAX_LIST_OFFSET)] = 0,
        state: Annotated[str | None, Query(pattern=f"^({'|'.join(SWEEP_STATES)})$")] = None,
    ):
        return {"sweeps": [v.to_json() for v in queue.list_sweeps(limit=limit, offset=offset, state=state)]}

    @router.get(
        "/sweeps/{sweep_id}",
        tags=["sweeps"],
        dependencies=[Read],
        openapi_extra=READ_SECURITY,
        responses=_responses(401, 404, 503),
    )
    async def get_sweep(sweep_id: str):
        # The hot polling endpoint runs on the event loop: a WAL read never waits for a
        # writer and takes well under a millisecond (a few indexed SELECTs), cheaper than
        # the hop to the thread pool.  Plain JSON types: no jsonable_encoder pass.
        return JSONResponse(get_or_404(sweep_id).to_json())

    def may_cancel(sweep_id: str, who: Principal) -> None:
        """404 for no such sweep, 403 unless ``who`` owns it or is an admin; 503 while writes are
        stopped (the database failed its check)."""
        try:
            store_health.ensure_writable()
        except StoreFailed as e:
            raise HTTPException(503, str(e)) from None
        owner = queue.sweep_owner(sweep_id)
        if owner is None:
            raise HTTPException(404, f"no sweep with id {sweep_id!r}")
        if not who.admin and owner != who.name:
            raise HTTPException(
                403,
                f"sweep {sweep_id} belongs to {owner!r}: only its owner or an admin token "
                f"may cancel it (this token is {who.name!r})",
            )

    @router.post(
        "/sweeps/{sweep_id}/cancel",
        tags=["sweeps"],
        openapi_extra=WRITE_SECURITY,
        responses=_responses(
            401,
            404,
            *BODY_ERRORS,
            503,
            e403="the sweep belongs to another user (or the Host check)",
            e422="a request body that is not UTF-8 (the body is not used)",
        ),
    )
    def cancel_sweep(sweep_id: str, who: Principal = Writer):
        may_cancel(sweep_id, who)
        view = queue.cancel_sweep(sweep_id)
        if view is None:
            raise HTTPException(404, f"no sweep with id {sweep_id!r}")
        return view.to_json()

    @router.get(
        "/sweeps/{sweep_id}/results.h5",
        tags=["sweeps"],
        dependencies=[Read],
        response_class=FileResponse,
        openapi_extra=READ_SECURITY,
        responses={
            200: {
                "content": {"application/x-hdf5": {"schema": {"type": "string", "format": "binary"}}},
                "description": "HDF5 file (docs/results-format.md)",
            },
            202: {
                "model": ExportPending,
                "headers": {"Retry-After": _header("seconds", True)},
                "description": "the export is being written: retry after `Retry-After` seconds",
            },
            **_responses(
                401,
                404,
                413,
                503,
                e413="more results than `max_export_results`",
                e500="a stored result is corrupt (set aside and computed again), or a bug",
                e503="the export cannot be written now (busy, with `Retry-After`; the "
                "exports directory; h5py missing), or a storage error",
            ),
        },
    )
    async def sweep_results(sweep_id: str):
        # On the event loop: a cached file is served at once; otherwise the export runs on
        # the exporter's own thread and this request waits for it here (no thread held)
        # for at most export_wait_s, then answers 202 "exporting" (retry).
        view = queue.get_sweep(sweep_id, detail=False)
        if view is None:
            raise HTTPException(404, f"no sweep with id {sweep_id!r}")
        _check_export_size(view)
        try:
            target = export_path(settings.data_dir, view)
        except OSError as e:
            raise HTTPException(503, f"HDF5 export failed: the exports directory cannot be used: {e}") from None
        if export_is_valid(target):
            return _h5_response(target, sweep_id)
        try:
            fut = exporter.request(sweep_id, target)
        except ExportBusy as e:
            raise HTTPException(503, str(e), headers={"Retry-After": "5"}) from None
        deadline = time.monotonic() + settings.export_wait_s
        pause = 0.005
        while not fut.done() and time.monotonic() < deadline:
            await asyncio.sleep(min(pause, max(0.0, deadline - time.monotonic())))
            pause = min(0.1, pause * 2)
        if not fut.done():
            n = view.n_results
            msg = (
                f"the HDF5 export of sweep {sweep_id} ({n} results) is being written: "
                "retry this request in a few seconds"
            )
            return JSONResponse(
                status_code=202,
                headers={"Retry-After": "2"},
                content={"state": "exporting", "id": sweep_id, "n_results": n, "detail": msg, "message": msg},
            )
        try:
            path = fut.result()
        except ImportError as e:
            raise HTTPException(503, f"HDF5 export unavailable: {e}") from None
        except OSError as e:
            raise HTTPException(503, f"HDF5 export failed: {e}") from None
        except CorruptResult as e:
            raise HTTPException(500, f"HDF5 export failed: {e}") from None
        if path is None:
            raise HTTPException(404, f"no sweep with id {sweep_id!r}")
        return _h5_response(path, sweep_id)

    def _h5_response(path, sweep_id: str) -> FileResponse:
        return FileResponse(path, media_type="application/x-hdf5", filename=f"sweep-{sweep_id}.h5")

    def _check_export_size(view: SweepView) -> None:
        n = view.n_results
        if n > settings.max_export_results:
            raise HTTPException(
                413,
                f"sweep {view.id} has {n} results, above the export limit of "
                f"{settings.max_export_results} per request (FRAGLAB_MAX_EXPORT_RESULTS)",
            )

    @router.get(
        "/sweeps/{sweep_id}/summary",
        tags=["sweeps"],
        dependencies=[Read],
        openapi_extra=READ_SECURITY,
        responses=_responses(
            401,
            404,
            413,
            503,
            e413="more results than `max_export_results`",
            e500="a stored result is corrupt (set aside and computed again), or a bug",
        ),
    )
    def sweep_summary(sweep_id: str):
        view = queue.get_sweep(sweep_id, detail=False)
        if view is not None:
            _check_export_size(view)
        try:
            out = sweep_summary_json(queue, sweep_id, settings.data_dir)
        except ImportError as e:
            raise HTTPException(503, f"analysis unavailable: {e}") from None
        except CorruptResult as e:
            raise HTTPException(500, f"summary failed: {e}") from None
        except OSError as e:
            raise HTTPException(503, f"summary failed: the exports directory cannot be used: {e}") from None
        if out is None:
            raise HTTPException(404, f"no sweep with id {sweep_id!r}")
        return out

    @router.get("/docs", include_in_schema=False)
    async def no_docs_ui():
        msg = (
            f"no interactive API docs here: Swagger UI loads from a CDN, which needs the internet; the OpenAPI "
            f"schema is at {API_PREFIX}/openapi.json (open it with any OpenAPI viewer)"
        )
        return JSONResponse(status_code=404, content={"detail": msg, "message": msg})

    @router.get(
        "/workers", tags=["service"], dependencies=[Read], openapi_extra=READ_SECURITY, responses=_responses(401, 503)
    )
    def list_workers():
        return {"workers": [w.to_json() for w in queue.list_workers(stale_s=settings.worker_stale_s)]}

    app.include_router(router)
    # what the web pages (service/web) share with the API: one auth, one submit path
    app.state.tokens, app.state.require_read, app.state.submit_body = tokens, require_read, submit_body
    app.state.may_cancel = may_cancel
    from .web import mount_web  # the pages: /, /sweeps/{id}, /workers, /submit, /login

    mount_web(app)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        detail, message = validation_message(exc.errors())
        return JSONResponse(status_code=422, content={"detail": detail, "message": message})

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        headers = getattr(exc, "headers", None)
        if exc.status_code == 405:
            # Starlette's 405 names only the first route of the path ("Allow: POST" on /sweeps): name them all
            allow = ", ".join(allowed_methods(request.app, request.scope))
            if request.method == "OPTIONS":  # OPTIONS asks which methods the path has: that is the answer
                return Response(status_code=204, headers={"Allow": allow})
            msg = f"method {request.method} is not allowed on {request.url.path}: use {allow}"
            return JSONResponse(status_code=405, content={"detail": msg, "message": msg}, headers={"Allow": allow})
        return JSONResponse(
            status_code=exc.status_code, content={"detail": exc.detail, "message": str(exc.detail)}, headers=headers
        )

    @app.exception_handler(sqlite3.DatabaseError)
    async def db_error(request: Request, exc: sqlite3.DatabaseError):
        text = str(exc)
        if isinstance(exc, (sqlite3.IntegrityError, sqlite3.ProgrammingError)):  # a bug, not the storage
            return await internal_error(request, exc)
        if is_transient(exc):  # transient: a retry may succeed
            return JSONResponse(
                status_code=503,
                headers={"Retry-After": "1"},
                content={"detail": f"database busy: {exc}", "message": f"database busy: {exc}"},
            )
        # read-only file, disk I/O error, full disk, a damaged file: a retry would fail the same way
        await run_in_threadpool(store_health.note_error, exc)  # a damaged file stops the writes
        msg = (
            f"storage error: {text} (the database in the data directory cannot be used: check its "
            "permissions, the disk, and the server log)"
        )
        return JSONResponse(status_code=503, content={"detail": msg, "message": msg})

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception):
        # the documented JSON error shape even for a bug (Starlette still logs the traceback)
        msg = f"internal error: {type(exc).__name__}: {exc}"[:500]
        return JSONResponse(status_code=500, content={"detail": msg, "message": msg})

    generated_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        """FastAPI's schema with the API's own error model: FastAPI adds a 422 (its HTTPValidationError)
        to every operation with parameters; where the only parameters are path strings no request can
        fail validation, so it goes, and elsewhere the documented 422 is :class:`ErrorOut`."""
        schema = generated_openapi()
        for item in schema["paths"].values():
            for op in item.values():
                default = op["responses"].get("422", {}).get("content", {}).get("application/json", {})
                if default.get("schema", {}).get("$ref", "").endswith("/HTTPValidationError"):
                    if "requestBody" in op or any(
                        p["in"] != "path" or p["schema"].get("type") != "string" for p in op.get("parameters", [])
                    ):
                        default["schema"] = {"$ref": "#/components/schemas/ErrorOut"}
                    else:
                        del op["responses"]["422"]
        for name in ("HTTPValidationError", "ValidationError"):
            schema["components"]["schemas"].pop(name, None)
        schema["components"]["securitySchemes"] = BEARER_SCHEME
        return schema

    app.openapi = openapi  # type: ignore[method-assign]

    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    if allowed_hosts is not None and strict_hosts:
        app.add_middleware(HostCheck, allowed=allowed_hosts)  # outermost: before anything else
    return app
