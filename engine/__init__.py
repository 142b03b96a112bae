"""fraglab.engine: the beam-particle DEM of MODEL.md and the fragment analysis.

The public entry point is :func:`run_realisation`, a pure function of a
:class:`RealisationSpec`.
"""
from .spec import (CLASS_BULK, CLASS_NAMES, CLASS_SPANNING, CLASS_SURFACE, ControlSpec, ImpactSpec,
                   MaterialSpec, RealisationResult, RealisationSpec, RunCancelled, SampleSpec, SimulationDiverged,
                   SpecError)
from .version import FRAGLAB_VERSION, MODEL_VERSION

__all__ = [
    "CLASS_BULK", "CLASS_NAMES", "CLASS_SPANNING", "CLASS_SURFACE", "ControlSpec", "ImpactSpec",
    "MaterialSpec", "RealisationResult", "RealisationSpec", "SampleSpec", "SpecError", "RunCancelled", "SimulationDiverged",
    "FRAGLAB_VERSION", "MODEL_VERSION", "run_realisation",
]


def run_realisation(spec, progress=None):
    """Run one impact realisation; see :func:`fraglab.engine.realisation.run_realisation`."""
    from .realisation import run_realisation as _run
    return _run(spec, progress=progress)
