"""A small HTTP client of the sweep service (used by the CLI; usable from scripts).

The server URL comes from the argument, else ``FRAGLAB_URL``, else the
``server.json`` that a running ``fraglab serve`` keeps in its data directory (trusted
only while that server holds the data directory's lock, see :mod:`.instance`).  There
is no default URL: a client that found no server refuses to guess.

The token: the argument or ``FRAGLAB_TOKEN`` (given explicitly: sent to the URL in use),
else the data directory's ``token`` file, which goes **only** to the server that data
directory names while it is live (its ``server.json`` under a held lock, whether the URL
came from there or was given and is the same).  A listener that took the port of a server
that stopped never sees that token.  Writes carry the token; reads carry none unless the
server asks for it (a 401), then they are sent once more with it.

Every answer is checked before it is used: JSON of the shape the client reads
(:mod:`.answers`), an HDF5 file for ``fetch``; anything else is a :class:`ClientError` of one
line (a server of another kind or version), never a ``KeyError``, nor JSON saved as ``.h5``.

A token goes over plain ``http://`` only to a loopback server (``localhost``, 127.0.0.0/8,
``::1``); to any other host it needs ``https://`` (or ``allow_plain_http``, the CLI's
``--insecure-http``), else the request is refused before anything is sent.  A loopback
server is reached directly, never through the environment's proxies (``HTTP_PROXY``,
``ALL_PROXY``, ...), which would otherwise see its token; other hosts use them as httpx does.
"""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path
from typing import Any

import httpx
from pydantic import TypeAdapter

from . import answers
from .instance import NoServer, running_server_url
from .loopback import is_loopback
from .schemas import API_PREFIX

#: the first 8 bytes of every HDF5 file (its superblock's signature; the format writes no user block)
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


class ClientError(RuntimeError):
    """A connection or HTTP error, with a one-line message."""

    def __init__(self, message: str, status: int | None = None):
        super().__init__(message)
        self.status = status


def resolve_url(url: str | None, data_dir: str | os.PathLike | None) -> str:
    if url:
        return url.rstrip("/")
    if os.environ.get("FRAGLAB_URL"):
        return os.environ["FRAGLAB_URL"].rstrip("/")
    if data_dir is None:
        raise ClientError("no service URL: give --url or FRAGLAB_URL (or --data of a running fraglab serve)")
    try:
        return running_server_url(data_dir)
    except NoServer as e:
        raise ClientError(str(e)) from None


def _same_url(a: str, b: str) -> bool:
    ua, ub = httpx.URL(a.rstrip("/")), httpx.URL(b.rstrip("/"))
    return (ua.scheme, ua.host, ua.port or 0) == (ub.scheme, ub.host, ub.port or 0)


def resolve_token(token: str | None, data_dir: str | os.PathLike | None, url: str | None = None) -> str | None:
    """The explicit token (argument, ``FRAGLAB_TOKEN``), else the data directory's token if
    ``url`` is the live server of that data directory; else None."""
    if token:
        return token
    if os.environ.get("FRAGLAB_TOKEN"):
        return os.environ["FRAGLAB_TOKEN"]
    if data_dir is None or url is None:
        return None
    try:
        if not _same_url(url, running_server_url(data_dir)):
            return None
        return (Path(data_dir) / "token").read_text().strip() or None
    except (NoServer, OSError):
        return None


