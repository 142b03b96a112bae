"""The campaign's frozen install's ``fraglab``, with a sweep's checkpoint every 10 minutes.

The frozen model-6 install (commit 4d6864f, docs/validation.md) analyses every point again at
each checkpoint, every 30 s; on the thick plates that takes longer than the interval and
starves the sweep (bench/README.md, "The checkpoints of a long sweep"; fixed in 0.6.4). This
runs the same install's CLI with ``checkpoint_seconds=600``: the same code writes the same
results, less often.  Run it with the frozen install's Python::

    FRAGLAB="/abs/frozen/.venv/bin/python /abs/validation/campaign/frozen_fraglab.py" bash run_H15.sh
"""

import functools
import sys

import fraglab.engine.sweep as sweep

sweep.run_local_sweep = functools.partial(sweep.run_local_sweep, checkpoint_seconds=600.0, checkpoint_every=10_000)

if __name__ == "__main__":
    from fraglab.cli.main import main

    sys.exit(main(sys.argv[1:]))
