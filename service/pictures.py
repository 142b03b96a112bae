"""Pictures of stored realisations for the web pages, recomputed on demand by a picture task.

The store keeps no per-sphere labels (it does not grow for the pictures): a realisation's
pictures come from running it again (deterministic: the same fragments bit for bit, checked
against the stored fragment masses), in a worker (a picture task, :mod:`fraglab.service.jobs`),
and are cached as files in ``<data>/exports/pictures/<spec hash>/``.  At most
:data:`MAX_CACHED` realisations keep their pictures on disk (the oldest are removed first).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import threading
from pathlib import Path

from .export import exports_dir

MAX_CACHED = 64
#: the picture kinds of the breakup in time (made when asked: the run records frames)
ANIMATION = ("frames", "animation")
#: pyplot is not thread-safe: one picture drawn at a time in a process
_render_lock = threading.Lock()


def root(data_dir: str | os.PathLike) -> Path:
    """``<data>/exports/pictures`` (made on first use)."""
    return exports_dir(data_dir) / "pictures"


def picture_path(data_dir: str | os.PathLike, spec_hash: str, kind: str) -> Path:
    from fraglab.engine.figures.pictures import KINDS

    return root(data_dir) / spec_hash / KINDS[kind]


def have(data_dir: str | os.PathLike, spec_hash: str, kinds) -> bool:
    return all(picture_path(data_dir, spec_hash, k).exists() for k in kinds)


def wanted(animate: bool) -> tuple[str, ...]:
    """The picture kinds a page shows (with the breakup in time or not)."""
    from fraglab.engine.figures.pictures import STILL

    return STILL + (ANIMATION if animate else ())


def make_pictures(queue, data_dir, args: dict, progress) -> None:
    """Run the realisation ``args["spec"]`` again, check its fragments against the stored
    result and draw its pictures (each written to a temporary file, then renamed: a page
    never sees half a file).  Blocking: a worker runs it, never the API."""
    from fraglab.engine.figures.pictures import KINDS, check_same, recompute, write_picture
    from fraglab.engine.spec import RealisationSpec

    spec = RealisationSpec.from_dict(args["spec"])
    stored = queue.get_result(spec.spec_hash())
    if stored is None:
        raise LookupError(f"no stored result of the realisation {spec.spec_hash()[:16]}")
    plate, _, frames = recompute(spec, frames=args["animate"], progress=progress)
    check_same(plate, stored.fragment_mass, "the stored result")
    plate = dataclasses.replace(plate, origin=args["origin"])
    d = root(data_dir) / spec.spec_hash()
    d.mkdir(parents=True, exist_ok=True)
    with _render_lock:
        for kind in wanted(args["animate"]):
            tmp = d / f".tmp-{KINDS[kind]}"
            write_picture(kind, plate, tmp, frames)
            tmp.replace(d / KINDS[kind])
    _prune(root(data_dir))


def _prune(top: Path) -> None:
    dirs = sorted((p for p in top.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime)
    for old in dirs[: max(0, len(dirs) - MAX_CACHED)]:
        shutil.rmtree(old, ignore_errors=True)
