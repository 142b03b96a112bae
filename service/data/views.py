"""What the data layer returns: frozen dataclasses, one per thing a caller reads.

``to_json()`` gives the REST API's JSON of a view (the keys in the order the API has always
sent them; docs/service.md).  Jinja templates read ``view.field`` as they read dict keys.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ..db import TaskKind, TaskState, WorkerState
from .states import CellState, SweepState


class View:
    """A view's JSON: its fields, nested views as objects (:func:`dataclasses.asdict`)."""

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


@dataclass(frozen=True)
class TaskCounts(View):
    """A sweep's tasks in each task state (the order of :class:`fraglab.service.db.TaskState`)."""

    queued: int
    running: int
    succeeded: int
    failed: int
    cancelled: int


@dataclass(frozen=True)
class SweepView(View):
    """A sweep: who, what (``spec``: ``SweepSpec.to_dict()``), its counters and derived state.

    ``done``: the tasks that ran to an end (succeeded or failed; cancelled ones are not
    progress: a cancelled sweep's bar stops where its work stopped); ``progress`` = done / n_tasks."""

    id: str
    name: str
    owner: str
    state: SweepState
    priority: int
    model_version: str
    n_tasks: int
    counts: TaskCounts
    from_store: int
    done: int
    progress: float
    cancel_requested: bool
    created_at: float
    started_at: float | None
    finished_at: float | None
    spec: dict[str, Any]

    @property
    def n_results(self) -> int:
        """The sweep's results so far (its succeeded tasks)."""
        return self.counts.succeeded


@dataclass(frozen=True)
class PacedSweep(SweepView):
    """A sweep with its pace: tasks completed per second over the last few minutes, and the
    seconds left at that rate (None: not measurable, or cancelling)."""

    rate_per_s: float | None
    eta_s: float | None


@dataclass(frozen=True)
class RunningTask(View):
    task: int
    H: float
    v0: float
    realisation: int
    worker: str
    attempts: int
    progress: dict[str, Any] | None  # the last heartbeat's progress report


@dataclass(frozen=True)
class FailedTask(View):
    task: int
    H: float
    v0: float
    realisation: int
    attempts: int
    error: str


@dataclass(frozen=True)
class SweepDetail(PacedSweep):
    """A sweep with its pace, its first running tasks and its first failed ones."""

    running: list[RunningTask]
    errors: list[FailedTask]


@dataclass(frozen=True)
class GridCell(View):
    """One (H, v0) point of a sweep's grid: its tasks in each task state, and its state."""

    v0: float
    state: CellState
    counts: dict[str, int]
    total: int
    done: int


@dataclass(frozen=True)
class GridRow(View):
    H: float
    cells: list[GridCell]


@dataclass(frozen=True)
class WorkerView(View):
    """A worker of the registry (the columns of ``workers``; ``state`` as the registry judges it)."""

    id: str
    pid: int
    host: str
    state: WorkerState
    task_id: int | None
    started_at: float
    last_seen: float
    n_done: int


@dataclass(frozen=True)
class TaskBrief(View):
    """Where a task is: its kind, its sweep and point (None for a job), state and last progress report."""

    id: int
    kind: TaskKind
    sweep_id: str | None
    h: float | None
    v0: float | None
    realisation: int | None
    status: TaskState
    progress: dict[str, Any] | None


@dataclass(frozen=True)
class TokenInfo(View):
    """A per-user token as listed (never the token, nor its hash)."""

    name: str
    admin: bool
    created_at: float
    revoked_at: float | None


@dataclass(frozen=True)
class QueueStats(View):
    """The number of sweeps and of tasks in each task state, over the whole queue."""

    sweeps: int
    tasks: TaskCounts
