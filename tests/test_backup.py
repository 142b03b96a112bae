"""Issue 24 item 2: a damaged WAL or database file must not destroy the store.

Checkpoints put the WAL into the database file (at start, on a schedule, at stop), so a
truncated WAL loses nothing; ``fraglab backup`` makes online, checked copies and ``serve``
keeps snapshots; a malformed database is a 503 ``storage error`` that stops every write; and
``fraglab restore`` brings back every finished result from a backup.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys

from fastapi.testclient import TestClient
from fraglab.service import backup, db
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings
from fraglab.service.health import StoreHealth

from tests.service_helpers import LiveServer

from .test_api import API, BODY, LOCAL, complete_some
from .test_storage import snapshot

CLI = [sys.executable, "-m", "fraglab.cli.main"]


def _store(tmp_path, n_done=3):
    """A data dir with 2 sweeps, n_done results, and the app's client on it."""
    client = TestClient(create_app(Settings(data_dir=tmp_path)), client=LOCAL)
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    ids = [client.post(f"{API}/sweeps", json={**BODY, "seed": s}, headers=auth).json()["id"] for s in (1, 2)]
    complete_some(tmp_path, n_done)
    return client, auth, ids


def _wal(tmp_path):
    return tmp_path / "fraglab.sqlite-wal"


def test_a_checkpoint_leaves_nothing_only_in_the_wal(tmp_path):
    """The issue's store: every result in fraglab.sqlite-wal, a 4 KB database file.  After the
    maintenance round (what serve runs at start, every checkpoint_interval_s and at stop) a
    truncated WAL loses nothing."""
    client, auth, ids = _store(tmp_path, n_done=5)
    before = snapshot(tmp_path)
    settings = Settings(data_dir=tmp_path, snapshot_interval_s=0)
    keeper = backup.Maintenance(settings, StoreHealth(tmp_path, settings.min_free_bytes))
    keeper.tick(0.0)
    assert (tmp_path / "fraglab.sqlite").stat().st_size > 4096
    client.app.state.queue.close()
    del client
    with open(_wal(tmp_path), "r+b") as f:  # damage: the WAL cut after its header
        f.truncate(32)
    (tmp_path / "fraglab.sqlite-shm").unlink(missing_ok=True)
    assert snapshot(tmp_path) == before


def test_serve_checkpoints_at_start_and_stop_and_keeps_snapshots(tmp_path):
    data = tmp_path / "data"
    _store(data, n_done=2)
    assert _wal(data).stat().st_size > 0
    with LiveServer(data, args=["--snapshots-keep", "2"], log_path=tmp_path / "serve.log"):
        pass
    assert not _wal(data).exists() or _wal(data).stat().st_size == 0  # checkpointed at stop: WAL empty
    snaps = backup.snapshots(data)
    assert len(snaps) == 1  # one at start (none was there)
    c = sqlite3.connect(str(snaps[0]))
    assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert c.execute("SELECT count(*) FROM results").fetchone()[0] == 2
    c.close()
    for _ in range(3):  # at most snapshots_keep are kept
        backup.snapshot(data, keep=2)
    assert len(backup.snapshots(data)) == 2


def test_a_malformed_database_is_a_storage_error_stops_writes_and_restores_from_a_backup(tmp_path):
    data = tmp_path / "data"
    client, auth, ids = _store(data, n_done=4)
    out = subprocess.run([*CLI, "backup", str(tmp_path / "bk"), "--data", str(data)], capture_output=True, text=True)
    assert out.returncode == 0 and "integrity checked" in out.stdout, out.stderr
    copy = next((tmp_path / "bk").glob("fraglab-*.sqlite"))
    before = snapshot(data)
    backup.checkpoint(db.db_path(data))
    client.app.state.queue.close()
    client = TestClient(create_app(Settings(data_dir=data)), client=LOCAL)  # a live server, then
    # the damage: the database file cut to its first page, the WAL emptied (the two truncations)
    with open(db.db_path(data), "r+b") as f:
        f.truncate(4096)
    with open(_wal(data), "r+b") as f:
        f.truncate(0)
    for path in (f"/sweeps/{ids[0]}", "/sweeps"):
        r = client.get(API + path)
        assert r.status_code == 503 and r.json()["message"].startswith("storage error:"), (path, r.text)
    r = client.post(f"{API}/sweeps", json={**BODY, "seed": 7}, headers=auth)
    assert r.status_code == 503 and "shorter than" in r.json()["message"] and "restore" in r.json()["message"]
    r = client.post(f"{API}/sweeps/{ids[0]}/cancel", headers=auth)
    assert r.status_code == 503 and "writes are stopped" in r.json()["message"], r.text
    h = client.get(f"{API}/health")
    assert h.status_code == 503 and h.json()["status"] == "degraded", h.text
    assert any("cannot be trusted" in p for p in h.json()["problems"]), h.json()
    client.app.state.queue.close()
    # restored: every finished result is back, and the damaged files are kept aside
    out = subprocess.run([*CLI, "restore", str(copy), "--data", str(data)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert snapshot(data) == before
    aside = list(data.glob("damaged-*/fraglab.sqlite"))
    assert len(aside) == 1 and aside[0].stat().st_size == 4096
    client = TestClient(create_app(Settings(data_dir=data)), client=LOCAL)
    assert (
        client.get(f"{API}/sweeps/{ids[0]}").json()["counts"]["succeeded"]
        + client.get(f"{API}/sweeps/{ids[1]}").json()["counts"]["succeeded"]
        == 4
    )
    assert client.post(f"{API}/sweeps", json={**BODY, "seed": 7}, headers=auth).status_code == 201


def test_backup_and_restore_refuse_clearly(tmp_path):
    data = tmp_path / "data"
    out = subprocess.run([*CLI, "backup", str(tmp_path / "bk"), "--data", str(data)], capture_output=True, text=True)
    assert out.returncode == 1 and out.stderr.startswith("fraglab: error: no database to back up"), out.stderr
    (tmp_path / "junk.sqlite").write_bytes(b"not a database" * 100)
    _store(data, n_done=0)
    out = subprocess.run(
        [*CLI, "restore", str(tmp_path / "junk.sqlite"), "--data", str(data)], capture_output=True, text=True
    )
    assert out.returncode == 1 and "not a sound fraglab database" in out.stderr and "Traceback" not in out.stderr
    with LiveServer(data, log_path=tmp_path / "serve.log"):
        out = subprocess.run(
            [*CLI, "restore", str(tmp_path / "junk.sqlite"), "--data", str(data)], capture_output=True, text=True
        )
    assert out.returncode == 1 and "is running" in out.stderr, out.stderr
