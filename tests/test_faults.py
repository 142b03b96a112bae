"""Fault suite (issue 9): real processes, real SQLite, real HTTP on loopback.

A small sweep runs under ``fraglab serve`` with two supervised workers whose engine is a
gated stand-in (tests/fault_entry.py): a realisation finishes only when the test releases
it, so every kill lands while tasks are running, whatever the machine's speed.  Each of
``FRAGLAB_FAULT_ROUNDS`` rounds (default 6) releases one realisation and then SIGKILLs, at
random (``FRAGLAB_FAULT_SEED``), a worker holding a task, the server alone (its workers
drain and exit), or the whole process group; the server is restarted on the same data
directory.  Then the server is SIGKILLed in the middle of an HDF5 export.  At the end:
0 tasks lost, 0 doubled (one result per task, each in the export exactly once), counters
consistent, and the export written before the crash intact.  Every wait is bounded and
waits for an event (a task running, a worker gone, a file written), never for a time.
"""

from __future__ import annotations

import hashlib
import logging
import os
import random
import signal
import sqlite3
import sys
from collections import Counter
from pathlib import Path

import httpx
import pytest
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.service.data.workers import pid_alive
from fraglab.service.export import export_is_valid

from tests.service_helpers import LiveServer, _wait

log = logging.getLogger(__name__)

