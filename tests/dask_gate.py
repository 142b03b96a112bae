"""A ``dask worker --preload`` for the Dask executor's tests: every realisation waits at a gate.

On a Dask worker started with ``--preload tests/dask_gate.py``,
``fraglab.engine.run_realisation`` (which ``fraglab.engine.run.dask_cluster.run_on_worker``
calls) becomes :func:`gated_run`: it writes ``started-<spec hash>`` (holding the worker's
pid) into ``$FRAGLAB_GATE_DIR``, then waits for the file ``open`` there, calling the
run's progress callback meanwhile, so that a cancel reaches it (it then writes
``stopped-<spec hash>`` and lets ``RunCancelled`` through); once the gate is open it
runs the real realisation.  So a test knows a task is running on a worker, and it
cannot finish before the test says so, whatever the speed of the machine.  The wait
is bounded (``FRAGLAB_GATE_TIMEOUT_S``, default 300 s): the run then fails.
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def gated_run(spec, progress=None, _real=None):
    from fraglab.engine.spec import RunCancelled

    gate = Path(os.environ["FRAGLAB_GATE_DIR"])
    h = spec.spec_hash()[:16]
    (gate / f"started-{h}").write_text(str(os.getpid()))
    deadline = time.monotonic() + float(os.environ.get("FRAGLAB_GATE_TIMEOUT_S", "300"))
    while not (gate / "open").exists():
        if time.monotonic() > deadline:
            raise RuntimeError("dask_gate: the gate was never opened")
        try:
            if progress is not None:
                progress({"step": 0, "gate": "closed"})
        except RunCancelled:
            (gate / f"stopped-{h}").write_text(str(os.getpid()))
            raise
        time.sleep(0.05)
    return _real(spec, progress=progress)


def dask_setup(worker) -> None:
    import functools

    import fraglab.engine as engine

    engine.run_realisation = functools.partial(gated_run, _real=engine.run_realisation)
