"""Local sweep runner: a SweepSpec on worker processes of this machine, into one HDF5 file.

``run_local_sweep(sweep, out_path, jobs=None)`` expands the grid with
:meth:`SweepSpec.tasks`, skips every realisation whose spec hash is already stored in
``out_path`` (resume), runs the rest on a ``ProcessPoolExecutor`` (spawn context: numba's
threading layer and fork do not mix; one numba thread per worker), or with
``scheduler=ADDR`` on the workers of a Dask cluster (:mod:`fraglab.engine.run.dask_cluster`),
and rewrites the file
atomically every ``checkpoint_every`` finished realisations or ``checkpoint_seconds``,
and at the end.  An interrupted sweep therefore loses at most the realisations that were
running plus those since the last checkpoint.  A checkpoint analyses again only the points
that gained realisations (:class:`~fraglab.engine.analysis.stored.TauMemo`), and the next one
waits at least ``CHECKPOINT_COST_FACTOR`` times as long as the last took, so that writing
the file never takes more than a small share of the parent's time however large it grows.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import json
import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from ..analysis.point import PointData
from ..analysis.stored import TauMemo
from ..io.results_io import read_sweep_h5
from ..result import HISTORY_COLUMNS
from ..spec import RealisationSpec, SpecError
from .results_file import write_results
from .sweepgrid import SweepSpec, load_sweep_toml

#: A checkpoint is not due before this many times the last one's duration has passed.
CHECKPOINT_COST_FACTOR = 10.0

SEED_SCHEME = (
    "seed of realisation r at (H, v0) = SeedSequence(sweep_seed, spawn_key=(round(1000 H), "
    "round(1e6 v0), r)).generate_state(2, uint32) -> 63-bit integer (fraglab.engine.run.sweepgrid)"
)


_POLL_S = 0.5  # longest the main loop blocks without looking at signals
_JOIN_S = 10.0  # longest an interrupted sweep waits for the executor's manager thread


@contextlib.contextmanager
def interrupts_deferred():
    """Hold a SIGINT that arrives inside the block until its end, then raise
    KeyboardInterrupt (main thread only: elsewhere signals cannot arrive as exceptions)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
    if caught:
        raise KeyboardInterrupt


def _exit_with_parent(parent: int, interval: float = 1.0) -> None:
    """Daemon thread of a worker: end the process once its parent is gone (re-parented),
    so a killed sweep leaves no orphan computing tasks that nobody will collect."""

    def watch():
        while os.getppid() == parent:
            time.sleep(interval)
        os._exit(1)

    threading.Thread(target=watch, name="fraglab-parent-watch", daemon=True).start()


def _stop_workers(procs, grace_s: float = 5.0) -> None:
    """End the worker processes of an interrupted sweep and reap them: SIGTERM, then
    SIGKILL for any still alive after ``grace_s``.  The workers ignore SIGINT, so an
    interrupt reaches their tasks only this way; reaping them here means the
    executor's own shutdown finds no live child to wait for."""
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    deadline = time.monotonic() + grace_s
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(grace_s)


def limit_threads() -> None:
    """One Numba thread for the realisations of this thread (numba's setting is per thread)."""
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # noqa: BLE001 - numba absent or threading layer not started: nothing to limit
        pass


