"""Storage suite (issue 9): a read-only database, an unusable exports directory and corrupt
stored results each give a clear JSON error, and nothing is lost: once the fault is gone,
every sweep, task and result is there as before.

A real read-only database: SQLite's ``PRAGMA query_only`` on every connection of the app,
so the refusals are SQLite's own (``attempt to write a readonly database``, SQLITE_READONLY);
as root, ``chmod`` would not make the file read-only.  Stored results carry a SHA-256 of
their bytes (schema version 3), verified on every read.
"""

from __future__ import annotations

import json
import sqlite3
import zlib

import pytest
from fastapi.testclient import TestClient
from fraglab.engine.io.results_io import read_sweep_h5
from fraglab.service import db
from fraglab.service.app import create_app
from fraglab.service.auth import read_token
from fraglab.service.config import Settings
from fraglab.service.data import jobs as jobs_table
from fraglab.service.queue import CorruptResult, Queue, encode_result

from tests.service_helpers import claim_loop, synthetic_result

from .service_helpers import JOB_WAIT_S, job_worker
from .test_api import API, BODY, LOCAL, complete_some, make_env


@pytest.fixture
def env(tmp_path):
    with job_worker(tmp_path):
        yield make_env(tmp_path)


def snapshot(data_dir) -> dict:
    """Every row that matters, for 'nothing lost' comparisons."""
    c = sqlite3.connect(str(db.db_path(data_dir)))
    try:
        c.row_factory = sqlite3.Row
        return {
            t: [dict(r) for r in c.execute(f"SELECT * FROM {t} ORDER BY 1, 2")] for t in ("sweeps", "tasks", "results")
        }
    finally:
        c.close()


# ---- injected messages: only "busy"/"locked" invites a retry -------------------------------
def test_storage_errors_are_clear_and_only_busy_invites_a_retry(env, monkeypatch):
    client, auth, settings, app = env
    q = app.state.queue

    def raiser(msg):
        def f(*a, **k):
            raise sqlite3.OperationalError(msg)

        return f

    monkeypatch.setattr(q, "submit_sweep", raiser("attempt to write a readonly database"))
    r = client.post(f"{API}/sweeps", json=BODY, headers=auth)
    assert r.status_code == 503 and "retry-after" not in r.headers
    assert r.json()["message"].startswith("storage error: attempt to write a readonly database")
    monkeypatch.setattr(q, "submit_sweep", raiser("disk I/O error"))
    r = client.post(f"{API}/sweeps", json=BODY, headers=auth)
    assert r.status_code == 503 and "retry-after" not in r.headers and "disk I/O error" in r.json()["message"]
    monkeypatch.setattr(q, "submit_sweep", raiser("database is locked"))
    r = client.post(f"{API}/sweeps", json=BODY, headers=auth)
    assert r.status_code == 503 and r.headers["retry-after"] == "1" and "database busy" in r.json()["message"]


# ---- a real read-only database ---------------------------------------------------------------
def test_read_only_database_refuses_writes_clearly_serves_reads_and_loses_nothing(tmp_path, monkeypatch):
    client = TestClient(create_app(Settings(data_dir=tmp_path, export_wait_s=JOB_WAIT_S)), client=LOCAL)
    auth = {"Authorization": f"Bearer {read_token(tmp_path)}"}
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    complete_some(tmp_path, 2)
    with job_worker(tmp_path):  # the export and the summary made while the store was writable
        assert client.get(f"{API}/sweeps/{sid}/results.h5").status_code == 200
        assert client.get(f"{API}/sweeps/{sid}/summary").status_code == 200
    before = snapshot(tmp_path)

    connect = db.connect

    def read_only(*a, **k):
        conn = connect(*a, **k)
        conn.execute("PRAGMA query_only = 1")
        return conn

    monkeypatch.setattr(db, "connect", read_only)
    # a server on the read-only database: every connection it opens is read-only
    client = TestClient(create_app(Settings(data_dir=tmp_path)), client=LOCAL)
    writes = [(f"{API}/sweeps", {"json": {**BODY, "seed": 9}}), (f"{API}/sweeps/{sid}/cancel", {})]
    for path, kw in writes:
        r = client.post(path, headers=auth, **kw)
        assert r.status_code == 503 and r.headers["content-type"] == "application/json", (path, r.text)
        msg = r.json()["message"]
        assert msg.startswith("storage error: attempt to write a readonly database") and "permissions" in msg, msg
        assert "retry-after" not in r.headers  # a retry would fail the same way
    for path in ("/sweeps", f"/sweeps/{sid}", "/workers", f"/sweeps/{sid}/summary"):
        assert client.get(API + path).status_code == 200, path  # reads go on
    h = client.get(API + "/health")  # and /health says why writes fail
    assert h.status_code == 503 and any("readonly" in p for p in h.json()["problems"]), h.text
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    assert r.status_code == 200
    (tmp_path / "ro.h5").write_bytes(r.content)
    assert sum(p.n_realisations for p in read_sweep_h5(tmp_path / "ro.h5")[0]) == 2

    monkeypatch.setattr(db, "connect", connect)  # the disk is writable again; the server restarts
    assert snapshot(tmp_path) == before  # nothing lost, nothing half-written
    client = TestClient(create_app(Settings(data_dir=tmp_path)), client=LOCAL)
    assert client.post(f"{API}/sweeps", json={**BODY, "seed": 9}, headers=auth).status_code == 201
    assert client.post(f"{API}/sweeps/{sid}/cancel", headers=auth).status_code == 200


