"""The states the data layer derives, each in one place: a sweep's state from its task
counters (in Python and, for filtering before paging, in SQL), a grid cell's state from the
counts of its tasks, and which sweep states are terminal.

A task's and a worker's states are stored, not derived: :class:`fraglab.service.db.TaskState`
and :class:`fraglab.service.db.WorkerState`, each checked by the schema.
"""

from __future__ import annotations

import enum
from typing import Mapping


class SweepState(enum.StrEnum):
    """The state of a sweep, derived from its task counters (:func:`sweep_state`)."""

    QUEUED = "queued"
    RUNNING = "running"
    CANCELLING = "cancelling"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


SWEEP_STATES = tuple(SweepState)
#: the states of a sweep with nothing left to run or stop: its results no longer change
TERMINAL = frozenset({SweepState.SUCCEEDED, SweepState.FAILED, SweepState.CANCELLED})
#: the states in which cancelling a sweep stops something
CANCELLABLE = frozenset({SweepState.QUEUED, SweepState.RUNNING})

_OPEN = "(n_queued + n_running)"
_DONE = "(n_succeeded + n_failed + n_cancelled)"
#: :func:`sweep_state` as SQL conditions on a sweeps row, so that listing by state filters
#: before paging (tests check that both agree on every row).
SWEEP_STATE_SQL = {
    SweepState.SUCCEEDED: f"{_OPEN} = 0 AND n_cancelled = 0 AND n_failed = 0",
    SweepState.FAILED: f"{_OPEN} = 0 AND n_cancelled = 0 AND n_failed > 0",
    SweepState.CANCELLED: f"{_OPEN} = 0 AND n_cancelled > 0",
    SweepState.CANCELLING: f"{_OPEN} > 0 AND cancel_requested",
    SweepState.RUNNING: f"{_OPEN} > 0 AND NOT cancel_requested AND (n_running > 0 OR {_DONE} > 0)",
    SweepState.QUEUED: f"{_OPEN} > 0 AND NOT cancel_requested AND n_running = 0 AND {_DONE} = 0",
}


def sweep_state(row: Mapping) -> SweepState:
    """queued, running, cancelling, succeeded, failed or cancelled, from a sweeps row (its
    ``n_<task state>`` counters and ``cancel_requested``; in SQL: :data:`SWEEP_STATE_SQL`)."""
    open_ = row["n_queued"] + row["n_running"]
    if open_ == 0:
        if row["n_cancelled"]:
            return SweepState.CANCELLED
        return SweepState.FAILED if row["n_failed"] else SweepState.SUCCEEDED
    if row["cancel_requested"]:
        return SweepState.CANCELLING
    if row["n_running"] or row["n_succeeded"] + row["n_failed"] + row["n_cancelled"]:
        return SweepState.RUNNING
    return SweepState.QUEUED


class CellState(enum.StrEnum):
    """The state of one (H, v0) point of a sweep's grid, from its tasks (:func:`cell_state`)."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


def cell_state(counts: Mapping[str, int]) -> CellState:
    """A grid point's state from the number of its tasks in each task state: failed as soon
    as one failed, running while one runs (or some are done and more are to come), done when
    all succeeded, cancelled when the rest was cancelled, else queued."""
    total = sum(counts.values())
    if counts.get("failed"):
        return CellState.FAILED
    if counts.get("running"):
        return CellState.RUNNING
    if total and counts.get("succeeded", 0) == total:
        return CellState.DONE
    if counts.get("cancelled") and not counts.get("queued"):
        return CellState.CANCELLED
    if counts.get("succeeded"):
        return CellState.RUNNING  # partly done, more to come
    return CellState.QUEUED
