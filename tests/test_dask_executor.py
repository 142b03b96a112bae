"""The service and local sweeps on a Dask cluster, with real processes on loopback.

* ``fraglab serve --executor dask --dask-local 2`` (a LocalCluster of 2 worker processes)
  runs a small sweep whose every result is bit-identical to the local executor's;
* on a cluster of ``dask scheduler`` + ``dask worker`` processes whose realisations wait
  at a gate (tests/dask_gate.py, so a task is provably running when the test acts):
  a Dask worker SIGKILLed mid-task and the service restarted while futures run -> every
  task exactly once; a cancelled sweep -> its remote runs stop; the scheduler stopped
  mid-sweep -> the tasks go back to the queue, /health says the executor is unavailable,
  and once a scheduler is back the sweep completes;
* ``fraglab sweep --scheduler`` writes its HDF5 file and resumes it.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

pytest.importorskip("distributed")

from fraglab.engine.io.results_io import read_sweep_h5  # noqa: E402
from fraglab.engine.result import MACHINE_FIELDS  # noqa: E402
from fraglab.engine.run.sweep import run_local_sweep  # noqa: E402
from fraglab.engine.run.sweepgrid import SweepSpec  # noqa: E402
from fraglab.service.queue import decode_result  # noqa: E402

from .test_service_e2e import cli, db_rows, free_port, wait_for  # noqa: E402

API = "/api/v1"
TIMEOUT = 300  # bound on every wait (tiny plates; a busy machine is slow)
LEASE = "6"  # heartbeats every 2 s: a cancel reaches the dispatcher within 2 s
GATE = Path(__file__).with_name("dask_gate.py")
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TINY = ["--H", "3", "--L", "6", "--sound-speed", "1.5"]


def spawn(args, log: Path, env=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, *args],
        stdout=open(log, "a"),
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )


def stop(proc: subprocess.Popen, sig=signal.SIGKILL) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
    proc.wait(30)


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


class DaskCluster:
    """``dask scheduler`` on a loopback port and ``dask worker`` with 2 processes of one
    thread, their realisations gated by tests/dask_gate.py (``gate`` given)."""

    def __init__(self, tmp: Path, gate: Path | None):
        self.tmp, self.gate = tmp, gate
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
        if gate is not None:
            self.env["FRAGLAB_GATE_DIR"] = str(gate)
        self.scheduler = self.workers = None
        self.start()

    def start(self) -> None:
        self.scheduler = spawn(
            ["-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(self.port), "--no-dashboard"],
            self.tmp / "scheduler.log",
            self.env,
        )
        wait_for(lambda: listening(self.port), 60, "the Dask scheduler to listen")
        preload = ["--preload", str(GATE)] if self.gate is not None else []
        self.workers = spawn(
            [
                "-m",
                "distributed.cli.dask_worker",
                self.address,
                "--nworkers",
                "2",
                "--nthreads",
                "1",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
                *preload,
            ],
            self.tmp / "workers.log",
            self.env,
        )

    def stop(self) -> None:
        """Kill the scheduler first, then the workers: a scheduler that outlived its workers
        for a moment would report their runs as failed (KilledWorker, one attempt each)
        instead of losing the connection, and whether it does depends on the machine's load."""
        for p in (self.scheduler, self.workers):
            if p is not None:
                stop(p)


@pytest.fixture
def clusters():
    started: list[DaskCluster] = []
    yield started
    for c in started:
        c.stop()


class Service:
    """``fraglab serve`` on a loopback port with extra flags (e.g. the Dask executor)."""

    def __init__(self, data: Path, log: Path, *flags: str):
        self.data, self.port = data, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc = spawn(
            ["-m", "fraglab.cli.main", "serve", "--port", str(self.port), "--data", str(data), "--nice", "0", *flags],
            log,
        )
        wait_for(self.health, 60, "the service to answer /health")

    def health(self) -> dict | None:
        if self.proc.poll() is not None:
            raise AssertionError(f"fraglab serve exited with {self.proc.returncode}")
        try:
            r = httpx.get(self.url + API + "/health", timeout=5)
        except httpx.HTTPError:
            return None
        # 503 is /health's documented "degraded" answer (e.g. no live executor while work
        # waits), with the same body
        return r.json() if r.status_code in (200, 503) else None

    def executor_state(self) -> str | None:
        h = self.health()
        return h["executor"]["state"] if h else None

    def sweep(self, sid: str) -> dict:
        return httpx.get(f"{self.url}{API}/sweeps/{sid}", timeout=10).json()

    def submit(self, *args: str) -> str:
        out = cli("submit", *args, *TINY, "--json", "--url", self.url, "--data", str(self.data))
        return json.loads(out.stdout)["id"]

    def wait_done(self, sid: str, state: str = "succeeded") -> dict:
        v = wait_for(
            lambda: (v := self.sweep(sid))["state"] in ("succeeded", "failed", "cancelled") and v,
            TIMEOUT,
            f"sweep {sid} to end",
        )
        assert v["state"] == state, v
        return v


