"""Results are tied to the code that made them: small realisations must reproduce the digests
recorded for the current MODEL_VERSION (engine/run/golden.json), bit for bit."""

import pytest
from fraglab.engine import MODEL_VERSION, RealisationSpec, run_realisation
from fraglab.engine.run.golden import digest, recorded


def _golden():
    return recorded()


def test_golden_file_belongs_to_this_model_version():
    """After a MODEL_VERSION bump the digests must be regenerated (python -m tests.golden)."""
    assert _golden()["model_version"] == MODEL_VERSION, (
        f"engine/run/golden.json was made by {_golden()['model_version']}, the engine is {MODEL_VERSION}: "
        "regenerate it with `python -m tests.golden`"
    )


@pytest.mark.parametrize("case", range(len(_golden()["cases"])))
def test_results_unchanged_without_a_model_version_bump(case):
    g = _golden()["cases"][case]
    got = digest(run_realisation(RealisationSpec.from_dict(g["spec"])))
    assert got == {k: g[k] for k in got}, (
        f"the results of {g['spec']} changed while MODEL_VERSION is still {MODEL_VERSION}: a change that can "
        "change a result must bump MODEL_VERSION in engine/version.py (then run `python -m tests.golden`)"
    )
