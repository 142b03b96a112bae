"""Issue 37 item 4: a damaged WAL or database loses no accepted work.

* a WAL removed, a database file replaced or truncated under a running service is found by
  the next write, which is refused (503), and the failure is recorded for every process;
* a worker whose store failed writes nothing into it and keeps its finished result in the
  spool;
* ``fraglab salvage`` rebuilds the store from every row that can still be read (checksums
  kept), the spool and the newest snapshot, and queues again what did not survive.
"""

from __future__ import annotations

import dataclasses
import os
import sqlite3
import subprocess
import sys

import pytest
from fastapi.testclient import TestClient
from fraglab.engine.version import engine_source_digest
from fraglab.service import backup, db
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings
from fraglab.service.data.salvage import build_salvaged, salvage
from fraglab.service.executor import ThreadExecutor
from fraglab.service.health import FAILED_MARKER, StoreFailed, StoreHealth, recorded_failure
from fraglab.service.queue import Queue
from fraglab.service.spool import spooled
from fraglab.service.worker import Worker

from tests.service_helpers import synthetic_result, tiny_sweep

from .test_api import API, BODY, LOCAL

CLI = [sys.executable, "-m", "fraglab.cli.main"]


def _wal(data):
    return data / "fraglab.sqlite-wal"


def test_a_wal_removed_under_a_running_server_stops_every_write_at_once(tmp_path):
    """The issue: with the WAL deleted the server went on answering 201 while /health said 503,
    and the accepted sweeps were gone after a restart.  Now the next write is refused."""
    client = TestClient(create_app(Settings(data_dir=tmp_path)), client=LOCAL)
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    assert client.post(f"{API}/sweeps", json=BODY, headers=auth).status_code == 201
    os.unlink(_wal(tmp_path))
    r = client.post(f"{API}/sweeps", json={**BODY, "seed": 9}, headers=auth)
    assert r.status_code == 503 and "WAL" in r.json()["message"] and "salvage" in r.json()["message"], r.text
    assert "WAL" in recorded_failure(tmp_path)  # every other process reads it
    with pytest.raises(StoreFailed, match="WAL"):
        StoreHealth(tmp_path, 0).ensure_writable()
    h = client.get(f"{API}/health")
    assert h.status_code == 503 and any("WAL" in p for p in h.json()["problems"]), h.text
    client.app.state.queue.close()


def test_a_database_file_replaced_or_truncated_is_found_by_the_next_write(tmp_path):
    q = Queue(tmp_path)
    q.submit_sweep(tiny_sweep(n_v0=2, realisations=4))
    backup.checkpoint(db.db_path(tmp_path))
    health = StoreHealth(tmp_path, 0)
    health.ensure_writable()
    size = db.db_path(tmp_path).stat().st_size
    with open(db.db_path(tmp_path), "r+b") as f:
        f.truncate(size // 2)
    with pytest.raises(StoreFailed, match="shorter than"):
        health.ensure_writable()
    q.close()
    health.close()

    other = tmp_path / "other"
    q = Queue(other)
    health = StoreHealth(other, 0)
    copy = other / "copy.sqlite"
    backup.backup_file(other, copy)
    os.replace(copy, db.db_path(other))
    with pytest.raises(StoreFailed, match="replaced"):
        health.ensure_writable()
    q.close()
    health.close()


def test_a_worker_whose_store_fails_writes_nothing_and_spools_its_result(tmp_path):
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=2))

    def run(spec, progress=None):  # the store fails while the realisation runs
        os.unlink(_wal(tmp_path))
        return synthetic_result(spec.spec_hash(), seed=3)

    w = Worker(Settings(data_dir=tmp_path, lease_s=5, poll_s=0.05), executor=ThreadExecutor(run), queue=q)
    w.run(max_tasks=2, idle_exit_s=1)
    assert w.store_failed and "WAL" in w.store_failed and w.n_run == 1  # claimed nothing more
    got = list(spooled(tmp_path))
    ran = [r for r in q.task_rows(view.id) if r["status"] == "running"]
    assert [g[1] for g in got] == [r["spec_hash"] for r in ran] and len(got) == 1
    assert (tmp_path / FAILED_MARKER).is_file()
    q.close()


def _damage_index(data, name: str) -> None:
    """Overwrite the root page of index ``name`` with garbage: the file is malformed, while a
    full scan of its table (which does not use the index) still reads every row."""
    c = sqlite3.connect(str(db.db_path(data)))
    page_size = c.execute("PRAGMA page_size").fetchone()[0]
    root = c.execute("SELECT rootpage FROM sqlite_master WHERE name = ?", (name,)).fetchone()[0]
    c.close()
    with open(db.db_path(data), "r+b") as f:
        f.seek((root - 1) * page_size)
        f.write(b"\xa5" * page_size)


