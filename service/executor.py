"""The executor seam: how a claimed realisation is actually run.

The worker loop (:mod:`fraglab.service.worker`) owns the queue protocol -- claim,
heartbeat, complete, fail, release -- and hands the computation to an
:class:`Executor`, which only needs four calls:

    handle = executor.submit(key, spec)       # start running spec (non-blocking)
    outcome = executor.poll(handle, timeout)   # None while running, else an Outcome
    executor.progress(handle)                  # latest progress dict, or None
    executor.cancel(handle)                    # ask the run to stop (cooperative)

Nothing here assumes a local process pool.  ``ThreadExecutor`` (the default)
runs the engine in a thread of the worker process itself, so one worker process
is one unit of isolation: if the engine crashes the process, the supervisor
restarts it and the task comes back through its lease.  A Dask executor maps
one-to-one: ``submit`` -> ``client.submit(run_realisation, spec, key=key,
pure=False, retries=0)`` (retries stay the queue's job), ``poll`` ->
``future.done()`` / ``future.result()``, ``cancel`` -> ``future.cancel()`` plus a
``distributed.Event(key)`` that the remote progress callback checks to raise
``RunCancelled``; SQLite stays the durable source of truth (PRACTICE.md 2.5).
"""
from __future__ import annotations

import threading
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from fraglab.engine.jsonutil import jsonable
from fraglab.engine.spec import RealisationResult, RealisationSpec, RunCancelled

OK, ERROR, CANCELLED = "ok", "error", "cancelled"


@dataclass
class Outcome:
    kind: str                                   # "ok", "error" or "cancelled"
    result: RealisationResult | None = None
    error: str | None = None


class Executor(Protocol):
    def submit(self, key: str, spec: RealisationSpec) -> Any: ...
    def poll(self, handle: Any, timeout: float = 0.0) -> Outcome | None: ...
    def progress(self, handle: Any) -> dict | None: ...
    def cancel(self, handle: Any) -> None: ...
    def shutdown(self) -> None: ...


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
    """Run each submitted spec in a daemon thread of this process.

    ``fn(spec, progress=callback)`` defaults to :func:`fraglab.engine.run_realisation`;
    the callback stores the latest progress and raises ``RunCancelled`` once
    :meth:`cancel` was called.  (Tests of pure queue semantics may inject another
    ``fn``; the production path always runs the engine.)
    """

    def __init__(self, fn: Callable[..., RealisationResult] | None = None):
        self.fn = fn or _default_run

    def submit(self, key: str, spec: RealisationSpec) -> _Run:
        run = _Run(key)

        def callback(info: dict) -> None:
            run.last_progress = _jsonable(info)
            if run.cancel_event.is_set():
                raise RunCancelled(f"task {key} cancelled")

        def target() -> None:
            try:
                run.outcome = Outcome(OK, result=self.fn(spec, progress=callback))
            except RunCancelled:
                run.outcome = Outcome(CANCELLED)
            except BaseException as exc:  # noqa: BLE001 - every failure is reported to the queue
                run.outcome = Outcome(ERROR, error=format_error(exc))
            finally:
                run.done.set()

        run.thread = threading.Thread(target=target, name=f"fraglab-run-{key}", daemon=True)
        run.thread.start()
        return run

    def poll(self, handle: _Run, timeout: float = 0.0) -> Outcome | None:
        if handle.done.wait(timeout):
            return handle.outcome
        return None

    def progress(self, handle: _Run) -> dict | None:
        return handle.last_progress

    def cancel(self, handle: _Run) -> None:
        handle.cancel_event.set()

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
