"""One compile target and one arithmetic for every CPU: the same seed gives the same bits on
Intel and AMD (docs/reliability.md, "Same bits on every CPU").

Two things made a result depend on the machine that computed it:

* **Numba compiles for the host CPU** by default, so an AVX-512 Xeon and an AVX2 EPYC run
  different machine code (vector width, instruction selection).  :func:`pin_numba_target`
  fixes the target before Numba is imported: ``x86-64-v3`` (AVX2 with FMA, every x86-64 CPU
  since 2013-2015) on every x86-64 host that has those instructions, with no host-specific
  features added.  A user's own ``NUMBA_CPU_NAME`` is respected; a host without them
  compiles for itself and says so (its workers then fail the fingerprint unless it happens
  to agree: :mod:`fraglab.service.fingerprint`).
* **numpy dispatches its transcendental ufuncs by CPU**: ``np.power`` (and exp, log, sin, ...)
  run Intel's SVML on AVX-512 machines and libm elsewhere, which differ in the last bit for
  some inputs.  :func:`libm_power` computes element-wise powers through Python's
  ``math.pow`` (glibc's ``pow``), the same bits on every x86-64 CPU; the engine uses it for
  every non-trivial power of an array that reaches a result (masses r^3, beam moments r_b^4).
"""

from __future__ import annotations

import logging
import math
import os
import platform

import numpy as np

log = logging.getLogger(__name__)

#: the one x86-64 compile target of the kernels (an LLVM CPU name) and what it needs
PINNED_CPU = "x86-64-v3"
_V3_FLAGS = frozenset({"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"})


def _host_flags() -> frozenset[str] | None:
    """The CPU flags of ``/proc/cpuinfo`` (Linux); None where it cannot be read."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        return None
    return None


def _host_has_v3() -> bool:
    flags = _host_flags()
    if flags is not None:
        return _V3_FLAGS <= flags
    import llvmlite.binding as llvm  # other systems: ask LLVM (about 0.1 s to import)

    have = {k for k, v in llvm.get_host_cpu_features().items() if v}
    return {"avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave"} <= have


def pin_numba_target(environ=os.environ) -> str | None:
    """Set ``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` in ``environ`` to :data:`PINNED_CPU` and
    the CPU's own features (none of the host's added); returns the CPU name Numba will compile
    for (None: the host).  Must run before Numba reads its configuration."""
    if "NUMBA_CPU_NAME" in environ:
        return environ["NUMBA_CPU_NAME"]
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    if not _host_has_v3():
        log.warning(
            "this CPU lacks the instructions of %s (AVX2, FMA): Numba compiles for the host, and its results "
            "may differ in the last bits from those of other machines",
            PINNED_CPU,
        )
        return None
    environ["NUMBA_CPU_NAME"] = PINNED_CPU
    environ["NUMBA_CPU_FEATURES"] = ""
    return PINNED_CPU


def numba_target() -> dict:
    """The compile target Numba uses in this process: ``cpu`` and ``features`` (what, beside
    the sources and the libraries, decides a kernel's bits)."""
    from numba.core import config

    return {"cpu": getattr(config, "CPU_NAME", None) or "host", "features": getattr(config, "CPU_FEATURES", None)}


def libm_power(x, exponent: float) -> np.ndarray:
    """``x ** exponent`` element by element through libm's ``pow``: the same bits on every CPU,
    where numpy's vectorised power (SVML on AVX-512 machines) differs in the last bit for
    some inputs."""
    a = np.asarray(x, np.float64)
    e = float(exponent)
    return np.fromiter((math.pow(v, e) for v in a.ravel()), np.float64, count=a.size).reshape(a.shape)
