"""What the OpenAPI schema of ``/api/v1`` says beyond FastAPI's defaults: every status of every
operation (:func:`responses`), the bearer security of reads and writes, the operation ids, and the
API's own error model in place of FastAPI's 422 (:func:`use_error_model`)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.routing import APIRoute

from .schemas import ErrorOut


def header_doc(description: str, required: bool = False) -> dict[str, Any]:
    """An integer response header of the schema (``Retry-After``)."""
    return {"description": description, "required": required, "schema": {"type": "integer", "minimum": 0}}


RETRY_AFTER = {"Retry-After": header_doc("seconds to wait before retrying")}
#: what each error status of the API means; :func:`responses` picks those a route can return
ERRORS: dict[int, dict[str, Any]] = {
    401: {
        "description": "missing, wrong or revoked token (reads need one off loopback)",
        "headers": {"WWW-Authenticate": {"description": "`Bearer`", "required": True, "schema": {"type": "string"}}},
    },
    403: {"description": "the Host header is not a name of this server (DNS rebinding guard)"},
    404: {"description": "no sweep with this id"},
    409: {"description": "the sweep still has queued or running tasks: cancel it first"},
    413: {"description": "request body above the limit (1 MiB)"},
    415: {"description": "a Content-Type charset other than UTF-8"},
    422: {"description": "invalid request: `message` names the first field and its allowed range, `detail` lists all"},
    429: {"description": "queue quota exceeded (all users, or this user)", "headers": RETRY_AFTER},
    500: {"description": "internal error (a bug), in the same JSON shape"},
    503: {
        "description": "storage error, database busy (with `Retry-After`), or writes stopped: the store "
        "cannot be trusted (a failed integrity check, its files removed, replaced or truncated)",
        "headers": RETRY_AFTER,
    },
}
#: where a POST body is checked by the body middleware before any handler: too large, another charset, not UTF-8
BODY_ERRORS = (413, 415, 422)


def responses(*codes: int, **special: str) -> dict[int | str, dict[str, Any]]:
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


def route_id(route: APIRoute) -> str:
    """The operation id: ``<tag>-<handler name>`` (``sweeps-submit_sweep``)."""
    return f"{route.tags[0]}-{route.name}" if route.tags else route.name


def use_error_model(app: FastAPI) -> None:
    """Give ``app`` FastAPI's schema with the API's own error model: FastAPI adds a 422 (its
    HTTPValidationError) to every operation with parameters; where the only parameters are path
    strings no request can fail validation, so it goes, and elsewhere the documented 422 is
    :class:`ErrorOut`."""
    generated = app.openapi

    def openapi() -> dict[str, Any]:
        schema = generated()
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
