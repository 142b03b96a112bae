"""Rewrite engine/run/golden.json after a MODEL_VERSION bump: the digests of the golden
realisations and of the bars' pulse speeds (:mod:`fraglab.engine.run.golden` defines both; the
tests and every service worker check them).

    python -m tests.golden
"""

import json

from fraglab.engine import MODEL_VERSION, RealisationSpec, run_realisation
from fraglab.engine.run.golden import PATH, SPECS, bar_pulses, digest, pulse_digest


def compute() -> dict:
    return {
        "model_version": MODEL_VERSION,
        "cases": [{"spec": s, **digest(run_realisation(RealisationSpec.from_dict(s)))} for s in SPECS],
        "pulse_speeds": pulse_digest(bar_pulses()),
    }


if __name__ == "__main__":
    with open(PATH, "w") as f:
        json.dump(compute(), f, indent=1)
        f.write("\n")
