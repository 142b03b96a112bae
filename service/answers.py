"""The answers of the REST API as :class:`~.client.ServiceClient` reads them: the keys the client
and the CLI use, of the types they use them as (the server sends more; the REST shapes are in
docs/service.md and the OpenAPI schema).  :func:`checked` holds an answer to its shape, so that a
server of another kind or version is one line naming what is wrong, not a ``KeyError``.
"""

from __future__ import annotations

import json
from typing import Any

from pydantic import TypeAdapter, ValidationError
from typing_extensions import NotRequired, TypedDict

from .data.states import SweepState
from .schemas import HealthOut


class Created(TypedDict):
    """``POST /sweeps``."""

    id: str
    created: bool
    n_tasks: int
    state: SweepState


class Counts(TypedDict):
    queued: int
    running: int
    succeeded: int
    failed: int
    cancelled: int


class SweepBrief(TypedDict):
    """An entry of ``GET /sweeps``."""

    id: str
    name: str
    state: SweepState
    n_tasks: int
    done: int
    created_at: float


class SweepProgress(TypedDict):
    """A sweep with its counts (``POST /sweeps/{id}/cancel``), and its pace where it has one."""

    id: str
    state: SweepState
    n_tasks: int
    done: int
    progress: float
    counts: Counts
    name: NotRequired[str]
    from_store: NotRequired[int]
    rate_per_s: NotRequired[float | None]
    eta_s: NotRequired[float | None]


class Grid(TypedDict):
    thicknesses: list[float]
    velocities: list[float]
    realisations: int
    seed: int


class RunningTask(TypedDict):
    task: int
    H: float
    v0: float
    realisation: int
    worker: str
    progress: dict[str, Any] | None


class FailedTask(TypedDict):
    task: int
    H: float
    v0: float
    realisation: int
    error: str


class SweepDetail(SweepProgress):
    """``GET /sweeps/{id}``."""

    spec: Grid
    running: NotRequired[list[RunningTask]]
    errors: NotRequired[list[FailedTask]]


class SweepList(TypedDict):
    sweeps: list[SweepBrief]


class WorkerList(TypedDict):
    workers: list[dict[str, Any]]


class Removed(TypedDict):
    """``DELETE /sweeps/{id}``: what the deletion took out of the store."""

    tasks: int
    results: int
    bytes: int


class UserUsage(TypedDict):
    owner: str
    sweeps: int
    open_tasks: int
    results: int
    bytes: int


class Usage(TypedDict):
    """``GET /usage``."""

    users: list[UserUsage]
    max_queued_tasks: int
    max_queued_per_user: int


HEALTH = TypeAdapter(HealthOut)
CREATED = TypeAdapter(Created)
SWEEP = TypeAdapter(SweepDetail)
PROGRESS = TypeAdapter(SweepProgress)
SWEEPS = TypeAdapter(SweepList)
WORKERS = TypeAdapter(WorkerList)
REMOVED = TypeAdapter(Removed)
USAGE = TypeAdapter(Usage)
OBJECT = TypeAdapter(dict[str, Any])


class UnexpectedAnswer(ValueError):
    """An answer that is not of its shape; the message is one line."""


def checked(body: bytes, shape: TypeAdapter) -> Any:
    """The JSON ``body`` decoded, once it holds ``shape`` (strictly: a number is not a string);
    else :class:`UnexpectedAnswer` naming the first key that does not."""
    try:
        shape.validate_json(body, strict=True)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise UnexpectedAnswer(f"{where + ': ' if where else ''}{err['msg']}") from None
    return json.loads(body)
