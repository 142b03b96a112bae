"""Service throughput: task claims per second on one SQLite file, and API latency.

1. claims/s: ``--claimers`` processes (default 8) claim tasks from one SQLite file
   (``BEGIN IMMEDIATE`` + ``UPDATE ... RETURNING``) until the queue is empty;
   measured for claim only, and for claim + completion (result write + task done).
2. latency: ``fraglab serve`` on a free loopback port with ``--workers`` real
   workers running the engine on tiny plates; ``--clients`` concurrent HTTP
   clients (default 50) each send ``--requests`` ``GET /api/v1/sweeps/{id}``, once
   in a closed loop (no pause: the worst case) and once paced (a pause of about
   ``--think`` s between requests, like ``fraglab watch`` polling); p50/p90/p99/max in ms.

Usage:  python bench/service_throughput.py [--tasks 8000] [--claimers 8] [--clients 50]
                                            [--requests 40] [--workers 2] [--json]
Everything runs on loopback in a temporary directory; all loops are bounded.
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures as cf
import json
import multiprocessing as mp
import os
import platform
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import sqlite3

    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, SQLite {sqlite3.sqlite_version}"


def fill_queue(data_dir: str, n_tasks: int, seed: int = 1) -> str:
    from fraglab.engine.run.sweepgrid import SweepSpec
    from fraglab.service.queue import Queue

    n_v0 = 40
    reals = max(1, n_tasks // n_v0)
    sweep = SweepSpec(
        thicknesses=[3.0],
        velocities=[0.1 + 0.01 * i for i in range(n_v0)],
        realisations=reals,
        seed=seed,
        sample={"L": 6.0},
        impact={"sound_speed": 1.5},
    ).validate(max_tasks=10**7)
    q = Queue(data_dir)
    view, _ = q.submit_sweep(sweep, name="bench")
    q.close()
    return view["id"]


def bench_claims(n_tasks: int, claimers: int, complete: bool) -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout: the test helpers
    from tests.service_helpers import claim_loop

    with tempfile.TemporaryDirectory() as d:
        fill_queue(d, n_tasks)
        start = time.time() + 2.0
        with cf.ProcessPoolExecutor(claimers, mp_context=mp.get_context("spawn")) as pool:
            futs = [pool.submit(claim_loop, d, f"bench{i}", start, 30.0, complete) for i in range(claimers)]
            got = [f.result(timeout=600) for f in futs]
            end = time.time()
        flat = [t for g in got for t in g]
        assert len(flat) == len(set(flat)), "a task was claimed twice"
        n = len(flat)
        return {
            "case": "claim+complete" if complete else "claim",
            "claimers": claimers,
            "tasks": n,
            "seconds": round(end - start, 3),
            "per_s": round(n / (end - start), 1),
            "per_claimer": [len(g) for g in got],
        }


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) of one process, from /proc."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _get(reader, writer, request: bytes) -> int:
    """One keep-alive HTTP/1.1 GET on raw asyncio streams (a load generator far lighter
    than an HTTP library, so the figures are the server's, not the client's)."""
    writer.write(request)
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    length = 0
    for line in head.split(b"\r\n"):
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
    await reader.readexactly(length)
    return status


async def _clients(
    host: str, port: int, path: str, n_clients: int, n_requests: int, think_s: float = 0.0
) -> list[float]:
    lat: list[float] = []
    request = f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nAccept: */*\r\n\r\n".encode()

    async def one():
        reader, writer = await asyncio.open_connection(host, port)
        try:
            for _ in range(n_requests):
                t0 = time.perf_counter()
                status = await _get(reader, writer, request)
                lat.append(time.perf_counter() - t0)
                if status != 200:
                    raise RuntimeError(f"GET {path} -> {status}")
                if think_s:
                    await asyncio.sleep(think_s * (0.5 + random.random()))
        finally:
            writer.close()

    await asyncio.gather(*(one() for _ in range(n_clients)))
    return lat


def bench_latency(n_clients: int, n_requests: int, workers: int, n_tasks: int, think_s: float = 0.0) -> dict:
    import httpx

    with tempfile.TemporaryDirectory() as d:
        sid = fill_queue(d, n_tasks, seed=2)
        port = free_port()
        code = (
            "import sys; from fraglab.service.server import serve; from fraglab.service.config import Settings;"
            f"sys.exit(serve(Settings.from_env(data_dir={d!r}), port={port}, n_workers={workers}))"
        )
        proc = subprocess.Popen(
            [sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        base = f"http://127.0.0.1:{port}/api/v1"
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    if httpx.get(base + "/health", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the service did not start")
                time.sleep(0.2)
            # let the workers get going (numba from cache, first tasks running)
            deadline = time.monotonic() + 120
            while workers and httpx.get(f"{base}/sweeps/{sid}").json()["counts"]["running"] < workers:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.5)
            view0 = httpx.get(f"{base}/sweeps/{sid}").json()
            t0 = time.perf_counter()
            cpu0 = _cpu_s(proc.pid)
            lat = asyncio.run(_clients("127.0.0.1", port, f"/api/v1/sweeps/{sid}", n_clients, n_requests, think_s))
            server_cpu = _cpu_s(proc.pid) - cpu0
            wall = time.perf_counter() - t0
            view1 = httpx.get(f"{base}/sweeps/{sid}").json()
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
        lat.sort()
        ms = [x * 1000 for x in lat]

        def pct(p):
            return round(ms[min(len(ms) - 1, int(p / 100 * len(ms)))], 2)

        return {
            "case": "GET /sweeps/{id}",
            "clients": n_clients,
            "think_s": think_s,
            "requests": len(ms),
            "workers": workers,
            "running_during": view1["counts"]["running"],
            "tasks_in_sweep": view1["n_tasks"],
            "succeeded_during": view1["counts"]["succeeded"] - view0["counts"]["succeeded"],
            "seconds": round(wall, 2),
            "req_per_s": round(len(ms) / wall, 1),
            "server_cpu_ms_per_req": round(1000 * server_cpu / len(ms), 2),
            "p50_ms": pct(50),
            "p90_ms": pct(90),
            "p99_ms": pct(99),
            "max_ms": round(ms[-1], 2),
            "mean_ms": round(statistics.fmean(ms), 2),
        }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", type=int, default=8000, help="tasks in the claim benchmark")
    p.add_argument("--claimers", type=int, default=8)
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--requests", type=int, default=40, help="requests per client")
    p.add_argument("--workers", type=int, default=2, help="engine workers running during the latency test")
    p.add_argument(
        "--think", type=float, default=0.5, help="mean pause between a client's requests in the paced latency case (s)"
    )
    p.add_argument("--skip-latency", action="store_true")
    p.add_argument("--skip-claims", action="store_true")
    p.add_argument("--json", action="store_true", help="one JSON object per case")
    a = p.parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    print(f"# machine: {machine()}", file=sys.stderr)
    print(f"# command: python bench/service_throughput.py {' '.join(argv or sys.argv[1:])}", file=sys.stderr)
    cases = []
    if not a.skip_claims:
        cases.append(bench_claims(a.tasks, a.claimers, complete=False))
        cases.append(bench_claims(a.tasks, a.claimers, complete=True))
    if not a.skip_latency:
        cases.append(bench_latency(a.clients, a.requests, a.workers, n_tasks=4000))
        if a.think > 0:
            cases.append(bench_latency(a.clients, a.requests, a.workers, n_tasks=4000, think_s=a.think))
    for c in cases:
        if a.json:
            print(json.dumps(c))
        elif "per_s" in c:
            print(
                f"{c['case']:<16} {c['claimers']} processes: {c['tasks']} tasks in {c['seconds']:.2f} s "
                f"= {c['per_s']:.0f} claims/s"
            )
        else:
            mode = f"paced ~{c['think_s']:g} s" if c["think_s"] else "closed loop"
            print(
                f"{c['case']:<16} {c['clients']} clients ({mode}), {c['requests']} requests, {c['workers']} engine "
                f"workers running ({c['succeeded_during']} tasks finished meanwhile): "
                f"{c['req_per_s']:.0f} req/s, p50 {c['p50_ms']:.1f} ms, p90 {c['p90_ms']:.1f} ms, "
                f"p99 {c['p99_ms']:.1f} ms, max {c['max_ms']:.1f} ms "
                f"(server CPU {c['server_cpu_ms_per_req']:.2f} ms/request)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
