"""Service settings: one validated object, from defaults, environment and flags.

Every knob has an environment variable ``FRAGLAB_<NAME>`` (e.g. ``FRAGLAB_LEASE_S``);
command-line flags of ``fraglab serve`` / ``fraglab worker`` override it.  The fields of
:class:`Settings` are the one table: each carries its flag and help text
(:func:`_knob`), from which :meth:`Settings.from_env`, :meth:`Settings.add_arguments`
(the flags of serve, worker and the worker child) and :meth:`Settings.worker_args` are made.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from .db import TASK_KINDS, TaskKind

DEFAULT_DATA_DIR = "./fraglab-data"


def _knob(default=None, flag: str | None = None, help: str = "", default_factory=None, **argparse_kw):
    """A Settings field with its command-line flag (None: environment only) and help text:
    the one table from which the environment, the flags and the worker's argv are made."""
    meta = {"flag": flag, "help": help, "argparse": argparse_kw}
    if default_factory is not None:
        return field(default_factory=default_factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class Settings:
    data_dir: Path = _knob(
        flag="--data",
        help="data directory: database, token, exports",
        default_factory=lambda: Path(os.environ.get("FRAGLAB_DATA", DEFAULT_DATA_DIR)),
    )
    #: seconds a claimed task's lease lasts; the worker renews it every heartbeat_s.
    lease_s: float = _knob(30.0, "--lease", "task lease in seconds")
    #: seconds between heartbeats (None: lease_s / 3).
    heartbeat_s: float | None = _knob(None, "--heartbeat", "seconds between heartbeats (default: lease / 3)")
    #: attempts (claims) before a task that keeps failing or losing its worker is failed.
    max_attempts: int = _knob(3, "--max-attempts", "attempts before a task is failed")
    #: retry delay after a failure: retry_backoff_s * 2**(attempt-1), capped at 60 s
    #: (fraglab.service.db.retry_delay).
    retry_backoff_s: float = _knob(
        2.0, "--retry-backoff", "base of the retry delay after a failure, seconds (doubled per attempt, at most 60)"
    )
    #: seconds between reaper passes (expired leases back to the queue).
    reap_interval_s: float = _knob(2.0)
    #: seconds an idle worker waits between claim attempts.
    poll_s: float = _knob(0.5, "--poll", "seconds an idle worker waits between claim attempts")
    #: seconds a draining worker (SIGTERM) lets its running task finish before requeueing it.
    grace_s: float = _knob(
        30.0, "--grace", "seconds a running task may take to finish on SIGTERM before it is requeued"
    )
    #: request limits of POST /sweeps.
    max_realisations: int = _knob(10_000, "--max-realisations", "most realisations per point")
    max_tasks: int = _knob(100_000, "--max-tasks", "largest sweep accepted (tasks)")
    max_body_bytes: int = _knob(1 << 20)
    #: quota on queued + running tasks over all sweeps (429 beyond it); max_tasks above
    #: is the quota per submission (422 beyond it).
    max_queued_tasks: int = _knob(
        1_000_000, "--max-queued-tasks", "quota on queued + running tasks over all sweeps (429 beyond)"
    )
    #: quota on the queued + running tasks of one user's sweeps (per token name; 429 beyond it).
    max_queued_per_user: int = _knob(
        1_000_000, "--max-queued-per-user", "quota on the queued + running tasks of one user's sweeps (429 beyond)"
    )
    #: per-task limits (issue 9 item 6, service side; the engine's own bounds are in
    #: fraglab.engine.spec): a worker ends a task that runs longer than max_task_wall_s
    #: (failed, not retried; 0 = no limit); a submission whose plates would hold more than
    #: max_particles spheres, whose realisations may take more than max_task_steps steps,
    #: or whose control.n_quiet is above max_n_quiet is a 422 naming the field.
    max_task_wall_s: float = _knob(
        43_200.0,
        "--max-task-wall",
        "seconds one task may run before its worker ends it (failed, not retried; 0 = no limit)",
    )
    max_particles: int = _knob(
        200_000, "--max-particles", "most particles per plate, N ~ 0.62 L^2 H / (pi/6) (422 beyond)"
    )
    max_task_steps: int = _knob(
        10_000_000, "--max-task-steps", "most time steps one realisation may take in the worst case (422 beyond)"
    )
    max_n_quiet: int = _knob(100_000, "--max-n-quiet", "largest control.n_quiet accepted (422 beyond)")
    #: GET results.h5 / summary: most results one request may export (413 above).
    max_export_results: int = _knob(20_000)
    #: seconds a results.h5 or summary request waits for its task before answering that it
    #: is being made (202 "exporting"; the summary a 503 with Retry-After).
    export_wait_s: float = _knob(10.0)
    #: the kinds of task a worker claims: "all", or some of realisation, export, summary,
    #: picture, figure (comma-separated; e.g. a worker that only makes the API's files).
    task_kinds: str = _knob(
        "all",
        "--kinds",
        "kinds of task this worker claims: all, or a comma-separated list of realisation, export, summary, picture, figure",
    )
    #: niceness of worker processes: the API (and the transactions it waits for) keeps
    #: the CPU when workers saturate every core.  0 = same priority as the API.
    worker_nice: int = _knob(10, "--nice", "niceness added to worker processes so the API stays responsive (0 = none)")
    #: where the realisations run: "local" (worker processes of this machine) or "dask"
    #: (a Dask cluster: dask_scheduler, or a LocalCluster of dask_local processes).
    executor: str = _knob(
        "local",
        "--executor",
        "where realisations run: local worker processes, or a Dask cluster (--scheduler or --dask-local)",
        choices=("local", "dask"),
    )
    #: the Dask scheduler of executor = dask (tcp://HOST:PORT).
    dask_scheduler: str = _knob(
        "", "--scheduler", "address of the Dask scheduler for --executor dask (tcp://HOST:PORT)", metavar="ADDR"
    )
    #: executor = dask without a scheduler: start a LocalCluster of this many worker processes.
    dask_local: int = _knob(
        0,
        "--dask-local",
        "for --executor dask: start a LocalCluster of N worker processes instead of connecting to --scheduler",
    )
    #: tasks kept waiting on the Dask scheduler beyond its worker threads: a backlog that
    #: lets an adaptive cluster (adapt()) see work and scale up.
    dask_backlog: int = _knob(
        0, "--dask-backlog", "tasks queued on the Dask scheduler beyond its worker threads (for adaptive clusters)"
    )
    #: keeping the store (service/backup.py): a WAL checkpoint every checkpoint_interval_s
    #: (and at start and stop), a checked snapshot in <data dir>/snapshots every
    #: snapshot_interval_s (0 = none), the newest snapshots_keep kept.
    checkpoint_interval_s: float = _knob(30.0)
    snapshot_interval_s: float = _knob(
        3600.0, "--snapshot-interval", "seconds between snapshots of the database in DATA/snapshots (0 = none)"
    )
    snapshots_keep: int = _knob(24, "--snapshots-keep", "snapshots kept in DATA/snapshots (the newest)")
    #: /health says degraded when the data directory's file system has less free space.
    min_free_bytes: int = _knob(16 << 20)
    #: who may read without a token: "loopback" (default), "all" or "none".
    read_auth: str = _knob(
        "loopback",
        "--read-auth",
        "who reads without a token: loopback clients, all, none",
        choices=("loopback", "all", "none"),
    )
    #: the address `fraglab serve` listens on (set by serve; None: unknown, no Host check
    #: unless allowed_hosts is given).
    bind_host: str | None = _knob(None)
    #: extra Host header names accepted besides localhost, 127.0.0.1, ::1 and the bound
    #: address (comma-separated; "*" turns the DNS-rebinding check off).
    allowed_hosts: str = _knob(
        "",
        "--allowed-hosts",
        "Host header names accepted besides localhost, 127.0.0.1, ::1 and --host "
        "(comma-separated; * = no check). Guards loopback servers against DNS rebinding",
        metavar="NAMES",
    )

    def __post_init__(self):
        self.data_dir = Path(self.data_dir)
        if self.heartbeat_s is None:
            self.heartbeat_s = max(0.2, self.lease_s / 3.0)
        if self.read_auth not in ("loopback", "all", "none"):
            raise ValueError(f"read_auth = {self.read_auth!r}: must be 'loopback', 'all' or 'none'")
        if not self.lease_s > 0 or not self.heartbeat_s < self.lease_s:
            raise ValueError(f"lease_s = {self.lease_s} must be > 0 and > heartbeat_s = {self.heartbeat_s}")
        self._check_allowed_hosts()
        if not self.checkpoint_interval_s > 0 or not self.snapshot_interval_s >= 0:
            raise ValueError(
                f"checkpoint_interval_s = {self.checkpoint_interval_s} must be > 0 and "
                f"snapshot_interval_s = {self.snapshot_interval_s} >= 0 (0 = no snapshots)"
            )
        if self.snapshots_keep < 1:
            raise ValueError(f"snapshots_keep = {self.snapshots_keep} must be >= 1")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts = {self.max_attempts} must be >= 1")
        if not self.max_task_wall_s >= 0:
            raise ValueError(f"max_task_wall_s = {self.max_task_wall_s} must be >= 0 (0 = no limit)")
        for name in ("max_particles", "max_task_steps", "max_n_quiet"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} = {getattr(self, name)} must be >= 1")
        self.claim_kinds  # noqa: B018 - checks task_kinds
        self._check_executor()

    def _check_executor(self) -> None:
        """The executor and its Dask settings agree."""
        if self.executor not in ("local", "dask"):
            raise ValueError(f"executor = {self.executor!r}: must be 'local' or 'dask'")
        if self.dask_local < 0 or self.dask_backlog < 0:
            raise ValueError("dask_local and dask_backlog must be >= 0")
        dask_where = bool(self.dask_scheduler) + bool(self.dask_local)
        if self.executor == "dask" and dask_where != 1:
            raise ValueError(
                "executor = dask needs either a scheduler address (--scheduler tcp://HOST:PORT) "
                "or a local cluster (--dask-local N), not both"
            )
        if self.executor == "local" and dask_where:
            raise ValueError("--scheduler and --dask-local need --executor dask")

    def _check_allowed_hosts(self) -> None:
        for h in self.allowed_hosts.split(","):
            h = h.strip()
            if h and not re.fullmatch(r"\*|\[?[A-Za-z0-9.\-:]+\]?", h):
                raise ValueError(
                    f"allowed_hosts entry {h!r} is not a host name or address (comma-separated names, or *)"
                )

    @property
    def claim_kinds(self) -> tuple[TaskKind, ...]:
        """The kinds of :attr:`task_kinds` (ValueError unless it is "all" or names kinds)."""
        if self.task_kinds.strip() == "all":
            return TASK_KINDS
        try:
            kinds = tuple(TaskKind(k.strip()) for k in self.task_kinds.split(",") if k.strip())
        except ValueError:
            kinds = ()
        if not kinds:
            raise ValueError(f"task_kinds = {self.task_kinds!r}: must be 'all' or some of {', '.join(TASK_KINDS)}")
        return kinds

    @property
    def worker_stale_s(self) -> float:
        """Seconds without news after which ``/workers`` shows a worker as lost: one lease
        (a busy worker heartbeats every heartbeat_s), and at least two idle check-ins."""
        return max(self.lease_s, 2 * self.reap_interval_s + self.poll_s)

    @staticmethod
    def env_name(name: str) -> str:
        """The environment variable of a setting: ``FRAGLAB_<NAME>`` (``FRAGLAB_DATA`` for data_dir)."""
        return "FRAGLAB_DATA" if name == "data_dir" else "FRAGLAB_" + name.upper()

    @classmethod
    def from_env(cls, **overrides) -> "Settings":
        """Defaults, then the environment, then ``overrides`` (None values ignored)."""
        kw: dict = {}
        for f in dataclasses.fields(cls):
            env = os.environ.get(cls.env_name(f.name))
            if env is not None:
                kw[f.name] = _converter(f)(env)
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**kw)

    @classmethod
    def add_arguments(cls, parser, names) -> None:
        """Add the flags of the settings ``names`` to an argparse parser (dest = the field
        name, default None so that the environment and the defaults apply)."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for name in names:
            f = fields[name]
            meta = f.metadata
            default = DEFAULT_DATA_DIR if name == "data_dir" else f.default
            shown = (
                ""
                if default is None or "default" in meta["help"]
                else f"default {default if default != '' else 'none'}; "
            )
            kw = dict(meta["argparse"])
            if "choices" not in kw:
                kw.setdefault(
                    "metavar",
                    "DIR"
                    if name == "data_dir"
                    else "S"
                    if name.endswith("_s")
                    else "N"
                    if _converter(f) is int
                    else "X",
                )
            parser.add_argument(
                meta["flag"],
                dest=name,
                type=_converter(f),
                default=None,
                help=f"{meta['help']} ({shown}${cls.env_name(name)})",
                **kw,
            )

    @classmethod
    def from_args(cls, args, names, **extra) -> "Settings":
        """Settings from parsed flags (those of :meth:`add_arguments`) over the environment."""
        return cls.from_env(**{n: getattr(args, n, None) for n in names}, **extra)

    def worker_args(self) -> list[str]:
        """Flags that hand these settings to a ``python -m fraglab.service.worker`` child."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        out: list[str] = []
        for name in WORKER_SETTINGS:
            v = getattr(self, name)
            out += [fields[name].metadata["flag"], repr(v) if isinstance(v, float) else str(v)]
        return out


def _converter(f):
    """The type that reads a setting from text (environment or flag)."""
    return {"float": float, "int": int, "str": str, "float | None": float, "Path": Path}.get(str(f.type), str)


#: The settings of each process, in the order of their flags.
DASK_SETTINGS = ("executor", "dask_scheduler", "dask_local", "dask_backlog")
WORKER_SETTINGS = (
    "data_dir",
    "lease_s",
    "heartbeat_s",
    "max_attempts",
    "retry_backoff_s",
    "poll_s",
    "grace_s",
    "worker_nice",
    "max_task_wall_s",
    "task_kinds",
    *DASK_SETTINGS,
)
#: Settings flags of ``fraglab worker`` (and ``fraglab serve``).
SERVICE_SETTINGS = ("data_dir", "lease_s", "grace_s", "max_attempts", "worker_nice", "max_task_wall_s", *DASK_SETTINGS)
#: Settings flags of ``fraglab serve`` only (the API's).
SERVE_SETTINGS = (
    "max_tasks",
    "max_realisations",
    "max_queued_tasks",
    "max_queued_per_user",
    "max_particles",
    "max_task_steps",
    "max_n_quiet",
    "read_auth",
    "allowed_hosts",
    "snapshot_interval_s",
    "snapshots_keep",
)
