"""Dask against the local executor: realisations per hour and per-task overhead through
``fraglab serve``, on the same small grid, side by side in one run.

    .venv/bin/python bench/dask_throughput.py                       # L = 6, H = 3, 2 v0 x 8 realisations
    .venv/bin/python bench/dask_throughput.py --rounds 2 --json

Per round and executor: ``fraglab serve`` on a free loopback port with 2 slots, the local
executor (``--workers 2``) or the Dask one (``--executor dask --dask-local 2``, a
LocalCluster of 2 worker processes); a 2-task warm-up sweep (kernels loaded, cluster
up), then the measured sweep.  Both executors run the same sweep (same seeds) on fresh
packings (an empty FRAGLAB_CACHE of their own; Numba's cache is shared and warm).
From the database: wall = last task finished - sweep submitted; realisations per hour =
tasks / wall; engine time = the results' wall_time (run_realisation, packing included);
overhead per task = (slots x wall - sum of engine times) / tasks: the time a slot spent
not running the engine (claim, dispatch, result transfer, the store's transaction, idle
waits).  Everything runs on loopback in temporary directories; all waits are bounded.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from service_throughput import free_port, machine

SLOTS = 2
EXECUTORS = {"local": ["--workers", str(SLOTS)], "dask": ["--executor", "dask", "--dask-local", str(SLOTS)]}
TIMEOUT_S = 1800


def _get(url: str):
    import httpx

    try:
        r = httpx.get(url, timeout=5)
    except httpx.HTTPError:
        return None
    return r.json() if r.status_code == 200 else None


def _wait(cond, what: str, proc: subprocess.Popen):
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"fraglab serve exited with {proc.returncode} while waiting for {what}")
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise RuntimeError(f"timed out waiting for {what}")


def _submit(url: str, token: str, body: dict) -> str:
    import httpx

    r = httpx.post(f"{url}/api/v1/sweeps", json=body, headers={"Authorization": f"Bearer {token}"}, timeout=30)
    r.raise_for_status()
    return r.json()["id"]


def run_case(executor: str, args, seed: int, numba_cache: str) -> dict:
    grid = {
        "thicknesses": [args.H],
        "velocities": args.v0,
        "sample": {"L": args.L},
        "impact": {"sound_speed": args.sound_speed},
    }
    with tempfile.TemporaryDirectory() as d:
        data = Path(d) / "data"
        env = {**os.environ, "FRAGLAB_CACHE": str(Path(d) / "cache"), "NUMBA_CACHE_DIR": numba_cache}
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fraglab.cli.main",
                "serve",
                "--port",
                str(port),
                "--data",
                str(data),
                "--nice",
                "0",
                *EXECUTORS[executor],
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            _wait(
                lambda: (h := _get(f"{url}/api/v1/health")) and h["executor"]["state"] == "available",
                "the executor",
                proc,
            )
            token = (data / "token").read_text().strip()

            def done(sid):
                v = _get(f"{url}/api/v1/sweeps/{sid}")
                return v is not None and v["state"] in ("succeeded", "failed", "cancelled") and v

            warm = _submit(url, token, {**grid, "realisations": 1, "seed": seed + 10_000})
            _wait(lambda: done(warm), "the warm-up sweep", proc)
            sid = _submit(url, token, {**grid, "realisations": args.realisations, "seed": seed})
            final = _wait(lambda: done(sid), "the sweep", proc)
            if final["state"] != "succeeded":
                raise RuntimeError(f"{executor}: the sweep ended {final['state']}: {final.get('errors')}")
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(120)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
        c = sqlite3.connect(str(data / "fraglab.sqlite"))
        created = c.execute("SELECT created_at FROM sweeps WHERE id = ?", (sid,)).fetchone()[0]
        n, last, engine = c.execute(
            "SELECT count(*), max(t.finished_at), sum(r.wall_time) FROM tasks t JOIN results r"
            " ON r.spec_hash = t.spec_hash WHERE t.sweep_id = ?",
            (sid,),
        ).fetchone()
        c.close()
    wall = last - created
    return {
        "executor": executor,
        "seed": seed,
        "slots": SLOTS,
        "realisations": n,
        "wall_s": round(wall, 2),
        "per_hour": round(3600.0 * n / wall, 1),
        "engine_s_per_task": round(engine / n, 3),
        "overhead_s_per_task": round((SLOTS * wall - engine) / n, 3),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--L", type=float, default=6.0)
    p.add_argument("--H", type=float, default=3.0)
    p.add_argument("--v0", type=float, nargs="+", default=[0.2, 0.3])
    p.add_argument("--realisations", type=int, default=8, help="per point")
    p.add_argument("--sound-speed", type=float, default=1.5)
    p.add_argument("--rounds", type=int, default=1, help="local then dask, this many times (a new seed each round)")
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    a = p.parse_args(argv)
    print(f"# machine: {machine()}", file=sys.stderr)
    print(f"# command: python bench/dask_throughput.py {' '.join(argv or sys.argv[1:])}", file=sys.stderr)
    numba_cache = tempfile.mkdtemp(prefix="fraglab-bench-numba-")
    subprocess.run(
        [sys.executable, "-c", "from fraglab.engine.run.realisation import warm_up; warm_up()"],
        check=True,
        env={**os.environ, "NUMBA_CACHE_DIR": numba_cache, "FRAGLAB_CACHE": tempfile.mkdtemp()},
    )
    for rnd in range(a.rounds):
        for executor in EXECUTORS:
            c = run_case(executor, a, seed=100 + rnd, numba_cache=numba_cache)
            c["round"] = rnd + 1
            if a.json:
                print(json.dumps(c), flush=True)
            else:
                print(
                    f"round {c['round']} {executor:<5} {c['realisations']} realisations on {c['slots']} slots in "
                    f"{c['wall_s']:.1f} s = {c['per_hour']:.0f}/hour; engine {c['engine_s_per_task']:.2f} s/task, "
                    f"overhead {c['overhead_s_per_task']:.3f} s/task",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
