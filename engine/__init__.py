"""fraglab.engine: the beam-particle DEM of docs/model.md and the fragment analysis.

The public entry point is :func:`run_realisation`, a pure function of a
:class:`RealisationSpec`.
"""
import os as _os
import sys as _sys

from .version import engine_source_digest as _engine_source_digest


def _numba_cache_dir() -> str:
    """Numba's on-disk cache, keyed by a hash of the engine's sources.

    Numba invalidates a cached kernel only when its own file changes, not when a
    kernel it calls (in another module) changes; stale mixtures can crash.  Keying
    the cache directory by the sources of the whole engine avoids that.  A user's
    NUMBA_CACHE_DIR is respected.
    """
    root = _os.environ.get("FRAGLAB_CACHE") or _os.path.join(_os.path.expanduser("~"), ".cache", "fraglab")
    return _os.path.join(root, "numba", _engine_source_digest())


if "NUMBA_CACHE_DIR" not in _os.environ:
    _os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
    if "numba" in _sys.modules:
        _sys.modules["numba"].config.reload_config()

from .spec import (CLASS_BULK, CLASS_NAMES, CLASS_SPANNING, CLASS_SURFACE, ControlSpec, ImpactSpec,  # noqa: E402
                   MaterialSpec, RealisationResult, RealisationSpec, RunCancelled, SampleSpec, SimulationDiverged,
                   SpecError)
from .version import FRAGLAB_VERSION, MODEL_VERSION  # noqa: E402 - after NUMBA_CACHE_DIR is set

__all__ = [
    "CLASS_BULK", "CLASS_NAMES", "CLASS_SPANNING", "CLASS_SURFACE", "ControlSpec", "ImpactSpec",
    "MaterialSpec", "RealisationResult", "RealisationSpec", "SampleSpec", "SpecError", "RunCancelled", "SimulationDiverged",
    "FRAGLAB_VERSION", "MODEL_VERSION", "run_realisation",
]


def run_realisation(spec, progress=None):
    """Run one impact realisation; see :func:`fraglab.engine.realisation.run_realisation`."""
    from .realisation import run_realisation as _run
    return _run(spec, progress=progress)
