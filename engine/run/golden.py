"""The golden cases: a few small realisations and the plane-pulse sound speed of two small
packed bars, whose digests are recorded for the current MODEL_VERSION in ``golden.json``
(beside this module), bit for bit.

The measured sound speed c scales v0 in every spec that leaves it to the material, and no
spec hash can see it: it is a result too, pinned here with the realisations.  One definition
for the two users: ``tests/test_golden.py`` and ``tests/test_soundspeed.py`` check them, and
every service worker runs them at start (:mod:`fraglab.service.fingerprint`) and refuses to
claim work when its code does not reproduce them.  ``python -m tests.golden`` rewrites the
file after a MODEL_VERSION bump.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "golden.json")

#: the golden realisations (tiny plates, a fixed sound speed: about a second together)
SPECS = [
    {"sample": {"L": 6, "H": 3}, "impact": {"v0": 0.3, "sound_speed": 1.5}, "control": {"max_steps": 1500}, "seed": 11},
    {
        "sample": {"L": 6, "H": 3},
        "impact": {"v0": 0.8, "sound_speed": 1.5, "neighbours": "beam"},
        "control": {"max_steps": 1500},
        "seed": 12,
    },
    {
        "sample": {"L": 6, "H": 4},
        "impact": {"v0": 0.5, "sound_speed": 1.5},
        "material": {"tension_only": False},
        "seed": 13,
    },
]


def digest(result) -> dict:
    """What a result is judged by: SHA-256 of its fragment masses (exact hex floats), sizes and
    classes, and of its breaking log, plus the step count."""
    h = hashlib.sha256()
    for m, s, c in zip(result.fragment_mass.tolist(), result.fragment_size.tolist(), result.fragment_class.tolist()):
        h.update(f"{m.hex()} {s} {c};".encode())
    b = hashlib.sha256(result.break_beam.tobytes() + result.break_step.tobytes())
    return {
        "fragments": h.hexdigest(),
        "breaks": b.hexdigest(),
        "steps": int(result.steps),
        "n_fragments": int(result.n_fragments),
    }


def result_digest(result) -> str:
    """One hex SHA-256 of :func:`digest`: two runs of one spec agree on it exactly when they
    agree on everything a result is judged by (the store compares it, not the bytes, which
    also hold the wall time)."""
    return hashlib.sha256(json.dumps(digest(result), sort_keys=True).encode()).hexdigest()


#: the bars of the pulse digest: packings of 14 x 14 x 6 <d>, slabs every 2 <d>
BAR_SEEDS = (1, 2)


def bar_packings():
    """The default material and its two packed bars."""
    from ..spec import MaterialSpec, SampleSpec
    from .packing import make_packing

    mat = MaterialSpec()
    return mat, [make_packing(SampleSpec(L=14, H=6), seed, mat) for seed in BAR_SEEDS]


def bar_pulses():
    """The plane-pulse measurement (docs/model.md 8.1, 8.3) on the two packed bars."""
    from .soundspeed import measure_pulse_speed

    mat, packs = bar_packings()
    return [measure_pulse_speed(pk.pos, pk.radius, mat, spacing=2.0) for pk in packs]


def pulse_digest(pulses) -> list:
    """SHA-256 of each bar's front arrival times and of its c, their least-squares slope
    (exact hex floats; the slope's sums are correctly rounded, so c is pinned too).  The
    peak times never reach a result and are not pinned."""
    return [
        hashlib.sha256((" ".join(float(t).hex() for t in r.t_front) + f" c={float(r.c).hex()}").encode()).hexdigest()
        for r in pulses
    ]


@functools.lru_cache(maxsize=1)
def recorded() -> dict:
    """The recorded file: ``model_version``, ``cases`` (each spec with its digest) and
    ``pulse_speeds`` (tests/test_soundspeed.py)."""
    with open(PATH) as f:
        return json.load(f)
