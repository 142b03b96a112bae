"""``/api/v1/workers``: the worker registry."""

from __future__ import annotations

from fastapi import APIRouter

from ..deps import Read, Svc
from ..openapi import READ_SECURITY, responses
from ..schemas import API_PREFIX

router = APIRouter(prefix=API_PREFIX, tags=["service"])


@router.get("/workers", dependencies=[Read], openapi_extra=READ_SECURITY, responses=responses(401, 503))
def list_workers(svc: Svc):
    return {"workers": [w.to_json() for w in svc.queue.list_workers(stale_s=svc.settings.worker_stale_s)]}
