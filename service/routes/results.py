"""``/api/v1/sweeps/{id}/results.h5`` and ``/summary``: a sweep's results as HDF5
(docs/results-format.md) and its analysis table as JSON."""

from __future__ import annotations

import asyncio
import time
from contextlib import contextmanager

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse, JSONResponse

from ..data.views import SweepView
from ..db import TaskState
from ..deps import Read, Services, Svc
from ..export import export_is_valid, export_path, read_summary, summary_answer, summary_path
from ..jobs import ask_export, ask_summary
from ..openapi import READ_SECURITY, header_doc, responses
from ..queue import CorruptResult, Job, JobRefused
from ..schemas import API_PREFIX, ExportPending

#: how a job's error names a corrupt stored result (the worker's Outcome: "<type>: <message>")
CORRUPT = f"{CorruptResult.__name__}: "

router = APIRouter(prefix=API_PREFIX, tags=["sweeps"], dependencies=[Read])

#: what the two reads of a sweep's results may answer besides their result
RESULT_ERRORS = {
    "e413": "more results than `max_export_results`",
    "e500": "a stored result is corrupt (set aside and computed again), or a bug",
}


def _check_export_size(view: SweepView, svc: Services) -> None:
    """413 when the sweep has more results than one request may export or analyse."""
    n, limit = view.n_results, svc.settings.max_export_results
    if n > limit:
        raise HTTPException(
            413,
            f"sweep {view.id} has {n} results, above the export limit of "
            f"{limit} per request (FRAGLAB_MAX_EXPORT_RESULTS)",
        )


@contextmanager
def _answers(prefix: str):
    """The errors of asking for a file as answers: too many asked for already (503 with
    Retry-After), the exports directory (503); each message ``<prefix>: <error>``."""
    try:
        yield
    except JobRefused as e:
        raise HTTPException(503, f"{prefix}: {e}", headers={"Retry-After": "5"}) from None
    except OSError as e:
        raise HTTPException(503, f"{prefix}: the exports directory cannot be used: {e}") from None


def _h5_response(path, sweep_id: str) -> FileResponse:
    return FileResponse(path, media_type="application/x-hdf5", filename=f"sweep-{sweep_id}.h5")


@router.get(
    "/sweeps/{sweep_id}/results.h5",
    response_class=FileResponse,
    openapi_extra=READ_SECURITY,
    responses={
        200: {
            "content": {"application/x-hdf5": {"schema": {"type": "string", "format": "binary"}}},
            "description": "HDF5 file (docs/results-format.md)",
        },
        202: {
            "model": ExportPending,
            "headers": {"Retry-After": header_doc("seconds", True)},
            "description": "the export is being written: retry after `Retry-After` seconds",
        },
        **responses(
            401,
            404,
            413,
            503,
            **RESULT_ERRORS,
            e503="the export cannot be written now (busy, with `Retry-After`; the "
            "exports directory; h5py missing), or a storage error",
        ),
    },
)
async def sweep_results(sweep_id: str, svc: Svc):
    # On the event loop: a cached file is served at once; otherwise a worker writes it (an
    # export task) and this request waits for the task here (no thread held) for at most
    # export_wait_s, then answers 202 "exporting" (retry).
    view = _view(svc, sweep_id)
    with _answers("HDF5 export failed"):
        target = export_path(svc.settings.data_dir, view)
        if export_is_valid(target):
            return _h5_response(target, sweep_id)
        target, job = ask_export(svc.queue, svc.settings.data_dir, view)
    job = await _wait(svc, job)
    if job.open:
        n = view.n_results
        msg = f"the HDF5 export of sweep {sweep_id} ({n} results) is being written: retry this request in a few seconds"
        return JSONResponse(
            status_code=202,
            headers={"Retry-After": "2"},
            content={"state": "exporting", "id": sweep_id, "n_results": n, "detail": msg, "message": msg},
        )
    if job.state != TaskState.SUCCEEDED or not export_is_valid(target):
        raise _failed("HDF5 export failed", job)
    return _h5_response(target, sweep_id)


def _view(svc: Services, sweep_id: str) -> SweepView:
    """The sweep (404 if none) within the export limit (413)."""
    view = svc.queue.get_sweep(sweep_id, detail=False)
    if view is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    _check_export_size(view, svc)
    return view


async def _wait(svc: Services, job: Job) -> Job:
    """The job once it has finished, or as it is after ``export_wait_s``: polled, the pause
    doubling from 5 ms to 100 ms (one indexed read each)."""
    deadline = time.monotonic() + svc.settings.export_wait_s
    pause = 0.005
    while job.open and time.monotonic() < deadline:
        await asyncio.sleep(min(pause, max(0.0, deadline - time.monotonic())))
        pause = min(0.1, pause * 2)
        job = svc.queue.jobs.get(job.key) or job
    return job


@router.get(
    "/sweeps/{sweep_id}/summary",
    openapi_extra=READ_SECURITY,
    responses=responses(401, 404, 413, 503, **RESULT_ERRORS),
)
async def sweep_summary(sweep_id: str, svc: Svc):
    # As results.h5: a worker computes it (a summary task), this request waits for it for at
    # most export_wait_s, then answers 503 with Retry-After.
    view = _view(svc, sweep_id)
    with _answers("summary failed"):
        target, job = summary_path(svc.settings.data_dir, view), None
        if (summary := read_summary(target)) is None:
            _, job = ask_summary(svc.queue, svc.settings.data_dir, view)
            job = await _wait(svc, job)
            summary = read_summary(target)
    if summary is not None:
        return summary_answer(view, summary)
    if job is not None and job.open:
        raise HTTPException(
            503,
            f"the summary of sweep {sweep_id} ({view.n_results} results) is being computed: retry in a few seconds",
            headers={"Retry-After": "2"},
        )
    raise _failed("summary failed", job)


def _failed(prefix: str, job: Job | None) -> HTTPException:
    """The answer of a job that did not make its file: 500 for a corrupt stored result (set
    aside and computed again: a retry later succeeds), else 503."""
    error = job.error if job is not None and job.error else "the file was not written"
    return HTTPException(500 if CORRUPT in error else 503, f"{prefix}: {error.split(CORRUPT, 1)[-1]}")
