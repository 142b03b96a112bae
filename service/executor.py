"""The executor seam: how a claimed task is actually run.

The worker loop (:mod:`fraglab.service.worker`) owns the queue protocol -- claim,
heartbeat, complete, fail, release -- and hands the computation to an
:class:`Executor`:

    executor.available()                       # False: it has nowhere to run (claim nothing)
    executor.capacity()                        # runs it can hold at once now
    handle = executor.submit(key, work)        # start running a spec or a job's Work (non-blocking)
    executor.wait(handles, timeout)            # until one of them is done, at most timeout
    outcome = executor.poll(handle, timeout)   # None while running, else an Outcome
    executor.progress(handle)                  # latest progress dict, or None
    executor.cancel(handle)                    # ask the run to stop (cooperative)
    executor.abandon(handle)                   # give up on a run that ignores cancel()

Nothing here assumes a local process pool.  ``ThreadExecutor`` (the default)
runs the engine in a thread of the worker process itself, one run at a time, so one
worker process is one unit of isolation: if the engine crashes the process, the
supervisor restarts it and the task comes back through its lease.
``DaskExecutor`` (:mod:`fraglab.service.dask_executor`) runs each spec as a future on
a Dask cluster and holds as many runs as the cluster has worker threads; SQLite stays
the durable source of truth (a lost future is a task whose lease runs out, never a lost result).

A realisation is submitted as its :class:`RealisationSpec`; a job (an export, a summary, a
picture: :mod:`fraglab.service.jobs`) as its :data:`Work`, which reads and writes the data
directory and so runs in the worker process with either executor.
"""

from __future__ import annotations

import threading
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from fraglab.engine.jsonutil import jsonable
from fraglab.engine.result import RealisationResult
from fraglab.engine.spec import RealisationSpec, RunCancelled

#: Outcome kinds.  LOST: the executor lost the run through no fault of the run (e.g. the
#: Dask scheduler went away): the task goes back to the queue, the attempt not counted.
OK, ERROR, CANCELLED, LOST = "ok", "error", "cancelled", "lost"


#: a job's work: ``work(progress)`` makes the job's file; ``progress(info)`` reports (and raises
#: RunCancelled once the run is cancelled)
Work = Callable[[Callable[[dict], None]], None]


@dataclass
class Outcome:
    kind: str  # OK, ERROR, CANCELLED or LOST
    result: RealisationResult | None = None  # a realisation's (None for a job)
    error: str | None = None


class Executor(Protocol):
    def available(self) -> bool: ...
    def capacity(self) -> int: ...
    def submit(self, key: str, work: RealisationSpec | Work) -> Any: ...
    def wait(self, handles: list, timeout: float) -> None: ...
    def poll(self, handle: Any, timeout: float = 0.0) -> Outcome | None: ...
    def progress(self, handle: Any) -> dict | None: ...
    def cancel(self, handle: Any) -> None: ...
    def abandon(self, handle: Any) -> bool: ...
    def shutdown(self) -> None: ...


def make_executor(settings) -> Executor:
    """The executor of ``settings.executor``: a ThreadExecutor, or a DaskExecutor (imported
    only then: the plain install has no Dask)."""
    if settings.executor == "dask":
        from .dask_executor import DaskExecutor

        return DaskExecutor(
            scheduler=settings.dask_scheduler or None, local_workers=settings.dask_local, backlog=settings.dask_backlog
        )
    return ThreadExecutor()


def _default_run(spec, progress=None):
    from fraglab.engine import run_realisation

    return run_realisation(spec, progress=progress)


def format_error(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno} in {tb[-1].name})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


@dataclass
class _Run:
    key: str
    cancel_event: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    outcome: Outcome | None = None
    last_progress: dict | None = None
    thread: threading.Thread | None = None


class ThreadExecutor:
    """Run each submitted spec or job in a daemon thread of this process.

    A spec runs as ``fn(spec, progress=callback)``, by default
    :func:`fraglab.engine.run_realisation`, a job's work as ``work(callback)``; the callback
    stores the latest progress and raises ``RunCancelled`` once :meth:`cancel` was called.
    (Tests of pure queue semantics may inject another ``fn``; the production path always
    runs the engine.)  ``finished``: the event set whenever a run ends (its own by default).
    """

    def __init__(self, fn: Callable[..., RealisationResult] | None = None, finished: threading.Event | None = None):
        self.fn = fn or _default_run
        self._finished = finished or threading.Event()  # set whenever a run ends (wait)

    def available(self) -> bool:
        return True

    def capacity(self) -> int:
        return 1

    def submit(self, key: str, work: RealisationSpec | Work) -> _Run:
        run = _Run(key)

        def callback(info: dict) -> None:
            run.last_progress = _jsonable(info)
            if run.cancel_event.is_set():
                raise RunCancelled(f"task {key} cancelled")

        def target() -> None:
            try:
                if isinstance(work, RealisationSpec):
                    run.outcome = Outcome(OK, result=self.fn(work, progress=callback))
                else:
                    work(callback)
                    run.outcome = Outcome(OK)
            except RunCancelled:
                run.outcome = Outcome(CANCELLED)
            except BaseException as exc:  # noqa: BLE001 - every failure is reported to the queue
                run.outcome = Outcome(ERROR, error=format_error(exc))
            finally:
                run.done.set()
                self._finished.set()

        run.thread = threading.Thread(target=target, name=f"fraglab-run-{key}", daemon=True)
        run.thread.start()
        return run

    def wait(self, handles: list[_Run], timeout: float) -> None:
        if not any(h.done.is_set() for h in handles):
            self._finished.wait(timeout)
        self._finished.clear()

    def poll(self, handle: _Run, timeout: float = 0.0) -> Outcome | None:
        if handle.done.wait(timeout):
            return handle.outcome
        return None

    def progress(self, handle: _Run) -> dict | None:
        return handle.last_progress

    def cancel(self, handle: _Run) -> None:
        handle.cancel_event.set()

    def abandon(self, handle: _Run) -> bool:
        """A thread cannot be stopped: False, this process must end to be rid of it."""
        return False

    def shutdown(self) -> None:
        pass


def _scalar(v: Any) -> Any:
    """A progress value that is no JSON type: as a number if it is one, else as text."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def _jsonable(info: Any) -> dict | None:
    """A progress report as JSON (engine.jsonutil.jsonable: NaN becomes null)."""
    return jsonable(info, fallback=_scalar) if isinstance(info, dict) else None
