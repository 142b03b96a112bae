"""What one checkpoint of a running sweep costs: the seconds to rewrite a real sweep file
after one more realisation has finished, with and without the tau memo a sweep keeps between
its checkpoints (fraglab.engine.analysis.stored.TauMemo), and the share of the parent process that
the checkpoint cadence leaves to it (fraglab.engine.run.sweep.CHECKPOINT_COST_FACTOR).

    .venv/bin/python bench/checkpoint_cost.py validation/campaign/H11.h5
    .venv/bin/python bench/checkpoint_cost.py validation/campaign/H15.h5 --repeat 3 --json

The file's last point loses its last realisation for the "before" state, as a sweep's file
looks one realisation before a checkpoint; the memo has seen that state.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import tempfile
import time

import numpy as np

log = logging.getLogger("bench.checkpoint_cost")


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", help="a sweep file (HDF5) to rewrite")
    ap.add_argument("--repeat", type=int, default=2, help="timings of each kind; the smallest is kept")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    from fraglab.engine.analysis.stored import TauMemo
    from fraglab.engine.io.results_io import read_sweep_h5
    from fraglab.engine.run.results_file import write_results
    from fraglab.engine.run.sweep import CHECKPOINT_COST_FACTOR

    points, attrs = read_sweep_h5(args.file)
    last = points[-1]
    before = points[:-1] + [last.select(np.arange(last.n_realisations - 1))]
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "ckpt.h5")
        fresh = min(_timed(lambda: write_results(out, points, attrs)) for _ in range(args.repeat))
        memo_times = []
        for _ in range(args.repeat):
            memo = TauMemo()
            write_results(out, before, attrs, memo=memo)
            memo_times.append(_timed(lambda m=memo: write_results(out, points, attrs, memo=m)))
        size = os.path.getsize(out)
    memo_s = min(memo_times)
    fig = {
        "file": args.file,
        "points": len(points),
        "realisations": int(sum(p.n_realisations for p in points)),
        "fragments": int(sum(p.n_fragments for p in points)),
        "file_MB": round(size / 1e6, 2),
        "checkpoint_fresh_s": round(fresh, 2),
        "checkpoint_memo_s": round(memo_s, 2),
        "speedup": round(fresh / memo_s, 1),
        "parent_share_max": round(1.0 / (1.0 + CHECKPOINT_COST_FACTOR), 3),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
    }
    if args.json:
        print(json.dumps(fig))
        return
    for k, v in fig.items():
        log.info("%-20s %s", k, v)


if __name__ == "__main__":
    main()
