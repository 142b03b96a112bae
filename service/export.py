"""HDF5 export and JSON summary of a sweep, built from the store.

The file format is the one of :mod:`fraglab.engine.io.results_io` (docs/results-format.md);
this module only gathers a sweep's results and calls its single writer.  Exports go
to ``<data dir>/exports/<sweep id>-<n results>.h5``: one writer at a time per sweep
(an ``flock`` on a lock file, so several API processes are safe too), the writer
itself writes a temporary file and renames it, and a file once written is reused
until the sweep has more results, if it still matches the SHA-256 recorded beside it
(``<file>.sha256``): a damaged export is written again, never served.  A partial export of a running sweep is allowed.
Only grid points that have results are written (a 100 000-task sweep with no result
is an empty file, not 100 000 empty groups).

The API never writes an export in a request thread: :class:`Exporter` runs them on
its own daemon threads (``export_workers``, default 1), one job per target file however
many clients ask, and a request waits for its job on the event loop (no thread held)
for at most ``export_wait_s`` before answering 202 "exporting".
"""

from __future__ import annotations

import concurrent.futures as cf
import fcntl
import hashlib
import json
import os
import queue as queue_mod
import threading
import time
from pathlib import Path

from fraglab.engine.jsonutil import jsonable
from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION, source_digest

from .data.states import TERMINAL, SweepState
from .data.views import SweepView
from .queue import Queue

KEEP_OLD_S = 120.0  # older exports of a sweep are removed after this many seconds


def exports_dir(data_dir: str | os.PathLike) -> Path:
    d = Path(data_dir) / "exports"
    d.mkdir(parents=True, exist_ok=True)
    return d


def sweep_attrs(view: SweepView) -> dict:
    return {
        "sweep_id": view.id,
        "sweep_name": view.name,
        "sweep_state": view.state.value,
        "sweep_spec": json.dumps(view.spec, sort_keys=True),
        "n_tasks": view.n_tasks,
        "n_succeeded": view.counts.succeeded,
        "n_failed": view.counts.failed,
        "n_cancelled": view.counts.cancelled,
        "complete": view.state == SweepState.SUCCEEDED,
        "model_version": view.model_version,
        "fraglab_version": FRAGLAB_VERSION,
        "exported_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "source": "fraglab service",
    }


def export_path(data_dir: str | os.PathLike, view: SweepView) -> Path:
    """Where the export of a sweep in the state ``view`` (a sweep view) lives."""
    n = view.counts.succeeded
    final = view.state in TERMINAL
    return exports_dir(data_dir) / f"{view.id}-{n}{'' if final else '-partial'}.h5"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _checksum_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def export_is_valid(path: Path) -> bool:
    """Whether ``path`` is a complete export: it exists and matches the SHA-256 recorded when
    it was written (a truncated or altered file is not served; it is written again)."""
    try:
        return _checksum_path(path).read_text().strip() == _sha256(path)
    except OSError:
        return False


def _record_checksum(path: Path) -> None:
    cs = _checksum_path(path)
    tmp = cs.with_name(f".{cs.name}.{os.getpid()}.tmp")
    tmp.write_text(_sha256(path) + "\n")
    os.replace(tmp, cs)


