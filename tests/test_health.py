"""Issue 24 item 3: /health tells the truth.  ``degraded`` with a 503 (for a load balancer)
when the store cannot be written (a full disk: a small tmpfs where this machine may mount
one, and SQLite's own page limit everywhere), when the database fails its check (a malformed
file), or when no worker is alive while work is queued."""

from __future__ import annotations

import os
import subprocess

import pytest
from fastapi.testclient import TestClient
from fraglab.service import db
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings
from fraglab.service.queue import Queue

from .test_api import API, BODY, LOCAL


def _app(data, **kw):
    client = TestClient(create_app(Settings(data_dir=data, **kw)), client=LOCAL)
    return client, {"Authorization": f"Bearer {read_token(data)}"}


def _degraded(client, *words):
    r = client.get(f"{API}/health")
    body = r.json()
    assert r.status_code == 503 and body["status"] == "degraded", r.text
    assert any(all(w in p for w in words) for p in body["problems"]), body["problems"]
    return body


def test_health_is_ok_then_degraded_while_work_waits_for_no_worker(tmp_path):
    client, auth = _app(tmp_path)
    r = client.get(f"{API}/health")
    assert r.status_code == 200 and r.json()["status"] == "ok" and r.json()["store"]["writable"], r.text
    client.post(f"{API}/sweeps", json=BODY, headers=auth)
    body = _degraded(client, "no live worker while 4 tasks are queued")
    assert body["workers"] == 0
    q = Queue(tmp_path)
    q.register_worker("alive", pid=os.getpid())  # a live worker on this host
    r = client.get(f"{API}/health")
    assert r.status_code == 200 and r.json()["workers"] == 1, r.text
    q.close()


def test_health_at_sqlites_page_limit_is_degraded(tmp_path, monkeypatch):
    """SQLite's own limit (max_page_count at the current size): what a full disk does to it."""
    client, auth = _app(tmp_path)
    connect = db.connect

    def at_the_limit(*a, **k):
        conn = connect(*a, **k)
        n = conn.execute("PRAGMA page_count").fetchone()[0]
        conn.execute(f"PRAGMA max_page_count = {n}")
        return conn

    monkeypatch.setattr(db, "connect", at_the_limit)
    client, auth = _app(tmp_path)
    body = _degraded(client, "cannot be written", "full")
    assert body["store"]["writable"] is False
    r = client.post(f"{API}/sweeps", json={**BODY, "realisations": 50}, headers=auth)  # 100 tasks
    assert r.status_code == 503 and r.json()["message"].startswith("storage error: database or disk is full"), r.text
    monkeypatch.setattr(db, "connect", connect)
    client, auth = _app(tmp_path)
    assert client.get(f"{API}/health").status_code == 200


@pytest.fixture
def small_tmpfs(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if (
        os.geteuid() != 0
        or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], capture_output=True).returncode
        != 0
    ):
        pytest.skip("this machine does not let the tests mount a tmpfs (the page-limit test covers it)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_health_on_a_full_disk_is_degraded(small_tmpfs):
    data = small_tmpfs / "data"
    client, auth = _app(data, min_free_bytes=256 << 10)
    assert client.post(f"{API}/sweeps", json=BODY, headers=auth).status_code == 201
    Queue(data).register_worker("alive", pid=os.getpid())
    assert client.get(f"{API}/health").status_code == 200
    with open(small_tmpfs / "filler", "wb") as f:  # fill the disk
        try:
            while True:
                f.write(b"\0" * (64 << 10))
                f.flush()
        except OSError:
            pass
    body = _degraded(client, "cannot be written", "bytes free")
    assert body["store"]["free_bytes"] < 256 << 10
    (small_tmpfs / "filler").unlink()
    assert client.get(f"{API}/health").status_code == 200


def test_health_on_a_malformed_database_is_degraded_and_writes_stop(tmp_path):
    client, auth = _app(tmp_path)
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    q = Queue(tmp_path)
    q.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    q.close()
    with open(db.db_path(tmp_path), "r+b") as f:  # the live server's file: pages after the first zeroed
        f.seek(4096)
        size = os.path.getsize(db.db_path(tmp_path))
        f.write(b"\0" * (size - 4096))
    body = _degraded(client, "cannot be trusted")
    assert body["store"]["check"] == "failed"
    r = client.post(f"{API}/sweeps/{sid}/cancel", headers=auth)
    assert r.status_code == 503 and "writes are stopped" in r.json()["message"]
