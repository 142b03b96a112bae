"""Versions recorded in every result's provenance.

MODEL_VERSION changes whenever a change to the engine can change a result for the
same spec; it is part of every spec hash, so the shared store never mixes models.
"""

import functools
import hashlib
import os
from importlib import metadata

MODEL_VERSION = "fraglab-model-6"


@functools.lru_cache(maxsize=1)
def engine_source_digest() -> str:
    """SHA-256 (16 hex digits) of the engine's own sources, engine/*.py.

    Keys every on-disk cache whose content the engine computes (Numba's compiled kernels,
    packings, measured sound speeds), so that a cache made by other code is never reused:
    the cache is rebuilt instead of trusted (mechanical versioning).
    """
    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            with open(os.path.join(here, name), "rb") as f:
                h.update(name.encode() + f.read())
    return h.hexdigest()[:16]


try:
    FRAGLAB_VERSION = metadata.version("fraglab")
except metadata.PackageNotFoundError:  # running from a source tree without install
    FRAGLAB_VERSION = "0+unknown"
