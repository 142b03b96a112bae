"""fraglab.engine: the beam-particle DEM of docs/model.md and the fragment analysis.

The Python API (docs/python-api.md), the same steps as the CLI:

* :func:`run_realisation` - one impact, a pure function of a :class:`RealisationSpec`;
* :func:`run_sweep` - a grid of thicknesses x velocities x realisations on local
  processes into one HDF5 file (``fraglab sweep``);
* :func:`read_sweep` - the points and attributes of a sweep file;
* :func:`analyse` - the summary of a sweep (``fraglab analyze --json``);
* :func:`draw_massdist`, :func:`draw_moments`, :func:`draw_subsets`,
  :func:`draw_collapse` - the figures of ``fraglab plot``, drawn onto a matplotlib Axes
  or Figure that the caller owns (:mod:`fraglab.engine.figures.plots`);
* :func:`build_report` - the campaign report of a set of sweep files as Markdown, PNG and
  JSON (``fraglab report``, :mod:`fraglab.engine.report`).

Importing this package is cheap: numba, h5py, scipy and matplotlib are imported on first
use of the function that needs them.
"""

import os as _os
import sys as _sys

from .model.cpu_target import pin_numba_target as _pin_numba_target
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


_configured = "NUMBA_CACHE_DIR" not in _os.environ or "NUMBA_CPU_NAME" not in _os.environ
_os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())
_pin_numba_target()  # one compile target on every x86-64 CPU (cpu_target.py)
if _configured and "numba" in _sys.modules:
    _sys.modules["numba"].config.reload_config()

from .result import RealisationResult  # noqa: E402
from .spec import (  # noqa: E402
    CLASS_BULK,
    CLASS_NAMES,
    CLASS_SPANNING,
    CLASS_SURFACE,
    ControlSpec,
    ImpactSpec,
    MaterialSpec,
    RealisationSpec,
    RunCancelled,
    SampleSpec,
    SimulationDiverged,
    SpecError,
)
from .version import FRAGLAB_VERSION, MODEL_VERSION  # noqa: E402 - after NUMBA_CACHE_DIR is set

__all__ = [
    "CLASS_BULK",
    "CLASS_NAMES",
    "CLASS_SPANNING",
    "CLASS_SURFACE",
    "ControlSpec",
    "ImpactSpec",
    "MaterialSpec",
    "RealisationResult",
    "RealisationSpec",
    "SampleSpec",
    "SpecError",
    "RunCancelled",
    "SimulationDiverged",
    "FRAGLAB_VERSION",
    "MODEL_VERSION",
    "run_realisation",
    "run_sweep",
    "read_sweep",
    "analyse",
    "AnalysisOptions",
    "draw_massdist",
    "draw_moments",
    "draw_subsets",
    "draw_collapse",
    "plots",
    "report",
    "build_report",
    "pictures",
    "draw_plate",
    "draw_regions",
    "draw_classes",
    "animate",
]

# lazy names: attribute -> (module, attribute); matplotlib is imported on first use only
_LAZY = {
    "AnalysisOptions": (".analysis.options", "AnalysisOptions"),
    "plots": (".figures.plots", None),
    "draw_massdist": (".figures.plots", "massdist"),
    "draw_moments": (".figures.plots", "moments"),
    "draw_subsets": (".figures.plots", "subsets"),
    "draw_collapse": (".figures.plots", "collapse"),
    "report": (".report", None),
    "build_report": (".report", "build_report"),
    "pictures": (".figures.pictures", None),
    "draw_plate": (".figures.pictures", "draw_plate"),
    "draw_regions": (".figures.pictures", "draw_regions"),
    "draw_classes": (".figures.pictures", "draw_classes"),
    "animate": (".figures.pictures", "animate"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        mod_name, attr = _LAZY[name]
        mod = importlib.import_module(mod_name, __name__)
        return mod if attr is None else getattr(mod, attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


def run_realisation(spec, progress=None):
    """Run one impact realisation; see :func:`fraglab.engine.run.realisation.run_realisation`."""
    from .run.realisation import run_realisation as _run

    return _run(spec, progress=progress)


def run_sweep(  # noqa: PLR0913 - the Python API takes the flags of `fraglab sweep` by name
    thicknesses,
    velocities,
    realisations: int,
    out,
    *,
    seed: int = 0,
    sample=None,
    material=None,
    impact=None,
    control=None,
    jobs: int | None = None,
    progress=False,
    overwrite: bool = False,
    **kw,
):
    """Run a sweep (``fraglab sweep``) into the HDF5 file ``out`` and return its
    :class:`fraglab.engine.run.sweep.SweepReport` (``done``, ``skipped``, ``failed``, ``path``).

    thicknesses (H in <d>) x velocities (v0/c) x ``realisations`` per point, seeded by
    ``seed``; ``sample``, ``material``, ``impact`` and ``control`` are partial overrides
    of the RealisationSpec parts (dicts of field -> value, e.g. ``sample={"L": 12}``,
    ``impact={"sound_speed": 1.5}``).  ``jobs``: worker processes (default: all cores);
    ``progress``: True for a bar, a callable ``progress(done, total)``, or False.  An
    existing ``out`` of the same sweep is resumed unless ``overwrite``.  Other keywords
    pass to :func:`fraglab.engine.run.sweep.run_local_sweep` (``scheduler="tcp://HOST:PORT"``:
    on the workers of a Dask cluster, docs/cluster.md).
    """
    from .run.sweep import run_local_sweep
    from .run.sweepgrid import SweepSpec

    sweep = SweepSpec(
        thicknesses=thicknesses,
        velocities=velocities,
        realisations=realisations,
        seed=seed,
        sample=dict(sample or {}),
        material=dict(material or {}),
        impact=dict(impact or {}),
        control=dict(control or {}),
    )
    return run_local_sweep(sweep, out, jobs=jobs, progress=progress, overwrite=overwrite, **kw)


def read_sweep(path):
    """``(points, attrs)`` of a sweep file: a list of PointData (one per (H, v0), in grid
    order) and the file's attributes; see :func:`fraglab.engine.io.results_io.read_sweep_h5`."""
    from .io.results_io import read_sweep_h5

    return read_sweep_h5(path)


def analyse(sweep, options=None) -> dict:
    """The JSON-able summary of a sweep (``fraglab analyze --json``): ``sweep`` is a file path,
    the ``(points, attrs)`` of :func:`read_sweep`, or points; ``options``: an
    :class:`~fraglab.engine.analysis.options.AnalysisOptions` (None: the defaults) for
    :func:`fraglab.engine.analysis.summary.sweep_summary`."""
    from .analysis.options import AnalysisOptions
    from .analysis.summary import sweep_summary

    if isinstance(sweep, (str, _os.PathLike)):
        sweep = read_sweep(sweep)[0]
    return sweep_summary(sweep, options if options is not None else AnalysisOptions())