def export_sweep_h5(queue: Queue, sweep_id: str, data_dir: str | os.PathLike) -> Path | None:
    """Path of an up-to-date HDF5 file of the sweep (written if needed); None if unknown.
    Blocking: the API calls it through :class:`Exporter`, never in a request thread."""
    from fraglab.engine.io.results_io import write_sweep_h5

    view = queue.get_sweep(sweep_id, detail=False)
    if view is None:
        return None
    path = export_path(data_dir, view)
    d = path.parent
    with open(d / f".{sweep_id}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if export_is_valid(path):
            return path
        points = [(H, v, res) for H, v, res in queue.sweep_points(sweep_id) or [] if res]
        write_sweep_h5(path, points, attrs=sweep_attrs(view))
        _record_checksum(path)
        now = time.time()
        for old in d.glob(f"{sweep_id}-*.h5"):
            if old != path and now - old.stat().st_mtime > KEEP_OLD_S:
                old.unlink(missing_ok=True)
                _checksum_path(old).unlink(missing_ok=True)
    return path


class ExportBusy(RuntimeError):
    """Too many different exports are waiting: retry later."""


class Exporter:
    """HDF5 exports off the request path: ``workers`` daemon threads, at most
    ``max_pending`` distinct jobs queued or running, one job per target file.

    :meth:`request` returns a ``concurrent.futures.Future`` of the exported path
    (shared by every caller asking for the same file while it is written).  The lock
    guards only the job table, never an export.  Daemon threads: a server that stops
    does not wait for an export (its temporary file is left; the next export of that
    sweep writes a new one)."""

    def __init__(
        self, queue: Queue, data_dir: str | os.PathLike, workers: int = 1, max_pending: int = 16, export_fn=None
    ):
        self.queue, self.data_dir = queue, Path(data_dir)
        self.workers, self.max_pending = max(1, int(workers)), max(1, int(max_pending))
        self.export_fn = export_fn  # None: export_sweep_h5 (looked up at run time)
        self._jobs: dict[Path, cf.Future] = {}
        self._todo: queue_mod.SimpleQueue = queue_mod.SimpleQueue()
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []

    def request(self, sweep_id: str, target: Path) -> cf.Future:
        with self._lock:
            fut = self._jobs.get(target)
            if fut is not None:
                return fut
            if len(self._jobs) >= self.max_pending:
                raise ExportBusy(f"{len(self._jobs)} exports are already queued or running: retry later")
            fut = self._jobs[target] = cf.Future()
            if len(self._threads) < self.workers:
                t = threading.Thread(target=self._run, name=f"fraglab-export-{len(self._threads)}", daemon=True)
                self._threads.append(t)
                t.start()
        self._todo.put((sweep_id, target, fut))
        return fut

    def pending(self) -> int:
        with self._lock:
            return len(self._jobs)

    def _run(self) -> None:
        while True:
            sweep_id, target, fut = self._todo.get()
            if fut.set_running_or_notify_cancel():
                try:
                    fn = self.export_fn or export_sweep_h5
                    fut.set_result(fn(self.queue, sweep_id, self.data_dir))
                except BaseException as e:  # noqa: BLE001 - handed to the requests
                    fut.set_exception(e)
            with self._lock:
                if self._jobs.get(target) is fut:
                    del self._jobs[target]


def sweep_summary_json(queue: Queue, sweep_id: str, data_dir: str | os.PathLike) -> dict | None:
    from fraglab.engine.analysis import sweep_summary

    view = queue.get_sweep(sweep_id, detail=False)
    if view is None:
        return None
    # The analysis (bootstrap errors) takes a while on big sweeps: cache it per result count and
    # per digest of the analysis code, so that a summary made by other code is never served.
    cache = exports_dir(data_dir) / f"{sweep_id}-{view.counts.succeeded}-{source_digest('analysis')}.summary.json"
    try:
        summary = json.loads(cache.read_text())
    except (OSError, ValueError):
        points = [(H, v, res) for H, v, res in queue.sweep_points(sweep_id) or [] if res]
        summary = jsonable(sweep_summary(points)) if points else {}
        tmp = cache.with_name(f".{cache.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(summary))
        os.replace(tmp, cache)
        now = time.time()
        for old in cache.parent.glob(f"{sweep_id}-*.summary.json"):
            if old != cache and now - old.stat().st_mtime > KEEP_OLD_S:
                old.unlink(missing_ok=True)
    return {
        "id": sweep_id,
        "state": view.state.value,
        "model_version": MODEL_VERSION,
        "n_tasks": view.n_tasks,
        "counts": view.counts.to_json(),
        "summary": summary,
    }
