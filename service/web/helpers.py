"""Small pure helpers of the web pages: the template filters, the (H x v0) grid of a sweep,
the same-origin test of the CSRF check and the local redirect after login."""

from __future__ import annotations

import re
import time
import urllib.parse

from fraglab.engine.textfmt import pm

from ..middleware import parse_host


def fmt_time(t) -> str:
    return "" if t is None else time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t))


def iso_time(t) -> str:
    return "" if t is None else time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def fmt_num(x, err=None, digits=3) -> str:
    """The template filter ``num``: :func:`fraglab.engine.textfmt.pm` ("–" for no number, no ±
    where the error is missing or zero)."""
    return pm(x, err, digits, missing="–")


_LOCAL_PATH = re.compile(r"/(?![/\\])[A-Za-z0-9._~!$&'()*+,;=:@%/?-]*")


def safe_next(value: str | None) -> str:
    r"""A local path to go to after login, never another site: ``//host``, ``/\host`` and
    paths with spaces or control characters (which browsers strip: ``/<TAB>/host``) give ``/``."""
    if not value or not _LOCAL_PATH.fullmatch(value):
        return "/"
    return value


DEFAULT_PORTS = {"http": 80, "https": 443}


def same_origin(origin: str, scheme: str, host_header: str) -> bool:
    """Whether an ``Origin`` header names this page's own origin: the same scheme, host and
    port (RFC 6454) as the request (its scheme and its ``Host``, default ports filled in)."""
    try:
        o = urllib.parse.urlsplit(origin)
        here = urllib.parse.urlsplit(f"{scheme}://{host_header}")
        ports = (o.port or DEFAULT_PORTS.get(o.scheme), here.port or DEFAULT_PORTS.get(scheme))
    except ValueError:
        return False
    return (
        bool(o.netloc)
        and o.scheme == scheme
        and parse_host(o.netloc) == parse_host(host_header)
        and ports[0] == ports[1]
    )
