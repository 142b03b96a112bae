"""Golden digests of a few small realisations (tests/test_golden.py).

    python -m tests.golden        # rewrite tests/data/golden.json after a MODEL_VERSION bump
"""
import hashlib
import json
import os

from fraglab.engine import MODEL_VERSION, RealisationSpec, run_realisation

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "golden.json")
SPECS = [
    {"sample": {"L": 6, "H": 3}, "impact": {"v0": 0.3, "sound_speed": 1.5}, "control": {"max_steps": 1500},
     "seed": 11},
    {"sample": {"L": 6, "H": 3}, "impact": {"v0": 0.8, "sound_speed": 1.5, "neighbours": "beam"},
     "control": {"max_steps": 1500}, "seed": 12},
    {"sample": {"L": 6, "H": 4}, "impact": {"v0": 0.5, "sound_speed": 1.5}, "material": {"tension_only": False},
     "seed": 13},
]


def digest(result) -> dict:
    """What a result is judged by: SHA-256 of its fragment masses (exact hex floats), sizes and
    classes, and of its breaking log, plus the step count."""
    h = hashlib.sha256()
    for m, s, c in zip(result.fragment_mass.tolist(), result.fragment_size.tolist(), result.fragment_class.tolist()):
        h.update(f"{m.hex()} {s} {c};".encode())
    b = hashlib.sha256(result.break_beam.tobytes() + result.break_step.tobytes())
    return {"fragments": h.hexdigest(), "breaks": b.hexdigest(), "steps": int(result.steps),
            "n_fragments": int(result.n_fragments)}


def compute() -> dict:
    return {"model_version": MODEL_VERSION,
            "cases": [{"spec": s, **digest(run_realisation(RealisationSpec.from_dict(s)))} for s in SPECS]}


if __name__ == "__main__":
    with open(PATH, "w") as f:
        json.dump(compute(), f, indent=1)
        f.write("\n")
