"""Finished results that the store could not take: ``<data dir>/spool/``.

A worker whose store failed (:mod:`fraglab.service.health`) does not write into it; the
realisation it has just finished is not lost either: its encoded result goes here, one file
per result (``<model version>/<spec hash>.zlib``, written to a temporary name and renamed, its
SHA-256 in the name of a sidecar).  ``fraglab salvage`` puts every spooled result with a
matching checksum into the fresh store (:mod:`fraglab.service.data.salvage`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

from fraglab.engine.result import RealisationResult

from . import db
from .data.results import encode_result

log = logging.getLogger(__name__)

SPOOL_DIR = "spool"


def spool_result(data_dir, spec_hash: str, result: RealisationResult) -> Path:
    """Write ``result`` (of the spec ``spec_hash``) to the spool; returns its file."""
    blob = encode_result(result)
    folder = Path(data_dir) / SPOOL_DIR / result.model_version
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{spec_hash}.zlib"
    tmp = folder / f".{spec_hash}.{os.getpid()}.part"
    with open(tmp, "wb") as f:
        f.write(blob)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    (folder / f"{spec_hash}.sha256").write_text(db.sha256_hex(blob))
    return path


def spooled(data_dir) -> Iterator[tuple[str, str, bytes, str]]:
    """``(model version, spec hash, blob, sha256)`` of every spooled result whose bytes match
    their recorded SHA-256 (others are logged and skipped)."""
    root = Path(data_dir) / SPOOL_DIR
    for path in sorted(root.glob("*/*.zlib")):
        spec_hash, model = path.stem, path.parent.name
        try:
            blob = path.read_bytes()
            sha = (path.with_suffix(".sha256")).read_text().strip()
        except OSError as e:
            log.warning("spooled result %s cannot be read: %s", path, e)
            continue
        if db.sha256_hex(blob) != sha:
            log.warning("spooled result %s does not match its SHA-256: skipped", path)
            continue
        yield model, spec_hash, blob, sha