def _worker_init():
    """One numba and BLAS thread per worker process; Ctrl-C is left to the parent, which
    checkpoints the file and terminates the workers; a worker ends itself if the parent dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent(os.getppid())
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    limit_threads()


def strip_result(result):
    """Drop what the sweep file does not store (energy history, break logs) before sending it back."""
    return dataclasses.replace(
        result,
        energy_history=np.zeros((0, len(HISTORY_COLUMNS))),
        break_step=np.zeros(0, np.int64),
        break_beam=np.zeros(0, np.int64),
        break_mode=np.zeros(0, np.int8),
    )


def run_task(spec_dict: dict):
    """Worker entry: run one realisation from its spec dict (a module-level, picklable function)."""
    from .. import run_realisation

    spec = RealisationSpec.from_dict(spec_dict)
    return strip_result(run_realisation(spec))


class _ProcessPool:
    """The realisations of a sweep on ``jobs`` processes of this machine."""

    def __init__(self, jobs: int, n_tasks: int):
        from .realisation import warm_up

        warm_up()  # compile once here: the workers then only read Numba's cache
        self.window = 2 * jobs
        self.ex = cf.ProcessPoolExecutor(
            max_workers=min(jobs, n_tasks), mp_context=mp.get_context("spawn"), initializer=_worker_init
        )

    def submit(self, spec_dict: dict) -> cf.Future:
        return self.ex.submit(run_task, spec_dict)

    def close(self, interrupted: bool) -> None:
        if not interrupted:
            self.ex.shutdown(wait=True)
            return
        # The executor cancels its queued futures itself (cancel_futures): a future cancelled
        # from outside would make its manager thread fail (InvalidStateError) when it marks
        # the pending futures broken after the workers are stopped.
        procs = list((getattr(self.ex, "_processes", None) or {}).values())
        manager = getattr(self.ex, "_executor_manager_thread", None)
        self.ex.shutdown(wait=False, cancel_futures=True)
        _stop_workers(procs)
        if manager is not None:
            manager.join(_JOIN_S)  # it closes the queues (no leaked semaphores)


class _DaskPool:
    """The realisations of a sweep on the workers of a Dask cluster (``scheduler``: its address)."""

    def __init__(self, scheduler: str):
        from .dask_cluster import connect, worker_threads

        self.client = connect(scheduler)
        self.window = 2 * max(1, worker_threads(self.client))
        self.ex = self.client.get_executor(pure=False, retries=0)

    def submit(self, spec_dict: dict) -> cf.Future:
        from .dask_cluster import run_on_worker

        return self.ex.submit(run_on_worker, spec_dict, strip=True)

    def close(self, interrupted: bool) -> None:
        # running tasks finish on their workers and are dropped: a rerun resumes from the file
        self.ex.shutdown(wait=not interrupted)
        self.client.close()


@dataclass
class SweepReport:
    """What a local sweep did."""

    total: int
    skipped: int = 0  # already stored in the output file (resume)
    done: int = 0  # computed now
    failed: list = field(default_factory=list)  # (H, v0, r, error text)
    wall_time: float = 0.0
    path: str = ""

    @property
    def complete(self) -> bool:
        return self.skipped + self.done == self.total


def sweep_attrs(sweep: SweepSpec, n_done: int) -> dict:
    return {
        "sweep_spec": json.dumps(sweep.to_dict(), sort_keys=True),
        "sweep_hash": sweep.sweep_hash(),
        "sweep_seed": int(sweep.seed),
        "seed_scheme": SEED_SCHEME,
        "n_tasks": sweep.n_tasks,
        "n_done": int(n_done),
        "complete": bool(n_done == sweep.n_tasks),
        "thicknesses": json.dumps(list(sweep.thicknesses)),
        "velocities": json.dumps(list(sweep.velocities)),
        "realisations_per_point": int(sweep.realisations),
    }


class OutputFileError(SpecError):
    """The output file of a sweep exists and cannot be resumed: ``path`` and ``reason``
    apart, so that the CLI can name its own flags (``--out``, ``--overwrite``)."""

    def __init__(self, path, reason: str):
        self.path, self.reason = str(path), reason
        super().__init__(f"{self.path}: {reason}; choose another path or start over with overwrite=True")


def load_existing(out_path: str, tasks) -> dict:
    """Stored realisations of ``out_path`` keyed by spec hash (``tasks``: tuples whose last
    item is the task's spec hash); raises OutputFileError when the file
    holds realisations that are not part of this sweep (so they are never overwritten)."""
    if not os.path.exists(out_path):
        return {}
    try:
        points, _ = read_sweep_h5(out_path)
    except (OSError, ValueError, KeyError) as exc:
        raise OutputFileError(out_path, f"exists but is not a readable fraglab sweep file ({exc})") from None
    wanted = {t[4] for t in tasks}
    stored, foreign = {}, 0
    for p in points:
        for r in range(p.n_realisations):
            h = str(p.realisations["spec_hash"][r])
            if h in wanted:
                stored[h] = p.realisation(r)
            else:
                foreign += 1
    if foreign:
        raise OutputFileError(out_path, f"holds {foreign} realisation(s) that are not part of this sweep")
    return stored


def _assemble(sweep: SweepSpec, task_list, results: dict) -> list[PointData]:
    """Group finished results into points in grid order (realisations in index order)."""
    by_point: dict = {}
    for H, v0, _r, _spec, h in task_list:
        res = results.get(h)
        if res is not None:
            by_point.setdefault((H, v0), []).append(res)
    return [
        PointData.from_results(H, v0, by_point[(H, v0)])
        for H in sweep.thicknesses
        for v0 in sweep.velocities
        if (H, v0) in by_point
    ]


class _Progress:
    """What a running sweep reports and keeps: the finished results by spec hash, the report,
    the progress bar or callback, and the checkpoints of the output file."""

    def __init__(self, sweep, out_path, task_list, results, progress, attrs, checkpoint_every, checkpoint_seconds):
        self.sweep, self.out_path, self.task_list, self.results = sweep, out_path, task_list, results
        self.report = SweepReport(total=len(task_list), skipped=len(results), path=out_path)
        self.bar = None
        if progress is True:
            from tqdm import tqdm

            self.bar = tqdm(
                total=len(task_list), initial=len(results), unit="real", desc="sweep", dynamic_ncols=True, smoothing=0.1
            )
        self.callback = progress if callable(progress) else None
        self.attrs = dict(attrs or {})
        self.every, self.seconds = checkpoint_every, checkpoint_seconds
        self.last_ckpt, self.since_ckpt, self.last_cost = time.time(), 0, 0.0
        self.memo = TauMemo()

    def checkpoint(self) -> None:
        t = time.time()
        att = {**sweep_attrs(self.sweep, len(self.results)), **self.attrs}
        write_results(self.out_path, _assemble(self.sweep, self.task_list, self.results), att, memo=self.memo)
        self.last_ckpt, self.since_ckpt = time.time(), 0
        self.last_cost = self.last_ckpt - t

    def checkpoint_due(self) -> bool:
        """``every`` realisations or ``seconds`` since the last checkpoint, and no sooner than
        ``CHECKPOINT_COST_FACTOR`` times the last checkpoint's own duration."""
        waited = time.time() - self.last_ckpt
        if waited < CHECKPOINT_COST_FACTOR * self.last_cost:
            return False
        return self.since_ckpt >= self.every or waited >= self.seconds

    def record(self, fut: cf.Future, task: tuple) -> None:
        """A finished future: its result kept, or its failure reported (not stored, so a rerun
        retries it)."""
        H, v0, r, _spec, h = task
        try:
            res = fut.result()
        except Exception as exc:  # noqa: BLE001 - report, keep the sweep going
            msg = "".join(traceback.format_exception_only(type(exc), exc)).strip()
            self.report.failed.append((H, v0, r, msg))
            if self.bar is not None:
                self.bar.write(f"fraglab: realisation H={H} v0={v0} r={r} failed: {msg}")
            return
        self.results[h] = res
        self.report.done += 1
        self.since_ckpt += 1
        if self.bar is not None:
            self.bar.update(1)
        if self.callback is not None:
            self.callback(self.report.skipped + self.report.done, self.report.total)

    def close(self, t0: float) -> None:
        if self.bar is not None:
            self.bar.close()
        self.report.wall_time = time.time() - t0


def _drain(pool, todo, prog: _Progress) -> None:
    """Keep ``pool.window`` realisations of ``todo`` in flight until all are done, checkpointing."""
    pending: dict[cf.Future, tuple] = {}
    it = iter(todo)

    def submit_more():
        while len(pending) < pool.window:
            t = next(it, None)
            if t is None:
                return
            pending[pool.submit(t[3].to_dict())] = t

    submit_more()
    while pending:
        # bounded waits: the main thread then sees a Ctrl-C within _POLL_S even when the
        # kernel delivered the signal to one of the executor's threads
        finished, _ = cf.wait(list(pending), timeout=_POLL_S, return_when=cf.FIRST_COMPLETED)
        for fut in finished:
            prog.record(fut, pending.pop(fut))
        submit_more()
        if pending and prog.checkpoint_due():
            prog.checkpoint()


def run_local_sweep(
    sweep: SweepSpec,
    out_path,
    jobs: int | None = None,
    progress=True,
    *,
    checkpoint_every: int = 20,
    checkpoint_seconds: float = 30.0,
    overwrite: bool = False,
    max_tasks: int | None = None,
    attrs: dict | None = None,
    scheduler: str | None = None,
) -> SweepReport:
    """Run a sweep on ``jobs`` local processes (default: all cores) into ``out_path``, or on
    the workers of the Dask cluster whose scheduler is at ``scheduler`` (``jobs`` unused).

    progress: True for a tqdm bar on stderr, False for none, or a callable
    ``progress(done, total)`` called after every finished realisation.
    max_tasks: stop after computing that many new realisations (tests, partial runs).
    Returns a :class:`SweepReport`; failed realisations are reported, not stored, so a
    rerun retries them.
    """
    sweep.validate()
    out_path = os.fspath(out_path)
    jobs = int(jobs) if jobs else (os.cpu_count() or 1)
    if jobs < 1:
        raise SpecError(f"jobs = {jobs} is out of range: must be an integer >= 1")
    task_list = [(H, v0, r, spec, spec.spec_hash()) for H, v0, r, spec in sweep.tasks()]
    results = {} if overwrite and os.path.exists(out_path) else load_existing(out_path, task_list)
    todo = [t for t in task_list if t[4] not in results]
    if max_tasks is not None:
        todo = todo[:max_tasks]
    t0 = time.time()
    prog = _Progress(sweep, out_path, task_list, results, progress, attrs, checkpoint_every, checkpoint_seconds)
    if not todo:
        if not os.path.exists(out_path) or overwrite:
            prog.checkpoint()
        prog.close(t0)
        return prog.report

    pool = _DaskPool(scheduler) if scheduler else _ProcessPool(jobs, len(todo))
    interrupted = False
    try:
        _drain(pool, todo, prog)
    except BaseException:
        interrupted = True
        raise
    finally:
        # the finished realisations reach the file first, whatever the moment of a Ctrl-C:
        # one that arrives during the write waits for its end
        try:
            with interrupts_deferred():
                if prog.report.done or not os.path.exists(out_path):
                    prog.checkpoint()
        finally:
            try:
                pool.close(interrupted)
            except BaseException:
                pool.close(True)
                raise
            finally:
                prog.close(t0)
    return prog.report


__all__ = [
    "run_local_sweep",
    "SweepReport",
    "OutputFileError",
    "load_sweep_toml",
    "run_task",
    "strip_result",
    "limit_threads",
    "sweep_attrs",
    "SEED_SCHEME",
]
