"""Service settings: one validated object, from defaults, environment and flags.

Every knob has an environment variable ``FRAGLAB_<NAME>`` (e.g. ``FRAGLAB_LEASE_S``);
command-line flags of ``fraglab serve`` / ``fraglab worker`` override it.
"""
from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_DATA_DIR = "./fraglab-data"


@dataclass
class Settings:
    data_dir: Path = field(default_factory=lambda: Path(os.environ.get("FRAGLAB_DATA", DEFAULT_DATA_DIR)))
    #: seconds a claimed task's lease lasts; the worker renews it every heartbeat_s.
    lease_s: float = 30.0
    #: seconds between heartbeats (None: lease_s / 3).
    heartbeat_s: float | None = None
    #: attempts (claims) before a task that keeps failing or losing its worker is failed.
    max_attempts: int = 3
    #: retry delay after a failure: retry_backoff_s * 2**(attempt-1), capped at 60 s.
    retry_backoff_s: float = 2.0
    #: seconds between reaper passes (expired leases back to the queue).
    reap_interval_s: float = 2.0
    #: seconds an idle worker waits between claim attempts.
    poll_s: float = 0.5
    #: seconds a draining worker (SIGTERM) lets its running task finish before requeueing it.
    grace_s: float = 30.0
    #: request limits of POST /sweeps.
    max_realisations: int = 10_000
    max_tasks: int = 100_000
    max_body_bytes: int = 1 << 20
    #: quota on queued + running tasks over all sweeps (429 beyond it); max_tasks above
    #: is the quota per submission (422 beyond it).
    max_queued_tasks: int = 1_000_000
    #: GET results.h5 / summary: most results one request may export (413 above).
    max_export_results: int = 20_000
    #: seconds a results.h5 request waits for its export before answering 202 "exporting".
    export_wait_s: float = 10.0
    #: threads writing HDF5 exports (each export runs on one; requests never do).
    export_workers: int = 1
    #: niceness of worker processes: the API (and the transactions it waits for) keeps
    #: the CPU when workers saturate every core.  0 = same priority as the API.
    worker_nice: int = 10
    #: who may read without a token: "loopback" (default), "all" or "none".
    read_auth: str = "loopback"
    #: the address `fraglab serve` listens on (set by serve; None: unknown, no Host check
    #: unless allowed_hosts is given).
    bind_host: str | None = None
    #: extra Host header names accepted besides localhost, 127.0.0.1, ::1 and the bound
    #: address (comma-separated; "*" turns the DNS-rebinding check off).
    allowed_hosts: str = ""

    def __post_init__(self):
        self.data_dir = Path(self.data_dir)
        if self.heartbeat_s is None:
            self.heartbeat_s = max(0.2, self.lease_s / 3.0)
        if self.read_auth not in ("loopback", "all", "none"):
            raise ValueError(f"read_auth = {self.read_auth!r}: must be 'loopback', 'all' or 'none'")
        if not self.lease_s > 0 or not self.heartbeat_s < self.lease_s:
            raise ValueError(f"lease_s = {self.lease_s} must be > 0 and > heartbeat_s = {self.heartbeat_s}")
        for h in self.allowed_hosts.split(","):
            h = h.strip()
            if h and not re.fullmatch(r"\*|\[?[A-Za-z0-9.\-:]+\]?", h):
                raise ValueError(f"allowed_hosts entry {h!r} is not a host name or address "
                                 "(comma-separated names, or *)")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts = {self.max_attempts} must be >= 1")

    @classmethod
    def from_env(cls, **overrides) -> "Settings":
        kw = {}
        for f in dataclasses.fields(cls):
            env = os.environ.get("FRAGLAB_" + f.name.upper())
            if env is None or f.name == "data_dir":
                continue
            typ = {"float": float, "int": int, "str": str, "float | None": float}.get(str(f.type), str)
            kw[f.name] = typ(env)
        if "FRAGLAB_DATA" in os.environ:
            kw["data_dir"] = os.environ["FRAGLAB_DATA"]
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**kw)

    def worker_args(self) -> list[str]:
        """Flags that hand these settings to a ``python -m fraglab.service.worker`` child."""
        return ["--data", str(self.data_dir), "--lease", repr(self.lease_s),
                "--heartbeat", repr(self.heartbeat_s), "--max-attempts", str(self.max_attempts),
                "--retry-backoff", repr(self.retry_backoff_s), "--poll", repr(self.poll_s),
                "--grace", repr(self.grace_s), "--nice", str(self.worker_nice)]
