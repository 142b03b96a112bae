"""The dependencies of the routes (FastAPI ``Depends``): the objects the app is assembled from, and
the two access rules of the API and the web pages.

Access: writes always need ``Authorization: Bearer <token>`` (401 otherwise): the data directory's
token (the admin) or a per-user token (:mod:`fraglab.service.auth`); a sweep's owner is the user who
submitted it.  Reads are open to clients on the loopback interface and need the token from anywhere
else (``Settings.read_auth``: "loopback" default, "all", "none"); a read may also carry the web
login's cookie.  Behind a reverse proxy on the same host, requests arrive from loopback: set
``read_auth="none"`` there (``FRAGLAB_READ_AUTH=none``).

Every dependency here is ``async``: they stat a small file and do at most one indexed read, cheaper
than the hop to the thread pool that a plain function would cost.
"""

from __future__ import annotations

from typing import Annotated, cast

from fastapi import Depends, HTTPException, Request
from starlette.datastructures import State

from .auth import Principal, TokenChecker
from .config import Settings
from .health import StoreHealth
from .loopback import is_loopback
from .middleware import parse_host
from .queue import Queue

#: the cookie of the web pages' login (service/web): the write token, HttpOnly, SameSite=Strict
TOKEN_COOKIE = "fraglab_token"


class Services(State):
    """What the app is made of, built once by :func:`fraglab.service.app.build_services` and held as
    the app's ``state`` (so ``app.state.queue`` is the app's queue)."""

    settings: Settings
    queue: Queue
    tokens: TokenChecker
    store_health: StoreHealth
    #: the Host names a request may carry (None: no check) and whether another one is refused
    allowed_hosts: frozenset[str] | None
    strict_hosts: bool
    #: the key of the web forms' CSRF tokens (one per app: a restart invalidates old forms)
    csrf_key: bytes


async def services(request: Request) -> Services:
    """The app's :class:`Services`."""
    return cast(Services, request.app.state)


Svc = Annotated[Services, Depends(services)]


def bearer(request: Request) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header, or None."""
    scheme, _, value = request.headers.get("authorization", "").partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def _unauthorised(message: str) -> HTTPException:
    return HTTPException(401, message, headers={"WWW-Authenticate": "Bearer"})


async def require_write(request: Request, svc: Svc) -> Principal:
    """Who sent the request's bearer token; 401 for a missing, wrong or revoked one."""
    presented = bearer(request)
    who = svc.tokens.identify(presented)
    if who is None:
        if svc.tokens.revoked(presented):
            raise _unauthorised("this token has been revoked: ask for a new one (`fraglab token create NAME`)")
        raise _unauthorised(
            "missing or wrong token: send 'Authorization: Bearer <token>' (the token is printed by `fraglab token`)"
        )
    return who


async def require_read(request: Request, svc: Svc) -> None:
    """401 unless the request may read: the read-auth rule (module docstring)."""
    settings, allowed = svc.settings, svc.allowed_hosts
    if settings.read_auth == "all":
        return
    host = request.client.host if request.client else ""
    local_name = allowed is None or parse_host(request.headers.get("host", "")) in allowed
    if settings.read_auth == "loopback" and is_loopback(host) and local_name:
        return
    # a read may also carry the web login's cookie (SameSite=Strict: never sent cross-site);
    # writes never accept it (the API has no CSRF token)
    if not svc.tokens.check(bearer(request) or request.cookies.get(TOKEN_COOKIE)):
        if is_loopback(host) and settings.read_auth == "loopback":
            raise _unauthorised(
                f"Host {request.headers.get('host', '')!r} is not a local name: reading "
                "needs the token (send 'Authorization: Bearer <token>', or add the name "
                "with --allowed-hosts)"
            )
        raise _unauthorised("reading from a non-loopback address needs the token: send 'Authorization: Bearer <token>'")


async def can_read(request: Request, svc: Svc) -> bool:
    """Whether the request may read (the web pages show the login form where not)."""
    try:
        await require_read(request, svc)
    except HTTPException:
        return False
    return True


Writer = Annotated[Principal, Depends(require_write)]
#: a route's ``dependencies=[Read]``: reads follow the read-auth rule
Read = Depends(require_read)
Readable = Annotated[bool, Depends(can_read)]
