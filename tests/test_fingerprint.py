"""Issue 24 item 1: results are tied to the code that made them.

* every worker proves at start that its code reproduces the golden digests recorded for its
  MODEL_VERSION (fraglab.engine.run.golden), and refuses to claim work otherwise: a copy of the
  package with one kernel constant changed is refused (in a temporary copy, never the tree);
* each stored result carries the engine digest of the code that made it;
* a result computed again that differs from the stored one is an error, never a silent
  replacement; a bit-identical one (another engine digest, a refactor) keeps the store.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from fraglab.engine.version import engine_source_digest
from fraglab.service import fingerprint
from fraglab.service.config import Settings
from fraglab.service.data import results as store
from fraglab.service.executor import ThreadExecutor
from fraglab.service.queue import Queue, ResultConflict
from fraglab.service.worker import Worker

from tests.service_helpers import synthetic_result, tiny_sweep

ROOT = Path(__file__).resolve().parents[1]


def test_this_code_reproduces_the_golden_digests_and_leaves_a_proof(tmp_path, monkeypatch):
    monkeypatch.setenv("FRAGLAB_CACHE", str(tmp_path))  # a fresh proof directory
    first = fingerprint.verify()
    assert not first.from_proof and first.engine_digest == engine_source_digest()
    assert fingerprint.proof_path().is_file()
    again = fingerprint.verify()
    assert again.from_proof and again.seconds == 0.0


def _copy_with_changed_constant(dst: Path) -> Path:
    """The installed layout (fraglab/engine, fraglab/service, fraglab/cli) with the Hertz force
    scaled by 1.001, importable through PYTHONPATH ahead of the installed package."""
    src = dst / "src"
    for folder in ("engine", "service", "cli"):
        shutil.copytree(ROOT / folder, src / "fraglab" / folder, ignore=shutil.ignore_patterns("__pycache__"))
    hertz = src / "fraglab" / "engine" / "model" / "hertz.py"
    text = hertz.read_text()
    assert "f_el = (4.0 / 3.0) * e_star * sq * xi" in text
    hertz.write_text(
        text.replace("f_el = (4.0 / 3.0) * e_star * sq * xi", "f_el = (4.0 / 3.0) * 1.001 * e_star * sq * xi")
    )
    return src


@pytest.mark.timeout(900)
def test_a_worker_with_a_changed_kernel_constant_refuses_to_claim_work(tmp_path):
    data = tmp_path / "data"
    q = Queue(data)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=2))
    src = _copy_with_changed_constant(tmp_path)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}  # the copy keys its own cache
    env.update(PYTHONPATH=str(src), FRAGLAB_CACHE=str(tmp_path / "cache"))
    p = subprocess.run(
        [sys.executable, "-m", "fraglab.service.worker", "--data", str(data), "--poll", "0.05", "--nice", "0"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=880,
    )
    assert p.returncode == fingerprint.EXIT_REFUSED, p.stderr[-3000:]
    assert "refusing to claim work" in p.stderr and "does not reproduce the golden results" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    rows = q.task_rows(view.id)
    assert [(r["status"], r["attempts"], r["lease_owner"]) for r in rows] == [("queued", 0, None)] * 2
    assert [w.state for w in q.list_workers()] == ["refused"]
    assert q.conn.execute("SELECT count(*) FROM results").fetchone()[0] == 0
    assert not list((tmp_path / "cache").glob("fingerprints/*.json"))  # no proof for that code
    q.close()


def _claimed(q: Queue, worker: str):
    q.register_worker(worker)
    return q.claim(worker, 30)


def test_each_stored_result_carries_the_engine_digest_that_made_it(tmp_path):
    q = Queue(tmp_path)
    q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    t = _claimed(q, "w")
    assert q.complete(t, synthetic_result(t.spec_hash))
    row = q.conn.execute("SELECT engine_digest FROM results").fetchone()
    assert row[0] == engine_source_digest() and len(row[0]) == 16
    q.close()


def test_a_different_result_for_a_stored_spec_is_an_error_and_keeps_the_stored_one(tmp_path):
    q = Queue(tmp_path)
    q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    first = _claimed(q, "w1")
    # w1's lease expires, w2 takes the task over and stores its result; w1 finishes late
    q.conn.execute("UPDATE tasks SET lease_expires_at = 0")
    q.reap(backoff_s=0)
    q.conn.execute("UPDATE tasks SET run_after = 0")
    second = _claimed(q, "w2")
    assert second.id == first.id
    assert q.complete(second, synthetic_result(second.spec_hash, seed=1))
    stored = q.conn.execute("SELECT data, sha256 FROM results").fetchall()
    with pytest.raises(ResultConflict, match="differs from the one stored"):
        q.complete(first, synthetic_result(first.spec_hash, seed=2, n_fragments=4))
    assert q.conn.execute("SELECT data, sha256 FROM results").fetchall() == stored
    # the same result again (another wall time, another engine digest: a bit-identical refactor) is fine
    again = dataclasses.replace(synthetic_result(first.spec_hash, seed=1), wall_time=123.0)
    with q.conn:
        store.insert_result(
            q.conn,
            first.spec_hash,
            again,
            store.encode_result(again),
            task_id=first.id,
            now=0.0,
            engine_digest="0123456789abcdef",
        )
    assert q.conn.execute("SELECT data, sha256 FROM results").fetchall() == stored
    q.close()


def test_a_worker_fails_a_task_whose_result_conflicts_with_the_store(tmp_path):
    """While the run was going, a different result for its spec reached the store: the task is
    failed (not retried) with the conflict, and the stored result stays."""
    q = Queue(tmp_path)
    view, _ = q.submit_sweep(tiny_sweep(n_v0=1, realisations=1))
    spec_hash = q.task_rows(view.id)[0]["spec_hash"]
    other = synthetic_result(spec_hash, seed=5)

    def run(spec, progress=None):
        side = Queue(tmp_path)
        with side.conn:
            store.insert_result(
                side.conn,
                spec_hash,
                other,
                store.encode_result(other),
                task_id=0,
                now=0.0,
                engine_digest="elsewhere0000000",
            )
        side.close()
        return synthetic_result(spec_hash, seed=6, n_fragments=5)

    w = Worker(Settings(data_dir=tmp_path, lease_s=5, poll_s=0.05), executor=ThreadExecutor(run), queue=q)
    w.run(max_tasks=1, idle_exit_s=1)
    row = q.task_rows(view.id)[0]
    assert row["status"] == "failed" and "differs from the one stored" in row["error"], row
    assert "elsewhere0000000" in row["error"]
    c = sqlite3.connect(str(tmp_path / "fraglab.sqlite"))
    assert c.execute("SELECT engine_digest FROM results").fetchall() == [("elsewhere0000000",)]
    c.close()
    q.close()


def _store_as(q: Queue, spec_hash: str, result, engine_digest: str) -> None:
    with q.conn:
        store.insert_result(
            q.conn, spec_hash, result, store.encode_result(result), task_id=0, now=0.0, engine_digest=engine_digest
        )


def test_a_row_stored_by_other_code_is_computed_again_not_reused(tmp_path):
    """Issue 37 item 5: a stored row whose engine digest is not this engine's (an edit that the
    golden cases do not exercise passes the fingerprint) is not reused by a submission or a
    claim; computing it again with the same bits makes it this engine's, other bits fail."""
    q = Queue(tmp_path)
    sweep = tiny_sweep(n_v0=1, realisations=2)
    hashes = [spec.spec_hash() for *_, spec in sweep.tasks()]
    _store_as(q, hashes[0], synthetic_result(hashes[0], seed=1), "othercode0000000")
    _store_as(q, hashes[1], synthetic_result(hashes[1], seed=2), engine_source_digest())
    view, _ = q.submit_sweep(sweep)
    rows = {r["spec_hash"]: r for r in q.task_rows(view.id)}
    assert (rows[hashes[0]]["status"], rows[hashes[1]]["status"]) == ("queued", "succeeded")
    assert not q.has_result(hashes[0]) and q.has_result(hashes[1])
    t = _claimed(q, "w")
    assert t.spec_hash == hashes[0]
    assert q.complete(t, dataclasses.replace(synthetic_result(hashes[0], seed=1), wall_time=9.0))
    assert q.conn.execute("SELECT engine_digest FROM results WHERE spec_hash = ?", (hashes[0],)).fetchone()[0] == (
        engine_source_digest()
    )
    assert q.has_result(hashes[0])
    q.close()


def test_the_export_carries_the_engine_digest_of_each_realisation(tmp_path):
    import h5py
    from fraglab.service.export import export_sweep_h5

    q = Queue(tmp_path)
    sweep = tiny_sweep(n_v0=1, realisations=2)
    hashes = [spec.spec_hash() for *_, spec in sweep.tasks()]
    view, _ = q.submit_sweep(sweep)
    made = dataclasses.replace(synthetic_result(hashes[0], seed=1), engine_digest="remoteworker0000")
    for _ in range(2):
        t = _claimed(q, "w")
        res = made if t.spec_hash == hashes[0] else synthetic_result(t.spec_hash, seed=2)  # no digest recorded
        assert q.complete(t, res)
    path = export_sweep_h5(q, view.id, tmp_path)
    with h5py.File(path) as f:
        got = [v.decode() for v in f["points/p0000/realisations/engine_digest"][()]]
    # the computing worker's digest where the result has it, else the storing worker's
    assert got == ["remoteworker0000", engine_source_digest()]
    q.close()
