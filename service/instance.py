"""One ``fraglab serve`` per data directory, and how clients find it.

The running server holds an exclusive ``flock`` on ``<data dir>/server.lock`` for its
whole life and only then writes ``<data dir>/server.json`` (URL, pid).  So:

* a second ``fraglab serve`` on the same data directory cannot take the lock and
  refuses to start (it never writes nor deletes ``server.json``);
* a client trusts ``server.json`` only while somebody holds the lock: a file left by a
  killed server names a port that anybody may be listening on now, and the write
  token must not go there.

The lock goes away with the process (SIGKILL included); the fd is not inherited by the
worker processes (PEP 446), so an orphaned worker does not keep it.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

SERVER_FILE = "server.json"
LOCK_FILE = "server.lock"


class AlreadyServing(RuntimeError):
    """Another ``fraglab serve`` holds the data directory."""


class NoServer(RuntimeError):
    """No running ``fraglab serve`` was found for a data directory."""


class DataDirError(RuntimeError):
    """The data directory cannot be used (one line for the CLI)."""


def check_data_dir(data_dir) -> None:
    """Refuse, in one line, a data directory that cannot be one: a dangling symbolic link
    (``mkdir`` would raise FileExistsError), or a file."""
    p = Path(data_dir)
    if p.is_symlink() and not p.exists():
        raise DataDirError(
            f"the data directory {p} is a symbolic link to {os.readlink(p)}, which does not exist: "
            "create it, or give another --data"
        )
    if p.exists() and not p.is_dir():
        raise DataDirError(f"the data directory {p} is not a directory: give another --data")


def server_file(data_dir) -> Path:
    return Path(data_dir) / SERVER_FILE


def lock_file(data_dir) -> Path:
    return Path(data_dir) / LOCK_FILE


def acquire_server_lock(data_dir, wait_s: float = 2.0):
    """Take the data directory's server lock (an open file: keep it for the server's
    life); raise :class:`AlreadyServing` if another server holds it.  A client's probe
    holds a shared lock for an instant: retry for ``wait_s`` before giving up."""
    path = lock_file(data_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = open(path, "a+")
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() >= deadline:
                f.close()
                other = _describe(data_dir)
                raise AlreadyServing(
                    f"another fraglab serve is already running on {data_dir}{other}: "
                    "stop it first, or use another --data"
                ) from None
            time.sleep(0.05)
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f


def _describe(data_dir) -> str:
    try:
        info = json.loads(server_file(data_dir).read_text())
        return f" (pid {int(info['pid'])}, {info['url']})"
    except (OSError, ValueError, KeyError, TypeError):
        return ""


def server_is_running(data_dir) -> bool:
    """True while some process holds the data directory's server lock."""
    try:
        f = open(lock_file(data_dir), "r")
    except OSError:
        return False
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
        return False


def running_server_url(data_dir) -> str:
    """The URL of the ``fraglab serve`` running on ``data_dir``; :class:`NoServer` when there
    is none (no server.json, or a stale one that no live server's lock backs)."""
    sf = server_file(data_dir)
    try:
        info = json.loads(sf.read_text())
        url = str(info["url"]).rstrip("/")
    except FileNotFoundError:
        raise NoServer(
            f"no running fraglab serve found for --data {data_dir} (no {SERVER_FILE}); "
            "start one, or give --url / FRAGLAB_URL"
        ) from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise NoServer(
            f"no running fraglab serve found for --data {data_dir}: {sf} is unreadable ({e}); give --url / FRAGLAB_URL"
        ) from None
    if not server_is_running(data_dir):
        raise NoServer(
            f"no running fraglab serve found for --data {data_dir}: {sf} is stale (no server "
            f"holds {LOCK_FILE}); start one, or give --url / FRAGLAB_URL"
        )
    return url
