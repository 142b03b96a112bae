"""A worker: claim tasks, run them through the executor, heartbeat, record the outcomes.

A task is a realisation or a job (an export, a summary, a picture: :mod:`fraglab.service.jobs`);
a worker runs one job beside the realisations its executor holds, so that a page or a download
never waits for a realisation to end.  ``--kinds`` (``FRAGLAB_TASK_KINDS``) limits what it claims.

It holds as many runs as its executor has room for (``Executor.capacity``): with the
default executor one realisation at a time (numba single-threaded,
``NUMBA_NUM_THREADS=1``), so N workers use N cores; with the Dask executor as many
as the cluster has worker threads, their leases renewed here while the futures run.
SIGTERM (or SIGINT, or the death of the supervising parent) makes it *drain*: it
claims nothing more, lets the running tasks finish within the grace period, and
otherwise stops the runs and gives the tasks back to the queue unharmed.  A second
signal stops at once (the tasks are given back).  Nothing is ever half-written: a
result is stored and its task marked done in one transaction, or not at all.

A store that cannot be trusted (:mod:`fraglab.service.health`: its files removed, replaced
or truncated, a failure recorded by another process, a malformed page met by a write) is
never written: the worker claims nothing more, puts the result it has just finished in the
spool (:mod:`fraglab.service.spool`, which ``fraglab salvage`` reads) and drains.

Run as ``python -m fraglab.service.worker --data DIR`` (what ``fraglab serve`` and
``fraglab worker`` start).
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before anything imports numba

import argparse  # noqa: E402
import logging  # noqa: E402
import signal  # noqa: E402
import sqlite3  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

from fraglab.engine.version import MODEL_VERSION  # noqa: E402

from . import fingerprint, jobs  # noqa: E402
from .config import WORKER_SETTINGS, Settings  # noqa: E402
from .db import JOB_KINDS, DatabaseError  # noqa: E402
from .executor import ERROR, LOST, OK, Executor, Outcome, ThreadExecutor, make_executor  # noqa: E402
from .health import DAMAGE_MARKERS, StoreFailed, StoreHealth, recorded_failure  # noqa: E402
from .logs import setup_child_logging  # noqa: E402
from .queue import Heartbeat, Queue, ResultConflict, Task, TaskKind, WorkerState, worker_identity  # noqa: E402
from .spool import spool_result  # noqa: E402

log_ = logging.getLogger("fraglab.service.worker")  # not __name__: also run as __main__

STOP_WAIT_S = 10.0  # after cancelling a run, how long to wait for it to stop
#: exit status of a worker whose database cannot be used (EX_TEMPFAIL): restarted after a back-off
EXIT_STORAGE = 75


@dataclass
class _InFlight:
    """A claimed task whose run the executor holds, and what the worker decided about it."""

    task: Task
    handle: Any
    next_hb: float
    lost: bool = False  # the lease was lost: stop it, keep a result only in the store
    cancelled: bool = False  # its sweep was cancelled
    give_back: bool = False  # draining: stopped, to be given back to the queue
    stop_deadline: float | None = None  # after cancel(): when to stop waiting for the run
    wall_deadline: float | None = None  # when it passes max_task_wall_s (None: no limit)
    overtime: bool = False  # stopped for running past max_task_wall_s


class Worker:
    def __init__(
        self,
        settings: Settings,
        executor: Executor | None = None,
        worker_id: str | None = None,
        parent_pid: int | None = None,
        queue: Queue | None = None,
        log=None,
    ):
        self.settings = settings
        self.executor = executor or ThreadExecutor()
        self.id = worker_id or worker_identity()
        self.parent_pid = parent_pid
        self.queue = queue or Queue(settings.data_dir)
        self.health = StoreHealth(settings.data_dir, 0)
        self.store_failed: str | None = None  # why this worker stopped writing (it drains then)
        self.draining = threading.Event()
        self.hard_stop = threading.Event()
        self.runs: list[_InFlight] = []
        self.n_run = 0  # tasks this worker ran through the executor
        self.n_done = 0  # tasks it completed (run or from the store)
        self.log = log  # None: this module's logger, the message prefixed by the worker id
        self._drain_deadline: float | None = None
        self._available: bool | None = None
        self._next_claim: dict[tuple, float] = {}  # per kind group, when to look again (runs in flight)

    def _log(self, level: int, msg: str) -> None:
        if self.log is not None:
            self.log(msg)
        else:
            log_.log(level, "worker %s: %s", self.id, msg)

    # ---- control ------------------------------------------------------------------
    def stop(self, *_args) -> None:
        """Begin draining; a second call stops the running tasks at once."""
        if self.draining.is_set():
            self.hard_stop.set()
        self.draining.set()

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, self.stop)
        # Ctrl-C reaches the whole process group: a supervised worker leaves it to its
        # supervisor, which drains the workers with SIGTERM (a second Ctrl-C hurries them).
        signal.signal(signal.SIGINT, signal.SIG_IGN if self.parent_pid is not None else self.stop)

    def _parent_gone(self) -> bool:
        return self.parent_pid is not None and os.getppid() != self.parent_pid

    @property
    def _beat(self) -> float:
        s = self.settings
        return s.heartbeat_s if s.heartbeat_s is not None else s.lease_s / 3.0  # set by Settings

    # ---- main loop ------------------------------------------------------------------
    def run(self, max_tasks: int | None = None, idle_exit_s: float | None = None) -> int:
        """Claim tasks while the executor has room, tend the runs in flight, until drained
        (or ``max_tasks`` completed, or idle for ``idle_exit_s``)."""
        s = self.settings
        self.queue.register_worker(self.id)
        self._log(logging.INFO, f"started (pid {os.getpid()})")
        next_reap = 0.0
        idle_since = time.monotonic()
        try:
            while True:
                if self._parent_gone() and not self.draining.is_set():
                    self._log(logging.INFO, "supervisor is gone; draining")
                    self.draining.set()
                if self.draining.is_set() or (max_tasks is not None and self.n_done >= max_tasks):
                    if not self.runs:
                        break
                elif self._claim(max_tasks):
                    idle_since = time.monotonic()
                if self.runs:
                    self._tend()
                    idle_since = time.monotonic()
                    continue
                now = time.monotonic()
                if now >= next_reap:
                    self.queue.reap(s.retry_backoff_s)
                    self.queue.worker_seen(
                        self.id, WorkerState.UNAVAILABLE if self._available is False else WorkerState.IDLE
                    )
                    next_reap = now + s.reap_interval_s
                if idle_exit_s is not None and now - idle_since > idle_exit_s:
                    break
                self.draining.wait(s.poll_s)
        finally:
            try:
                self.queue.worker_seen(self.id, WorkerState.STOPPED)
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
            self.executor.shutdown()
            self._log(logging.INFO, f"stopped after {self.n_done} task(s)")
        return 0

    def _claim(self, max_tasks: int | None) -> int:
        """Claim and start tasks until the executor is full (or the queue is empty), and one
        job beside them (a page or a download never waits for a realisation to end); returns
        how many were claimed."""
        available = self.executor.available()
        if available != self._available:
            if not available:
                self._log(logging.WARNING, "the executor is unavailable: claiming nothing until it is back")
            elif self._available is False:
                self._log(logging.INFO, "the executor is back")
            self._available = available
            self.queue.worker_seen(self.id, WorkerState.IDLE if available else WorkerState.UNAVAILABLE)
        if not available or not self._store_sound():
            return 0
        kinds = self.settings.claim_kinds
        n_jobs = sum(r.task.kind != TaskKind.REALISATION for r in self.runs)
        slots = {
            JOB_KINDS: 1 - n_jobs,
            (TaskKind.REALISATION,): self.executor.capacity() - (len(self.runs) - n_jobs),
        }
        claimed = 0
        for group, room in slots.items():
            group = tuple(k for k in group if k in kinds)
            if not group or (self.runs and time.monotonic() < self._next_claim.get(group, 0.0)):
                continue
            if max_tasks is not None:
                room = min(room, max_tasks - self.n_done - len(self.runs))
            for _ in range(max(0, room)):
                task = self.queue.claim(self.id, self.settings.lease_s, group)
                if task is None:  # runs in flight and none of these queued: look again after poll_s
                    self._next_claim[group] = time.monotonic() + self.settings.poll_s
                    break
                self._start(task)
                claimed += 1
        return claimed

    def _start(self, task: Task) -> None:
        if task.kind != TaskKind.REALISATION:
            self._submit(task, jobs.work(task, self.queue, self.settings.data_dir))
            return
        q = self.queue
        try:
            if task.sweep_id is None or task.h is None or task.v0 is None or task.realisation is None:
                raise ValueError("a realisation task without its sweep point")
            spec = q.sweep_spec(task.sweep_id).point_spec(task.h, task.v0, task.realisation)
        except Exception as exc:  # noqa: BLE001
            q.fail(task, f"cannot build the realisation spec: {exc}", permanent=True)
            return
        if spec.spec_hash() != task.spec_hash:
            q.fail(
                task,
                "spec hash mismatch: this worker's engine model version differs from the one "
                "the sweep was submitted with",
                permanent=True,
            )
            return
        if q.has_result(task.spec_hash):
            if q.complete(task, None, from_store=True):
                self.n_done += 1
            return
        self._submit(task, spec)

    def _submit(self, task: Task, work) -> None:
        handle = self.executor.submit(str(task.id), work)
        self.n_run += 1
        now = time.monotonic()
        wall = self.settings.max_task_wall_s
        self.runs.append(_InFlight(task, handle, now + self._beat, wall_deadline=now + wall if wall > 0 else None))

    def _tend(self) -> None:
        """One round over the runs in flight: record the finished ones, heartbeat, stop
        those whose sweep was cancelled or whose lease was lost, drain."""
        self.executor.wait([r.handle for r in self.runs], timeout=min(0.2, self._beat / 2))
        for run in list(self.runs):
            outcome = self.executor.poll(run.handle, 0)
            if outcome is not None:
                self.runs.remove(run)
                self._record(run, outcome)
        now = time.monotonic()
        due = [r for r in self.runs if now >= r.next_hb and not r.lost]
        if due:
            self._heartbeat(due, now)
        self._stop_overtime(now)
        self._tend_drain(now)
        self._abandon_unstopped(now)

    def _stop_overtime(self, now: float) -> None:
        """Stop the runs past max_task_wall_s."""
        wall = self.settings.max_task_wall_s
        for r in self.runs:
            if r.wall_deadline is not None and now >= r.wall_deadline and not r.overtime:
                r.overtime = True
                self._log(logging.WARNING, f"task {r.task.id} ran past max_task_wall_s = {wall:g} s; stopping it")
                if r.stop_deadline is None:
                    self._stop(r, now)

    def _tend_drain(self, now: float) -> None:
        """Draining (SIGTERM, or the parent gone): after grace_s, or at once on a hard stop, give
        every run back."""
        if self.draining.is_set() or self._parent_gone():
            if self._drain_deadline is None:
                self.draining.set()
                self._drain_deadline = now + self.settings.grace_s
                self._log(
                    logging.INFO, f"draining: {len(self.runs)} task(s) have {self.settings.grace_s:g} s to finish"
                )
            if self.hard_stop.is_set() or now >= self._drain_deadline:
                for r in self.runs:
                    if not r.give_back:
                        r.give_back = True
                        self._stop(r, now)

    def _abandon_unstopped(self, now: float) -> None:
        """Runs that did not stop within STOP_WAIT_S of their cancel: abandoned, or this process ends."""
        for r in [r for r in self.runs if r.stop_deadline is not None and now >= r.stop_deadline]:
            self.runs.remove(r)
            if self.executor.abandon(r.handle):
                self._log(
                    logging.WARNING, f"task {r.task.id} did not stop within {STOP_WAIT_S:g} s of cancelling; abandoned"
                )
            else:
                # Its thread cannot be killed: end this process; the supervisor starts a fresh worker.
                self._log(
                    logging.WARNING, f"task {r.task.id} did not stop within {STOP_WAIT_S:g} s of cancelling; exiting"
                )
                self.draining.set()
            self._record(r, None)

    def _stop(self, run: _InFlight, now: float) -> None:
        self.executor.cancel(run.handle)
        run.stop_deadline = now + STOP_WAIT_S

    def _heartbeat(self, runs: list[_InFlight], now: float) -> None:
        beats: list[Heartbeat | None]
        try:
            beats = list(
                self.queue.heartbeat_many(
                    [(r.task, self.executor.progress(r.handle)) for r in runs], self.settings.lease_s
                )
            )
        except Exception as exc:  # noqa: BLE001 - a busy database: try again next beat
            self._log(logging.WARNING, f"heartbeat failed: {exc}")
            beats = [None] * len(runs)
        for r, hb in zip(runs, beats):
            r.next_hb = now + self._beat
            if hb is not None and not hb.ok:
                self._log(logging.WARNING, f"lost the lease of task {r.task.id}; stopping it")
                r.lost = True
                self._stop(r, now)
            elif hb is not None and hb.cancel_requested and not r.cancelled:
                r.cancelled = True
                self._stop(r, now)

    def _store_sound(self) -> bool:
        """Whether the store may be written; the first time it may not, the worker drains."""
        if self.store_failed is None:
            try:
                self.health.ensure_writable()
                return True
            except StoreFailed as e:
                self._stop_writing(str(e))
        return False

    def _stop_writing(self, why: str) -> None:
        if self.store_failed is None:
            self.store_failed = why
            self._log(logging.ERROR, f"not writing to the store any more, draining: {why}")
            self.draining.set()

    def _spool(self, task: Task, result) -> None:
        try:
            path = spool_result(self.settings.data_dir, result.spec_hash, result)
            self._log(logging.WARNING, f"task {task.id}: its result is kept in {path} for fraglab salvage")
        except OSError as e:
            self._log(logging.ERROR, f"task {task.id}: its result cannot be spooled either ({e}): it is lost")

    def _record_ok(self, run: _InFlight, outcome: Outcome) -> None:
        """A finished run: its result stored (a job's file is written) and its task succeeded."""
        q, task = self.queue, run.task
        if task.kind != TaskKind.REALISATION:
            if self._store_sound() and q.complete_job(task) and not run.lost:
                self.n_done += 1
            return
        if not self._store_sound():
            self._spool(task, outcome.result)
            return
        try:
            if q.complete(task, outcome.result) and not run.lost:  # fenced: a lost lease stores only
                self.n_done += 1
        except sqlite3.DatabaseError as e:
            if not any(m in str(e).lower() for m in DAMAGE_MARKERS):
                raise
            self.health.fail(f"a write met a damaged database: {e}")
            self._stop_writing(str(e))
            self._spool(task, outcome.result)
        except ResultConflict as e:
            self._log(logging.ERROR, f"task {task.id}: {e}")
            if not run.lost:
                q.fail(task, str(e), permanent=True)

    def _record(self, run: _InFlight, outcome: Outcome | None) -> None:
        q, task = self.queue, run.task
        if outcome is not None and outcome.kind == OK:
            self._record_ok(run, outcome)
            return
        if run.lost:
            return
        if outcome is not None and outcome.kind == ERROR:
            # a job's error is its answer (the API asks for it again later); a lost worker is retried
            job = task.kind != TaskKind.REALISATION
            state = q.fail(
                task, outcome.error or "unknown error", backoff_s=self.settings.retry_backoff_s, permanent=job
            )
            self._log(logging.WARNING, f"task {task.id} failed ({state}): {outcome.error}")
            return
        # cancelled by us, lost by the executor, or abandoned
        if run.cancelled:
            q.mark_cancelled(task)
        elif run.overtime:
            # a task is a pure function of its input: run again, it would take as long
            wall = self.settings.max_task_wall_s
            q.fail(
                task,
                f"wall-clock limit: the run took longer than max_task_wall_s = {wall:g} s "
                "(--max-task-wall, FRAGLAB_MAX_TASK_WALL_S) and was stopped; not retried",
                permanent=True,
            )
            self._log(logging.WARNING, f"task {task.id} failed: over the wall-clock limit of {wall:g} s")
        else:
            q.release(task)
            why = f" (the executor lost it: {outcome.error})" if outcome is not None and outcome.kind == LOST else ""
            self._log(logging.INFO, f"gave task {task.id} back to the queue{why}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fraglab.service.worker", description="one fraglab worker")
    Settings.add_arguments(p, WORKER_SETTINGS)
    p.add_argument("--parent-pid", type=int, default=None, help="drain when this parent process dies")
    p.add_argument("--id", default=None, help="worker id (default host:pid:random)")
    return p


def main(argv: list[str] | None = None) -> int:
    import faulthandler

    faulthandler.enable()  # a crash in compiled code leaves a Python traceback in the log
    a = build_parser().parse_args(argv)
    setup_child_logging()  # the level and JSON log file of the supervisor (environment)
    settings = Settings.from_args(a, WORKER_SETTINGS)
    if settings.worker_nice > 0:
        # Compute workers yield to the API: lower priority, and SCHED_BATCH (no wake-up
        # preemption of interactive work) where the OS has it.
        try:
            os.nice(settings.worker_nice)
            if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_BATCH"):
                os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
        except OSError:
            pass
    try:
        w = Worker(settings, executor=make_executor(settings), worker_id=a.id, parent_pid=a.parent_pid)
        w.install_signal_handlers()
        damage = recorded_failure(settings.data_dir) or w.queue.integrity_problem()
        if damage:
            log_.error(
                "worker %s: not claiming work: the store in %s cannot be trusted (%s)",
                w.id,
                settings.data_dir,
                damage,
            )
            return EXIT_STORAGE
        w.queue.register_worker(w.id)  # a full disk fails here: one line, before any engine run
        try:
            proof = fingerprint.verify()
        except fingerprint.FingerprintMismatch as e:
            log_.error("worker %s: refusing to claim work: %s", w.id, e)
            w.queue.worker_seen(w.id, WorkerState.REFUSED)
            return fingerprint.EXIT_REFUSED
        log_.info(
            "worker %s: engine %s reproduces the golden results of %s (%s)",
            w.id,
            proof.engine_digest,
            MODEL_VERSION,
            "proof found" if proof.from_proof else f"{proof.seconds:.1f} s",
        )
        rc = w.run()
        return EXIT_STORAGE if w.store_failed else rc
    except (sqlite3.Error, DatabaseError, OSError) as e:
        # a full disk, a damaged or unreadable database: one line, and the supervisor retries later
        log_.error("worker stopped: the database in %s cannot be used: %s", settings.data_dir, e)
        return EXIT_STORAGE


if __name__ == "__main__":
    sys.exit(main())
