"""Issue 37 item 1: one seed gives the same bits on every CPU (engine/model/cpu_target.py).

On an AMD EPYC the bars' pulse digest differed from the one recorded on an AVX-512 Xeon:
numpy's ``np.power`` runs Intel's SVML on AVX-512 machines and libm elsewhere, and the beams'
second moment I_b = pi r_b^4 / 4 went through it; Numba compiled for each host's own CPU.
These tests pin both mechanisms where they can be seen on one machine: numpy's dispatch level
is lowered in a subprocess (the digests must not move), and the kernels' compile target is
the pinned one, not the host's.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys

import numpy as np
import pytest
from fraglab.engine.model.cpu_target import PINNED_CPU, _host_has_v3, libm_power, pin_numba_target

X86_V3 = platform.machine().lower() in ("x86_64", "amd64") and _host_has_v3()

_DIGESTS = """
import json
from fraglab.engine import RealisationSpec, run_realisation
from fraglab.engine.run.golden import SPECS, bar_pulses, digest, pulse_digest
print(json.dumps({"cases": [digest(run_realisation(RealisationSpec.from_dict(s))) for s in SPECS],
                  "pulses": pulse_digest(bar_pulses())}))
"""


def _dispatched_features() -> list[str]:
    """numpy's CPU features above its build baseline that this host has (what it dispatches to)."""
    from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_dispatch__, __cpu_features__

    return [f for f in __cpu_dispatch__ if __cpu_features__.get(f) and f not in __cpu_baseline__]


def test_libm_power_is_libm_pow_element_by_element():
    """libm_power(x, p)[i] == math.pow(x[i], p) bit for bit, shape kept (the definition)."""
    x = np.random.default_rng(3).uniform(0.2, 0.8, (7, 5))
    for p in (3, 4):
        got = libm_power(x, p)
        assert got.shape == x.shape
        assert [v.hex() for v in got.ravel().tolist()] == [math.pow(v, p).hex() for v in x.ravel().tolist()]


def test_a_users_numba_target_is_respected_and_ours_pins_cpu_and_features():
    env = {"NUMBA_CPU_NAME": "generic"}
    assert pin_numba_target(env) == "generic" and env == {"NUMBA_CPU_NAME": "generic"}
    env = {}
    got = pin_numba_target(env)
    if X86_V3:
        assert got == PINNED_CPU and env == {"NUMBA_CPU_NAME": PINNED_CPU, "NUMBA_CPU_FEATURES": ""}
    else:
        assert got is None and env == {}


@pytest.mark.skipif(not X86_V3, reason="the pinned target is x86-64-v3")
def test_the_kernels_compile_for_the_pinned_target_not_the_host():
    """Importing fraglab.engine fixes Numba's CPU name and leaves out the host's own features
    (with features left to Numba, an AVX-512 host adds them to any CPU name)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CPU")}
    code = "import fraglab.engine, numba; print(numba.config.CPU_NAME, repr(numba.config.CPU_FEATURES))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [PINNED_CPU, "''"]


@pytest.mark.timeout(600)
def test_digests_do_not_depend_on_numpys_cpu_dispatch():
    """The golden realisations and the bars' pulse digest, recorded in engine/run/golden.json, come
    out the same with numpy held to its baseline instructions (NPY_DISABLE_CPU_FEATURES): on an
    AVX-512 machine that swaps SVML for libm in numpy's transcendental ufuncs, which changed
    the bars' c before I_b went through libm_power."""
    from fraglab.engine.run.golden import recorded

    features = _dispatched_features()
    if not features:
        pytest.skip("numpy dispatches nothing above its baseline on this CPU")
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(features)}
    out = subprocess.run([sys.executable, "-c", _DIGESTS], env=env, capture_output=True, text=True, timeout=580)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    golden = recorded()
    assert got["pulses"] == golden["pulse_speeds"]
    assert got["cases"] == [{k: c[k] for k in got["cases"][0]} for c in golden["cases"]]
