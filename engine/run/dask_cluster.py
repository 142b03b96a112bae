"""Realisations on a Dask cluster: connecting to one, and the function its workers run.

Used by the service's Dask executor (``fraglab serve --executor dask``) and by local
sweeps on a cluster (``fraglab sweep --scheduler ADDR``).  ``distributed`` is an
optional dependency (``pip install 'fraglab[dask]'``) imported on first use only, so
the plain install never needs it.

On the workers, :func:`run_on_worker` runs :func:`fraglab.engine.run_realisation` with
one Numba thread (the kernels hold the GIL, so give each worker process one thread).
The first call in a process loads the Numba kernels with ``warm_up``, under its file
lock on the Numba cache directory, so processes that share a cold cache compile it
one at a time instead of writing it at once (which can corrupt it).  With a ``name``, the progress
callback publishes the run's progress on the topic :data:`PROGRESS_TOPIC` and raises
``RunCancelled`` once the ``distributed.Event`` :func:`cancel_event_name` ``(name)`` is set;
both are looked at every :data:`CHECK_EVERY_S` seconds at most.
"""

from __future__ import annotations

import logging
import threading
import time

from ..jsonutil import jsonable
from ..spec import RealisationSpec, RunCancelled, SpecError

log = logging.getLogger(__name__)

PROGRESS_TOPIC = "fraglab-progress"
CHECK_EVERY_S = 1.0  # most often a remote run reports progress and looks for a cancel
CONNECT_TIMEOUT_S = 10.0  # for a scheduler to answer a new client


def require_distributed():
    """The ``distributed`` module, or an ImportError that says how to install it."""
    try:
        import distributed
    except ImportError as exc:
        raise ImportError("dask.distributed is not installed: pip install 'fraglab[dask]'") from exc
    return distributed


def local_cluster(n_workers: int):
    """A ``LocalCluster`` of ``n_workers`` processes of one thread each, on loopback, without
    dashboards; its workers inherit this process's environment (NUMBA_NUM_THREADS, caches)."""
    d = require_distributed()
    return d.LocalCluster(
        n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    )


def connect(where, timeout: float = CONNECT_TIMEOUT_S):
    """A Client of the scheduler at ``where`` (an address or a cluster object), with the
    scheduler's own re-runs of tasks whose worker died turned off (retries are the
    caller's job: the service's queue, or a rerun of the sweep)."""
    d = require_distributed()
    client = d.Client(where, timeout=timeout, set_as_default=False)

    def no_reruns(dask_scheduler=None):  # a closure: pickled by value, so the scheduler
        dask_scheduler.allowed_failures = 0  # needs no fraglab to run it

    try:
        client.run_on_scheduler(no_reruns)
    except Exception as exc:  # noqa: BLE001 - a scheduler that refuses: its own setting stays
        log.warning(
            "could not set the scheduler's allowed-failures to 0 (%s): set "
            "distributed.scheduler.allowed-failures: 0 in its configuration",
            exc,
        )
    return client


def worker_threads(client) -> int:
    """Worker threads of the cluster now (the runs it can hold at once)."""
    return int(sum(client.nthreads().values()))


def cancel_event_name(name: str) -> str:
    """The ``distributed.Event`` that, once set, stops the run named ``name``."""
    return f"fraglab-cancel-{name}"


class SpecMismatch(SpecError):
    """The worker's engine gives the spec another hash: it runs another model version."""


_warm_lock = threading.Lock()
_warm = False


def _load_kernels() -> None:
    """Load (or compile) the Numba kernels once per process (``warm_up`` takes turns with
    the other processes on the cache)."""
    global _warm
    with _warm_lock:
        if not _warm:
            from .realisation import warm_up

            warm_up()
            _warm = True


class _RemoteControl:
    """The progress callback of a remote run: publishes progress, raises RunCancelled."""

    def __init__(self, name: str):
        from distributed import Event, get_worker

        self.name, self.worker = name, get_worker()
        self.event = Event(cancel_event_name(name))
        self.next_check = 0.0

    def check(self) -> None:
        try:
            cancelled = self.event.is_set()
        except OSError as exc:  # the scheduler is away: nobody can cancel, nobody collects
            log.debug("run %s: cannot reach the scheduler (%s)", self.name, exc)
            return
        if cancelled:
            raise RunCancelled(f"run {self.name} cancelled")

    def __call__(self, info: dict) -> None:
        now = time.monotonic()
        if now < self.next_check:
            return
        self.next_check = now + CHECK_EVERY_S
        self.worker.log_event(PROGRESS_TOPIC, {"name": self.name, "progress": jsonable(info, fallback=str)})
        self.check()


def run_on_worker(spec_dict: dict, name: str | None = None, spec_hash: str | None = None, strip: bool = False):
    """Run one realisation on a Dask worker (module level: workers import it by name).

    ``name``: the run's name for progress and cancellation (None: neither; the service uses
    the task's Dask key); ``spec_hash``:
    the hash the caller expects (a worker whose engine differs refuses the run);
    ``strip``: drop what a sweep file does not store (:func:`fraglab.engine.run.sweep.run_task`)."""
    from . import sweep

    sweep.limit_threads()
    _load_kernels()
    spec = RealisationSpec.from_dict(spec_dict)
    if spec_hash is not None and spec.spec_hash() != spec_hash:
        raise SpecMismatch(
            f"this Dask worker's fraglab gives the spec hash {spec.spec_hash()[:12]}, "
            f"the caller expects {spec_hash[:12]}: install the same fraglab on every worker"
        )
    control = None
    if name is not None:
        control = _RemoteControl(name)
        control.check()  # cancelled while it waited for a thread
    from .. import run_realisation  # looked up per call (tests patch it on the worker)

    result = run_realisation(spec, progress=control)
    return sweep.strip_result(result) if strip else result


__all__ = [
    "PROGRESS_TOPIC",
    "CHECK_EVERY_S",
    "require_distributed",
    "local_cluster",
    "connect",
    "worker_threads",
    "cancel_event_name",
    "run_on_worker",
    "SpecMismatch",
]
