"""The jobs: an export, a summary, a picture or a sweep's figure as a task, asked for by the API and run by a
worker through its executor like a realisation (leased, retried after a crash; the file
written to a temporary name, then renamed).

The API side (:func:`ask_export`, :func:`ask_summary`, :func:`ask_pictures`, :func:`ask_figure`) names the file a
job makes and asks the queue for the one task that makes it (:class:`fraglab.service.data.jobs.JobTable`);
the worker side (:func:`work`) is the job's :data:`fraglab.service.executor.Work`.  The API
process never runs one: it imports no kernel and no analysis for them.
"""

from __future__ import annotations

import os
from pathlib import Path

from .data.jobs import Job
from .data.tasks import Task
from .data.views import SweepView
from .db import TaskKind
from .executor import Work
from .export import export_path, export_sweep_h5, summary_path, write_summary
from .figures import draw_figure, figure_path
from .pictures import make_pictures
from .queue import Queue

#: at most this many jobs of a kind are queued or running (a request beyond is refused)
#: (a sweep page of 6 thicknesses shows 19 figures)
MAX_PENDING = {TaskKind.EXPORT: 16, TaskKind.SUMMARY: 16, TaskKind.PICTURE: 8, TaskKind.FIGURE: 48}


def _ask(queue: Queue, kind: TaskKind, name: str, args: dict, **kw) -> Job:
    """The open job of ``name`` (read, no write transaction: pages poll), else the queue's answer."""
    key = f"{kind}/{name}"
    job = queue.jobs.get(key)
    if job is not None and job.open:
        return job
    return queue.jobs.request(kind, key, args, max_pending=MAX_PENDING[kind], **kw)


def ask_export(queue: Queue, data_dir: str | os.PathLike, view: SweepView) -> tuple[Path, Job]:
    """The export file of the sweep in state ``view`` and the job that writes it."""
    target = export_path(data_dir, view)
    return target, _ask(queue, TaskKind.EXPORT, target.name, {"sweep_id": view.id, "target": target.name})


def ask_summary(queue: Queue, data_dir: str | os.PathLike, view: SweepView) -> tuple[Path, Job]:
    """The cached analysis of the sweep in state ``view`` and the job that computes it."""
    target = summary_path(data_dir, view)
    return target, _ask(queue, TaskKind.SUMMARY, target.name, {"sweep_id": view.id, "target": target.name})


def ask_figure(
    queue: Queue, data_dir: str | os.PathLike, view: SweepView, kind: str, H: float | None
) -> tuple[Path, Job]:
    """The PNG of the figure ``kind`` (at ``H``) of the sweep in state ``view`` and the job that
    draws it (a failed one is tried again after :data:`~fraglab.service.data.jobs.RETRY_FAILED_S`)."""
    target = figure_path(data_dir, view, kind, H)
    args = {"sweep_id": view.id, "kind": kind, "H": H, "target": target.name}
    return target, _ask(queue, TaskKind.FIGURE, target.name, args)


def ask_pictures(queue: Queue, spec, animate: bool, origin: str) -> Job:
    """The job that draws the pictures of the realisation ``spec`` (titled by ``origin``); a
    failed one stays failed (a recomputation is deterministic)."""
    key = spec.spec_hash() + ("+animation" if animate else "")
    args = {"spec": spec.to_dict(), "animate": animate, "origin": origin}
    return _ask(queue, TaskKind.PICTURE, key, args, retry_failed=False, spec_hash=spec.spec_hash())


def work(task: Task, queue: Queue, data_dir: str | os.PathLike) -> Work:
    """What the job ``task`` does, for the executor."""
    a, exports = task.args, Path(data_dir) / "exports"
    if task.kind == TaskKind.EXPORT:

        def export(progress) -> None:
            if export_sweep_h5(queue, a["sweep_id"], data_dir, exports / a["target"]) is None:
                raise LookupError(f"no sweep with id {a['sweep_id']!r}")

        return export
    if task.kind == TaskKind.SUMMARY:
        return lambda progress: write_summary(queue, a["sweep_id"], exports / a["target"])
    if task.kind == TaskKind.PICTURE:
        return lambda progress: make_pictures(queue, data_dir, a, progress)
    if task.kind == TaskKind.FIGURE:
        return lambda progress: draw_figure(queue, a["sweep_id"], a["kind"], a["H"], exports / "figures" / a["target"])
    raise ValueError(f"task {task.id}: {task.kind} is not a job")
