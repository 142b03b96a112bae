"""Golden digests of a few small realisations (tests/test_golden.py; the cases, their digest
and the recorded file are :mod:`fraglab.engine.golden`, which the service's workers check at
start too) and of the pulse speeds measured on two small packed bars (tests/test_soundspeed.py):
the measured c scales v0 in every spec that leaves it to the material, so it is a result too.

    python -m tests.golden        # rewrite engine/golden.json after a MODEL_VERSION bump
"""

import hashlib
import json

from fraglab.engine import MODEL_VERSION, RealisationSpec, run_realisation
from fraglab.engine.golden import PATH, SPECS, digest
from fraglab.engine.packing import make_packing
from fraglab.engine.soundspeed import measure_pulse_speed
from fraglab.engine.spec import MaterialSpec, SampleSpec

BAR_SEEDS = (1, 2)  # packings of 14 x 14 x 6, slabs every 2 <d>


def bar_packings():
    """The default material and its two packed bars."""
    mat = MaterialSpec()
    return mat, [make_packing(SampleSpec(L=14, H=6), seed, mat) for seed in BAR_SEEDS]


def bar_pulses():
    """The plane-pulse measurement (docs/model.md 8.1, 8.3) on the two packed bars."""
    mat, packs = bar_packings()
    return [measure_pulse_speed(pk.pos, pk.radius, mat, spacing=2.0) for pk in packs]


def pulse_digest(pulses) -> list:
    """SHA-256 of each bar's front arrival times and of its c, their least-squares slope
    (exact hex floats; the slope's sums are correctly rounded since model 6, so c is pinned
    too).  The peak times never reach a result and are not pinned."""
    return [
        hashlib.sha256((" ".join(float(t).hex() for t in r.t_front) + f" c={float(r.c).hex()}").encode()).hexdigest()
        for r in pulses
    ]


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
