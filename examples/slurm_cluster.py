"""A Dask cluster on Slurm for ``fraglab serve --executor dask`` (docs/cluster.md).

Run it on a host that may submit Slurm jobs and that the compute nodes can reach (the
scheduler lives in this process); it prints the scheduler's address and keeps the
cluster up until Ctrl-C:

    python examples/slurm_cluster.py --jobs 10                       # keep 10 nodes x 32 workers
    python examples/slurm_cluster.py --adapt 1 10                    # 1 to 10 nodes, as the queue needs
    fraglab serve --executor dask --scheduler tcp://HEAD:8786 --data /local/fraglab-data

Edit the partition, account, paths and sizes below for your site.
"""

from __future__ import annotations

import argparse
import time

import dask

SHARED = "/shared/fraglab"  # the software (a virtual environment with fraglab[dask])


def make_cluster(port: int = 8786, interface: str = "ib0"):
    from dask_jobqueue import SLURMCluster

    # The queue retries a task whose worker died (it counts the attempt); the scheduler
    # must not rerun it behind the queue's back (fraglab sets this too when it connects).
    dask.config.set({"distributed.scheduler.allowed-failures": 0})
    return SLURMCluster(
        queue="compute",
        account="mylab",
        cores=32,  # one job = one node of 32 cores ...
        processes=32,  # ... as 32 worker processes of one thread (the kernels hold the GIL)
        memory="64GB",  # 2 GB per worker (an L = 30 realisation peaks near 0.3 GB)
        walltime="12:00:00",
        interface=interface,  # the network the workers and the scheduler share
        scheduler_options={"port": port, "dashboard_address": ":8787"},
        local_directory="$TMPDIR",  # Dask's spill space on node-local disk
        log_directory=f"{SHARED}/dask-logs",
        python=f"{SHARED}/.venv/bin/python",
        job_script_prologue=[
            "export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1",
            # caches on node-local disk; the measured sound speeds copied from the service host's cache
            "export FRAGLAB_CACHE=$TMPDIR/fraglab-cache",
            f"mkdir -p $FRAGLAB_CACHE && cp -r {SHARED}/cache/soundspeed $FRAGLAB_CACHE/ 2>/dev/null || true",
        ],
        # leave before the walltime ends a job: a worker that retires hands its task back to
        # the scheduler instead of being killed with it (which would cost the task an attempt)
        worker_extra_args=["--lifetime", "11h40m", "--lifetime-stagger", "10m"],
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="a Dask cluster on Slurm for fraglab serve --executor dask")
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="Slurm jobs (nodes) to keep running (a job that ends at its walltime is replaced)",
    )
    p.add_argument(
        "--adapt",
        type=int,
        nargs=2,
        metavar=("MIN", "MAX"),
        help="scale between MIN and MAX jobs with the work queued on the scheduler "
        "(run fraglab serve with --dask-backlog so that the scheduler sees queued work)",
    )
    p.add_argument("--port", type=int, default=8786)
    a = p.parse_args(argv)
    cluster = make_cluster(a.port)
    # adapt() replaces jobs that end (scale() would not): with minimum = maximum it keeps that many
    lo, hi = a.adapt or (a.jobs, a.jobs)
    cluster.adapt(minimum_jobs=lo, maximum_jobs=hi)
    print(f"scheduler at {cluster.scheduler_address}", flush=True)
    try:
        while True:
            time.sleep(60)
    except KeyboardInterrupt:
        cluster.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