class ServiceClient:
    def __init__(
        self,
        url: str | None = None,
        token: str | None = None,
        data_dir: str | os.PathLike | None = None,
        timeout: float = 30.0,
        transport=None,
        allow_plain_http: bool = False,
    ):
        self.url = resolve_url(url, data_dir)
        self.token = resolve_token(token, data_dir, self.url)
        target = httpx.URL(self.url)
        local = is_loopback(target.host)
        #: the token would cross a network in clear text: refused (:attr:`_auth`)
        self._exposed = target.scheme != "https" and not local and not allow_plain_http
        # trust_env=False: no proxy from the environment for a loopback server (nor SSL_CERT_FILE/DIR)
        self.http = httpx.Client(
            base_url=self.url + API_PREFIX, timeout=timeout, transport=transport, trust_env=not local
        )

    @property
    def _auth(self) -> dict:
        """The token's header; a :class:`ClientError` where it would go over plain http off loopback."""
        if not self.token:
            return {}
        if self._exposed:
            raise ClientError(
                f"refusing to send the token to {self.url} over plain http, where anyone on the way can "
                "read it: use an https:// URL, or an ssh tunnel to a loopback address "
                "(or --insecure-http to send it anyway)"
            )
        return {"Authorization": f"Bearer {self.token}"}

    def close(self) -> None:
        self.http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _request(self, method: str, path: str, write: bool = False, **kw) -> httpx.Response:
        """A write carries the token; a read carries it only when the server asked (401)."""
        try:
            r = self.http.request(method, path, headers=self._auth if write else None, **kw)
            if r.status_code == 401 and not write and self.token:
                r = self.http.request(method, path, headers=self._auth, **kw)
        except httpx.ConnectError:
            raise ClientError(
                f"cannot connect to the fraglab service at {self.url} "
                "(is `fraglab serve` running? set --url or FRAGLAB_URL)"
            ) from None
        except httpx.TimeoutException:
            raise ClientError(f"the fraglab service at {self.url} did not answer in time") from None
        except httpx.HTTPError as e:
            raise ClientError(f"request to {self.url} failed: {e}") from None
        if r.status_code >= 400:
            raise ClientError(f"HTTP {r.status_code}: {_message(r)}", r.status_code)
        return r

    def _json(self, r: httpx.Response, shape: TypeAdapter) -> Any:
        """The JSON of answer ``r``, of ``shape`` (:mod:`.answers`); else a :class:`ClientError`:
        a server that answers otherwise is not the fraglab service this client knows."""
        what = f"{self.url} answered {r.request.method} {r.request.url.path}"
        ctype = r.headers.get("content-type", "").split(";")[0].strip()
        if ctype != "application/json":
            raise ClientError(f"{what} with {ctype or 'no content type'}, not JSON: is it a fraglab service?")
        try:
            return answers.checked(r.content, shape)
        except answers.UnexpectedAnswer as e:
            raise ClientError(
                f"{what} with JSON that is not a fraglab answer ({e}): is it a fraglab service?"
            ) from None

    def health(self) -> dict:
        return self._json(self._request("GET", "/health"), answers.HEALTH)

    def submit(self, body: dict) -> dict:
        return self._json(self._request("POST", "/sweeps", write=True, json=body), answers.CREATED)

    def sweeps(self, limit: int = 100) -> list[dict]:
        return self._json(self._request("GET", "/sweeps", params={"limit": limit}), answers.SWEEPS)["sweeps"]

    def sweep(self, sweep_id: str) -> dict:
        return self._json(self._request("GET", f"/sweeps/{sweep_id}"), answers.SWEEP)

    def cancel(self, sweep_id: str) -> dict:
        return self._json(self._request("POST", f"/sweeps/{sweep_id}/cancel", write=True), answers.PROGRESS)

    def delete(self, sweep_id: str) -> dict:
        """Delete a finished sweep (its owner or an admin): what it removed."""
        return self._json(self._request("DELETE", f"/sweeps/{sweep_id}", write=True), answers.REMOVED)

    def usage(self) -> dict:
        return self._json(self._request("GET", "/usage"), answers.USAGE)

    def summary(self, sweep_id: str) -> dict:
        return self._json(self._request("GET", f"/sweeps/{sweep_id}/summary"), answers.OBJECT)

    def workers(self) -> list[dict]:
        return self._json(self._request("GET", "/workers"), answers.WORKERS)["workers"]

    def fetch(self, sweep_id: str, out: str | os.PathLike, wait_s: float = 3600.0, sleep=time.sleep) -> int:
        """Download the sweep's HDF5 to ``out`` (temporary file, then rename); returns bytes.
        While the server answers 202 (export being written) retry after its Retry-After,
        for at most ``wait_s`` seconds."""
        out = Path(out)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
        deadline = time.monotonic() + wait_s
        headers: dict = {}
        try:
            while True:
                with self.http.stream("GET", f"/sweeps/{sweep_id}/results.h5", headers=headers) as r:
                    if r.status_code == 401 and self.token and not headers:
                        r.read()
                        headers = self._auth  # the server asks for the token: once more with it
                        continue
                    if r.status_code == 202:
                        r.read()
                        if time.monotonic() >= deadline:
                            raise ClientError(
                                f"the export of sweep {sweep_id} is still being written after "
                                f"{wait_s:.0f} s: try again later",
                                202,
                            )
                        try:
                            pause = float(r.headers.get("retry-after", "2"))
                        except ValueError:
                            pause = 2.0
                        sleep(max(0.0, min(pause, 30.0, deadline - time.monotonic())))
                        continue
                    return self._save(r, tmp, out)
        except httpx.ConnectError:
            raise ClientError(f"cannot connect to the fraglab service at {self.url}") from None
        except httpx.HTTPError as e:
            raise ClientError(f"download from {self.url} failed: {e}") from None
        finally:
            tmp.unlink(missing_ok=True)

    def _save(self, r: httpx.Response, tmp: Path, out: Path) -> int:
        """Write the HDF5 file answered to ``out``; an answer that is not one is a ClientError."""
        if r.status_code >= 400:
            r.read()
            raise ClientError(f"HTTP {r.status_code}: {_message(r)}", r.status_code)
        chunks = r.iter_bytes(1 << 16)
        first = next(chunks, b"")
        if not first.startswith(HDF5_SIGNATURE):
            ctype = r.headers.get("content-type", "") or "no content type"
            raise ClientError(
                f"{self.url} answered GET {r.request.url.path} with {ctype}, not an HDF5 file "
                f"(it begins {first[:40]!r}): nothing was written to {out}"
            )
        n = 0
        with open(tmp, "wb") as f:
            for chunk in itertools.chain([first], chunks):
                f.write(chunk)
                n += len(chunk)
        os.replace(tmp, out)
        return n


def _message(r: httpx.Response) -> str:
    try:
        body: Any = r.json()
    except ValueError:
        return r.text.strip()[:300] or r.reason_phrase
    if isinstance(body, dict):
        return str(body.get("message") or body.get("detail") or body)
    return str(body)[:300]