@pytest.fixture
def services():
    started: list[Service] = []
    yield started
    for s in started:
        stop(s.proc)


def results(data: Path, sid: str) -> dict[str, dict]:
    """The stored results of a sweep's tasks by spec hash, as dicts without the machine-dependent fields."""
    rows = db_rows(
        data,
        "SELECT r.spec_hash, r.encoding, r.data FROM tasks t JOIN results r "
        "ON r.spec_hash = t.spec_hash WHERE t.sweep_id = ?",
        (sid,),
    )
    out = {}
    for h, enc, blob in rows:
        d = decode_result(blob, enc).to_dict()
        out[h] = {k: v for k, v in d.items() if k not in MACHINE_FIELDS}
    return out


def assert_each_task_once(data: Path, sid: str, n: int) -> dict[int, int]:
    """Every task of the sweep succeeded, with one stored result each; returns attempts by task id."""
    tasks = db_rows(data, "SELECT id, spec_hash, status, attempts FROM tasks WHERE sweep_id = ?", (sid,))
    assert len(tasks) == n and all(t[2] == "succeeded" for t in tasks), tasks
    hashes = sorted(t[1] for t in tasks)
    stored = db_rows(
        data,
        f"SELECT spec_hash, count(*) FROM results WHERE spec_hash IN ({','.join('?' * n)}) GROUP BY spec_hash",
        hashes,
    )
    assert sorted(h for h, _ in stored) == hashes and all(c == 1 for _, c in stored)
    return {t[0]: t[3] for t in tasks}


def gate_files(gate: Path, prefix: str) -> dict[str, int]:
    """``{spec hash prefix: worker pid}`` of the gate's started- or stopped- files."""
    return {p.name.split("-", 1)[1]: int(p.read_text() or 0) for p in gate.glob(f"{prefix}-*") if p.read_text()}


def task_of(data: Path, sid: str, hash_prefix: str) -> int:
    return db_rows(
        data, "SELECT id FROM tasks WHERE sweep_id = ? AND substr(spec_hash, 1, 16) = ?", (sid, hash_prefix)
    )[0][0]


@pytest.mark.timeout(600)
def test_local_cluster_results_are_bit_identical_to_the_local_executor(tmp_path, services):
    dask_svc = Service(tmp_path / "dask", tmp_path / "dask.log", "--executor", "dask", "--dask-local", "2")
    services.append(dask_svc)
    local_svc = Service(tmp_path / "local", tmp_path / "local.log", "--workers", "2")
    services.append(local_svc)
    wait_for(lambda: dask_svc.executor_state() == "available", TIMEOUT, "/health: executor available")
    health = dask_svc.health()
    assert health["executor"]["kind"] == "dask" and health["workers"] == 1  # one worker holds the cluster
    grid = ["--v0", "0.2", "0.3", "-r", "2", "--seed", "5"]
    sid = dask_svc.submit(*grid)
    assert local_svc.submit(*grid) == sid  # the same sweep key
    for svc in (dask_svc, local_svc):
        svc.wait_done(sid)
        assert_each_task_once(svc.data, sid, 4)
    on_dask, local = results(dask_svc.data, sid), results(local_svc.data, sid)
    assert len(on_dask) == 4 and on_dask == local


def gated_cluster(tmp_path: Path, clusters: list) -> tuple[Path, DaskCluster]:
    """A Dask cluster whose tasks wait at ``tmp_path/gate`` (tests/dask_gate.py) until it opens."""
    gate = tmp_path / "gate"
    gate.mkdir()
    cluster = DaskCluster(tmp_path, gate)
    clusters.append(cluster)
    return gate, cluster


def dask_flags(cluster, *extra: str) -> tuple[str, ...]:
    """``fraglab serve`` flags of a service on ``cluster``'s scheduler."""
    return ("--executor", "dask", "--scheduler", cluster.address, "--lease", LEASE, *extra)


@pytest.mark.timeout(600)
def test_killed_dask_worker_and_restarted_service_run_every_task_once(tmp_path, clusters, services):
    gate, cluster = gated_cluster(tmp_path, clusters)
    data, log = tmp_path / "data", tmp_path / "serve.log"
    flags = dask_flags(cluster, "--grace", "1")
    svc = Service(data, log, *flags)
    services.append(svc)
    sid = svc.submit("--v0", "0.2", "-r", "3", "--seed", "8")

    # 1. both Dask workers hold a task at the gate: SIGKILL one of them mid-task
    started = wait_for(lambda: len(s := gate_files(gate, "started")) == 2 and s, TIMEOUT, "two running tasks")
    victim_hash, victim_pid = sorted(started.items())[0]
    victim = task_of(data, sid, victim_hash)
    os.kill(victim_pid, signal.SIGKILL)
    wait_for(
        lambda: (
            "Dask worker died" in (db_rows(data, "SELECT coalesce(error, '') FROM tasks WHERE id = ?", (victim,))[0][0])
        ),
        TIMEOUT,
        "the killed attempt to be failed",
    )

    # 2. restart the service while futures run (SIGTERM drains: the runs are cancelled and given back)
    svc.proc.send_signal(signal.SIGTERM)
    assert svc.proc.wait(60) == 0
    assert db_rows(data, "SELECT count(*) FROM tasks WHERE status IN ('running', 'failed')")[0][0] == 0
    svc = Service(data, log, *flags)
    services.append(svc)
    (gate / "open").touch()
    svc.wait_done(sid)
    attempts = assert_each_task_once(data, sid, 3)
    assert attempts.pop(victim) == 2 and set(attempts.values()) == {1}  # the dead worker's attempt counted


