"""A `fraglab` entry point whose local sweep the test controls (for the Ctrl-C test).

``python -c "from tests.sweep_gate import main; main()" sweep ...`` runs the real CLI with
``fraglab.engine.run.sweep.run_task`` replaced by :func:`gated_run_task`: the first task
that starts runs the real realisation, every other task waits for the file
``$FRAGLAB_GATE_DIR/open`` (which the Ctrl-C test never creates).  So the sweep cannot
finish before the test's SIGINT, whatever the speed of the machine.  The wait is
bounded (``FRAGLAB_GATE_TIMEOUT_S``, default 300 s): a task then fails, so a broken
test ends rather than hangs.  Every task writes ``pid-<pid>`` into the gate directory
so the test can check that no worker outlives the interrupted sweep.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path


def gated_run_task(spec_dict: dict):
    from fraglab.engine.run import sweep as engine_sweep

    gate = Path(os.environ["FRAGLAB_GATE_DIR"])
    (gate / f"pid-{os.getpid()}").touch()
    try:
        fd = os.open(gate / "free-slot", os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        deadline = time.monotonic() + float(os.environ.get("FRAGLAB_GATE_TIMEOUT_S", "300"))
        while not (gate / "open").exists():
            if time.monotonic() > deadline:
                raise RuntimeError("sweep_gate: the gate was never opened") from None
            time.sleep(0.05)
    else:
        os.close(fd)
    # in a (spawned) worker the engine module is not patched: run_task is the real one
    return getattr(engine_sweep, "_real_run_task", engine_sweep.run_task)(spec_dict)


def main(argv: list[str] | None = None) -> None:
    from fraglab.cli.main import main as cli_main
    from fraglab.engine.run import sweep as engine_sweep

    engine_sweep._real_run_task = engine_sweep.run_task
    engine_sweep.run_task = gated_run_task
    sys.exit(cli_main(sys.argv[1:] if argv is None else argv))