API = "/api/v1"
ROOT = Path(__file__).resolve().parents[1]
ROUNDS = int(os.environ.get("FRAGLAB_FAULT_ROUNDS", "6"))
WAIT_S = 120.0  # bound on every wait for an event
# 4 points x 3 realisations (more for more rounds: each round and the export release one)
BODY = {
    "thicknesses": [3.0],
    "velocities": [0.1, 0.2, 0.3, 0.4],
    "realisations": max(3, (ROUNDS + 5) // 4),
    "seed": 11,
    "sample": {"L": 6.0},
    "impact": {"sound_speed": 1.5},
    "name": "faults",
}


def rows(data: Path, sql: str, args=()) -> list:
    c = sqlite3.connect(str(data / "fraglab.sqlite"), timeout=30)
    try:
        return c.execute(sql, args).fetchall()
    finally:
        c.close()


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class Lab:
    """The server under test, restarted as often as it is killed."""

    def __init__(self, tmp: Path):
        self.data, self.gate, self.log = tmp / "data", tmp / "gate", tmp / "serve.log"
        self.gate.mkdir()
        self.env = {
            "FRAGLAB_GATE_DIR": str(self.gate),
            "PYTHONPATH": str(ROOT),
            "FRAGLAB_SHARED_NUMBA_CACHE": "1",
            "FRAGLAB_RETRY_BACKOFF_S": "0.2",
            "FRAGLAB_REAP_INTERVAL_S": "0.5",
            "FRAGLAB_POLL_S": "0.05",
            "FRAGLAB_EXPORT_WAIT_S": "1",
            "FRAGLAB_GATE_TIMEOUT_S": "300",
        }
        self.svc: LiveServer | None = None
        self.starts = 0

    def start(self) -> LiveServer:
        self.svc = LiveServer(
            self.data,
            workers=2,
            entry=[sys.executable, "-m", "tests.fault_entry"],
            args=["--lease", "2", "--grace", "1", "--nice", "0", "--max-attempts", "1000"],
            env=self.env,
            log_path=self.log,
        ).start()
        self.starts += 1
        return self.svc

    def get(self, path: str) -> httpx.Response:
        return httpx.get(self.svc.url + API + path, timeout=30)

    def running(self) -> list[tuple[int, str, int]]:
        """(task id, lease owner, worker pid) of tasks held by a live worker of this server."""
        kids = set(self.svc.children())
        out = []
        for tid, owner in rows(self.data, "SELECT id, lease_owner FROM tasks WHERE status = 'running'"):
            pid = int(owner.split(":")[1])
            if pid in kids:
                out.append((tid, owner, pid))
        return out

    def fetch_h5(self, sid: str, out: Path) -> Path:
        """GET results.h5, following 202 "exporting" (bounded)."""

        def got():
            r = self.get(f"/sweeps/{sid}/results.h5")
            assert r.status_code in (200, 202), r.text
            if r.status_code == 200:
                out.write_bytes(r.content)
                return True
            return False

        _wait(got, WAIT_S, "the HDF5 export", 0.2)
        return out


def succeeded(lab: Lab, sid: str) -> int:
    return rows(lab.data, "SELECT count(*) FROM tasks WHERE sweep_id = ? AND status = 'succeeded'", (sid,))[0][0]


class Releaser:
    """Releases, one at a time, realisations that a live worker holds."""

    def __init__(self, lab: Lab, hashes: dict, rng: random.Random):
        self.lab, self.hashes, self.rng = lab, hashes, rng
        self.released: set[str] = set()

    def __call__(self) -> list[tuple[int, str, int]]:
        """Release one running realisation (a queued one might wait for ever behind two held
        ones); returns the running tasks."""
        running = _wait(
            lambda: [t for t in self.lab.running() if self.hashes[t[0]] not in self.released],
            WAIT_S,
            "a running task not yet released",
        )
        h = self.hashes[self.rng.choice(running)[0]]
        self.released.add(h)
        (self.lab.gate / f"go-{h[:16]}").touch()
        return running


def kill_at_random(lab: Lab, svc: LiveServer, release: Releaser, rng: random.Random, faults: Counter) -> LiveServer:
    """ROUNDS rounds: release one realisation, then SIGKILL a worker holding a task, the server
    alone or the whole group (restarting the server); returns the live server."""
    for rnd in range(ROUNDS):
        running = release()  # it completes now, or races the kill below
        action = rng.choice(["worker", "worker", "server", "group"])
        if action == "worker":
            tid, owner, pid = rng.choice(running)
            os.kill(pid, signal.SIGKILL)
            # /workers shows it lost once the supervisor saw it exit (issue 9 item 13)
            _wait(
                lambda owner=owner: any(
                    w["id"] == owner and w["state"] == "lost" for w in lab.get("/workers").json()["workers"]
                ),
                WAIT_S,
                "the killed worker lost",
            )
        elif action == "server":
            orphans = svc.children()
            svc.kill(group=False)
            _wait(
                lambda orphans=orphans: not any(pid_alive(p) for p in orphans),
                WAIT_S,
                "orphaned workers to drain and exit",
            )
            svc = lab.start()
        else:
            svc.kill(group=True)
            svc = lab.start()
        faults[action] += 1
        log.info("round %d: %s (%d tasks were running)", rnd, action, len(running))
    return svc


def kill_during_export(lab: Lab, svc: LiveServer, sid: str, release: Releaser, tmp_path: Path) -> None:
    """SIGKILL the server while it writes an HDF5 export: the export before it survives, whole,
    and nothing half-written is served."""
    _wait(lambda: succeeded(lab, sid), WAIT_S, "a first result")
    old = lab.fetch_h5(sid, tmp_path / "old.h5")
    done = sum(p.n_realisations for p in read_sweep_h5(old)[0])
    # older exports of the sweep may still be kept beside it (export.KEEP_OLD_S): the one
    # served is the one whose bytes were fetched
    before = {p: sha256(p) for p in (lab.data / "exports").glob(f"{sid}-*.h5")}
    old_sha = sha256(old)
    (cached,) = [p for p, h in before.items() if h == old_sha]
    release()  # one more result: a new export
    _wait(lambda: succeeded(lab, sid) > done, WAIT_S, "one more result")
    (lab.gate / "export-hold").touch()
    r = lab.get(f"/sweeps/{sid}/results.h5")
    assert r.status_code == 202 and r.json()["state"] == "exporting", r.text
    _wait(lambda: (lab.gate / "exporting").exists(), WAIT_S, "the export to start writing")
    svc.kill(group=True)
    assert cached.exists() and export_is_valid(cached) and sha256(cached) == old_sha
    assert sha256(old) == old_sha and sum(p.n_realisations for p in read_sweep_h5(cached)[0]) == done
    after = {p: sha256(p) for p in (lab.data / "exports").glob(f"{sid}-*.h5")}
    assert after.items() <= before.items()  # nothing half-written served, no file changed


def assert_each_stored_once(lab: Lab, sid: str, hashes: dict, tmp_path: Path) -> list:
    """0 lost, 0 doubled: one succeeded task and one stored result per realisation, counters
    consistent, and each realisation in the final export exactly once; returns the tasks."""
    n_tasks = len(hashes)
    tasks = rows(lab.data, "SELECT id, spec_hash, status, attempts FROM tasks WHERE sweep_id = ?", (sid,))
    assert len(tasks) == n_tasks and {t[2] for t in tasks} == {"succeeded"}
    assert sorted(t[1] for t in tasks) == sorted(hashes.values())
    q = ",".join("?" * n_tasks)
    sql = f"SELECT spec_hash, count(*) FROM results WHERE spec_hash IN ({q}) GROUP BY 1"
    stored = rows(lab.data, sql, list(hashes.values()))
    assert len(stored) == n_tasks and all(n == 1 for _, n in stored)
    sql = "SELECT n_queued, n_running, n_succeeded, n_failed, n_cancelled FROM sweeps WHERE id = ?"
    assert rows(lab.data, sql, (sid,))[0] == (0, 0, n_tasks, 0, 0)
    points, attrs = read_sweep_h5(lab.fetch_h5(sid, tmp_path / "final.h5"))
    in_file = [str(h) for p in points for h in p.realisations["spec_hash"]]
    assert sorted(in_file) == sorted(hashes.values())  # each exactly once
    assert attrs["n_succeeded"] == n_tasks
    return tasks


@pytest.mark.timeout(900)
def test_random_kills_lose_and_double_nothing(tmp_path):
    seed = int(os.environ.get("FRAGLAB_FAULT_SEED", str(random.SystemRandom().randrange(10**6))))
    rng = random.Random(seed)
    lab = Lab(tmp_path)
    faults: Counter = Counter()
    try:
        svc = lab.start()
        r = httpx.post(svc.url + API + "/sweeps", json=BODY, headers=svc.auth, timeout=30)
        assert r.status_code == 201, r.text
        sid, n_tasks = r.json()["id"], r.json()["n_tasks"]
        hashes = {tid: h for tid, h in rows(lab.data, "SELECT id, spec_hash FROM tasks WHERE sweep_id = ?", (sid,))}
        release = Releaser(lab, hashes, rng)
        svc = kill_at_random(lab, svc, release, rng, faults)
        kill_during_export(lab, svc, sid, release, tmp_path)
        faults["export"] += 1

        # ---- let everything finish on a fresh server --------------------------------------
        (lab.gate / "export-hold").unlink()
        (lab.gate / "open").touch()
        svc = lab.start()
        final = _wait(
            lambda: (v := lab.get(f"/sweeps/{sid}").json())["state"] == "succeeded" and v,
            WAIT_S,
            "the sweep to finish",
            0.2,
        )
        assert final["counts"] == {"queued": 0, "running": 0, "succeeded": n_tasks, "failed": 0, "cancelled": 0}
        tasks = assert_each_stored_once(lab, sid, hashes, tmp_path)
        runs = len(list(lab.gate.glob("ran-*")))
        log.info(
            "fault suite (seed %d): %d rounds, faults %s, %d server starts, %d tasks, %d runs, %d attempts",
            seed,
            ROUNDS,
            dict(faults),
            lab.starts,
            n_tasks,
            runs,
            sum(t[3] for t in tasks),
        )
        assert runs >= n_tasks
    except BaseException:
        if lab.log.exists():
            sys.stderr.write(f"fault suite seed {seed}; serve log tail:\n{lab.log.read_text()[-6000:]}\n")
        raise
    finally:
        if lab.svc is not None:
            lab.svc.stop(timeout_s=30)
