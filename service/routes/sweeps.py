"""``/api/v1/sweeps``: submit, list, read, cancel and delete sweeps; ``/api/v1/usage``: what
each user holds in the store."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import JSONResponse

from .. import writes
from ..deps import Read, Svc, Writer
from ..openapi import BODY_ERRORS, READ_SECURITY, WRITE_SECURITY, responses
from ..queue import SWEEP_STATES, SweepBusy
from ..schemas import API_PREFIX, RemovedOut, SweepCreated, SweepIn, UsageOut

MAX_LIST_OFFSET = 1_000_000_000  # GET /sweeps?offset= (SQLite integers overflow at 2**63)

router = APIRouter(prefix=API_PREFIX, tags=["sweeps"])


@router.post(
    "/sweeps",
    status_code=201,
    response_model=SweepCreated,
    openapi_extra=WRITE_SECURITY,
    responses={
        200: {"model": SweepCreated, "description": "an identical sweep exists"},
        **responses(
            401,
            *BODY_ERRORS,
            429,
            503,
            e403="the Host check, or resubmitting another user's cancelled or failed "
            "sweep (only its owner or an admin may)",
            e422="invalid sweep: `message` names the field and its allowed range "
            "(the schema's bounds, H <= sample.L, and the service's limits), "
            "`detail` lists every problem",
        ),
    },
)
def submit_sweep(body: SweepIn, who: Writer, svc: Svc):
    status, content, headers = writes.submit_sweep(body, who, svc)
    return JSONResponse(status_code=status, content=content, headers=headers)


@router.get(
    "/sweeps",
    dependencies=[Read],
    openapi_extra=READ_SECURITY,
    responses=responses(401, 422, 503, e422="a query parameter out of range: `message` names it"),
)
def list_sweeps(
    svc: Svc,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_LIST_OFFSET)] = 0,
    state: Annotated[str | None, Query(pattern=f"^({'|'.join(SWEEP_STATES)})$")] = None,
):
    return {"sweeps": [v.to_json() for v in svc.queue.list_sweeps(limit=limit, offset=offset, state=state)]}


@router.get("/sweeps/{sweep_id}", dependencies=[Read], openapi_extra=READ_SECURITY, responses=responses(401, 404, 503))
async def get_sweep(sweep_id: str, svc: Svc):
    # The hot polling endpoint runs on the event loop: a WAL read never waits for a
    # writer and takes well under a millisecond (a few indexed SELECTs), cheaper than
    # the hop to the thread pool.  Plain JSON types: no jsonable_encoder pass.
    view = svc.queue.get_sweep(sweep_id)
    if view is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    return JSONResponse(view.to_json())


@router.post(
    "/sweeps/{sweep_id}/cancel",
    openapi_extra=WRITE_SECURITY,
    responses=responses(
        401,
        404,
        *BODY_ERRORS,
        503,
        e403="the sweep belongs to another user (or the Host check)",
        e422="a request body that is not UTF-8 (the body is not used)",
    ),
)
def cancel_sweep(sweep_id: str, who: Writer, svc: Svc):
    writes.may_cancel(sweep_id, who, svc)
    view = svc.queue.cancel_sweep(sweep_id)
    if view is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    return view.to_json()


@router.delete(
    "/sweeps/{sweep_id}",
    response_model=RemovedOut,
    openapi_extra=WRITE_SECURITY,
    responses=responses(401, 404, 409, 503, e403="the sweep belongs to another user (or the Host check)"),
)
def delete_sweep(sweep_id: str, who: Writer, svc: Svc):
    """Delete a finished (or cancelled) sweep, its tasks and the results no other sweep refers
    to; its owner or an admin.  ``fraglab archive`` exports the sweep first."""
    writes.may_cancel(sweep_id, who, svc, verb="delete")
    try:
        removed = svc.queue.delete_sweep(sweep_id)
    except SweepBusy as e:
        raise HTTPException(409, str(e)) from None
    if removed is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    return removed.to_json()


@router.get(
    "/usage", dependencies=[Read], response_model=UsageOut, openapi_extra=READ_SECURITY, responses=responses(401, 503)
)
def usage(svc: Svc):
    """Per user: sweeps, open tasks and stored results (count and bytes), beside the quotas."""
    s = svc.settings
    return {
        "users": svc.queue.usage(),
        "max_queued_tasks": s.max_queued_tasks,
        "max_queued_per_user": s.max_queued_per_user,
    }