@pytest.mark.timeout(600)
def test_cancelled_sweep_stops_its_runs_on_the_cluster(tmp_path, clusters, services):
    gate, cluster = gated_cluster(tmp_path, clusters)
    svc = Service(tmp_path / "data", tmp_path / "serve.log", *dask_flags(cluster))
    services.append(svc)
    sid = svc.submit("--v0", "0.2", "-r", "3", "--seed", "9")
    started = wait_for(lambda: len(s := gate_files(gate, "started")) == 2 and s, TIMEOUT, "two running tasks")
    cli("cancel", sid, "--url", svc.url, "--data", str(svc.data))
    stopped = wait_for(lambda: len(s := gate_files(gate, "stopped")) == 2 and s, TIMEOUT, "the runs to stop")
    assert stopped.keys() == started.keys()  # the remote runs themselves raised RunCancelled
    v = svc.wait_done(sid, "cancelled")
    assert v["counts"]["cancelled"] == 3 and not results(svc.data, sid)


@pytest.mark.timeout(600)
def test_scheduler_stopped_mid_sweep_then_back_completes_the_sweep(tmp_path, clusters, services):
    gate, cluster = gated_cluster(tmp_path, clusters)
    data = tmp_path / "data"
    svc = Service(data, tmp_path / "serve.log", *dask_flags(cluster))
    services.append(svc)
    sid = svc.submit("--v0", "0.2", "-r", "3", "--seed", "10")
    wait_for(lambda: len(gate_files(gate, "started")) == 2, TIMEOUT, "two running tasks")

    cluster.stop()  # scheduler and workers gone
    assert wait_for(lambda: svc.executor_state() == "unavailable", TIMEOUT, "/health: executor unavailable")
    assert svc.health()["status"] == "degraded"
    wait_for(lambda: svc.sweep(sid)["counts"]["queued"] == 3, TIMEOUT, "the tasks back in the queue")
    assert all(a == 0 for (a,) in db_rows(data, "SELECT attempts FROM tasks"))  # given back, not failed

    (gate / "open").touch()
    cluster.start()  # the same address again
    wait_for(lambda: svc.executor_state() == "available", TIMEOUT, "/health: executor available")
    svc.wait_done(sid)
    attempts = assert_each_task_once(data, sid, 3)
    assert set(attempts.values()) == {1}


@pytest.mark.timeout(600)
def test_local_sweep_on_a_scheduler_writes_and_resumes_its_file(tmp_path, clusters):
    cluster = DaskCluster(tmp_path, None)
    clusters.append(cluster)
    sweep = SweepSpec(
        thicknesses=(3.0,),
        velocities=(0.2, 0.3),
        realisations=2,
        seed=11,
        sample={"L": 6.0},
        impact={"sound_speed": 1.5},
    )
    out = tmp_path / "sweep.h5"
    first = run_local_sweep(sweep, out, progress=False, scheduler=cluster.address, max_tasks=1)
    assert first.done == 1 and sum(p.n_realisations for p in read_sweep_h5(out)[0]) == 1
    p = cli(
        "sweep",
        *TINY,
        "--v0",
        "0.2,0.3",
        "--realisations",
        "2",
        "--seed",
        "11",
        "--no-progress",
        "--scheduler",
        cluster.address,
        "--out",
        str(out),
    )
    assert "3 realisations computed, 1 already in" in p.stderr
    points, attrs = read_sweep_h5(out)
    assert attrs["complete"] and sorted((pt.v0, pt.n_realisations) for pt in points) == [(0.2, 2), (0.3, 2)]


def test_the_slurm_example_makes_jobs_of_one_thread_workers():
    """examples/slurm_cluster.py (docs/cluster.md) builds with the installed dask-jobqueue;
    its job script (not submitted) runs one-thread workers with fraglab's environment."""
    pytest.importorskip("dask_jobqueue")
    spec = importlib.util.spec_from_file_location("slurm_cluster", EXAMPLES / "slurm_cluster.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    cluster = example.make_cluster(port=0, interface="lo")
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    for needle in (
        "#SBATCH --cpus-per-task=32",
        "#SBATCH -t 12:00:00",
        "--nthreads 1",
        "--nworkers 32",
        "--lifetime 11h40m",
        "NUMBA_NUM_THREADS=1",
        "export FRAGLAB_CACHE=",
    ):
        assert needle in script, (needle, script)
