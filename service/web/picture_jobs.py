"""Pictures of stored realisations for the web pages, recomputed on demand.

The store keeps no per-sphere labels (it does not grow for the pictures): a realisation's
pictures come from running it again (deterministic: the same fragments bit for bit,
checked against the stored fragment masses) in a queue of picture jobs with one worker
thread, and are cached as files in ``<data>/exports/pictures/<spec hash>/``.  Pages ask
:meth:`PictureJobs.request` and answer at once with the job's state and progress.

Bounded work: at most ``MAX_PENDING`` jobs wait; a request beyond that is refused (the
page says so); at most ``MAX_CACHED`` realisations keep their pictures on disk (the oldest
are removed first).
"""

from __future__ import annotations

import dataclasses
import logging
import queue as queue_mod
import shutil
import threading
from dataclasses import dataclass, field
from pathlib import Path

from fraglab.engine.figures.pictures import KINDS, STILL, check_same, recompute, write_picture

from ..export import exports_dir
from . import figures

log = logging.getLogger(__name__)
MAX_PENDING = 8
MAX_CACHED = 64
ANIMATION = ("animation", "frames")


@dataclass
class Job:
    """One recomputation: ``state`` queued / running / done / failed, the last progress."""

    key: str
    spec: object
    stored_mass: object
    animate: bool
    origin: str = ""  # the pictures' name of the realisation (engine.pictures.sweep_origin)
    state: str = "queued"
    progress: dict = field(default_factory=dict)
    error: str = ""
    done: threading.Event = field(default_factory=threading.Event)


class PictureJobs:
    """The queue of picture jobs and their cache (under ``data_dir``); ``runner(spec, frames, progress)``
    returns ``(plate, result, frames)`` (default: :func:`fraglab.engine.figures.pictures.recompute`)."""

    def __init__(self, data_dir, runner=None):
        self.data_dir = data_dir
        self.runner = runner or (lambda spec, frames, progress: recompute(spec, frames=frames, progress=progress))
        self.jobs: dict[str, Job] = {}
        self.lock = threading.Lock()
        self.pending: queue_mod.Queue = queue_mod.Queue(MAX_PENDING)
        self.thread: threading.Thread | None = None

    @property
    def root(self) -> Path:
        """``<data>/exports/pictures`` (made on first use, as the figures' directory)."""
        return exports_dir(self.data_dir) / "pictures"

    def path(self, spec_hash: str, kind: str) -> Path:
        return self.root / spec_hash / KINDS[kind]

    def have(self, spec_hash: str, kinds) -> bool:
        return all(self.path(spec_hash, k).exists() for k in kinds)

    def request(self, spec, stored_mass, animate: bool = False, origin: str = "") -> Job:
        """The job that makes the pictures of ``spec`` (a done job when they are cached), their
        titles naming the realisation by ``origin``."""
        key = spec.spec_hash()
        want = STILL + (ANIMATION if animate else ())
        with self.lock:
            job = self.jobs.get(key)
            if self.have(key, want):
                return Job(key, spec, stored_mass, animate, state="done")
            if job is not None and job.state in ("queued", "running", "failed") and (job.animate or not animate):
                return job  # a failed job stays failed: a recomputation is deterministic
            job = Job(key, spec, stored_mass, animate, origin)
            try:
                self.pending.put_nowait(job)
            except queue_mod.Full:
                job.state, job.error = (
                    "refused",
                    (f"{MAX_PENDING} pictures are being made already: reload this page in a minute"),
                )
                return job
            self.jobs[key] = job
            for old in [k for k, j in self.jobs.items() if j.state == "failed"][:-MAX_CACHED]:
                del self.jobs[old]  # the failed jobs remembered stay bounded too
            if self.thread is None or not self.thread.is_alive():
                self.thread = threading.Thread(target=self._work, name="fraglab-pictures", daemon=True)
                self.thread.start()
            return job

    def _work(self) -> None:
        while True:
            try:
                job = self.pending.get(timeout=5.0)
            except queue_mod.Empty:
                return
            self._run(job)

    def _run(self, job: Job) -> None:
        job.state = "running"
        try:
            plate, _, frames = self.runner(job.spec, job.animate, job.progress.update)
            check_same(plate, job.stored_mass, "the stored result")
            plate = dataclasses.replace(plate, origin=job.origin)
            d = self.root / job.key
            d.mkdir(parents=True, exist_ok=True)
            with figures._render_lock:
                for kind in STILL + (ANIMATION if job.animate else ()):
                    tmp = d / f".tmp-{KINDS[kind]}"  # then renamed: a page never sees half a file
                    write_picture(kind, plate, tmp, frames)
                    tmp.replace(d / KINDS[kind])
            self._prune()
            job.state = "done"
            with self.lock:  # the files are the record now; failed jobs stay, to be shown
                self.jobs.pop(job.key, None)
        except Exception as e:  # noqa: BLE001 - a failed picture is a message on its page
            log.exception("pictures of %s failed", job.key[:16])
            job.state, job.error = "failed", f"{type(e).__name__}: {e}"
        finally:
            job.done.set()

    def _prune(self) -> None:
        dirs = sorted((p for p in self.root.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime)
        for old in dirs[: max(0, len(dirs) - MAX_CACHED)]:
            shutil.rmtree(old, ignore_errors=True)
