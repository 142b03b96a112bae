"""A worker: claim a task, run it through the executor, heartbeat, record the outcome.

One worker process runs one realisation at a time (numba single-threaded,
``NUMBA_NUM_THREADS=1``), so N workers use N cores.  SIGTERM (or SIGINT, or the
death of the supervising parent) makes it *drain*: it claims nothing more, lets
the running task finish within the grace period, and otherwise stops the run
and gives the task back to the queue unharmed.  A second signal stops at once
(the task is given back).  Nothing is ever half-written: a result is stored and
its task marked done in one transaction, or not at all.

Run as ``python -m fraglab.service.worker --data DIR`` (what ``fraglab serve`` and
``fraglab worker`` start).
"""
from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")   # before anything imports numba

import argparse  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

from .config import WORKER_SETTINGS, Settings  # noqa: E402
from .executor import ERROR, OK, Executor, ThreadExecutor  # noqa: E402
from .logs import setup_child_logging  # noqa: E402
from .queue import Queue, Task, worker_identity  # noqa: E402

log_ = logging.getLogger("fraglab.service.worker")     # not __name__: also run as __main__

STOP_WAIT_S = 10.0    # after cancelling a run, how long to wait for it to stop


class Worker:
    def __init__(self, settings: Settings, executor: Executor | None = None, worker_id: str | None = None,
                 parent_pid: int | None = None, queue: Queue | None = None, log=None):
        self.settings = settings
        self.executor = executor or ThreadExecutor()
        self.id = worker_id or worker_identity()
        self.parent_pid = parent_pid
        self.queue = queue or Queue(settings.data_dir)
        self.draining = threading.Event()
        self.hard_stop = threading.Event()
        self.n_run = 0            # tasks this worker ran through the executor
        self.n_done = 0           # tasks it completed (run or from the store)
        self.log = log            # None: this module's logger, the message prefixed by the worker id

    def _log(self, level: int, msg: str) -> None:
        if self.log is not None:
            self.log(msg)
        else:
            log_.log(level, "worker %s: %s", self.id, msg)

    # ---- control ------------------------------------------------------------------
    def stop(self, *_args) -> None:
        """Begin draining; a second call stops the running task at once."""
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

    # ---- main loop ------------------------------------------------------------------
    def run(self, max_tasks: int | None = None, idle_exit_s: float | None = None) -> int:
        s = self.settings
        self.queue.register_worker(self.id)
        self._log(logging.INFO, f"started (pid {os.getpid()})")
        next_reap = 0.0
        idle_since = time.monotonic()
        try:
            while not self.draining.is_set():
                if self._parent_gone():
                    self._log(logging.INFO, "supervisor is gone; draining")
                    self.draining.set()
                    break
                if max_tasks is not None and self.n_done >= max_tasks:
                    break
                task = self.queue.claim(self.id, s.lease_s)
                if task is None:
                    now = time.monotonic()
                    if now >= next_reap:
                        self.queue.reap(s.retry_backoff_s)
                        self.queue.worker_seen(self.id, "idle")
                        next_reap = now + s.reap_interval_s
                    if idle_exit_s is not None and now - idle_since > idle_exit_s:
                        break
                    self.draining.wait(s.poll_s)
                    continue
                self.process(task)
                idle_since = time.monotonic()
        finally:
            try:
                self.queue.worker_seen(self.id, "stopped")
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
            self.executor.shutdown()
            self._log(logging.INFO, f"stopped after {self.n_done} task(s)")
        return 0

    def process(self, task: Task) -> None:
        s, q = self.settings, self.queue
        try:
            spec = q.sweep_spec(task.sweep_id).point_spec(task.h, task.v0, task.realisation)
        except Exception as exc:  # noqa: BLE001
            q.fail(task, f"cannot build the realisation spec: {exc}", permanent=True)
            return
        if spec.spec_hash() != task.spec_hash:
            q.fail(task, "spec hash mismatch: this worker's engine model version differs from the one "
                         "the sweep was submitted with", permanent=True)
            return
        if q.has_result(task.spec_hash):
            if q.complete(task, None, from_store=True):
                self.n_done += 1
            return
        handle = self.executor.submit(str(task.id), spec)
        self.n_run += 1
        beat = s.heartbeat_s if s.heartbeat_s is not None else s.lease_s / 3.0    # set by Settings
        next_hb = time.monotonic() + beat
        drain_deadline = None
        lost = cancelled = give_back = overtime = False
        stop_deadline = None
        wall = s.max_task_wall_s
        wall_deadline = time.monotonic() + wall if wall > 0 else None
        while True:
            outcome = self.executor.poll(handle, timeout=min(0.2, beat / 2))
            if outcome is not None:
                break
            now = time.monotonic()
            if now >= next_hb and not lost:
                try:
                    hb = q.heartbeat(task, s.lease_s, self.executor.progress(handle))
                except Exception as exc:  # noqa: BLE001 - a busy database: try again next beat
                    self._log(logging.WARNING, f"heartbeat failed: {exc}")
                    hb = None
                next_hb = now + beat
                if hb is not None and not hb.ok:
                    self._log(logging.WARNING, f"lost the lease of task {task.id}; stopping it")
                    lost = True
                    self.executor.cancel(handle)
                    stop_deadline = now + STOP_WAIT_S
                elif hb is not None and hb.cancel_requested and not cancelled:
                    cancelled = True
                    self.executor.cancel(handle)
                    stop_deadline = now + STOP_WAIT_S
            if wall_deadline is not None and now >= wall_deadline and not overtime:
                overtime = True
                self._log(logging.WARNING, f"task {task.id} ran past max_task_wall_s = {wall:g} s; stopping it")
                self.executor.cancel(handle)
                stop_deadline = min(stop_deadline or math.inf, now + STOP_WAIT_S)
            if (self.draining.is_set() or self._parent_gone()) and not give_back:
                if drain_deadline is None:
                    self.draining.set()
                    drain_deadline = now + s.grace_s
                    self._log(logging.INFO, f"draining: task {task.id} has {s.grace_s:g} s to finish")
                if self.hard_stop.is_set() or now >= drain_deadline:
                    give_back = True
                    self.executor.cancel(handle)
                    stop_deadline = now + STOP_WAIT_S
            if stop_deadline is not None and now >= stop_deadline:
                # The run ignores cancellation: abandon it and end this process (its thread
                # cannot be killed); the supervisor starts a fresh worker.
                self._log(logging.WARNING, f"task {task.id} did not stop within {STOP_WAIT_S:g} s of cancelling; exiting")
                self.draining.set()
                outcome = None
                break
        self._record(task, outcome, lost=lost, cancelled=cancelled, give_back=give_back, overtime=overtime)

    def _record(self, task: Task, outcome, *, lost: bool, cancelled: bool, give_back: bool,
                overtime: bool = False) -> None:
        q = self.queue
        if lost:
            if outcome is not None and outcome.kind == OK:
                q.complete(task, outcome.result)      # fenced: stores the result only
            return
        if outcome is not None and outcome.kind == OK:
            if q.complete(task, outcome.result):
                self.n_done += 1
            return
        if outcome is not None and outcome.kind == ERROR:
            state = q.fail(task, outcome.error or "unknown error", backoff_s=self.settings.retry_backoff_s)
            self._log(logging.WARNING, f"task {task.id} failed ({state}): {outcome.error}")
            return
        # cancelled by us, or abandoned
        if cancelled:
            q.mark_cancelled(task)
        elif overtime:
            # a realisation is a pure function of its spec: run again, it would take as long
            wall = self.settings.max_task_wall_s
            q.fail(task, f"wall-clock limit: the run took longer than max_task_wall_s = {wall:g} s "
                         "(--max-task-wall, FRAGLAB_MAX_TASK_WALL_S) and was stopped; not retried", permanent=True)
            self._log(logging.WARNING, f"task {task.id} failed: over the wall-clock limit of {wall:g} s")
        else:
            q.release(task)
            self._log(logging.INFO, f"gave task {task.id} back to the queue")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fraglab.service.worker", description="one fraglab worker")
    Settings.add_arguments(p, WORKER_SETTINGS)
    p.add_argument("--parent-pid", type=int, default=None, help="drain when this parent process dies")
    p.add_argument("--id", default=None, help="worker id (default host:pid:random)")
    return p


def main(argv: list[str] | None = None) -> int:
    import faulthandler
    faulthandler.enable()          # a crash in compiled code leaves a Python traceback in the log
    a = build_parser().parse_args(argv)
    setup_child_logging()          # the level and JSON log file of the supervisor (environment)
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
    w = Worker(settings, worker_id=a.id, parent_pid=a.parent_pid)
    w.install_signal_handlers()
    return w.run()


if __name__ == "__main__":
    sys.exit(main())
