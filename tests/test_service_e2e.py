"""End to end with real processes, real SQLite, real HTTP and the real engine.

``fraglab serve`` on a free loopback port with a temporary data directory; a small
sweep of tiny plates submitted with the CLI from a TOML spec; one worker SIGKILLed
mid-task; the server itself SIGKILLed and restarted mid-sweep; the sweep still
completes with exactly one result per task and the fetched HDF5 reads back with
the expected realisation counts.  Then: an identical resubmission returns the
finished sweep, a sweep of already computed points completes from the store
without running the engine, and SIGTERM drains the service cleanly.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fraglab.engine.io.results_io import read_sweep_h5

log = logging.getLogger(__name__)

API = "/api/v1"
LEASE = "5"  # short lease: a killed worker's task returns within ~7 s
TIMEOUT = 600  # bound on every wait for the sweep (tiny plates; busy machines are slow)

SPEC = """\
name = "e2e"
thicknesses = [3.0]
velocities = [0.2, 0.3]
realisations = 3
seed = 5

[sample]
L = 6.0

[impact]
sound_speed = 1.5
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cli(*args, check=True, timeout=120) -> subprocess.CompletedProcess:
    p = subprocess.run(
        [sys.executable, "-m", "fraglab.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )
    if check and p.returncode != 0:
        raise AssertionError(f"fraglab {' '.join(args)} -> {p.returncode}\n{p.stdout}\n{p.stderr}")
    return p


def children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purposes
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) != "Z"
    except OSError:
        return False


def wait_for(cond, timeout: float, what: str, interval: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


class Service:
    def __init__(self, data: Path, port: int, log: Path):
        self.data, self.port, self.url = data, port, f"http://127.0.0.1:{port}"
        self.log = open(log, "a")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fraglab.cli.main",
                "serve",
                "--port",
                str(port),
                "--workers",
                "2",
                "--data",
                str(data),
                "--lease",
                LEASE,
                "--grace",
                "5",
                "--nice",
                "0",
            ],
            stdout=self.log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        self.pgid = self.proc.pid
        wait_for(self.healthy, 60, "the service to answer /health")

    def healthy(self):
        if self.proc.poll() is not None:
            raise AssertionError(f"fraglab serve exited with {self.proc.returncode}")
        try:
            return httpx.get(self.url + API + "/health", timeout=2).status_code == 200
        except httpx.HTTPError:
            return False

    def get(self, path: str) -> dict:
        r = httpx.get(self.url + API + path, timeout=10)
        r.raise_for_status()
        return r.json()

    def sweep(self, sid: str) -> dict:
        """The sweep's view; fails the test at once when tasks fail (e.g. an engine error)."""
        v = self.get(f"/sweeps/{sid}")
        if v["counts"]["failed"]:
            raise AssertionError(f"tasks failed: {v['errors']}")
        return v

    def workers(self) -> list[int]:
        return [p for p in children(self.proc.pid) if alive(p)]

    def kill_all(self):
        try:
            os.killpg(self.pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(10)
        self.log.close()


@pytest.fixture
def services():
    started: list[Service] = []
    yield started
    for s in started:
        s.kill_all()


def db_rows(data: Path, sql: str, args=()):
    c = sqlite3.connect(str(data / "fraglab.sqlite"), timeout=30)
    try:
        return c.execute(sql, args).fetchall()
    finally:
        c.close()


@pytest.mark.timeout(1800)
def kill_a_worker_mid_task(svc, sid: str) -> tuple[int, bool]:
    """SIGKILL a worker that holds a task and wait for its restart; returns (the task, whether
    it was still running when the worker died)."""
    running = wait_for(lambda: svc.sweep(sid)["running"], TIMEOUT, "a running task", 0.1)
    victim_task, owner = running[0]["task"], running[0]["worker"]
    victim_pid = int(owner.split(":")[1])
    assert victim_pid in svc.workers()
    os.kill(victim_pid, signal.SIGKILL)
    status, lease_owner = db_rows(svc.data, "SELECT status, lease_owner FROM tasks WHERE id = ?", (victim_task,))[0]
    killed_mid_task = status == "running" and lease_owner == owner
    log.info("killed worker %d holding task %d (mid-task: %s)", victim_pid, victim_task, killed_mid_task)
    # the supervisor restarts it
    wait_for(lambda: len(svc.workers()) == 2 and victim_pid not in svc.workers(), 30, "a restarted worker")
    return victim_task, killed_mid_task


def kill_the_server(svc, sid: str) -> None:
    """SIGKILL the server once the sweep has made some progress; its orphaned workers drain."""
    wait_for(lambda: svc.sweep(sid)["counts"]["succeeded"] >= 1, TIMEOUT, "a first result")
    orphans = svc.workers()
    os.kill(svc.proc.pid, signal.SIGKILL)
    svc.proc.wait(10)
    # orphaned workers notice and drain (finish within grace or give the task back)
    wait_for(lambda: not any(alive(p) for p in orphans), 60, "orphaned workers to drain and exit")
    mid = db_rows(svc.data, "SELECT count(*) FROM tasks WHERE sweep_id = ? AND status = 'succeeded'", (sid,))[0][0]
    assert mid < 6, "the sweep finished before the server was killed; make it bigger"
    log.info("server killed with %d/6 tasks done", mid)


def each_stored_once(data: Path, sid: str) -> list:
    """The sweep's 6 tasks all succeeded, each with exactly one stored result; returns them."""
    tasks = db_rows(data, "SELECT id, spec_hash, status, attempts FROM tasks WHERE sweep_id = ?", (sid,))
    hashes = [t[1] for t in tasks]
    assert len(tasks) == 6 and len(set(hashes)) == 6 and all(t[2] == "succeeded" for t in tasks)
    q = ",".join("?" * 6)
    stored = db_rows(
        data, f"SELECT spec_hash, count(*) FROM results WHERE spec_hash IN ({q}) GROUP BY spec_hash", hashes
    )
    assert sorted(h for h, _ in stored) == sorted(hashes) and all(n == 1 for _, n in stored)
    log.info("tasks (id, hash, status, attempts): %s", [(t[0], t[1][:8], t[2], t[3]) for t in tasks])
    return tasks


def new_sweep_from_the_store(svc, conn: list[str], sid: str) -> None:
    """A new sweep over already computed realisations completes from the store, engine untouched."""
    data = svc.data
    runs_before = db_rows(data, "SELECT coalesce(sum(n_done), 0) FROM workers")[0][0]
    flags = ["--H", "3", "--v0", "0.2", "--realisations", "2", "--seed", "5", "--L", "6"]
    sub = json.loads(cli("submit", *flags, "--set", "impact.sound_speed=1.5", "--json", *conn).stdout)
    assert sub["created"] and sub["id"] != sid
    assert sub["state"] == "succeeded" and sub["counts"]["succeeded"] == 2
    v = svc.get(f"/sweeps/{sub['id']}")
    assert v["from_store"] == 2
    assert all(a == 0 for (a,) in db_rows(data, "SELECT attempts FROM tasks WHERE sweep_id = ?", (sub["id"],)))
    assert db_rows(data, "SELECT coalesce(sum(n_done), 0) FROM workers")[0][0] == runs_before
    assert cli("watch", sub["id"], *conn).returncode == 0


def test_crash_recovery_end_to_end(tmp_path, services):
    data = tmp_path / "data"
    spec = tmp_path / "sweep.toml"
    spec.write_text(SPEC)
    log_path = tmp_path / "serve.log"
    svc = Service(data, free_port(), log_path)
    services.append(svc)
    assert (data / "token").exists() and "token" in log_path.read_text()
    conn = ["--url", svc.url, "--data", str(data)]

    created = json.loads(cli("submit", str(spec), "--json", *conn).stdout)
    sid = created["id"]
    assert created["created"] and created["n_tasks"] == 6

    # 1. SIGKILL a worker in the middle of a task; 2. SIGKILL the server itself.
    victim_task, killed_mid_task = kill_a_worker_mid_task(svc, sid)
    kill_the_server(svc, sid)

    # 3. Restart on the same data directory: the sweep completes.
    svc2 = Service(data, free_port(), log_path)
    services.append(svc2)
    final = wait_for(lambda: (v := svc2.sweep(sid))["state"] == "succeeded" and v, TIMEOUT, "the sweep to finish", 0.5)
    assert final["state"] == "succeeded", final
    assert final["counts"] == {"queued": 0, "running": 0, "succeeded": 6, "failed": 0, "cancelled": 0}
    tasks = each_stored_once(data, sid)
    hashes = [t[1] for t in tasks]
    if killed_mid_task:
        assert dict((t[0], t[3]) for t in tasks)[victim_task] >= 2  # the lost attempt counted

    out = tmp_path / "sweep.h5"
    conn2 = ["--url", svc2.url, "--data", str(data)]
    cli("fetch", sid, "-o", str(out), *conn2)
    points, attrs = read_sweep_h5(out)
    assert sorted((p.H, p.v0, p.n_realisations) for p in points) == [(3.0, 0.2, 3), (3.0, 0.3, 3)]
    assert sorted(str(h) for p in points for h in p.realisations["spec_hash"]) == sorted(hashes)
    assert attrs["sweep_id"] == sid
    st = cli("status", sid, *conn2)
    assert "succeeded" in st.stdout and "6/6" in st.stdout
    summary = json.loads(cli("fetch", sid, "--summary", *conn2).stdout)
    assert len(summary["summary"]["points"]) == 2

    # 4. Identical resubmission: the same, finished sweep.
    again = json.loads(cli("submit", str(spec), "--json", *conn2).stdout)
    assert again["id"] == sid and again["created"] is False and again["state"] == "succeeded"

    # 5. A new sweep over already computed realisations completes from the store.
    new_sweep_from_the_store(svc2, conn2, sid)

    # 6. SIGTERM drains: the server and its workers exit, nothing is left running.
    workers = svc2.workers()
    svc2.proc.send_signal(signal.SIGTERM)
    assert svc2.proc.wait(60) == 0
    wait_for(lambda: not any(alive(p) for p in workers), 30, "workers to exit")
    assert db_rows(data, "SELECT count(*) FROM tasks WHERE status = 'running'")[0][0] == 0
    assert not (data / "server.json").exists()
