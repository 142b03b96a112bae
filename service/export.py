"""HDF5 export and JSON summary of a sweep, built from the store.

The file format is the one of :mod:`fraglab.engine.io.results_io` (docs/results-format.md);
this module only gathers a sweep's results and calls its single writer.  Exports go
to ``<data dir>/exports/<sweep id>-<n results>.h5``: one writer at a time per sweep
(an ``flock`` on a lock file, so several workers are safe too), the writer
itself writes a temporary file and renames it, and a file once written is reused
until the sweep has more results, if it still matches the SHA-256 recorded beside it
(``<file>.sha256``): a damaged export is written again, never served.  A partial export of a running sweep is allowed.
Only grid points that have results are written (a 100 000-task sweep with no result
is an empty file, not 100 000 empty groups).  The summary (the analysis table) is cached
beside them, per result count and analysis code.

The API never writes either: it asks for an export or a summary task (:mod:`fraglab.service.jobs`),
which a worker runs, and answers with the task's state.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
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


def export_sweep_h5(
    queue: Queue, sweep_id: str, data_dir: str | os.PathLike, target: Path | None = None
) -> Path | None:
    """Write the HDF5 file of the sweep to ``target`` (default: :func:`export_path` of its
    state now) unless it is there and sound; its path, None if no such sweep.  Blocking: a
    worker runs it (an export task), never the API."""
    from fraglab.engine.run.results_file import write_results

    view = queue.get_sweep(sweep_id, detail=False)
    if view is None:
        return None
    path = target or export_path(data_dir, view)
    d = path.parent
    with open(d / f".{sweep_id}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if export_is_valid(path):
            return path
        points = [(H, v, res) for H, v, res in queue.sweep_points(sweep_id) or [] if res]
        write_results(path, points, attrs=sweep_attrs(view))
        _record_checksum(path)
        _remove_older(d.glob(f"{sweep_id}-*.h5"), path)
    return path


def _remove_older(paths, keep: Path) -> None:
    """Remove the files of ``paths`` but ``keep`` older than :data:`KEEP_OLD_S` (and their checksums)."""
    now = time.time()
    for old in paths:
        if old != keep and now - old.stat().st_mtime > KEEP_OLD_S:
            old.unlink(missing_ok=True)
            _checksum_path(old).unlink(missing_ok=True)


def summary_path(data_dir: str | os.PathLike, view: SweepView) -> Path:
    """The cached analysis of a sweep in the state ``view``: per result count and per digest of
    the analysis code (a summary made by other code is never served)."""
    return exports_dir(data_dir) / f"{view.id}-{view.counts.succeeded}-{source_digest('analysis')}.summary.json"


def write_summary(queue: Queue, sweep_id: str, target: Path) -> None:
    """Write the analysis table (with its bootstrap errors) of the sweep's results to ``target``
    (a temporary file, then renamed).  Blocking: a worker runs it (a summary task), never the API."""
    from fraglab.engine.analysis import sweep_summary

    points = [(H, v, res) for H, v, res in queue.sweep_points(sweep_id) or [] if res]
    summary = jsonable(sweep_summary(points)) if points else {}
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(summary))
    os.replace(tmp, target)
    _remove_older(target.parent.glob(f"{sweep_id}-*.summary.json"), target)


def read_summary(path: Path) -> dict | None:
    """The analysis cached in ``path``, None if it is not there (or unreadable: made again)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def summary_answer(view: SweepView, summary: dict) -> dict:
    """The body of ``GET /sweeps/{id}/summary``."""
    return {
        "id": view.id,
        "state": view.state.value,
        "model_version": MODEL_VERSION,
        "n_tasks": view.n_tasks,
        "counts": view.counts.to_json(),
        "summary": summary,
    }
