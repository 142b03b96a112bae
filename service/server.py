"""``fraglab serve``: the API (uvicorn) plus N supervised workers in one command (with the
Dask executor, one supervised worker that runs every task on the cluster)."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import sqlite3
import sys

import uvicorn

from .app import assemble, build_services
from .auth import ensure_token
from .backup import Maintenance
from .config import Settings
from .db import DatabaseError
from .instance import SERVER_FILE, AlreadyServing, acquire_server_lock, server_file  # noqa: F401
from .logs import add_json_log, json_log_path
from .queue import Queue
from .schemas import API_PREFIX
from .supervisor import Supervisor

log = logging.getLogger(__name__)


def _json_log(settings: Settings) -> None:
    """JSON lines of this process and its workers in <data dir>/logs/fraglab.jsonl."""
    try:
        add_json_log(json_log_path(settings.data_dir))
    except OSError as e:
        log.warning("no JSON log file in %s: %s", settings.data_dir, e)


def client_url(host: str, port: int) -> str:
    if host in ("0.0.0.0", "", "::"):
        host = "127.0.0.1"
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}"


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # proto=IPPROTO_TCP matters: asyncio sets TCP_NODELAY only on sockets that say they are
    # TCP, and without it keep-alive responses wait ~40 ms for delayed ACKs (Nagle).
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(2048)
    sock.set_inheritable(False)
    return sock


def _check_executor(settings: Settings) -> bool:
    """False (with one line on stderr) when the Dask executor is asked for without Dask."""
    if settings.executor != "dask":
        return True
    from fraglab.engine.run.dask_cluster import require_distributed

    try:
        require_distributed()
    except ImportError as e:
        print(f"fraglab: error: --executor dask: {e}", file=sys.stderr)
        return False
    return True


def _processes(settings: Settings, n_workers: int) -> int:
    """Worker processes to supervise: with the Dask executor, one (it holds every run of the
    cluster), unless none was asked for."""
    return min(n_workers, 1) if settings.executor == "dask" else n_workers


def _executor_text(settings: Settings, n_workers: int) -> str:
    if settings.executor != "dask":
        return f"{n_workers} workers"
    where = settings.dask_scheduler or f"a LocalCluster of {settings.dask_local} processes"
    return f"Dask executor on {where}" if n_workers else "Dask executor off (--workers 0)"


def serve(
    settings: Settings,
    host: str = "127.0.0.1",
    port: int = 8000,
    n_workers: int = 2,
    log_level: str = "warning",
    out=sys.stdout,
) -> int:
    if not _check_executor(settings):
        return 1
    n_workers = _processes(settings, n_workers)
    try:  # one server per data dir (held until exit)
        lock = acquire_server_lock(settings.data_dir)
    except AlreadyServing as e:
        print(f"fraglab: error: {e}", file=sys.stderr)
        return 1
    _json_log(settings)
    try:
        return _serve_locked(settings, host, port, n_workers, log_level, out)
    finally:
        lock.close()


def _serve_locked(settings: Settings, host: str, port: int, n_workers: int, log_level: str, out) -> int:
    try:
        queue = Queue(settings.data_dir)  # creates / migrates the database
        queue.prune_workers()
    except (sqlite3.Error, DatabaseError, OSError) as e:
        print(f"fraglab: error: cannot use the database in {settings.data_dir}: {e}", file=sys.stderr)
        return 1
    token, created = ensure_token(settings.data_dir)
    try:
        sock = _bind(host, port)
    except OSError as e:
        print(f"fraglab: cannot listen on {host}:{port}: {e.strerror or e}", file=sys.stderr)
        return 1
    port = sock.getsockname()[1]
    url = client_url(host, port)
    settings.bind_host = host  # the Host header check (DNS rebinding)
    services = build_services(settings, queue)
    app = assemble(services)
    keeper = Maintenance(settings, services.store_health).start()  # checkpoint, check, snapshot
    server = uvicorn.Server(
        uvicorn.Config(app, log_level=log_level, access_log=False, timeout_graceful_shutdown=5, lifespan="off")
    )
    sup = Supervisor(settings, n_workers)
    stopping = {"n": 0}

    def on_signal(signum, frame):  # re-raised by uvicorn after its own shutdown
        stopping["n"] += 1
        if stopping["n"] > 1:
            sup.hurry()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    sup.start()
    sf = server_file(settings.data_dir)
    tmp = sf.with_name(f".{SERVER_FILE}.{os.getpid()}")
    tmp.write_text(
        json.dumps(
            {
                "url": url,
                "pid": os.getpid(),
                "host": host,
                "port": port,
                "workers": n_workers,
                "executor": settings.executor,
            }
        )
    )
    os.replace(tmp, sf)
    print(
        f"fraglab service running at {url}/  (web pages; API at {url}{API_PREFIX}, "
        f"{_executor_text(settings, n_workers)}, data in {settings.data_dir})",
        file=out,
    )
    print(f"token{' (new)' if created else ''}: {token}", file=out)
    print(f"    export FRAGLAB_URL={url} FRAGLAB_TOKEN={token}", file=out, flush=True)
    try:
        server.run(sockets=[sock])
    finally:
        log.info("stopping workers (draining)")
        sup.stop()
        keeper.stop()  # the last checkpoint: the WAL is emptied
        try:
            if json.loads(sf.read_text()).get("pid") == os.getpid():
                sf.unlink()
        except (OSError, ValueError):
            pass
        queue.close()
    return 0


def run_workers(settings: Settings, n_workers: int = 1, out=sys.stdout) -> int:
    """``fraglab worker``: N more supervised workers on this machine (no API)."""
    if not _check_executor(settings):
        return 1
    n_workers = _processes(settings, n_workers)
    try:
        Queue(settings.data_dir).close()
    except (sqlite3.Error, DatabaseError, OSError) as e:
        print(f"fraglab: error: cannot use the database in {settings.data_dir}: {e}", file=sys.stderr)
        return 1
    _json_log(settings)
    sup = Supervisor(settings, n_workers)
    stopping = {"n": 0}
    import threading

    done = threading.Event()

    def on_signal(signum, frame):
        stopping["n"] += 1
        if stopping["n"] > 1:
            sup.hurry()
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    sup.start()
    print(
        f"fraglab: {_executor_text(settings, n_workers)} on {settings.data_dir} (starting once the kernels "
        "are warm); SIGTERM or Ctrl-C drains",
        file=out,
        flush=True,
    )
    while not done.wait(1.0):
        pass
    sup.stop()
    return 0
