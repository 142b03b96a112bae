"""HDF5 export and JSON summary of a sweep, built from the store.

The file format is the one of :mod:`fraglab.engine.results_io` (docs/results-format.md);
this module only gathers a sweep's results and calls its single writer.  Exports go
to ``<data dir>/exports/<sweep id>-<n results>.h5``: one writer at a time per sweep
(an ``flock`` on a lock file, so several API processes are safe too), the writer
itself writes a temporary file and renames it, and a file once written is reused
until the sweep has more results.  A partial export of a running sweep is allowed.
"""
from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

from fraglab.engine.version import FRAGLAB_VERSION, MODEL_VERSION

from .queue import Queue

KEEP_OLD_S = 120.0   # older exports of a sweep are removed after this many seconds


def exports_dir(data_dir: str | os.PathLike) -> Path:
    d = Path(data_dir) / "exports"
    d.mkdir(parents=True, exist_ok=True)
    return d


def sweep_attrs(view: dict) -> dict:
    return {
        "sweep_id": view["id"], "sweep_name": view["name"], "sweep_state": view["state"],
        "sweep_spec": json.dumps(view["spec"], sort_keys=True), "n_tasks": view["n_tasks"],
        "n_succeeded": view["counts"]["succeeded"], "n_failed": view["counts"]["failed"],
        "n_cancelled": view["counts"]["cancelled"], "complete": view["state"] == "succeeded",
        "model_version": view["model_version"], "fraglab_version": FRAGLAB_VERSION,
        "exported_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "source": "fraglab service",
    }


def export_sweep_h5(queue: Queue, sweep_id: str, data_dir: str | os.PathLike) -> Path | None:
    """Path of an up-to-date HDF5 file of the sweep (written if needed); None if unknown."""
    from fraglab.engine.results_io import write_sweep_h5

    view = queue.get_sweep(sweep_id, detail=False)
    if view is None:
        return None
    d = exports_dir(data_dir)
    n = view["counts"]["succeeded"]
    final = view["state"] in ("succeeded", "failed", "cancelled")
    path = d / f"{sweep_id}-{n}{'' if final else '-partial'}.h5"
    with open(d / f".{sweep_id}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.exists():
            return path
        points = queue.sweep_points(sweep_id)
        write_sweep_h5(path, points, attrs=sweep_attrs(view))
        now = time.time()
        for old in d.glob(f"{sweep_id}-*.h5"):
            if old != path and now - old.stat().st_mtime > KEEP_OLD_S:
                old.unlink(missing_ok=True)
    return path


def sweep_summary_json(queue: Queue, sweep_id: str, data_dir: str | os.PathLike) -> dict | None:
    from fraglab.engine.analysis import sweep_summary

    view = queue.get_sweep(sweep_id, detail=False)
    if view is None:
        return None
    # The analysis (bootstrap errors) takes a while on big sweeps: cache it per result count.
    cache = exports_dir(data_dir) / f"{sweep_id}-{view['counts']['succeeded']}.summary.json"
    try:
        summary = json.loads(cache.read_text())
    except (OSError, ValueError):
        points = [(H, v, res) for H, v, res in queue.sweep_points(sweep_id) if res]
        summary = _finite_json(sweep_summary(points)) if points else {}
        tmp = cache.with_name(f".{cache.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(summary))
        os.replace(tmp, cache)
        now = time.time()
        for old in cache.parent.glob(f"{sweep_id}-*.summary.json"):
            if old != cache and now - old.stat().st_mtime > KEEP_OLD_S:
                old.unlink(missing_ok=True)
    return {"id": sweep_id, "state": view["state"], "model_version": MODEL_VERSION,
            "n_tasks": view["n_tasks"], "counts": view["counts"], "summary": summary}


def _finite_json(obj):
    """NaN/inf are not JSON: replace them by None (recursively; numpy scalars to Python)."""
    import math

    import numpy as np
    if isinstance(obj, dict):
        return {str(k): _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite_json(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
