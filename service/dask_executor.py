"""The Dask executor: each claimed realisation runs as a future on a Dask cluster.

The worker loop (:mod:`fraglab.service.worker`) stays the one owner of the queue: it
claims as many tasks as :meth:`DaskExecutor.capacity` (the cluster's worker threads,
plus ``backlog``), renews their leases while the futures run, and stores each result
in the transaction that marks its task succeeded.  Here:

* ``submit`` -> ``client.submit(run_on_worker, spec, key=..., pure=False, retries=0)``;
  the scheduler's own re-runs after a worker death are off too
  (:func:`fraglab.engine.run.dask_cluster.connect`), so a dead worker is a failed attempt
  (``KilledWorker``) and the queue retries it.
* progress: the remote run publishes it on a topic this client subscribes to;
  ``cancel`` sets the run's ``distributed.Event``, which the remote progress callback
  reads and raises ``RunCancelled``.
* a scheduler that goes away cancels every future (reason
  ``scheduler-connection-lost``): they come back as ``LOST`` and the worker gives their
  tasks back to the queue; :meth:`available` is False until a new client connects
  (tried every :data:`RECONNECT_S` s, in a thread, so that the worker loop never waits
  for it).
* a job (:data:`fraglab.service.executor.Work`) reads and writes the data directory: it runs
  in a thread of this process (a :class:`ThreadExecutor`), never on the cluster.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from dataclasses import dataclass
from typing import Any

from fraglab.engine.run import dask_cluster
from fraglab.engine.spec import RealisationSpec, RunCancelled

from .executor import CANCELLED, ERROR, LOST, OK, Outcome, ThreadExecutor, Work, format_error

log = logging.getLogger(__name__)

RECONNECT_S = 2.0  # between attempts to reach a scheduler that is away
CAPACITY_REFRESH_S = 1.0  # the cluster's thread count is asked for at most this often
CLOSE_TIMEOUT_S = 5.0


@dataclass
class _DaskRun:
    key: str  # the Dask key, also the name of its cancel event and progress
    future: Any
    cancel_sent: bool = False


@dataclass
class _Capacity:
    threads: int = 0
    asked_at: float = -1e9


class DaskExecutor:
    """Runs specs on the cluster of the scheduler at ``scheduler``, or on a LocalCluster of
    ``local_workers`` processes started here (and closed by :meth:`shutdown`)."""

    def __init__(self, scheduler: str | None = None, local_workers: int = 0, backlog: int = 0):
        if bool(scheduler) == bool(local_workers):
            raise ValueError("DaskExecutor: give either a scheduler address or local_workers")
        self.address = scheduler or ""
        self.backlog = int(backlog)
        self.cluster = dask_cluster.local_cluster(local_workers) if local_workers else None
        self.client = None
        self._changed = threading.Event()  # set whenever a future or a local job finishes (wait)
        self._local = ThreadExecutor(finished=self._changed)  # the jobs
        self._progress: dict[str, dict | None] = {}  # latest progress of each run in flight
        self._capacity = _Capacity()
        self._next_connect = 0.0
        self._reconnecting: threading.Thread | None = None
        self._dropped = None  # a client that lost its scheduler, to close
        self._connect()

    @property
    def where(self) -> str:
        return self.cluster.scheduler_address if self.cluster is not None else self.address

    # ---- the connection -----------------------------------------------------------
    def _connect(self) -> None:
        """Close a client that lost its scheduler, connect a new one (blocks up to the
        connect timeout: after the first time, this runs in a thread of its own)."""
        old, self._dropped = self._dropped, None
        if old is not None:
            try:
                old.close(timeout=CLOSE_TIMEOUT_S)
            except Exception as exc:  # noqa: BLE001 - a client whose scheduler is gone may not close cleanly
                log.debug("closing the old client: %s", exc)
        try:
            client = dask_cluster.connect(self.cluster or self.address)
        except (OSError, TimeoutError) as exc:
            log.warning("no Dask scheduler at %s (%s); trying again every %g s", self.where, exc, RECONNECT_S)
            self._next_connect = time.monotonic() + RECONNECT_S
            return
        client.subscribe_topic(dask_cluster.PROGRESS_TOPIC, self._on_progress)
        self._capacity = _Capacity()
        self.client = client
        log.info("connected to the Dask scheduler at %s: %d worker threads", self.where, self.capacity())

    def available(self) -> bool:
        """Connected to a scheduler?  When not, a thread tries to connect every RECONNECT_S s."""
        if self.client is not None and self.client.status != "running":
            log.warning("lost the Dask scheduler at %s: the runs in flight go back to the queue", self.where)
            self._dropped, self.client = self.client, None
        busy = self._reconnecting is not None and self._reconnecting.is_alive()
        if self.client is None and not busy and time.monotonic() >= self._next_connect:
            self._reconnecting = threading.Thread(target=self._connect, name="fraglab-dask-connect", daemon=True)
            self._reconnecting.start()
        return self.client is not None

    def capacity(self) -> int:
        if self.client is None:
            return 0
        now = time.monotonic()
        if now - self._capacity.asked_at >= CAPACITY_REFRESH_S:
            try:
                self._capacity = _Capacity(dask_cluster.worker_threads(self.client), now)
            except (OSError, TimeoutError):
                return 0
        return self._capacity.threads + self.backlog

    def _on_progress(self, event) -> None:
        msg = event[1]
        if isinstance(msg, dict) and msg.get("name") in self._progress:
            self._progress[msg["name"]] = msg.get("progress")

    # ---- runs ---------------------------------------------------------------------
    def submit(self, key: str, work: RealisationSpec | Work) -> Any:
        if not isinstance(work, RealisationSpec):
            return self._local.submit(key, work)
        spec = work
        if self.client is None:
            raise RuntimeError("the Dask executor is unavailable")
        dkey = f"fraglab-{key}-{uuid.uuid4().hex[:12]}"
        self._progress[dkey] = None
        fut = self.client.submit(
            dask_cluster.run_on_worker, spec.to_dict(), dkey, spec.spec_hash(), key=dkey, pure=False, retries=0
        )
        fut.add_done_callback(lambda _f: self._changed.set())
        return _DaskRun(dkey, fut)

    def wait(self, handles: list, timeout: float) -> None:
        if not any(h.future.done() if isinstance(h, _DaskRun) else h.done.is_set() for h in handles):
            self._changed.wait(timeout)
        self._changed.clear()

    def poll(self, handle, timeout: float = 0.0) -> Outcome | None:
        if not isinstance(handle, _DaskRun):
            return self._local.poll(handle, timeout)
        if timeout and not handle.future.done():
            self.wait([handle], timeout)
        if not handle.future.done():
            return None
        outcome = self._outcome(handle.future)
        self._forget(handle)
        return outcome

    @staticmethod
    def _outcome(fut) -> Outcome:
        status = fut.status
        if status == "cancelled":
            return Outcome(LOST, error="the Dask future was cancelled (the scheduler went away)")
        try:
            return Outcome(OK, result=fut.result())
        except RunCancelled:
            return Outcome(CANCELLED)
        except Exception as exc:  # noqa: BLE001 - every failure is reported to the queue
            from distributed import KilledWorker

            if isinstance(exc, KilledWorker):
                return Outcome(ERROR, error=f"the Dask worker died running it ({exc})")
            if fut.status == "cancelled":  # lost while its result was fetched
                return Outcome(LOST, error=format_error(exc))
            return Outcome(ERROR, error=format_error(exc))

    def _forget(self, handle: _DaskRun) -> None:
        self._progress.pop(handle.key, None)
        if handle.cancel_sent and self.client is not None:
            try:
                self._event(handle).clear()
            except (OSError, TimeoutError):
                pass

    def _event(self, handle: _DaskRun):
        from distributed import Event

        return Event(dask_cluster.cancel_event_name(handle.key), client=self.client)

    def progress(self, handle) -> dict | None:
        if not isinstance(handle, _DaskRun):
            return self._local.progress(handle)
        return self._progress.get(handle.key)

    def cancel(self, handle) -> None:
        if not isinstance(handle, _DaskRun):
            return self._local.cancel(handle)
        if self.client is None or handle.cancel_sent:
            return
        try:
            self._event(handle).set()
            handle.cancel_sent = True
        except (OSError, TimeoutError) as exc:
            log.warning("could not cancel %s on the cluster: %s", handle.key, exc)

    def abandon(self, handle) -> bool:
        """Drop the future (its event stays set, so the remote run stops at its next check);
        a local job's thread cannot be dropped (False)."""
        if not isinstance(handle, _DaskRun):
            return self._local.abandon(handle)
        self._progress.pop(handle.key, None)
        try:
            handle.future.cancel()
        except Exception as exc:  # noqa: BLE001 - the scheduler may be gone; nothing is kept
            log.debug("cancelling %s: %s", handle.key, exc)
        return True

    def shutdown(self) -> None:
        if self._reconnecting is not None:
            self._reconnecting.join(dask_cluster.CONNECT_TIMEOUT_S + CLOSE_TIMEOUT_S)
        if self.client is not None:
            try:
                self.client.close(timeout=CLOSE_TIMEOUT_S)
            except Exception as exc:  # noqa: BLE001 - shutting down anyway
                log.debug("closing the client: %s", exc)
            self.client = None
        if self.cluster is not None:
            self.cluster.close(timeout=CLOSE_TIMEOUT_S)
            self.cluster = None
