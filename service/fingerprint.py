"""A worker's proof that its code makes the results recorded for its MODEL_VERSION.

The store is keyed by spec hash and MODEL_VERSION, so a result made by other code under the
same MODEL_VERSION (a changed constant, another numpy on another CPU) would be served as if
it were the same.  Before it claims anything, every worker runs the golden cases of
:mod:`fraglab.engine.run.golden` (three tiny realisations and the plane-pulse sound speed of two
small bars, a few seconds once the kernels are loaded) and compares their digests with those
recorded for its MODEL_VERSION: the measured c scales v0 in every spec that leaves it to the
material, so a worker whose c differs in one bit is refused like one whose fragments do; a worker
whose code does not reproduce them refuses to claim work (:class:`FingerprintMismatch`,
exit status :data:`EXIT_REFUSED`, which its supervisor does not restart).

A passing run leaves a proof in ``<cache>/fingerprints/<key>.json``, the key being the hash
of MODEL_VERSION, the engine's source digest and the toolchain (Python, numpy, numba,
llvmlite, the CPU and its features, Numba's compile target): another worker of exactly that code on exactly that
machine reads the proof instead of running the cases again.  Any change of code, library
or CPU is another key, hence a fresh run.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path

from fraglab.engine.model.cpu_target import numba_target
from fraglab.engine.run.golden import bar_pulses, digest, pulse_digest, recorded
from fraglab.engine.version import MODEL_VERSION, engine_source_digest

log = logging.getLogger(__name__)

#: the worker's exit status when its code fails the fingerprint (EX_CONFIG): not restarted
EXIT_REFUSED = 78


class FingerprintMismatch(RuntimeError):
    """This code does not reproduce the golden digests recorded for its MODEL_VERSION."""


@dataclass(frozen=True)
class Fingerprint:
    engine_digest: str  # engine_source_digest() of the code that passed
    seconds: float  # the run (0 when a proof of this exact code and machine was found)
    from_proof: bool


def toolchain() -> dict:
    """What besides the sources decides a result's bits."""
    import llvmlite
    import llvmlite.binding as llvm
    import numba
    import numpy

    return {
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "machine": platform.machine(),
        "cpu": llvm.get_host_cpu_name(),
        "cpu_features": llvm.get_host_cpu_features().flatten(),
        "numba_target": numba_target(),
    }


def proof_path() -> Path:
    from fraglab.engine.run.packing import cache_dir

    key = hashlib.sha256(
        json.dumps([MODEL_VERSION, engine_source_digest(), toolchain()], sort_keys=True).encode()
    ).hexdigest()[:24]
    return Path(cache_dir()) / "fingerprints" / f"{key}.json"


def run_cases() -> float:
    """Run the golden cases; :class:`FingerprintMismatch` names the first that differs.
    Returns the seconds taken."""
    from fraglab.engine import RealisationSpec, run_realisation

    golden = recorded()
    if golden["model_version"] != MODEL_VERSION:
        raise FingerprintMismatch(
            f"the golden digests in the package are those of {golden['model_version']}, "
            f"this engine is {MODEL_VERSION}: regenerate them (python -m tests.golden)"
        )
    t0 = time.perf_counter()
    for case in golden["cases"]:
        got = digest(run_realisation(RealisationSpec.from_dict(case["spec"])))
        wrong = [k for k in got if got[k] != case[k]]
        if wrong:
            raise FingerprintMismatch(
                f"this engine (source digest {engine_source_digest()}) does not reproduce the golden results "
                f"of {MODEL_VERSION}: case {case['spec']} differs in {', '.join(wrong)} "
                f"({', '.join(f'{k} {str(case[k])[:12]} recorded, {str(got[k])[:12]} now' for k in wrong)}); "
                "a change that changes results must bump MODEL_VERSION (engine/version.py)"
            )
    pulses = bar_pulses()
    if pulse_digest(pulses) != golden["pulse_speeds"]:
        raise FingerprintMismatch(
            f"this engine (source digest {engine_source_digest()}) does not reproduce the golden results "
            f"of {MODEL_VERSION}: the sound speed measured on the golden bars differs (c = "
            f"{', '.join(repr(r.c) for r in pulses)} now), and c scales v0 in every spec that leaves it to the "
            "material; a change that changes results must bump MODEL_VERSION (engine/version.py)"
        )
    return time.perf_counter() - t0


def verify() -> Fingerprint:
    """The proof for this code on this machine: found, or made by running the cases."""
    path = proof_path()
    try:
        proof = json.loads(path.read_text())
        if proof.get("model_version") == MODEL_VERSION and proof.get("engine_digest") == engine_source_digest():
            return Fingerprint(engine_source_digest(), 0.0, True)
    except (OSError, ValueError):
        pass
    seconds = run_cases()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        tmp.write_text(
            json.dumps(
                {
                    "model_version": MODEL_VERSION,
                    "engine_digest": engine_source_digest(),
                    "toolchain": toolchain(),
                    "seconds": round(seconds, 3),
                    "at": time.time(),
                }
            )
        )
        os.replace(tmp, path)
    except OSError as e:  # no proof left: the next worker runs the cases again
        log.warning("cannot record the fingerprint proof in %s: %s", path, e)
    return Fingerprint(engine_source_digest(), seconds, False)
