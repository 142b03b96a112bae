"""The exception handlers of the app: every error leaves in the API's one shape
(:class:`~.schemas.ErrorOut`), a 405 names all the methods of its path and OPTIONS answers
them (:func:`allowed_methods`), and a storage error is told apart from a bug."""

from __future__ import annotations

import sqlite3

from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from .health import StoreHealth, is_transient
from .schemas import error_response, validation_message

#: the parts of a request's scope that routing looks at
_ROUTING_KEYS = (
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


def allowed_methods(app, scope) -> list[str]:
    """The methods that the app's own routing sends to an endpoint for ``scope``'s path (Starlette
    names only the first route of the path in a 405's ``Allow``: ``POST`` for ``/sweeps``, not ``GET``)."""
    found = []
    for method in ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE"):
        probe = {k: scope[k] for k in _ROUTING_KEYS if k in scope} | {"method": method}
        if any(route.matches(dict(probe))[0] == Match.FULL for route in app.router.routes):
            found.append(method)
    return found + ["OPTIONS"] if found else []


async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    detail, message = validation_message(exc.errors())
    return JSONResponse(status_code=422, content={"detail": detail, "message": message})


async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
    headers = getattr(exc, "headers", None)
    if exc.status_code == 405:
        # Starlette's 405 names only the first route of the path ("Allow: POST" on /sweeps): name them all
        allow = ", ".join(allowed_methods(request.app, request.scope))
        if request.method == "OPTIONS":  # OPTIONS asks which methods the path has: that is the answer
            return Response(status_code=204, headers={"Allow": allow})
        return error_response(
            405, f"method {request.method} is not allowed on {request.url.path}: use {allow}", {"Allow": allow}
        )
    return JSONResponse(
        status_code=exc.status_code, content={"detail": exc.detail, "message": str(exc.detail)}, headers=headers
    )


async def internal_error(request: Request, exc: Exception) -> JSONResponse:
    # the documented JSON error shape even for a bug (Starlette still logs the traceback)
    return error_response(500, f"internal error: {type(exc).__name__}: {exc}"[:500])


def database_error(store_health: StoreHealth):
    """The handler of SQLite's errors: 503 (with ``Retry-After`` when transient) for the storage,
    noted in ``store_health`` (a damaged file stops the writes); 500 for a bug."""

    async def handler(request: Request, exc: sqlite3.DatabaseError) -> JSONResponse:
        if isinstance(exc, (sqlite3.IntegrityError, sqlite3.ProgrammingError)):  # a bug, not the storage
            return await internal_error(request, exc)
        if is_transient(exc):  # transient: a retry may succeed
            return error_response(503, f"database busy: {exc}", {"Retry-After": "1"})
        # read-only file, disk I/O error, full disk, a damaged file: a retry would fail the same way
        await run_in_threadpool(store_health.note_error, exc)
        return error_response(
            503,
            f"storage error: {exc} (the database in the data directory cannot be used: check its "
            "permissions, the disk, and the server log)",
        )

    return handler


def add_error_handlers(app: FastAPI, store_health: StoreHealth) -> None:
    """Every error of ``app`` in the API's shape."""
    app.add_exception_handler(RequestValidationError, validation_error)  # type: ignore[arg-type]
    app.add_exception_handler(StarletteHTTPException, http_error)  # type: ignore[arg-type]
    app.add_exception_handler(sqlite3.DatabaseError, database_error(store_health))  # type: ignore[arg-type]
    app.add_exception_handler(Exception, internal_error)
