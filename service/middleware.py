"""The ASGI middleware in front of every route: the Host check against DNS rebinding
(:class:`HostCheck`, its policy :func:`host_policy`) and the request body's size and encoding
(:class:`BodyLimit`); both answer in the API's error shape before any handler runs."""

from __future__ import annotations

from fastapi.responses import JSONResponse

from .config import Settings
from .schemas import error_response, field_error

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
                return await error_response(403, msg)(scope, receive, send)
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

    async def _read(self, receive) -> bytes | None:
        """The whole body, up to the limit (no length: chunked); None beyond it."""
        chunks, size, more = [], 0, True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                break
            chunks.append(msg.get("body", b""))
            size += len(chunks[-1])
            if size > self.limit:
                return None
            more = msg.get("more_body", False)
        return b"".join(chunks)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        charset = _charset(headers.get(b"content-type", b""))
        if charset is not None and charset not in ("utf-8", "utf8"):
            msg = f"Content-Type charset {charset!r} is not supported: send the JSON body as UTF-8"
            return await error_response(415, msg)(scope, receive, send)
        length = headers.get(b"content-length")
        too_big = error_response(413, f"request body too large: the limit is {self.limit} bytes")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                n = self.limit + 1
            if n > self.limit:
                return await too_big(scope, receive, send)
        body = await self._read(receive)
        if body is None:
            return await too_big(scope, receive, send)
        try:
            body.decode("utf-8")
            bad = b"\x00" in body
        except UnicodeDecodeError:
            bad = True
        if bad:
            msg = "body: not UTF-8 JSON: a JSON body must be UTF-8 (RFC 8259), not UTF-16, UTF-32 or Latin-1"
            return await JSONResponse(status_code=422, content=field_error("body", msg, "json_invalid"))(
                scope, receive, send
            )
        done = False

        async def replay():
            nonlocal done
            if not done:
                done = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)