# ---- an unusable exports directory ----------------------------------------------------------
def test_unwritable_exports_dir_is_a_json_error_and_loses_nothing(env, tmp_path):
    client, auth, *_ = env
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    complete_some(tmp_path, 1)
    before = snapshot(tmp_path)
    (tmp_path / "exports").write_text("not a directory")  # fails for root too (chmod would not)
    for path in ("results.h5", "summary"):
        r = client.get(f"{API}/sweeps/{sid}/{path}")
        assert r.status_code == 503 and r.headers["content-type"] == "application/json", (path, r.text)
        assert "exports" in r.json()["message"], r.json()
    assert client.get(f"{API}/sweeps/{sid}").json()["counts"]["succeeded"] == 1
    (tmp_path / "exports").unlink()
    assert snapshot(tmp_path) == before
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    assert r.status_code == 200 and r.headers["content-type"] == "application/x-hdf5"


# ---- corrupt stored results -------------------------------------------------------------------
def _other_result_blob(tmp_path) -> bytes:
    """Valid stored bytes of a different result: they decode, only the checksum can tell."""
    return encode_result(synthetic_result("f" * 64, seed=99, n_fragments=7))


def _damage(tmp_path, sweep_id: str, damage: str) -> tuple[str, bytes]:
    """Damage the stored result of the first task of ``sweep_id``; returns (spec hash, new bytes)."""
    q = Queue(tmp_path)
    victim = q.conn.execute(
        "SELECT r.spec_hash, r.data FROM results r JOIN tasks t ON t.spec_hash = r.spec_hash"
        " WHERE t.sweep_id = ? ORDER BY t.id LIMIT 1",
        (sweep_id,),
    ).fetchone()
    data = bytearray(victim["data"])
    if damage == "undecodable":
        data = bytearray(b"\x00\x11\x22\x33")
    elif damage == "swapped":
        data = bytearray(_other_result_blob(tmp_path))
    else:
        data[len(data) // 2] ^= 0x01
    q.conn.execute("UPDATE results SET data = ? WHERE spec_hash = ?", (bytes(data), victim["spec_hash"]))
    q.close()
    return victim["spec_hash"], bytes(data)


def _damaged_rows(tmp_path) -> list:
    c = sqlite3.connect(str(db.db_path(tmp_path)))
    try:
        return c.execute("SELECT spec_hash, data, reason FROM results_damaged").fetchall()
    finally:
        c.close()


@pytest.mark.parametrize("damage", ["undecodable", "swapped", "bit-flip"])
def test_a_damaged_stored_result_found_by_a_read_is_set_aside_and_computed_again(env, tmp_path, damage, monkeypatch):
    """A read that meets a damaged row answers a clear JSON error once, sets the row aside (bytes
    kept in results_damaged) and queues its realisation again; nothing else is touched."""
    client, auth, *_ = env
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    other = client.post(f"{API}/sweeps", json={**BODY, "seed": 2}, headers=auth).json()["id"]
    complete_some(tmp_path, 8)  # both sweeps finish
    victim, data = _damage(tmp_path, sid, damage)
    before = snapshot(tmp_path)
    q = Queue(tmp_path)
    with pytest.raises(CorruptResult, match="corrupt"):
        q.get_result(victim)
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    assert r.status_code == 500 and r.headers["content-type"] == "application/json", r.text
    msg = r.json()["message"]
    assert "stored result of H = 3.0" in msg and "corrupt" in msg and victim[:16] in msg, msg
    assert "set aside" in msg and "computed afresh" in msg, msg
    if damage != "undecodable":
        assert "SHA-256" in msg, msg  # decodable bytes: only the checksum tells
    assert [(h, bytes(d)) for h, d, _ in _damaged_rows(tmp_path)] == [(victim, data)]  # kept aside
    v = client.get(f"{API}/sweeps/{sid}").json()
    assert v["counts"]["succeeded"] == 3 and v["counts"]["queued"] == 1 and v["state"] == "running", v
    # the reads go on: the 3 sound results, the other sweep whole
    r = client.get(f"{API}/sweeps/{sid}/summary")
    assert r.status_code == 200, r.text
    r = client.get(f"{API}/sweeps/{other}/results.h5")
    assert r.status_code == 200
    (tmp_path / "other.h5").write_bytes(r.content)
    assert sorted(p.n_realisations for p in read_sweep_h5(tmp_path / "other.h5")[0]) == [2, 2]
    after = snapshot(tmp_path)
    changed = [a for a, b in zip(after["tasks"], before["tasks"]) if a != b]
    assert len(changed) == 1 and changed[0]["spec_hash"] == victim and changed[0]["status"] == "queued"
    assert [r for r in before["results"] if r["spec_hash"] != victim] == after["results"]
    # computed again: the sweep is whole
    assert len(claim_loop(str(tmp_path), "again", 0.0)) == 1
    assert client.get(f"{API}/sweeps/{sid}").json()["state"] == "succeeded"
    monkeypatch.setattr(jobs_table, "RETRY_FAILED_S", 0.0)  # the failed export stands that long, then is made again
    r = client.get(f"{API}/sweeps/{sid}/results.h5")
    (tmp_path / "again.h5").write_bytes(r.content)
    assert sorted(p.n_realisations for p in read_sweep_h5(tmp_path / "again.h5")[0]) == [2, 2]
    q.close()


def test_a_flipped_bit_is_never_reused_from_the_store(env, tmp_path):
    """Issue 24 item 6: resubmitting the sweep, a new sweep that shares the damaged point, and a
    worker that claims it all count the damaged result as missing: it is computed again."""
    client, auth, *_ = env
    sid = client.post(f"{API}/sweeps", json=BODY, headers=auth).json()["id"]
    complete_some(tmp_path, 4)
    victim, data = _damage(tmp_path, sid, "bit-flip")
    r = client.post(f"{API}/sweeps", json=BODY, headers=auth)  # resubmitted
    assert r.status_code == 200 and r.json()["state"] != "succeeded" and r.json()["counts"]["queued"] == 1, r.json()
    assert [bytes(d) for _, d, _ in _damaged_rows(tmp_path)] == [data]
    # a wider sweep with the same seed shares the 4 points: 3 from the store, the damaged one queued
    wider = client.post(f"{API}/sweeps", json={**BODY, "velocities": [0.2, 0.3, 0.4]}, headers=auth).json()
    assert wider["counts"] == {**wider["counts"], "succeeded": 3, "queued": 3}, wider
    assert len(claim_loop(str(tmp_path), "again", 0.0)) == 3  # the damaged point once, the 2 new ones
    assert client.get(f"{API}/sweeps/{sid}").json()["state"] == "succeeded"
    assert client.get(f"{API}/sweeps/{wider['id']}").json()["state"] == "succeeded"
    # and a claim of a task whose stored result went bad meanwhile runs it instead of reusing it
    q = Queue(tmp_path)
    _damage(tmp_path, sid, "bit-flip")
    assert not q.has_result(victim) and len(_damaged_rows(tmp_path)) == 2
    q.close()


def test_every_stored_result_carries_the_sha256_of_its_bytes(tmp_path):
    q = Queue(tmp_path)
    from tests.service_helpers import tiny_sweep

    q.submit_sweep(tiny_sweep(n_v0=2, realisations=2))
    complete_some(tmp_path, 4)
    rows = q.conn.execute("SELECT data, sha256 FROM results").fetchall()
    assert len(rows) == 4 and all(r["sha256"] == db.sha256_hex(r["data"]) and len(r["sha256"]) == 64 for r in rows)
    q.close()


def test_a_version_2_store_migrates_with_checksums(tmp_path):
    """Results stored before schema version 3 get the checksum of their bytes and read as before."""
    conn = db.connect(db.db_path(tmp_path))
    for version in (0, 1):
        for stmt in db._split_sql(db.MIGRATIONS[version]):
            conn.execute(stmt)
    conn.execute("PRAGMA user_version = 2")
    from fraglab.engine.version import MODEL_VERSION

    from tests.service_helpers import tiny_sweep

    sweep = tiny_sweep(n_v0=1, realisations=1)
    H, v0, r, spec = next(sweep.tasks())
    h = spec.spec_hash()
    blob = zlib.compress(json.dumps(synthetic_result(h).to_dict()).encode())
    conn.execute(
        "INSERT INTO sweeps (id, sweep_key, spec_json, model_version, n_tasks, created_at)"
        " VALUES ('old', 'oldkey', ?, ?, 1, 0)",
        (json.dumps(sweep.to_dict()), MODEL_VERSION),
    )
    conn.execute(
        "INSERT INTO tasks (sweep_id, h, v0, realisation, seed, spec_hash, status, created_at)"
        " VALUES ('old', ?, ?, 0, ?, ?, 'succeeded', 0)",
        (H, v0, spec.seed, h),
    )
    conn.execute(
        "INSERT INTO results (spec_hash, model_version, data, created_at) VALUES (?, ?, ?, 0)", (h, MODEL_VERSION, blob)
    )
    conn.close()
    q = Queue(tmp_path)
    assert q.conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION >= 3
    assert q.conn.execute("SELECT sha256 FROM results").fetchone()[0] == db.sha256_hex(blob)
    assert q.get_result(h).n_fragments == 3
    assert [len(res) for _, _, res in q.sweep_points("old")] == [1]
    q.close()
