"""Supervised worker processes and the reaper, for ``fraglab serve`` and ``fraglab worker``.

Each worker is a separate process (``python -m fraglab.service.worker``) with
numba single-threaded.  A worker that dies is restarted (with a back-off when it
keeps dying at start-up); the task it held comes back through its lease, which
the reaper -- a thread here, and every idle worker too -- returns to the queue.
Stopping sends SIGTERM (workers drain: finish within the grace period or give
their task back) and SIGKILLs whatever is still alive after grace + a margin.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

from .config import Settings
from .fingerprint import EXIT_REFUSED
from .logs import child_env
from .queue import Queue

log_ = logging.getLogger(__name__)

WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class _Slot:
    index: int
    proc: subprocess.Popen | None = None
    started: float = 0.0
    fails: int = 0  # consecutive quick deaths
    next_start: float = 0.0


class Supervisor:
    #: the module each worker process runs (``python -m``); tests may name a wrapper of it
    worker_module = "fraglab.service.worker"

    def __init__(self, settings: Settings, n_workers: int, log=None):
        self.settings = settings
        self.n_workers = n_workers
        self.slots = [_Slot(i) for i in range(n_workers)]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.restarts = 0
        self.log = log  # None: this module's logger

    def _log(self, level: int, msg: str) -> None:
        if self.log is not None:
            self.log(msg)
        else:
            log_.log(level, msg)

    def _slot_caches(self) -> bool:
        """One Numba cache per worker slot?  Not for the Dask executor: its worker runs no
        kernel, and the cluster's workers take turns to fill a cold cache (engine.dask_cluster)."""
        return (
            bool(os.environ.get("NUMBA_CACHE_DIR"))
            and os.environ.get("FRAGLAB_SHARED_NUMBA_CACHE", "0") != "1"
            and self.settings.executor != "dask"
        )

    def _slot_cache(self, slot: _Slot) -> str:
        return os.path.join(os.environ["NUMBA_CACHE_DIR"], f"worker-{slot.index}")

    def warm_caches(self, timeout_s: float = 900.0) -> None:
        """Compile the kernels once, into the parent's Numba cache, then seed every worker
        slot's cache with a copy, so that no worker pays the compilation (about 30 s
        per kernel set; loading a warm cache takes about 1 s).

        The compilation runs in one child process with the workers' environment
        (``warm_up``: a tiny realisation); copying keeps the slots' caches separate,
        so two workers never write one cache directory (see :meth:`_spawn`).
        A failure only costs the workers their warm start (they compile themselves)."""
        if not self._slot_caches() or not self.slots:
            return
        base = os.environ["NUMBA_CACHE_DIR"]
        env = {**os.environ, **WORKER_ENV, **child_env(), "NUMBA_CACHE_DIR": base}
        cmd = [sys.executable, "-c", "from fraglab.engine.run.realisation import warm_up; warm_up()"]
        t0 = time.monotonic()
        try:
            proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL)
        except OSError as exc:
            self._log(logging.WARNING, f"kernel warm-up failed to start ({exc}); workers compile on their own")
            return
        while proc.poll() is None:
            if self._stop.wait(0.2) or time.monotonic() - t0 > timeout_s:
                proc.kill()
                proc.wait()
                if not self._stop.is_set():
                    self._log(logging.WARNING, "kernel warm-up timed out; workers compile on their own")
                return
        if proc.returncode != 0:
            self._log(
                logging.WARNING, f"kernel warm-up exited with status {proc.returncode}; workers compile on their own"
            )
            return
        entries = [e for e in os.listdir(base) if not e.startswith("worker-")]
        for slot in self.slots:
            dst = self._slot_cache(slot)
            for e in entries:
                src = os.path.join(base, e)
                if os.path.isdir(src):
                    shutil.copytree(src, os.path.join(dst, e), dirs_exist_ok=True)
                else:
                    os.makedirs(dst, exist_ok=True)
                    shutil.copy2(src, os.path.join(dst, e))
        self._log(
            logging.INFO, f"kernels warm in {time.monotonic() - t0:.1f} s; {len(self.slots)} worker caches seeded"
        )

    def _spawn(self, slot: _Slot) -> None:
        env = {**os.environ, **WORKER_ENV, **child_env()}
        # One Numba cache per worker slot: processes that write one cache directory at the
        # same time can corrupt it (parallel/gufunc entries were seen to), and a corrupt
        # entry crashes every later worker.  A slot keeps its cache across restarts; it is
        # seeded from the parent's warm cache by warm_caches().
        if self._slot_caches():
            env["NUMBA_CACHE_DIR"] = self._slot_cache(slot)
        cmd = [sys.executable, "-m", self.worker_module, *self.settings.worker_args(), "--parent-pid", str(os.getpid())]
        slot.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL)
        slot.started = time.monotonic()
        self._log(logging.INFO, f"worker slot {slot.index}: pid {slot.proc.pid}")

    def start(self) -> "Supervisor":
        """Warm the kernels and start the workers from the supervisor thread (the API
        answers meanwhile; queued tasks wait for the workers)."""
        self._thread = threading.Thread(target=self._run, name="fraglab-supervisor", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        self.warm_caches()
        if self._stop.is_set():
            return
        for slot in self.slots:
            self._spawn(slot)
        self._loop()

    def pids(self) -> list[int]:
        return [s.proc.pid for s in self.slots if s.proc is not None and s.proc.poll() is None]

    def _loop(self) -> None:
        queue = Queue(self.settings.data_dir)
        next_reap = 0.0
        while not self._stop.wait(0.25):
            now = time.monotonic()
            for slot in self.slots:
                if slot.proc is None:
                    if now >= slot.next_start and not self._stop.is_set():
                        self._spawn(slot)
                    continue
                rc = slot.proc.poll()
                if rc is None:
                    if now - slot.started > 30:
                        slot.fails = 0
                    continue
                if rc == EXIT_REFUSED:
                    self._log(
                        logging.ERROR,
                        f"worker pid {slot.proc.pid} refused to claim work: its code does not "
                        "reproduce the golden results of its MODEL_VERSION (see its log line); not restarted",
                    )
                    slot.proc = None
                    slot.next_start = float("inf")
                    continue
                slot.fails = slot.fails + 1 if now - slot.started < 10 else 0
                delay = min(30.0, 0.5 * 2 ** max(0, slot.fails - 1)) if slot.fails else 0.0
                self._log(
                    logging.WARNING,
                    f"worker pid {slot.proc.pid} exited with status {rc}; restarting"
                    + (f" in {delay:.1f} s" if delay else ""),
                )
                self._mark_exited(queue, slot.proc.pid)
                self.restarts += 1
                slot.proc = None
                slot.next_start = now + delay
            if now >= next_reap:
                try:
                    counts = queue.reap(self.settings.retry_backoff_s)
                    if counts:
                        self._log(
                            logging.INFO,
                            "reaper: expired leases -> " + ", ".join(f"{n} {s}" for s, n in counts.items()),
                        )
                except Exception as exc:  # noqa: BLE001 - keep supervising
                    self._log(logging.WARNING, f"reaper: {exc}")
                next_reap = now + self.settings.reap_interval_s
        queue.close()

    def _mark_exited(self, queue: Queue | None, pid: int) -> None:
        """/workers shows a worker that died as lost at once (a clean exit says stopped itself)."""
        own = queue is None
        try:
            if queue is None:
                queue = Queue(self.settings.data_dir)
            queue.worker_exited(pid)
        except Exception as exc:  # noqa: BLE001 - keep supervising
            self._log(logging.WARNING, f"cannot mark worker pid {pid} lost: {exc}")
        finally:
            if own and queue is not None:
                queue.close()

    def stop(self, grace_s: float | None = None) -> None:
        """SIGTERM every worker, wait for the drain, SIGKILL stragglers."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        grace = self.settings.grace_s if grace_s is None else grace_s
        procs = [s.proc for s in self.slots if s.proc is not None and s.proc.poll() is None]
        for p in procs:
            try:
                p.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace + 15.0
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self._log(logging.WARNING, f"worker pid {p.pid} did not stop in time; killing it")
                p.kill()
                p.wait()
                self._mark_exited(None, p.pid)

    def hurry(self) -> None:
        """A second SIGTERM: tell draining workers to give their tasks back now."""
        for s in self.slots:
            if s.proc is not None and s.proc.poll() is None:
                try:
                    s.proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