def test_salvage_brings_back_every_readable_result_and_the_spool_after_the_issues_damage(tmp_path):
    """The issue: the WAL cut to zero after a sweep finished, the database malformed, the only
    restorable copy held 3 of 8 results while all 8 rows were readable with valid checksums."""
    data = tmp_path / "data"
    q = Queue(data)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=2, realisations=5))
    backup.snapshot(data, keep=2)  # an old snapshot: no result yet
    for _ in range(8):
        t = q.claim("w", 30)
        assert q.complete(t, synthetic_result(t.spec_hash, seed=t.id))
    last = q.claim("w", 30)  # the ninth finished after the store failed: spooled
    from fraglab.service.spool import spool_result

    made = dataclasses.replace(synthetic_result(last.spec_hash, seed=last.id), engine_digest=engine_source_digest())
    spool_result(data, last.spec_hash, made)
    q.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    stored = dict(q.conn.execute("SELECT spec_hash, sha256 FROM results").fetchall())
    q.close()
    assert len(stored) == 8
    _damage_index(data, "tasks_claim")
    with open(_wal(data), "w+b"):
        pass  # the WAL cut to zero
    c = sqlite3.connect(str(db.db_path(data)))
    assert c.execute("PRAGMA quick_check").fetchone()[0] != "ok"  # malformed
    c.close()

    out = subprocess.run([*CLI, "salvage", "--data", str(data)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "1 result(s) from the spool" in out.stdout and "0 damaged" in out.stdout, out.stdout
    q = Queue(data)
    assert q.integrity_problem() is None
    now = dict(q.conn.execute("SELECT spec_hash, sha256 FROM results").fetchall())
    assert {h: now[h] for h in stored} == stored and last.spec_hash in now and len(now) == 9
    v = q.get_sweep(view.id, detail=False)
    assert (v.counts.succeeded, v.counts.queued, v.counts.running) == (8, 2, 0)  # the running one queued again
    rows = q.task_rows(view.id)
    assert len(rows) == 10 and sorted(r["status"] for r in rows) == ["queued"] * 2 + ["succeeded"] * 8
    t = q.claim("w2", 30)  # the queue works again; the spooled result completes from the store
    assert t is not None and q.has_result(last.spec_hash)
    q.close()
    aside = list(data.glob("damaged-*"))
    assert len(aside) == 1 and (aside[0] / "fraglab.sqlite").is_file() and (aside[0] / "spool").is_dir()
    assert not (data / FAILED_MARKER).exists()


def test_salvage_rebuilds_lost_task_rows_from_the_sweep_and_drops_damaged_results(tmp_path):
    data = tmp_path / "data"
    complete_n = 3
    q = Queue(data)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=2, realisations=2))
    for _ in range(complete_n):
        t = q.claim("w", 30)
        assert q.complete(t, synthetic_result(t.spec_hash, seed=t.id))
    victim = q.conn.execute("SELECT spec_hash FROM results ORDER BY spec_hash LIMIT 1").fetchone()[0]
    q.conn.execute("UPDATE results SET data = zeroblob(10) WHERE spec_hash = ?", (victim,))  # bit rot
    q.conn.execute("DELETE FROM tasks WHERE realisation = 1")  # rows that did not survive
    q.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    q.close()
    report = build_salvaged(data, tmp_path / "fresh.sqlite")
    assert report.bad_results == 1 and report.rows["results"] == complete_n - 1
    c = sqlite3.connect(str(tmp_path / "fresh.sqlite"))
    c.row_factory = sqlite3.Row
    tasks = c.execute("SELECT realisation, status, spec_hash FROM tasks").fetchall()
    sweep = c.execute("SELECT n_tasks, n_succeeded, n_queued FROM sweeps").fetchone()
    c.close()
    assert len(tasks) == 4 and all(t["spec_hash"] != victim or t["status"] == "queued" for t in tasks)
    assert sweep["n_tasks"] == 4 and sweep["n_succeeded"] + sweep["n_queued"] == 4
    assert sweep["n_succeeded"] == complete_n - 1


def test_salvage_and_restore_are_refused_while_a_server_runs(tmp_path, monkeypatch):
    from fraglab.service.data import salvage as salvage_mod

    Queue(tmp_path).close()
    monkeypatch.setattr(salvage_mod, "server_is_running", lambda d: True)
    with pytest.raises(backup.BackupError, match="stop it"):
        salvage(tmp_path)
