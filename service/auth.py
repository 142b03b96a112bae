"""The write token: created on first start in the data directory, as Jupyter does.

The token lives in ``<data dir>/token`` (mode 0600).  ``fraglab token`` shows it,
``fraglab token --rotate`` replaces it; a running server notices the new file at
once (the file's mtime is checked on every request).
"""
from __future__ import annotations

import hmac
import os
import secrets
import threading
from pathlib import Path

TOKEN_FILE = "token"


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


class TokenChecker:
    """Compares a presented token with the one on disk (re-read when the file changes)."""

    def __init__(self, data_dir: str | os.PathLike):
        self.path = token_path(data_dir)
        self._lock = threading.Lock()
        self._mtime: tuple[int, int, int] | None = None
        self._token = ""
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

    def check(self, presented: str | None) -> bool:
        tok = self.current()
        return bool(tok) and presented is not None and hmac.compare_digest(presented.encode(), tok.encode())
