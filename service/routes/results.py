"""``/api/v1/sweeps/{id}/results.h5`` and ``/summary``: a sweep's results as HDF5
(docs/results-format.md) and its analysis table as JSON."""

from __future__ import annotations

import asyncio
import time
from contextlib import contextmanager

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse, JSONResponse

from ..data.views import SweepView
from ..deps import Read, Services, Svc
from ..export import ExportBusy, export_is_valid, export_path, sweep_summary_json
from ..openapi import READ_SECURITY, header_doc, responses
from ..queue import CorruptResult
from ..schemas import API_PREFIX, ExportPending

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
def _answers(unavailable: str, corrupt: str, storage: str):
    """The errors of reading the results as answers: h5py or the analysis missing (503), a
    corrupt stored result (500), the exports directory (503); each message ``<prefix>: <error>``."""
    try:
        yield
    except ImportError as e:
        raise HTTPException(503, f"{unavailable}: {e}") from None
    except CorruptResult as e:
        raise HTTPException(500, f"{corrupt}: {e}") from None
    except OSError as e:
        raise HTTPException(503, f"{storage}: {e}") from None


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
    # On the event loop: a cached file is served at once; otherwise the export runs on
    # the exporter's own thread and this request waits for it here (no thread held)
    # for at most export_wait_s, then answers 202 "exporting" (retry).
    view = svc.queue.get_sweep(sweep_id, detail=False)
    if view is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    _check_export_size(view, svc)
    try:
        target = export_path(svc.settings.data_dir, view)
    except OSError as e:
        raise HTTPException(503, f"HDF5 export failed: the exports directory cannot be used: {e}") from None
    if export_is_valid(target):
        return _h5_response(target, sweep_id)
    try:
        fut = svc.exporter.request(sweep_id, target)
    except ExportBusy as e:
        raise HTTPException(503, str(e), headers={"Retry-After": "5"}) from None
    deadline = time.monotonic() + svc.settings.export_wait_s
    pause = 0.005
    while not fut.done() and time.monotonic() < deadline:
        await asyncio.sleep(min(pause, max(0.0, deadline - time.monotonic())))
        pause = min(0.1, pause * 2)
    if not fut.done():
        n = view.n_results
        msg = f"the HDF5 export of sweep {sweep_id} ({n} results) is being written: retry this request in a few seconds"
        return JSONResponse(
            status_code=202,
            headers={"Retry-After": "2"},
            content={"state": "exporting", "id": sweep_id, "n_results": n, "detail": msg, "message": msg},
        )
    with _answers("HDF5 export unavailable", "HDF5 export failed", "HDF5 export failed"):
        path = fut.result()
    if path is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    return _h5_response(path, sweep_id)


@router.get(
    "/sweeps/{sweep_id}/summary",
    openapi_extra=READ_SECURITY,
    responses=responses(401, 404, 413, 503, **RESULT_ERRORS),
)
def sweep_summary(sweep_id: str, svc: Svc):
    view = svc.queue.get_sweep(sweep_id, detail=False)
    if view is not None:
        _check_export_size(view, svc)
    with _answers("analysis unavailable", "summary failed", "summary failed: the exports directory cannot be used"):
        out = sweep_summary_json(svc.queue, sweep_id, svc.settings.data_dir)
    if out is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    return out
