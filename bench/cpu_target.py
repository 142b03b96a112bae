"""The cost of the pinned compile target (engine/model/cpu_target.py): step throughput of the kernels
compiled for ``x86-64-v3`` (what fraglab uses on every x86-64 host) against the same kernels
compiled for this host's own CPU (``NUMBA_CPU_NAME`` = LLVM's host name, what Numba does by
default), A/B interleaved in fresh processes on one thread (bench/engine_throughput.py's
step case, its packing cache shared).

Usage:  python bench/cpu_target.py [--case step-H3] [--steps 2000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def run_case(case: str, steps: int, target: dict, cache: str) -> float:
    """Beam-steps/s of one fresh process compiled for ``target`` (environment variables)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CPU")}
    env.update(target, NUMBA_NUM_THREADS="1", FRAGLAB_CACHE=cache)
    out = subprocess.run(
        [sys.executable, os.path.join(HERE, "engine_throughput.py"), "--cases", case, "--steps", str(steps), "--json"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    return next(r["beam_steps_per_s"] for r in rows if r.get("threads") == 1)


def main() -> None:
    import llvmlite.binding as llvm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="step-H3", choices=["step-H3", "step-H15"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    host = llvm.get_host_cpu_name()
    targets = {"pinned x86-64-v3": {}, f"host {host}": {"NUMBA_CPU_NAME": host}}
    cache = tempfile.mkdtemp(prefix="fraglab-bench-target-")
    got: dict[str, list[float]] = {name: [] for name in targets}
    for _ in range(a.repeats):
        for name, target in targets.items():
            got[name].append(run_case(a.case, a.steps, target, cache))
    for name, vals in got.items():
        print(
            f"{a.case} {name:22s} "
            + "  ".join(f"{v:.3g}" for v in vals)
            + f"  median {statistics.median(vals):.3g} beam-steps/s"
        )
    pinned, native = (statistics.median(v) for v in got.values())
    print(f"pinned / host = {pinned / native:.3f}")


if __name__ == "__main__":
    main()
