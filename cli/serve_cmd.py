"""``fraglab serve`` and ``fraglab worker``: the service and its workers on a data directory, with the
service settings as flags (:class:`fraglab.service.config.Settings`)."""

from __future__ import annotations

import os

from .text import fail

DEFAULT_DATA = os.environ.get("FRAGLAB_DATA", "./fraglab-data")


def _add_service_settings(p, serve: bool = False):
    from fraglab.service.config import SERVE_SETTINGS, SERVICE_SETTINGS, Settings

    Settings.add_arguments(p, SERVICE_SETTINGS + (SERVE_SETTINGS if serve else ()))


def _settings(args, serve: bool = False):
    from fraglab.service.config import SERVE_SETTINGS, SERVICE_SETTINGS, Settings

    try:
        return Settings.from_args(args, SERVICE_SETTINGS + (SERVE_SETTINGS if serve else ()))
    except (ValueError, TypeError) as e:
        raise SystemExit(fail(str(e))) from None


def data_dir_ok(data_dir) -> None:
    from fraglab.service.instance import DataDirError, check_data_dir

    try:
        check_data_dir(data_dir)
    except DataDirError as e:
        raise SystemExit(fail(str(e))) from None


def cmd_serve(args) -> int:
    from fraglab.service.server import serve

    if args.workers < 0:
        return fail("--workers must be >= 0")
    settings = _settings(args, serve=True)
    data_dir_ok(settings.data_dir)
    # --log-level (every command) sets fraglab's loggers and, given explicitly, uvicorn's (default warning)
    return serve(
        settings,
        host=args.host,
        port=args.port,
        n_workers=args.workers,
        log_level=getattr(args, "log_level", None) or "warning",
    )


def cmd_worker(args) -> int:
    from fraglab.service.server import run_workers

    if args.workers < 1:
        return fail("--workers must be >= 1")
    settings = _settings(args)
    data_dir_ok(settings.data_dir)
    return run_workers(settings, n_workers=args.workers)


def register(sub) -> None:
    p = sub.add_parser(
        "serve",
        help="run the sweep service: REST API and supervised workers",
        description="Start the REST API under /api/v1 with N supervised worker processes "
        "on the SQLite store in the data directory; prints the URL and the token.",
    )
    p.add_argument("--host", default="127.0.0.1", help="listen address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="worker processes (default 2; 0 = API only; with --executor dask one worker runs the whole cluster)",
    )
    _add_service_settings(p, serve=True)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("worker", help="add worker processes on this machine to a service's data directory")
    p.add_argument("--workers", "-n", type=int, default=1, help="worker processes (default 1)")
    _add_service_settings(p)
    p.set_defaults(func=cmd_worker)
