"""A `fraglab serve` whose work the fault suite controls (tests/test_faults.py).

``python -m tests.fault_entry serve ...`` runs the real CLI with two seams set:

* the workers it supervises run ``python -m tests.fault_entry --data ...``: the real
  worker loop whose engine is :func:`gated_run`, a stand-in that returns a synthetic result
  only once the test releases its realisation (``$FRAGLAB_GATE_DIR/go-<hash16>``) or opens
  the whole gate (``open``), and reports progress meanwhile, so cancel and drain stop it;
* the HDF5 writer of its workers (``fraglab.engine.io.results_io._after_point_hook``) stops
  after its first point while ``export-hold`` exists, after touching ``exporting``: the test
  kills the server and its workers mid-export at a known moment, whatever the machine's speed.

Every wait is bounded (``FRAGLAB_GATE_TIMEOUT_S``, default 300 s): a task then fails, so
a broken test ends rather than hangs.  Each completed run touches ``ran-<hash16>-<pid>``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path


def _gate() -> Path:
    return Path(os.environ["FRAGLAB_GATE_DIR"])


def _timeout() -> float:
    return float(os.environ.get("FRAGLAB_GATE_TIMEOUT_S", "300"))


def gated_run(spec, progress=None):
    from tests.service_helpers import synthetic_result

    gate, h = _gate(), spec.spec_hash()
    deadline = time.monotonic() + _timeout()
    step = 0
    while not ((gate / "open").exists() or (gate / f"go-{h[:16]}").exists()):
        if time.monotonic() > deadline:
            raise RuntimeError(f"fault_entry: realisation {h[:16]} was never released")
        if progress is not None:
            progress({"step": step})
        step += 1
        time.sleep(0.02)
    (gate / f"ran-{h[:16]}-{os.getpid()}").touch()
    return synthetic_result(h, seed=spec.seed % 1000, n_fragments=2 + spec.seed % 3)


def export_hook(i: int) -> None:
    gate = _gate()
    if i == 0 and (gate / "export-hold").exists():
        (gate / "exporting").touch()
        deadline = time.monotonic() + _timeout()
        while not (gate / "export-go").exists() and time.monotonic() < deadline:
            time.sleep(0.02)


def main(argv: list[str]) -> int:
    if argv[:1] != ["serve"]:  # a worker child: the supervisor's worker flags
        from fraglab.engine.io import results_io
        from fraglab.service import executor, worker

        executor._default_run = gated_run
        results_io._after_point_hook = export_hook  # the workers write the exports
        return worker.main(argv)
    from fraglab.cli.main import main as cli_main
    from fraglab.service.supervisor import Supervisor

    Supervisor.worker_module = "tests.fault_entry"
    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
