"""The two writes that the REST API and the web pages share, so that both follow the same rules
and say the same messages: submitting a sweep (:func:`submit_sweep`) and the right to cancel one
(:func:`may_cancel`).  Nothing is written before a request is fully validated."""

from __future__ import annotations

import dataclasses

from fastapi import HTTPException
from fraglab.engine.run.sweepgrid import SweepSpec
from fraglab.engine.spec import SpecError

from .auth import ADMIN_NAME, Principal
from .deps import Services
from .health import StoreFailed
from .limits import LimitExceeded, check_limits
from .queue import NotYourSweep, QuotaExceeded
from .schemas import API_PREFIX, GRID_FIELDS, PART_SPECS, SweepCreated, SweepIn, field_error


def _normalise(part: str, values: dict) -> dict:
    """Give override values the type of their field (6 -> 6.0 for a float field), so that
    equal specs written differently hash alike."""
    types = {f.name: str(f.type) for f in dataclasses.fields(PART_SPECS[part])}
    out = {}
    for k, v in values.items():
        t = types.get(k, "")
        if isinstance(v, int) and not isinstance(v, bool) and t.startswith("float"):
            v = float(v)
        elif isinstance(v, float) and t.startswith("int") and v.is_integer():
            v = int(v)
        out[k] = v
    return out


def _spec_error_field(e: SpecError) -> str:
    """The request field a SpecError is about (``e.field``; "body" where it names none)."""
    return GRID_FIELDS.get(e.field, e.field) if e.field else "body"


class Refusal(Exception):
    """A submission refused: its status, the :class:`~.schemas.ErrorOut` content and headers."""

    def __init__(self, status: int, field: str | None, msg: str, typ: str = "value_error", headers: dict | None = None):
        super().__init__(msg)
        self.status, self.content, self.headers = status, field_error(field, msg, typ), headers or {}


def checked_sweep(body: SweepIn, svc: Services) -> SweepSpec:
    """The sweep of a parsed body, validated against the spec's rules and the service's limits."""
    settings = svc.settings
    try:
        sweep = SweepSpec(
            thicknesses=body.thicknesses,
            velocities=body.velocities,
            realisations=body.realisations,
            seed=body.seed,
            sample=_normalise("sample", body.sample),
            material=_normalise("material", body.material),
            impact=_normalise("impact", body.impact),
            control=_normalise("control", body.control),
        )
        sweep.validate(max_realisations=settings.max_realisations, max_tasks=settings.max_tasks)
        check_limits(
            sweep,
            max_particles=settings.max_particles,
            max_task_steps=settings.max_task_steps,
            max_n_quiet=settings.max_n_quiet,
        )
    except LimitExceeded as e:
        raise Refusal(422, e.field, str(e)) from None
    except SpecError as e:
        raise Refusal(422, _spec_error_field(e), str(e)) from None
    except (TypeError, ValueError, OverflowError) as e:
        raise Refusal(422, "body", f"invalid sweep: {e}") from None
    return sweep


def submit_sweep(body: SweepIn, who: Principal | None, svc: Services) -> tuple[int, dict, dict]:
    """Validate and queue a parsed body: ``(status, JSON content, headers)``: 201 for a new
    sweep, 200 for an identical one that exists, a refusal's status otherwise."""
    settings = svc.settings
    try:
        sweep = checked_sweep(body, svc)
        try:
            svc.store_health.ensure_writable()
            view, created = svc.queue.submit_sweep(
                sweep,
                name=body.name,
                priority=body.priority,
                max_attempts=settings.max_attempts,
                max_open_tasks=settings.max_queued_tasks,
                owner=who.name if who else ADMIN_NAME,
                max_open_per_owner=settings.max_queued_per_user,
                admin=who.admin if who else True,
            )
        except StoreFailed as e:
            raise Refusal(503, "body", str(e), "storage_error") from None
        except QuotaExceeded as e:
            raise Refusal(429, "body", str(e), "quota_exceeded", {"Retry-After": "60"}) from None
        except NotYourSweep as e:
            raise Refusal(403, "body", str(e), "not_owner") from None
    except Refusal as r:
        return r.status, r.content, r.headers
    out = SweepCreated(
        id=view.id,
        created=created,
        n_tasks=view.n_tasks,
        state=view.state,
        counts=view.counts.to_json(),
        url=f"{API_PREFIX}/sweeps/{view.id}",
    )
    return (201 if created else 200), out.model_dump(), {}


def may_cancel(sweep_id: str, who: Principal, svc: Services, verb: str = "cancel") -> None:
    """404 for no such sweep, 403 unless ``who`` owns it or is an admin (to ``verb`` it); 503
    while writes are stopped (the store cannot be trusted)."""
    try:
        svc.store_health.ensure_writable()
    except StoreFailed as e:
        raise HTTPException(503, str(e)) from None
    owner = svc.queue.sweep_owner(sweep_id)
    if owner is None:
        raise HTTPException(404, f"no sweep with id {sweep_id!r}")
    if not who.admin and owner != who.name:
        raise HTTPException(
            403,
            f"sweep {sweep_id} belongs to {owner!r}: only its owner or an admin token "
            f"may {verb} it (this token is {who.name!r})",
        )
