"""The assembly of the HTTP app: the one place that builds the service's objects (settings, queue,
tokens, store health) and puts the app together from its parts.

* :func:`build_services` builds the objects once; the app holds them as its ``state``
  (:class:`~.deps.Services`), and the routes receive them through :mod:`.deps`.
* :func:`create_app` includes the routers, the REST API (:mod:`.routes`) and the web pages
  (:mod:`.web`), the exception handlers (:mod:`.errors`), the schema's error model
  (:mod:`.openapi`) and the middleware (:mod:`.middleware`).
"""

from __future__ import annotations

import secrets

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles
from fraglab.engine.version import FRAGLAB_VERSION

from .auth import TokenChecker
from .config import Settings
from .deps import Services
from .errors import add_error_handlers
from .health import StoreHealth
from .middleware import BodyLimit, HostCheck, host_policy
from .openapi import route_id, use_error_model
from .queue import Queue
from .routes import results as api_results
from .routes import service as api_service
from .routes import sweeps as api_sweeps
from .routes import workers as api_workers
from .schemas import API_PREFIX
from .web import account, pages, realisation, submit
from .web import sweeps as sweep_pages
from .web import workers as worker_pages

#: the routers in the order their paths are matched (and listed in the schema)
ROUTERS = (
    api_service.router,
    api_sweeps.router,
    api_results.router,
    api_workers.router,
    sweep_pages.router,
    worker_pages.router,
    submit.router,
    account.router,
    realisation.router,
)


def build_services(settings: Settings | None = None, queue: Queue | None = None) -> Services:
    """The objects of one app (the settings from the environment and the queue of their data
    directory where not given)."""
    settings = settings or Settings.from_env()
    queue = queue or Queue(settings.data_dir)
    svc = Services()
    svc.settings, svc.queue = settings, queue
    svc.tokens = TokenChecker(settings.data_dir, queue.tokens)
    svc.store_health = StoreHealth(settings.data_dir, settings.min_free_bytes)
    svc.allowed_hosts, svc.strict_hosts = host_policy(settings)
    svc.csrf_key = secrets.token_bytes(32)
    return svc


def create_app(settings: Settings | None = None, queue: Queue | None = None) -> FastAPI:
    """The app of :func:`build_services`' objects."""
    return assemble(build_services(settings, queue))


def assemble(svc: Services) -> FastAPI:
    """The app over ``svc``: the API under ``/api/v1`` and the web pages on one origin."""
    app = FastAPI(
        title="fraglab sweep service",
        version=FRAGLAB_VERSION,
        description="Impact-fragmentation parameter sweeps: submit, watch, download HDF5.",
        generate_unique_id_function=route_id,
        openapi_url=f"{API_PREFIX}/openapi.json",
        docs_url=None,  # Swagger UI would load from a CDN: not offline
        redoc_url=None,
    )
    app.state = svc
    for router in ROUTERS:
        app.include_router(router)
    app.mount("/static", StaticFiles(directory=str(pages.HERE / "static")), name="static")
    add_error_handlers(app, svc.store_health)
    pages.add_refusal_handler(app)
    use_error_model(app)
    app.add_middleware(BodyLimit, limit=svc.settings.max_body_bytes)
    if svc.allowed_hosts is not None and svc.strict_hosts:
        app.add_middleware(HostCheck, allowed=svc.allowed_hosts)  # outermost: before anything else
    return app
