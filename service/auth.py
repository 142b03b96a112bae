"""Tokens: the data directory's admin token and named per-user tokens.

The zero-configuration token lives in ``<data dir>/token`` (mode 0600), created on
first start as Jupyter does.  ``fraglab token`` shows it, ``fraglab token --rotate``
replaces it; a running server notices the new file at once (the file's mtime is
checked on every request).  It is the admin token, and its user is named ``admin``.

Per-user tokens (``fraglab token create NAME [--admin]``, ``list``, ``revoke NAME``)
live in the database's ``tokens`` table (:class:`fraglab.service.data.tokens.TokenTable`),
which holds only the SHA-256 of each token (32 random bytes, URL-safe base64), never
the token: it is printed once, on creation.  A request's token is hashed and looked up; the stored hash is compared
with :func:`hmac.compare_digest`.  Revoking takes effect on the next request.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path

from .data.tokens import TokenTable

TOKEN_FILE = "token"
#: the user of the data directory's token file (and the owner of sweeps made before per-user tokens)
ADMIN_NAME = "admin"
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}")


@dataclass(frozen=True)
class Principal:
    """Who a request's token belongs to."""

    name: str
    admin: bool


def token_path(data_dir: str | os.PathLike) -> Path:
    return Path(data_dir) / TOKEN_FILE


def _write(path: Path, token: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    os.replace(tmp, path)


def ensure_token(data_dir: str | os.PathLike) -> tuple[str, bool]:
    """Return ``(token, created)``; create a new random token if none exists."""
    path = token_path(data_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        return read_token(data_dir), False
    token = secrets.token_urlsafe(32)
    try:  # O_EXCL: two processes starting at once agree on one token
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return read_token(data_dir), False
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token, True


def read_token(data_dir: str | os.PathLike) -> str:
    return token_path(data_dir).read_text().strip()


def rotate_token(data_dir: str | os.PathLike) -> str:
    token = secrets.token_urlsafe(32)
    path = token_path(data_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write(path, token)
    return token


# ---- per-user tokens (hashed, in the database) ----------------------------------------------
def hash_token(token: str) -> str:
    """The stored form of a token: hex SHA-256 (the token itself has 256 random bits, so no salt
    or slow hash is needed)."""
    return hashlib.sha256(token.encode()).hexdigest()


def check_name(name: str) -> str:
    if not NAME_RE.fullmatch(name or ""):
        raise ValueError(
            f"token name {name!r}: use 1-64 letters, digits, '_', '.', '@' or '-', starting with a letter or digit"
        )
    if name == ADMIN_NAME:
        raise ValueError(f"token name {ADMIN_NAME!r} is reserved for the data directory's token (`fraglab token`)")
    return name


def create_token(table: TokenTable, name: str, admin: bool = False) -> str:
    """Create the token of user ``name`` and return it (the only time it is seen: only its
    hash is stored).  A revoked name may be given a new token; a valid one may not."""
    check_name(name)
    token = secrets.token_urlsafe(32)
    table.add(name, hash_token(token), admin)
    return token


def lookup_token(table: TokenTable, token: str) -> tuple[Principal | None, bool]:
    """``(principal, revoked)`` of a per-user token: ``(None, False)`` if unknown."""
    h = hash_token(token)
    row = table.find(h)
    if row is None or not hmac.compare_digest(row[1].encode(), h.encode()):
        return None, False
    name, _, admin, revoked_at = row
    if revoked_at is not None:
        return None, True
    return Principal(name, admin), False


class TokenChecker:
    """Who a presented token belongs to: the token file on disk (re-read when the file
    changes; the admin) or a per-user token in the database's ``table``."""

    def __init__(self, data_dir: str | os.PathLike, table: TokenTable | None = None):
        self.path = token_path(data_dir)
        self._lock = threading.Lock()
        self._mtime: tuple[int, int, int] | None = None
        self._token = ""
        self._table = table
        ensure_token(data_dir)

    def current(self) -> str:
        try:
            st = self.path.stat()
        except FileNotFoundError:
            return ""
        key = (st.st_mtime_ns, st.st_ino, st.st_size)
        with self._lock:
            if key != self._mtime:
                self._token = self.path.read_text().strip()
                self._mtime = key
            return self._token

    def identify(self, presented: str | None) -> Principal | None:
        """The user of a valid token, None for a missing, wrong or revoked one."""
        if not presented:
            return None
        tok = self.current()
        if tok and hmac.compare_digest(presented.encode(), tok.encode()):
            return Principal(ADMIN_NAME, True)
        if self._table is None or len(presented) > 256:
            return None
        return lookup_token(self._table, presented)[0]

    def revoked(self, presented: str | None) -> bool:
        """Whether ``presented`` is a revoked per-user token (for the 401's message)."""
        if not presented or self._table is None or len(presented) > 256:
            return False
        return lookup_token(self._table, presented)[1]

    def check(self, presented: str | None) -> bool:
        return self.identify(presented) is not None
